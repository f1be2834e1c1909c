"""FlightSession: every decision of one companion flight over MAVLink, with no I/O.

The session reads no clock, opens no socket, waits on nothing and writes no file. A driver
(:class:`flightctl.companion.Companion` on a live link, in lockstep or in a replay;
:mod:`flightctl.simulate_mavlink` for the study) owns the time and the link and calls it in three ways:

* ``on_event(event)``: a decoded MAVLink event or sample (:mod:`flightctl.mavlink.events`,
  :mod:`flightctl.types`), at the driver's clock snapshot ``now_us`` (set before the call);
* ``tick(now_us, autopilot_now_us) -> (packets, record)``: one control tick: samples to the core
  (:class:`flightctl.core.FlightCore`: estimator, guidance, sliding-mode controller), the setpoint mapping
  (:mod:`flightctl.control.mapping`), the clamps, the failsafe (:mod:`flightctl.safety.failsafe`) and the
  safety commands' retries; the packets to send, in order, and the tick's row (None when no tick ran);
* ``flight()``: the pre-flight and flight sequence (:mod:`flightctl.session.sequence`), a generator of
  :class:`~flightctl.session.options.Wait` (tick until a condition or a timeout; the driver sends back
  whether the condition held) and :class:`~flightctl.session.options.Send` steps.

Packets the session decides outside a tick or a Send (a land command after a failure, an altitude stream
request made while telemetry is awaited) wait in ``outbox`` for the driver, which sends them before it
waits or ticks again.

Operator stops (Ctrl-C, SIGTERM) are requests: the driver hands their count to :meth:`take_stops` at its
next step, and the failsafe and the sequence act on it there; nothing is sent from a signal handler.

Time: ``now_us`` is the driver's clock snapshot [us] (its monotonic clock on a live link, rounded to 4 us; the
replay's clock; unused in lockstep, where simulation time is the period marker ``marker_us``). Autopilot time
(``autopilot_now_us``, message timestamps) is in microseconds of the autopilot's clock.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque
from operator import attrgetter

from flightctl.autopilots import ardupilot as apm
from flightctl.autopilots import px4
from flightctl.control import mapping, mapping_kernel, smc_kernel
from flightctl.core import FlightCore
from flightctl.estimation import kalman, sensor_kernels
from flightctl.frozen import maker
from flightctl.guidance import segments
from flightctl.mavlink import events as ev
from flightctl.mavlink.codec import Codec, signing_timestamp
from flightctl.mavlink.timesync import TimesyncEstimator
from flightctl.safety.commands import EXPIRED, RetriedCommand
from flightctl.safety.crash import CrashDetector
from flightctl.safety.failsafe import (EXIT, HANDBACK, LAND, NOMINAL, Failsafe, FailsafeDecision, FailsafeInputs,
                                       estimate_fault)
from flightctl.session.options import (_SAFETY_RETRY_US, ATTITUDE_OUTPUT_GAINS, CLOCKS, COMPANION_SYSID, GUID_TIMEOUT_S,
                                       LANDED_ON_GROUND, LIFTOFF_MEASURED_M, MAV_AUTOPILOT_INVALID,
                                       MAV_CMD_SET_MESSAGE_INTERVAL,
                                       MAV_COMP_ID_AUTOPILOT1, OUTPUTS, STALE_BACKLOG_US, TOUCHDOWN_FRESH_US,
                                       TOUCHDOWN_GAP_M, TOUCHDOWN_STALL_S, TOUCHDOWN_STALL_SPEED_M_S, VEHICLE_TYPES,
                                       CompanionOptions, FlightSummary, TargetError, needed_telemetry)
from flightctl.session.records import FlightRecords
from flightctl.session.sequence import FlightSequence
from flightctl.session.telemetry import TelemetryRequests
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample

_make_failsafe_inputs = maker(FailsafeInputs)
#: the decision of every tick with the failsafe off (the study's runs: keep streaming whatever happens)
_NO_FAILSAFE = FailsafeDecision(0, NOMINAL, None, False, True, False, False, True, None, False)
_SAMPLES = (ImuSample, AttitudeSample, PositionSample, BaroSample, MagSample)
_T_US = attrgetter("t_us")


def flight_core(cfg, estimator: str, profile: str | None, output: str, pending, origin_ned_m, newest_t_us: int,
                switching: str | None = None, ardupilot: bool = False, explicit=()) -> FlightCore:
    """The FlightCore of a flight over MAVLink, made at the first tick that knows the vehicle's local position.

    Parameters
    ----------
    cfg : Config; estimator : 'kf' | 'none' | 'raw'; profile : mission profile name (None = default);
    output : 'rates' | 'attitude' | 'actuator'; switching : switching-law override (None = params).
    pending : the samples received so far and not yet fused (their timestamps [us], autopilot clock).
    origin_ned_m : the first LOCAL_POSITION_NED position, NED [m]: the mission's start point.
    newest_t_us : timestamp of the newest sample received [us] (autopilot clock).
    ardupilot : the vehicle is an ArduPilot one (its rules for the tilt's heading and the outer loop's gains:
        flightctl.autopilots.ardupilot). explicit : the flight's --set overrides (they win over those rules).

    The heading is the newest pending attitude sample's yaw [rad] (else the profile's); mission time 0 is
    put far in the future until :meth:`FlightCore.start_mission`; the filter starts at the oldest pending
    sample. The companion and the study's MAVLink runner (:mod:`flightctl.simulate_mavlink`) both use this.
    """
    if ardupilot and output != "attitude" and apm.softened_outer_loop(output):
        # (attitude output has them already, from its options)
        cfg = apm.with_overrides(cfg, ATTITUDE_OUTPUT_GAINS, explicit)
    yaw0 = None
    att = [e for e in pending if isinstance(e, AttitudeSample)]
    if att:
        yaw0 = att[-1].euler_rad[2]
    core = FlightCore(cfg, estimator, switching, profile=profile, t0_us=newest_t_us + 10**12,
                      origin_ned_m=origin_ned_m, yaw0_rad=yaw0)
    core.estimator.t_us = min(e.t_us for e in pending) if pending else newest_t_us
    # an attitude setpoint is (roll_d, pitch_d, psi_d) as a whole: resolve the tilt about psi_d
    core.controller.tilt_at_commanded_heading = (apm.tilt_at_commanded_heading(output) if ardupilot
                                                 else output == "attitude")
    return core


def warm_up(cfg, estimator: str) -> None:
    """Compile (or load from numba's cache) the estimator's and the controller's kernels: ~20 s once per
    install, ~0.5 s later. A driver does this before the link matters, not at the first estimator step."""
    if estimator == "kf":
        kalman.warm_up(cfg.estimator, cfg.vehicle)
    elif estimator == "raw":
        sensor_kernels.warm_up()
    smc_kernel.warm_up()
    segments.warm_up()
    mapping_kernel.warm_up()


class FlightSession(FlightSequence, TelemetryRequests, FlightRecords):
    """One flight's decisions (module docstring).

    Parameters
    ----------
    cfg : Config (flightctl.config).
    opts : CompanionOptions.
    log : callable taking one line of text.
    wall_offset_us : Unix time of the driver's clock 0 [us], a multiple of 4 (TIMESYNC requests and our
        HEARTBEATs are scheduled in Unix time, the .tlog records' base, so that a replay sends the same bytes).
    now_us : the driver's clock snapshot at the start [us].
    """

    def __init__(self, cfg, opts: CompanionOptions = CompanionOptions(), log=print, wall_offset_us: int = 0,
                 now_us: int = 0) -> None:
        if opts.output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, got {opts.output!r}")
        if opts.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {opts.clock!r}")
        if opts.tick_source not in ("wall", "telemetry"):
            raise ValueError(f"tick_source must be 'wall' or 'telemetry', got {opts.tick_source!r}")
        self.cfg, self.opts, self.log = cfg, opts, log
        self._now_us = now_us
        self.wall_offset_us = wall_offset_us
        #: packets decided outside a tick or a Send step, for the driver to send next (module docstring)
        self.outbox: list = []
        # (BodyRates: no branch of on_event uses them; MagSample: only the raw-sensor estimator does)
        # the autopilot is chosen here (_on_heartbeat), not by the codec's first heartbeat
        self.codec = Codec(source_system=COMPANION_SYSID, body_rates=False, mag=opts.estimator == "raw",
                           target_system=opts.target_system, target_component=opts.target_component,
                           auto_target=False)
        if opts.signing_key is not None:
            # sign what we send and accept only correctly signed frames (the autopilot's policy too)
            self.codec.setup_signing(opts.signing_key, signing_timestamp(wall_offset_us + now_us),
                                     opts.signing_link_id)
        self._event_tap = getattr(opts.setpoints, "on_event", None)
        #: the control rate [Hz]: the tick's and the controller's time step are one value, the params'
        #: sim.control_rate_hz (``flightctl --rate`` sets it); an opts.rate_hz that differs is refused
        self.rate_hz = rate_hz = float(cfg.sim.control_rate_hz)
        if opts.rate_hz is not None and float(opts.rate_hz) != rate_hz:
            raise ValueError(f"rate_hz {opts.rate_hz:g} Hz differs from the params' sim.control_rate_hz {rate_hz:g} Hz "
                             "(the tick and the controller's time step are one value)")
        self.period_s = 1.0 / rate_hz
        self.period_us = int(round(1e6 / rate_hz))
        self._lockstep = opts.tick_source == "telemetry"
        self._reorder_us = int(opts.reorder_s * 1e6)
        v = cfg.vehicle
        #: the vehicle and loop constants of the rate-mode mapping (mapping.body_rate_setpoint's arguments)
        self._rate_map = (v.inertia_kg_m2, v.rotor_inertia_kg_m2, 1.0 if v.front_rear_spin_cw else -1.0,
                          opts.tau_rate_s, self.period_s, opts.limits.rate_max_rad_s)
        #: the U a dry run tells the estimator: hover thrust, no torque
        self._hover_u = (v.mass_kg * v.gravity_m_s2, 0.0, 0.0, 0.0)
        self.summary = FlightSummary(output=opts.output)
        self.failsafe = Failsafe(opts.failsafe)
        self.crash = CrashDetector()
        self._hb_rx_us = None              # clock snapshot of the newest autopilot HEARTBEAT [us]
        self._disarm_requested = False     # we asked for a disarm or the land mode (a disarm then is no crash sign)
        self._arm_sent = False             # we asked for arming (only then may a failure land the vehicle)
        #: the failsafe's land and disarm, re-sent until the heartbeat confirms them (flightctl.safety.commands)
        self._land_cmd = RetriedCommand("land", _SAFETY_RETRY_US, int(opts.land_timeout_s * 1e6))
        self._disarm_cmd = RetriedCommand("disarm", 2 * _SAFETY_RETRY_US, int(opts.land_timeout_s * 1e6))
        self._stops_seen = 0               # operator stops the session has taken (take_stops)
        self._aborting = False             # landing after a failed sequence (FlightSequence.flight)
        self.core: FlightCore | None = None
        self.thrust = mapping.ThrustCalibration.from_model(v.mass_kg, v.gravity_m_s2, v.u1_max_n)
        self._init_state()

    def _init_state(self) -> None:
        """The flight's state before anything is heard (what the autopilot said, the telemetry, the mission)."""
        opts = self.opts
        self.hb: ev.Heartbeat | None = None
        self.acks: dict = {}
        self.params: dict = {}
        self.statustext: deque = deque(maxlen=20)
        #: PX4's EVENT messages (its status reports to a link that sent no GCS heartbeat): the newest few
        self.autopilot_events: deque = deque(maxlen=20)
        self.autopilot_version: ev.AutopilotVersion | None = None
        self.landed_state: int | None = None
        self.prearm_ok: bool | None = None
        #: ArduPilot (from the first heartbeat): its rules in flightctl.autopilots.ardupilot
        self._ardupilot = False
        #: SET_MESSAGE_INTERVAL results by message id (MAV_RESULT; None: no ack came)
        self.stream_results: dict = {}
        self._stream_order = None          # the stream requests awaiting their acks (message ids, in order)
        self._stream_acks: list = []
        self._streams_sent_us = 0
        self._stream_retry_us = 0       # ArduPilot: the last re-request of streams that have not come
        #: the altitude source in use (a codec baro_from name), the ones given up, when it was chosen [us]
        self.altitude_source: str | None = None
        self._precise_altitude = False
        self._altitude_given_up: list = []
        self._altitude_chosen_us = 0
        self._imu_fallback_sent = False
        #: ArduPilot: the newest ATTITUDE_TARGET, and the body rates sent since (t_us, (p, q, r))
        self.attitude_target: ev.AttitudeTarget | None = None
        self._rates_sent: deque = deque(maxlen=400)
        self._target_fallback = None       # (q, t_us): own integration when no ATTITUDE_TARGET comes
        #: pre-mission thrust: 0, or on ArduPilot after arming a small one that lets it spool up
        self._idle_thrust = 0.0
        self._airborne_said = False
        #: ArduPilot, a live PX4: the landing was handed to the autopilot's land mode for the last centimetres
        self._land_handover = False
        self.pending: list = []
        #: the pending samples are in time order (each arrived no older than the newest before it)
        self._pending_sorted = True
        self.last_t_us: dict = {}          # sample kind -> (newest message timestamp [us], its arrival now_us)
        self.ap_clock = None               # (autopilot t_us, arrival snapshot [us]) of the newest sample
        self.origin = None                 # first LOCAL_POSITION_NED: the mission's start point
        self.pos_ned = None
        self.streaming = False
        self.mission_done = False
        self._estimator_failed = False
        self.decision = None
        self.marker_us = None              # lockstep: simulation time of the last period marker [us]
        #: lockstep: a period marker came since the driver last ticked (the driver clears it)
        self.marker_pending = False
        #: live link: TIMESYNC round trips and clock offset (the autopilot's clock of ap_now_us with
        #: opts.clock 'timesync'), and how far the telemetry clock ran behind the TIMESYNC one [us]
        self.timesync = TimesyncEstimator()
        self.clock_lag_us: list = []
        #: our next HEARTBEAT, Unix time [us] (None: at the first tick after anything was received)
        self._next_heartbeat_us = None
        self._stall_since_us = None        # landing: when the descent stalled (_touchdown_check)
        self._heartbeat_us = int(1e6 / opts.heartbeat_hz) if opts.heartbeat_hz > 0 else 0
        self.heartbeats_sent = 0
        self.mission_started = False
        self.mission_t0_us = None
        self.tick_times: list = []
        self.last_tick = None              # (t_us, Tick) of the latest control tick
        #: every control tick's (t_us, Tick) when a list (a replay's per-tick record), else not kept
        self.tick_log: list | None = None
        self.records: dict = {k: [] for k in ("t", "pos", "ref", "eul", "des", "u")}
        self.last_setpoint = None          # the latest tick's setpoint (the driver's status line)

    # ------------------------------------------------------------------------------ output
    def _emit(self, data: bytes, request: bool = False) -> None:
        """Queue one encoded message for the driver; a dry run sends nothing but telemetry requests
        (``request``: SET_MESSAGE_INTERVAL, which commands no flight)."""
        if (self.opts.dry_run and not request) or not data:
            return
        self.outbox.append(data)

    #: (the name a setpoint source, flightctl.identify, sends by)
    _send = _emit

    def take_outbox(self) -> list:
        """The queued packets, in order (the outbox is emptied)."""
        out, self.outbox = self.outbox, []
        return out

    def take_stops(self, n: int) -> bool:
        """The driver's count of operator stop requests (Ctrl-C, SIGTERM), handed over at its next step;
        everything decides with the count taken here. True when it is new (the driver records a stop marker)."""
        if n == self._stops_seen:
            return False
        self._stops_seen = n
        return True

    # ------------------------------------------------------------------------------ events
    #: sample type -> its kind's name, and event type -> handler (:data:`_SAMPLE_NAMES`, :data:`_EVENT_HANDLERS`;
    #: a subclass may take other tables, e.g. a replay's taps)
    _sample_names: dict = None        # (set after the class, below)
    _event_handlers: dict = None

    def on_event(self, e) -> None:
        """Take one decoded event: a sample (:meth:`_take_sample`) or another event, by its type
        (:attr:`_sample_names`, :attr:`_event_handlers`; a subclass is looked up by its bases once and then
        cached, so that it is taken as its base type was)."""
        if self._event_tap is not None:
            self._event_tap(e)
        kind = type(e)
        name = self._sample_names.get(kind)
        if name is None:
            handler = self._event_handlers.get(kind, _UNRESOLVED)
            if handler is _UNRESOLVED:
                handler = _resolve_event_type(kind, self._event_handlers)
                if handler is _SAMPLE:
                    name = self._sample_names[kind] = kind.__name__
            if name is None:
                if handler is not None:
                    handler(self, e)
                return
        self._take_sample(e, name)

    def _take_sample(self, e, name: str) -> None:
        """A sample of kind ``name``: pending for the estimator; its kind's newest time and the telemetry
        clock (the newest sample time, with our clock snapshot at its arrival) [us]."""
        now = self._now_us
        t = e.t_us
        self.last_t_us[name] = (t, now)
        if name == "AttitudeSample":
            self.crash.on_attitude(t, e.euler_rad[0], e.euler_rad[1])
        if self.ap_clock is None or t >= self.ap_clock[0]:
            self.ap_clock = (t, now)
        else:
            self._pending_sorted = False      # older than a sample before it (:meth:`_release_samples`)
        self.pending.append(e)

    def _on_local_position(self, e: ev.LocalPosition) -> None:
        self.pos_ned = e.pos_ned_m
        if self.origin is None:
            self.origin = e.pos_ned_m
        self.crash.on_position(e.t_us, self.origin[2] - e.pos_ned_m[2], e.vel_ned_m_s[2])

    def _on_heartbeat(self, e: ev.Heartbeat) -> None:
        if self.hb is None:
            if not self._is_target(e):
                return
            # the choice: this system and component from now on (the codec drops the others' messages)
            self.codec.target_system, self.codec.target_component = e.sysid, e.compid
        elif (e.sysid, e.compid) != (self.hb.sysid, self.hb.compid):
            return
        if e.is_autopilot:
            h = self.crash.height_m
            on_ground = self.landed_state == LANDED_ON_GROUND or (h is not None and h < self.crash.cfg.air_height_m)
            now = self._now_us
            pos = self.last_t_us.get("PositionSample")
            # (a heartbeat within 1.5 s before, and a position within 0.5 s: no gap in which it could have landed)
            fresh = (self._hb_rx_us is not None and now - self._hb_rx_us < 1_500_000 and pos is not None
                     and now - pos[1] < 500_000)
            self.crash.on_armed(e.armed, on_ground, self._disarm_requested, fresh)
            self.hb = e
            self._hb_rx_us = now

    def _is_target(self, e: ev.Heartbeat) -> bool:
        """Whether a heartbeat is of the autopilot to fly: the --target-system (and component) when given, else
        an autopilot (MAV_AUTOPILOT not INVALID) of a rotorcraft (:data:`VEHICLE_TYPES`) as component 1."""
        o = self.opts
        if not e.is_autopilot:
            return False
        if o.target_system:
            return e.sysid == o.target_system and (not o.target_component or e.compid == o.target_component)
        return e.mav_type in VEHICLE_TYPES and e.compid == MAV_COMP_ID_AUTOPILOT1

    def _autopilots_heard(self) -> list:
        """The (system, component) pairs heard as autopilots that :meth:`_is_target` would choose (without a
        --target-system): more than one is an ambiguous choice."""
        if self.opts.target_system:
            return []
        return sorted(k for k, (ap, kind) in self.codec.heard.items()
                      if ap != MAV_AUTOPILOT_INVALID and kind in VEHICLE_TYPES and k[1] == MAV_COMP_ID_AUTOPILOT1)

    def _check_one_autopilot(self) -> None:
        """Refuse (TargetError, exit 2) when two autopilots have been heard and none was named."""
        heard = self._autopilots_heard()
        if len({k[0] for k in heard}) > 1:
            raise TargetError("two or more autopilots on the link (systems "
                              + ", ".join(str(k[0]) for k in heard) + "): choose one with --target-system")

    def _on_command_ack(self, e: ev.CommandAck) -> None:
        if e.target_system not in (0, COMPANION_SYSID):
            return          # the answer to another system's command (a ground station's, with --forward)
        if e.command == MAV_CMD_SET_MESSAGE_INTERVAL and self._stream_order is not None:
            self._stream_acks.append(e.result)
        self.acks[e.command] = e

    def _on_statustext(self, e: ev.StatusText) -> None:
        self.statustext.append(e.text)
        self.log(f"autopilot: {e.text}")
        self.crash.on_statustext(e.text)

    def _on_autopilot_version(self, e: ev.AutopilotVersion) -> None:
        self.autopilot_version = e

    def _on_autopilot_event(self, e: ev.AutopilotEvent) -> None:
        self.autopilot_events.append(e)

    def _on_param_value(self, e: ev.ParamValue) -> None:
        self.params[e.name] = e

    def _on_extended_sys_state(self, e: ev.ExtendedSysState) -> None:
        self.landed_state = e.landed_state

    def _on_sys_status(self, e: ev.SysStatus) -> None:
        self.prearm_ok = e.prearm_ok

    def _on_attitude_target(self, e: ev.AttitudeTarget) -> None:
        if self.attitude_target is None or e.t_us >= self.attitude_target.t_us:
            self.attitude_target = e

    def _on_timesync(self, e: ev.Timesync) -> None:
        now = self._now_us
        if self._lockstep:
            if e.tc1_ns == 0:
                # lockstep end-of-period marker (docs/sitl.md): simulation time in ns; one tick is due
                self.marker_us = e.ts1_ns // 1000
                self.marker_pending = True
        elif e.tc1_ns > 0 and self.timesync.on_reply(e.tc1_ns, e.ts1_ns, self.wall_offset_us + now):
            # a reply to our request: how far the telemetry clock is behind the autopilot's now
            ts_now = self.timesync.autopilot_now_us(self.wall_offset_us + now)
            tel_now = self._telemetry_clock_us(now)
            if tel_now is not None:
                self.clock_lag_us.append(ts_now - tel_now)

    def ap_now_us(self) -> int | None:
        """The autopilot's clock now [us]. In lockstep the period marker's time. On a live link, with
        ``opts.clock == 'timesync'`` (the default) our clock plus the TIMESYNC offset once the autopilot
        has answered a request (:class:`TimesyncEstimator`), else the telemetry clock: the newest message
        timestamp plus the time since it came, which runs behind by the downlink's delay."""
        if self.ap_clock is None:
            return None
        if self._lockstep:
            return self.marker_us if self.marker_us is not None else self.ap_clock[0]
        now = self._now_us
        if self.opts.clock == "timesync" and self.timesync.offset_ns is not None:
            return self.timesync.autopilot_now_us(self.wall_offset_us + now)
        return self._telemetry_clock_us(now)

    def _telemetry_clock_us(self, now_us: int) -> int | None:
        """The telemetry clock (the newest message timestamp plus the time since it came) at our time
        now_us [us] (None before any telemetry)."""
        if self.ap_clock is None:
            return None
        t_us, at = self.ap_clock
        return t_us + (now_us - at)

    def _ages_at_s(self, ap_now_us: int | None, kind_a: str, kind_b: str) -> tuple:
        """Ages [s] of the newest samples of two kinds (None: none yet, or no autopilot clock), with the
        autopilot's clock now, ``ap_now_us`` [us], already read (the failsafe's attitude and altitude ages,
        once per tick)."""
        if ap_now_us is None:
            return None, None
        last = self.last_t_us
        va, vb = last.get(kind_a), last.get(kind_b)
        if self._lockstep:
            return (None if va is None else max(0.0, (ap_now_us - va[0]) * 1e-6),
                    None if vb is None else max(0.0, (ap_now_us - vb[0]) * 1e-6))
        now = self._now_us
        return None if va is None else (now - va[1]) * 1e-6, None if vb is None else (now - vb[1]) * 1e-6

    #: (the name the drivers and tests used before the session was split out)
    _on_event = on_event

    # ------------------------------------------------------------------------------ the tick
    def tick_time_us(self) -> int | None:
        """The autopilot's time of a tick at the snapshot ``now_us`` [us] (:meth:`ap_now_us`; None: unknown yet).
        On a live link kept increasing: a new TIMESYNC offset (a quicker round trip) may move the clock back
        a little."""
        t_us = self.ap_now_us()
        if t_us is not None and not self._lockstep and self.last_tick is not None and t_us <= self.last_tick[0]:
            t_us = self.last_tick[0] + 1
        return t_us

    def link_upkeep(self) -> None:
        """A live link, at a tick that knows the autopilot's clock (after its tick marker): our HEARTBEAT and
        the TIMESYNC request that is due, to the outbox."""
        if self._heartbeat_us:
            self._maybe_heartbeat()
        unix_us = self.wall_offset_us + self._now_us
        if self.hb is not None and not self.opts.dry_run and self.timesync.due(unix_us):
            # measure the link: one TIMESYNC request a second (the reply comes in on_event). Our times
            # in the exchange are Unix time, the .tlog records' base, so that a replay sends the same bytes
            self._emit(self.codec.timesync(0, self.timesync.request(unix_us)))

    def tick(self, now_us: int, autopilot_now_us: int | None) -> tuple:
        """One control tick: estimator, controller, mapping, clamps, failsafe, the safety commands' retries.

        Parameters
        ----------
        now_us : the driver's clock snapshot for the whole tick [us].
        autopilot_now_us : the tick's time on the autopilot's clock [us] (:meth:`tick_time_us`; None: unknown).

        Returns
        -------
        (packets, record)
            The encoded messages to send, in order; and the tick's row ``(tick, setpoint, failsafe state)``
            once the mission has started (for the per-tick table), else None.
        """
        self._now_us = now_us
        record = self._tick_body(autopilot_now_us)
        self._poll_commands()
        return self.take_outbox(), record

    def _tick_body(self, t_us: int | None):
        lockstep = self._lockstep
        if self.core is None:
            self._maybe_make_core()
        core = self.core
        if t_us is None or core is None:
            self._advance_lockstep()
            return None
        if self._precise_altitude and self.mission_started and not self._airborne_said:
            self._check_liftoff(core)
        try:
            core.on_samples(self._release_samples())
            tick = core.step(t_us, predict=lockstep)
            if tick.ref.landing and not tick.out.idle and self.mission_started and self.opts.setpoints is None:
                self._touchdown_check(tick, t_us)       # (a setpoint source, e.g. identify, lands its own way)
            self.last_tick = last = (t_us, tick)
            if self.tick_log is not None:
                self.tick_log.append(last)
            sp, u_applied = self._setpoint(tick, t_us)
            sp, report = mapping.clamp_setpoint(sp, self.opts.limits)
        except (mapping.SetpointError, ArithmeticError, ValueError) as exc:
            # a non-finite value in the chain (a diverged estimate makes math.cos raise): never send
            # anything computed from it; land (the failsafe sees the estimator as failed)
            self.summary.setpoints_refused += 1
            self.log(f"setpoint not sent: {type(exc).__name__}: {exc}")
            self._estimator_failed = True
            self._failsafe_step(t_us, t_us)
            self._advance_lockstep()
            return None
        if report is not mapping.NO_CLAMP and report.any:
            fired = self.summary.clamps_fired
            for name in report.fired:
                fired[name] = fired.get(name, 0) + 1
        decision = self._failsafe_step(t_us, t_us)
        if self.streaming and (decision.stream_setpoints or not self.mission_started):
            self._emit(self.codec.encode_setpoint(sp))
            self.summary.setpoints_sent += 1
            if self._ardupilot and sp.kind == "rates":
                self._rates_sent.append((t_us, sp.body_rates_frd_rad_s))
        elif lockstep:
            self._advance_lockstep()
        if self.opts.dry_run:
            # nothing is sent, so our U is not what the vehicle applies: the model-based filter assumes
            # hover thrust and no torque (the accelerometer and the autopilot's attitude then carry it)
            u_applied = self._hover_u
        core.on_actuators(u_applied, 0.0, t_us)
        # loop timing: wall time on a live link; simulation time in lockstep (where wall time only
        # says how fast the simulator runs)
        self.tick_times.append(t_us * 1e-6 if lockstep else self._now_us * 1e-6)
        self.last_setpoint = sp
        if self.mission_started:
            self._record(tick)
            return tick, sp, decision.state
        return None

    def _maybe_heartbeat(self) -> None:
        """Announce ourselves at ``opts.heartbeat_hz`` (MAV_TYPE_ONBOARD_CONTROLLER, MAV_STATE_ACTIVE), as
        every MAVLink component does: routers route by it and autopilots keep per-link state with it.
        On a live link only (a lockstep simulator advances on setpoints), from the first tick that knows
        the autopilot's clock, after its tick marker (so that a replay of the .tlog sends it at the same
        ticks), on the tick's clock snapshot."""
        unix_us = self.wall_offset_us + self._now_us
        if self._next_heartbeat_us is None or unix_us >= self._next_heartbeat_us:
            self._next_heartbeat_us = unix_us + self._heartbeat_us
            self._emit(self.codec.heartbeat())
            self.heartbeats_sent += 1


    def _command_now_us(self) -> int:
        """The time the safety commands' schedules run on [us]: simulation time in lockstep (so that a
        lockstep flight stays deterministic), else the clock snapshot."""
        if self._lockstep:
            return self.marker_us or 0
        return self._now_us

    def _poll_commands(self) -> None:
        """Re-send the pending safety commands that are due, until the heartbeat confirms them: land (the
        land mode, or disarmed) and disarm (disarmed); say once when one is given up."""
        hb = self.hb
        if hb is None:
            return
        now = self._command_now_us()
        for cmd, confirmed, send in ((self._land_cmd, hb.in_land_mode or not hb.armed, self._send_land),
                                     (self._disarm_cmd, not hb.armed, self._send_disarm)):
            if cmd.pending:
                if cmd.poll(now, confirmed):
                    send()
                elif cmd.state == EXPIRED:
                    self.log(f"{cmd.name} not confirmed by the autopilot after {cmd.total_sends} sends")

    def _release_samples(self) -> list:
        """Samples due for fusion. Lockstep: all of them. A live link: those older than the newest
        by ``reorder_s`` (the fusion horizon), so datagrams delayed by jitter are fused in timestamp
        order rather than dropped as late; the controller uses the estimate extrapolated to now."""
        pending = self.pending
        if self._lockstep or self.opts.reorder_s <= 0 or not pending:
            self.pending = []
            self._pending_sorted = True
            return pending
        # the newest sample received is pending (with a horizon > 0 it is never due), so this is
        # max(t_us of pending) - horizon
        cutoff = self.ap_clock[0] - self._reorder_us
        if self._pending_sorted:           # (the usual case, e.g. a replayed log): the due ones are a prefix
            k = bisect_right(pending, cutoff, key=_T_US)
            self.pending = pending[k:]
            return pending[:k]
        times = [e.t_us for e in pending]
        keep = [t for t in times if t > cutoff]
        self._pending_sorted = keep == sorted(keep)
        self.pending = [e for e, t in zip(pending, times) if t > cutoff]
        return [e for e, t in zip(pending, times) if t <= cutoff]

    def _advance_lockstep(self) -> None:
        """In lockstep, a tick that streams no setpoint still lets simulation time advance: send
        the null setpoint (type_mask 0xC7: attitude, rates and thrust ignored; docs/sitl.md)."""
        if self._lockstep:
            t = self.marker_us or 0
            self._emit(self.codec.set_attitude_target(t // 1000, 0xC7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))

    def _touchdown_check(self, tick, t_us: int) -> None:
        """Landing: the ground may be higher than the estimate's (PX4 SIH's EKF2 height drifts 0.2-0.6 m in a
        flight), and then the altitude rule that idles the motors 5 cm above it never fires: the vehicle
        pushed against the pad for a minute. When the reference is below the estimate by more than
        :data:`TOUCHDOWN_GAP_M` and the estimate has not descended for :data:`TOUCHDOWN_STALL_S`, the vehicle
        is on the ground: idle now (from the next tick; the autopilot's land detector then confirms it)."""
        est, ref = tick.est, tick.ref
        pos = self.last_t_us.get("PositionSample")
        # only on fresh telemetry: in a gap the estimate stops moving too, and idling then dropped the vehicle
        # from the air (a 1 s downlink blackout in the landing: "Crash detected")
        fresh = pos is not None and self._now_us - pos[1] < TOUCHDOWN_FRESH_US
        stalled = (fresh and abs(est.vel_ned_m_s[2]) < TOUCHDOWN_STALL_SPEED_M_S
                   and ref.pos_ned_m[2] - est.pos_ned_m[2] > TOUCHDOWN_GAP_M)
        if not stalled:
            self._stall_since_us = None
            return
        if self._stall_since_us is None:
            self._stall_since_us = t_us
        elif t_us - self._stall_since_us >= TOUCHDOWN_STALL_S * 1e6 and self._hands_over_landing():
            self._land_handover = True        # the autopilot's land mode and land detector take it from here
            self.log(f"touchdown: not descending for {TOUCHDOWN_STALL_S:.1f} s, "
                     f"{ref.pos_ned_m[2] - est.pos_ned_m[2]:.2f} m above the landing reference: handing over")
        elif t_us - self._stall_since_us >= TOUCHDOWN_STALL_S * 1e6:
            self.core.controller.idle = True
            self.log(f"touchdown: not descending for {TOUCHDOWN_STALL_S:.1f} s, "
                     f"{ref.pos_ned_m[2] - est.pos_ned_m[2]:.2f} m above the landing reference: motors to idle")

    def _maybe_make_core(self) -> None:
        if self.origin is None or self.ap_clock is None:
            return
        if self.opts.estimator != "raw" and "AttitudeSample" not in self.last_t_us:
            # the mission's heading is the vehicle's (the newest attitude): without one yet it would be the
            # profile's, and the vehicle would turn to it at take-off (a position may come first, e.g. a
            # stream another client asked for)
            return
        # A link's backlog: ArduPilot keeps writing a TCP/serial port while no client reads it, and a new client
        # first gets those old bytes (seconds-old samples). The filter must not start from them (an 11 s
        # prediction on the ground overflowed its covariance), nor the mission from an old position.
        cutoff = self.ap_clock[0] - STALE_BACKLOG_US
        if any(e.t_us < cutoff for e in self.pending):
            self.pending = [e for e in self.pending if e.t_us >= cutoff]
            self._pending_sorted = all(a.t_us <= b.t_us for a, b in zip(self.pending, self.pending[1:]))
            if self.pos_ned is not None:
                self.origin = self.pos_ned
        self.core = self._new_core()

    def _setpoint(self, tick, t_us):
        """Map the controller output to a Setpoint; return it and the U the estimator should assume."""
        out = tick.out
        if not self.mission_started:
            idle = mapping.rates_setpoint((0.0, 0.0, 0.0), self._idle_thrust, t_us)
            return idle, (0.0, 0.0, 0.0, 0.0)
        if self.opts.setpoints is not None:
            return self.opts.setpoints.setpoint(self, tick, t_us)
        u_app = (out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm)
        # The estimator assumes the SMC's U was applied: ours in actuator mode; in rates mode the rate
        # setpoint is built so that the autopilot's rate loop produces the SMC's angular acceleration
        # (docs/model.md §10b); in attitude mode it is the acceleration the SMC expects the autopilot's
        # attitude loop to need (a zero-torque model tracked worse: 4.6-6.0 s against 1.8 s to 5 %).
        u_est = u_app
        output = self.opts.output
        euler_des = out.euler_des_rad
        if self._ardupilot and self._precise_altitude and not self._airborne_said:
            # still on the pad: level. A tilt asked for on the ground only winds up ArduPilot's rate
            # integrators (the vehicle cannot tilt), and they throw it over at lift-off
            euler_des = (0.0, 0.0, euler_des[2])
        if output == "rates" and self._ardupilot:
            # ArduPilot integrates body rates into its attitude target: move that target to the SMC's
            # desired attitude (flightctl.autopilots.ardupilot)
            q_d = mapping.attitude_quaternion(*euler_des)
            rates = apm.rates_toward_attitude(self._ardupilot_target(t_us), q_d, apm.TARGET_TC_S,
                                              apm.held_rate_limit(GUID_TIMEOUT_S, self.opts.limits.rate_max_rad_s))
            return mapping.rates_setpoint(rates, self.thrust.normalize(out.u1_n), t_us), u_est
        if output == "rates":
            if out.idle:
                # landed, motors idling: hold zero body rates. The torque mapping would send the measured
                # rate back (zero torque = keep turning as you are), and on the ground that tipped real PX4
                # SIH over while its land detector was still deciding (a roll past 150 deg at idle thrust)
                return mapping.rates_setpoint((0.0, 0.0, 0.0), self.thrust.normalize(out.u1_n), t_us), u_est
            est = tick.est
            rates, thrust = mapping_kernel.rate_command(est.euler_rad, est.euler_rates_rad_s, out.u1_n, u_app[1:],
                                                        0.0, self.thrust, *self._rate_map)
            if not self._lockstep and self.hb is not None and self.hb.autopilot == "PX4":
                # PX4 holds the last rate for COM_OF_LOSS_T if we die: it must not tip the vehicle meanwhile
                rates = px4.clamp_rates(rates, px4.held_rate_limit(px4.OFFBOARD_LOSS_TIMEOUT_S,
                                                                   self.opts.limits.rate_max_rad_s))
            return mapping.rates_setpoint(rates, thrust, t_us), u_est
        if output == "attitude":
            # the heading reference's rate as the yaw-rate feed-forward (non-zero while psi_d turns)
            return mapping.attitude_setpoint(euler_des, self.thrust.normalize(out.u1_n), t_us,
                                             tick.ref.yaw_rate_rad_s), u_est
        v = self.cfg.vehicle
        controls = mapping.actuator_controls(*u_app, v.u1_max_n, v.u2_max_nm, v.u3_max_nm, v.u4_max_nm)
        return mapping.actuator_setpoint(controls, t_us), u_app

    def _check_liftoff(self, core) -> None:
        """With the autopilot's own fused altitude as the measurement (LOCAL_POSITION_NED, GLOBAL_POSITION_INT:
        centimetres, not a barometer's decimetres), lift-off is when it reads LIFTOFF_MEASURED_M above the pad:
        tell the estimator, whose own test (thrust against the measured climb, or 0.3 m of barometer) lags it
        by half a second on ArduPilot, where the vehicle climbs slowly off the pad."""
        est = core.estimator
        if not hasattr(est, "declare_airborne") or self.pos_ned is None or self.origin is None:
            return
        if self.origin[2] - self.pos_ned[2] > LIFTOFF_MEASURED_M:
            self._airborne_said = True
            self.log(f"lift-off at mission time {(self.last_tick[0] - self.mission_t0_us) * 1e-6 if self.last_tick else 0:.2f} s")
            if est.declare_airborne():
                self.log(f"lift-off: {self.altitude_source} reads {self.origin[2] - self.pos_ned[2]:.3f} m "
                         "above the pad: estimator leaves its ground model")

    def _ardupilot_target(self, t_us: int) -> tuple:
        """ArduPilot's attitude target at t_us (autopilot clock) [quaternion w, x, y, z]: the newest
        ATTITUDE_TARGET turned by the rates sent since; without ATTITUDE_TARGET, integrated from the
        attitude at the mission's start (said once)."""
        at, sent = self.attitude_target, self._rates_sent
        if at is not None:
            # for when this setpoint arrives (the uplink's delay), with ArduPilot's rate shaping
            up_us = 0 if self._lockstep else apm.uplink_delay_us(self.timesync.rtt_ns)
            apm.drop_superseded(sent, at.t_us, up_us)
            return apm.predict_target(at.q_wxyz, at.t_us, sent, t_us, at.body_rates_frd_rad_s, apm.ACCEL_MAX_RAD_S2,
                                      up_us)
        if self._target_fallback is None:
            self.log("ArduPilot sends no ATTITUDE_TARGET: integrating its attitude target from the rates sent")
            e = self.last_tick[1].est.euler_rad if self.last_tick is not None else (0.0, 0.0, 0.0)
            self._target_fallback = (mapping.attitude_quaternion(*e), t_us)
        q0, t0 = self._target_fallback
        q = apm.predict_target(q0, t0, sent, t_us)
        self._target_fallback = (q, t_us)
        while len(sent) > 1:
            sent.popleft()
        return q

    def _failsafe_step(self, t_us: int, ap_now_us: int | None):
        """The failsafe's decision at the tick of time t_us [us] (autopilot clock), and its actions (land,
        disarm); ap_now_us: the autopilot's clock now (:meth:`ap_now_us`, read once for the tick) [us]."""
        if self.mission_done and self.decision is not None:
            return self.decision          # landed and idle: leaving offboard now is expected
        if not self.opts.failsafe_enabled:
            self.decision = d = _NO_FAILSAFE
            return d
        hb = self.hb
        pos, origin = self.pos_ned, self.origin
        home = None if pos is None or origin is None else (pos[0] - origin[0], pos[1] - origin[1], pos[2] - origin[2])
        altitude = "BaroSample" if "BaroSample" in self.last_t_us else "PositionSample"
        att_age, alt_age = self._ages_at_s(ap_now_us, "AttitudeSample", altitude)
        now = self._now_us
        hb_age = None if self._hb_rx_us is None or self._lockstep else (now - self._hb_rx_us) * 1e-6
        fault = None
        if self.mission_started and self.last_tick is not None and origin is not None:
            est = self.last_tick[1].est
            p = est.pos_ned_m
            fault = estimate_fault(est.euler_rad, est.euler_rates_rad_s, (p[0] - origin[0], p[1] - origin[1],
                                   p[2] - origin[2]), est.vel_ned_m_s, self.opts.failsafe)
        # FailsafeInputs in field order (now_us, attitude_age_s, altitude_age_s, estimator_converged, mode,
        # in_offboard, armed, landed, pos_from_home_ned_m, stop_requests, in_land_mode): keywords cost 0.6 us,
        # and the dataclass's own constructor twice what flightctl.frozen.maker's does
        d = self.failsafe.update(_make_failsafe_inputs(
            t_us, att_age, alt_age, self._converged(),
            hb.mode if hb else "", bool(hb and hb.in_offboard), bool(hb and hb.armed),
            self.landed_state == LANDED_ON_GROUND, home, self._stops_seen, bool(hb and hb.in_land_mode),
            self.crash.reason, hb_age, fault))
        if d.changed and d.state != NOMINAL:
            self.log(f"failsafe {d.state}: {d.reason}")
            if d.state in (LAND, HANDBACK) or (d.state == EXIT and self._stops_seen >= 2):
                self.summary.failsafe = self.summary.failsafe or d.reason
        if d.command_land:
            self._command_land()
        if d.request_disarm:
            self._disarm_requested = True
            if self._disarm_cmd.start(self._command_now_us()):     # rate-limited (flightctl.safety.commands)
                self._send_disarm()
        self.decision = d
        return d

    def _converged(self) -> bool:
        """Estimator health: before take-off, position and attitude known to 5 cm / 0.05 rad (the
        arming condition); in flight, only a diverged filter (non-finite, or position sigma over
        1 m) counts, so that a telemetry gap is reported by the staleness watchdog as what it is."""
        core = self.core
        if core is None or self._estimator_failed:
            return False
        return bool(core.estimator.converged(in_flight=self.mission_started))

    def _command_land(self) -> None:
        """Command the autopilot's land mode now, and keep re-sending it until the heartbeat shows it
        (:meth:`_poll_commands`)."""
        self._land_cmd.start(self._command_now_us())
        self._send_land()

    def _send_disarm(self) -> None:
        self._emit(self.codec.disarm())

    def _send_land(self) -> None:
        # the autopilot's land mode disarms by itself on touchdown: a disarm then is its land detector's,
        # not a crash sign (a crash in it still shows by tilt, impact or the autopilot's crash text)
        self._disarm_requested = True
        if self.hb is not None and self.hb.autopilot.lower() == "ardupilot":
            self._emit(self.codec.set_mode_ardupilot("LAND"))
        else:
            self._emit(self.codec.set_mode_px4("AUTO.LAND"))
    def _new_core(self) -> FlightCore:
        """A new FlightCore from the pending samples and the mission's start point (:func:`flight_core`)."""
        return flight_core(self.cfg, self.opts.estimator, self.opts.profile, self.opts.output, self.pending,
                           self.origin, self.ap_clock[0], switching=self.opts.switching, ardupilot=self._ardupilot,
                           explicit=self.opts.param_overrides)

    # ------------------------------------------------------------------------------ what the sequence waits for
    def _hands_over_landing(self) -> bool:
        """Whether the last centimetres of the landing go to the autopilot's land mode (:meth:`_mission_over`):
        ArduPilot always, PX4 on a live link (the bundled SITL in lockstep idles on the estimate's ground)."""
        return self._ardupilot or (self.hb is not None and self.hb.autopilot == "PX4" and not self._lockstep)

    def _last_status(self) -> str:
        """The autopilot's last status text, for a refusal's message. PX4 sends STATUSTEXT only to a link that
        sent a GCS heartbeat (we announce as an onboard controller): then its last EVENT ids (the texts are in
        the firmware's event metadata, which flightctl does not read)."""
        if self.statustext:
            return self.statustext[-1]
        if self.autopilot_events:
            ids = ", ".join(f"0x{e.event_id:08x}" for e in list(self.autopilot_events)[-3:])
            return f"no STATUSTEXT (PX4 reports to onboard links by EVENT only; last event ids {ids})"
        return "no STATUSTEXT"

    def _mission_over(self) -> bool:
        d = getattr(self, "decision", None)
        if d is not None and d.state != NOMINAL:
            return True
        # ArduPilot's LAND mode takes the last centimetres (its land detector does not fire in GUIDED_NOGPS);
        # so does a live PX4's AUTO.LAND: real SIH's height drifts by decimetres in a flight, and idling the
        # motors where the estimate puts the ground dropped the vehicle 0.2 m ("impact at 2.1 m/s")
        if self._land_handover:
            return True
        if self._hands_over_landing() and self.last_tick is not None:
            tick = self.last_tick[1]
            if tick.ref.landing and self.core.controller.ground_down_m - tick.est.pos_ned_m[2] < apm.LAND_HANDOVER_M:
                self._land_handover = True
                return True
        if self.opts.setpoints is not None:
            return self.opts.setpoints.over(self)
        if not self.core.controller.idle:
            return False
        on_ground = self.landed_state == LANDED_ON_GROUND if self.landed_state is not None else True
        return on_ground or not self.hb.armed

    def _needed_telemetry(self) -> tuple:
        """Sample kinds the estimator needs before arming (:func:`needed_telemetry`)."""
        return needed_telemetry(self.opts.estimator)

    def _telemetry_ready(self) -> bool:
        self._take_stream_acks()
        self._check_altitude_stream()
        if self._ardupilot and self._stream_order is None and self._streams_sent_us:
            self._request_missing_streams()
        return all(k in self.last_t_us for k in self._needed_telemetry()) and self._converged()

    def _mission_t0(self) -> int:
        """Mission time 0 [us, autopilot clock]: now in lockstep (the period marker); on a live link the
        last control tick's time, so that it is a time the tick schedule (and a replay) knows."""
        if not self._lockstep and self.last_tick is not None:
            return self.last_tick[0]
        return self.ap_now_us()



#: sample type -> its kind's name (FlightSession.last_t_us keys); the samples of :data:`_SAMPLES`
_SAMPLE_NAMES = {k: k.__name__ for k in _SAMPLES}
#: event type -> what FlightSession._on_event does with it (None: nothing; BodyRates, which the codec of a
#: Companion does not even make, and the events no branch takes)
_EVENT_HANDLERS = {ev.LocalPosition: FlightSession._on_local_position, ev.Heartbeat: FlightSession._on_heartbeat,
                   ev.CommandAck: FlightSession._on_command_ack, ev.StatusText: FlightSession._on_statustext,
                   ev.ParamValue: FlightSession._on_param_value, ev.ExtendedSysState: FlightSession._on_extended_sys_state,
                   ev.SysStatus: FlightSession._on_sys_status, ev.Timesync: FlightSession._on_timesync,
                   ev.AttitudeTarget: FlightSession._on_attitude_target, ev.AutopilotEvent: FlightSession._on_autopilot_event,
                   ev.AutopilotVersion: FlightSession._on_autopilot_version, ev.BodyRates: None}
_UNRESOLVED, _SAMPLE = object(), object()


def _resolve_event_type(kind: type, handlers: dict):
    """The handler of an event type not in the tables (a subclass, or a type nothing handles), found as
    ``isinstance`` finds it (a sample first, then the handled types of ``handlers`` by the type's bases)
    and cached in ``handlers``; _SAMPLE for a sample type (the caller caches its name)."""
    if issubclass(kind, _SAMPLES):
        return _SAMPLE
    handler = None
    for base in kind.__mro__[1:]:
        if base in handlers:
            handler = handlers[base]
            break
    handlers[kind] = handler
    return handler


FlightSession._sample_names, FlightSession._event_handlers = _SAMPLE_NAMES, _EVENT_HANDLERS
