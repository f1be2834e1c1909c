"""FlightSession: every decision of one companion flight over MAVLink, with no I/O.

The session reads no clock, opens no socket, waits on nothing and writes no file. A driver
(:class:`flightctl.companion.Companion` on a live link or in lockstep; :mod:`flightctl.replay.driver` in a
replay; :mod:`flightctl.simulate_mavlink` for the study) owns the time and the link and calls it in three ways:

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
(``autopilot_now_us``, message timestamps) is in microseconds of the autopilot's clock; the driver gives the
tick's (flightctl.autopilot_clock on a live link: TIMESYNC; :meth:`lockstep_time_us` in lockstep).

The jobs beside the tick are mixins, one module each: :mod:`~flightctl.session.handlers` (what each event
does), :mod:`~flightctl.session.samples` (the core, its samples), :mod:`~flightctl.session.output` (ArduPilot's
attitude target, lift-off), :mod:`~flightctl.session.safety` (failsafe, retried commands),
:mod:`~flightctl.session.landing`, :mod:`~flightctl.session.sequence`, :mod:`~flightctl.session.telemetry`,
:mod:`~flightctl.session.records`.
"""

from __future__ import annotations

from collections import deque

from flightctl.autopilots import ardupilot as apm
from flightctl.autopilots import px4
from flightctl.control import mapping, mapping_kernel
from flightctl.core import FlightCore
from flightctl.mavlink import events as ev
from flightctl.mavlink.codec import Codec, signing_timestamp
from flightctl.safety.commands import RetriedCommand
from flightctl.safety.crash import CrashDetector
from flightctl.safety.failsafe import Failsafe
from flightctl.session.handlers import (_EVENT_HANDLERS, _SAMPLE, _SAMPLES, _UNRESOLVED,  # noqa: F401 (drivers')
                                        SessionEvents, _resolve_event_type)
from flightctl.session.landing import Landing
from flightctl.session.options import (_SAFETY_RETRY_US, CLOCKS, COMPANION_SYSID, GUID_TIMEOUT_S, OUTPUTS,
                                       UPLINK_COMPENSATION_MAX_US, CompanionOptions, FlightSummary, RunningStats,
                                       needed_telemetry)
from flightctl.session.output import SetpointOutput
from flightctl.session.records import FlightRecords
from flightctl.session.safety import SafetyActions
from flightctl.session.samples import CoreSamples, flight_core, warm_up  # noqa: F401 (the drivers')
from flightctl.session.sequence import FlightSequence
from flightctl.session.telemetry import TelemetryRequests


class FlightSession(SessionEvents, CoreSamples, SetpointOutput, SafetyActions, Landing, FlightSequence,
                    TelemetryRequests, FlightRecords):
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
        self.codec = Codec(source_system=COMPANION_SYSID, body_rates=False, mag=opts.estimator == "sensor_ekf",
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
        #: the link's delay from us to the autopilot [us]: a live driver sets it from its TIMESYNC round trips
        #: (ArduPilot's attitude target is predicted for when a setpoint arrives); 0 in lockstep
        self.uplink_us = 0
        #: the link's one-way delay [us] for the failsafe's link-delay row and the pre-arm check: a live driver
        #: sets it from its TIMESYNC round trips (flightctl.autopilot_clock.one_way_delay_us); None: not known
        self.link_delay_us = None
        #: pre-mission thrust: 0, or on ArduPilot after arming a small one that lets it spool up
        self._idle_thrust = 0.0
        self._airborne_said = False
        #: the height above the first position sample while on the pad, before the mission [m]
        self._pad_height = RunningStats()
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

    #: (the name the drivers and tests used before the session was split out)
    _on_event = on_event

    # ------------------------------------------------------------------------------ the tick
    def link_upkeep(self) -> None:
        """A live link, at a tick that knows the autopilot's clock (after its tick marker): our HEARTBEAT, when
        it is due, to the outbox (the driver adds its TIMESYNC request)."""
        if self._heartbeat_us:
            self._maybe_heartbeat()

    def tick(self, now_us: int, autopilot_now_us: int | None) -> tuple:
        """One control tick: estimator, controller, mapping, clamps, failsafe, the safety commands' retries.

        Parameters
        ----------
        now_us : the driver's clock snapshot for the whole tick [us].
        autopilot_now_us : the tick's time on the autopilot's clock [us], the driver's (lockstep: the period
            marker, :meth:`lockstep_time_us`; live: TIMESYNC, flightctl.autopilot_clock; None: unknown yet).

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
        if self.mission_started and not self._airborne_said and (self._precise_altitude or not self.opts.dry_run):
            self._check_liftoff(core, t_us)
        try:
            core.on_samples(self._release_samples())
            # this tick's setpoint acts when it arrives: control the estimate for then (a dry run sends none)
            lead_us = 0 if lockstep or self.opts.dry_run else min(self.uplink_us, UPLINK_COMPENSATION_MAX_US)
            tick = core.step(t_us + lead_us, predict=lockstep)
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
        core.on_actuators(u_applied, 0.0, t_us + lead_us)     # in force from its arrival
        # loop timing: wall time on a live link; simulation time in lockstep (where wall time only
        # says how fast the simulator runs)
        self.tick_times.append(t_us * 1e-6 if lockstep else self._now_us * 1e-6)
        self.last_setpoint = sp
        if self.mission_started:
            self._record(tick)
            return tick, sp, decision.state
        return None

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
        if self._holds_on_pad():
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

    # ------------------------------------------------------------------------------ what the sequence waits for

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
        return self.lockstep_time_us() if self._lockstep else self.telemetry_clock_us(self._now_us)
