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

The jobs beside the tick are collaborators, each owning its own state, with a narrow interface and no I/O, and
each testable alone (tests/unit/test_session_collaborators.py): :class:`~flightctl.session.autopilot.AutopilotState`
(what the autopilot said), :class:`~flightctl.session.samples.SampleQueue` (the samples not yet fused, the
telemetry clock), :class:`~flightctl.session.telemetry.StreamRequests` (the telemetry asked for, the altitude
source), :class:`~flightctl.session.output.SetpointMapper`, :class:`~flightctl.session.output.ArduPilotTarget` and
:class:`~flightctl.session.output.Liftoff` (the setpoint and what it needs), :class:`~flightctl.session.safety.SafetyCommands`
and :class:`~flightctl.session.safety.EstimateCheck` (the failsafe's commands and the estimate's faults),
:class:`~flightctl.session.landing.Touchdown`, :class:`~flightctl.session.records.FlightRecord`; and the sequence,
:class:`~flightctl.session.sequence.FlightSequence`, the script of the flight's steps over the session's state.
"""

from __future__ import annotations

from operator import attrgetter

from flightctl.control import mapping
from flightctl.core import FlightCore
from flightctl.frozen import maker
from flightctl.mavlink import events as ev
from flightctl.mavlink.codec import Codec, signing_timestamp
from flightctl.safety.crash import CrashDetector
from flightctl.safety.failsafe import EXIT, HANDBACK, LAND, NOMINAL, Failsafe, FailsafeInputs
from flightctl.session import samples
from flightctl.session.autopilot import AutopilotState
from flightctl.session.dispatch import _SAMPLE, _SAMPLE_NAMES, _SAMPLES, _UNRESOLVED, _resolve_event_type  # noqa: F401
from flightctl.session.landing import HANDOVER, IDLE, Touchdown, hands_over_landing
from flightctl.session.options import (CLOCKS, COMPANION_SYSID, LANDED_ON_GROUND, OUTPUTS,
                                       MAV_CMD_SET_MESSAGE_INTERVAL, TOUCHDOWN_FRESH_US, TOUCHDOWN_STALL_S,
                                       UPLINK_COMPENSATION_MAX_US, CompanionOptions, FlightSummary,
                                       needed_telemetry)
from flightctl.session.output import ArduPilotTarget, Liftoff, SetpointMapper
from flightctl.session.records import FlightRecord
from flightctl.session.safety import NO_FAILSAFE, EstimateCheck, SafetyCommands
from flightctl.session.samples import SampleQueue, flight_core, warm_up  # noqa: F401 (the drivers')
from flightctl.session.sequence import FlightSequence
from flightctl.session.telemetry import HeartbeatSchedule, StreamRequests
from flightctl.types import RatesSetpoint

_make_failsafe_inputs = maker(FailsafeInputs)


def _view(owner: str, name: str) -> property:
    """The attribute ``name`` of the session's collaborator ``owner``, read and set under the session's name
    (for the drivers and the tests; the session's own hot paths read the collaborator)."""
    return property(attrgetter(f"{owner}.{name}"), lambda self, value: setattr(getattr(self, owner), name, value))


class FlightSession:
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
        #: the driver's clock snapshot [us]: the driver sets it before :meth:`on_event` and the sequence's
        #: steps, and :meth:`tick` sets it from its argument (the session reads no clock of its own)
        self.now_us = now_us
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
        #: sim.control_rate_hz (``flightctl --rate`` sets it; the options have no rate of their own)
        self.rate_hz = rate_hz = float(cfg.sim.control_rate_hz)
        self.period_s = 1.0 / rate_hz
        self.period_us = int(round(1e6 / rate_hz))
        self._lockstep = opts.tick_source == "telemetry"
        #: every pending sample is due at each tick (lockstep, or no fusion horizon: SampleQueue.release)
        self._fuse_all = self._lockstep or opts.reorder_s <= 0
        v = cfg.vehicle
        self.mapper = SetpointMapper(cfg, opts, self.period_s)
        #: the U a dry run tells the estimator: hover thrust, no torque
        self._hover_u = (v.mass_kg * v.gravity_m_s2, 0.0, 0.0, 0.0)
        self.summary = FlightSummary(output=opts.output)
        self.failsafe = Failsafe(opts.failsafe)
        self.crash = CrashDetector()
        #: the failsafe's land and disarm, re-sent until the heartbeat confirms them; the estimate's faults
        self.safety = SafetyCommands(self.codec, self.emit, log, opts.land_timeout_s)
        self.estimate_check = EstimateCheck(opts.failsafe, opts.mission_limits)
        self.stops_seen = 0               # operator stops the session has taken (take_stops)
        self.core: FlightCore | None = None
        self.thrust = mapping.ThrustCalibration.from_model(v.mass_kg, v.gravity_m_s2, v.u1_max_n)
        self._init_state()
        #: the pre-flight and flight sequence (:meth:`flight`)
        self.sequence = FlightSequence(self)

    def _init_state(self) -> None:
        """The flight's state before anything is heard (what the autopilot said, the telemetry, the mission)."""
        opts = self.opts
        #: what the autopilot said (its heartbeat, acks, parameters, reports)
        self.autopilot = AutopilotState(self.codec, opts.target_system, opts.target_component)
        #: ArduPilot (from the first heartbeat): its rules in flightctl.autopilots.ardupilot
        self._ardupilot = False
        #: the telemetry's requests, their acks, the altitude source
        self.streams = StreamRequests(self.codec, opts.estimator, lambda data: self.emit(data, request=True),
                                      self.log)
        #: ArduPilot: its attitude target (the newest ATTITUDE_TARGET and the body rates sent since)
        self.ap_target = ArduPilotTarget(self.log)
        #: the link's delay from us to the autopilot [us]: a live driver sets it from its TIMESYNC round trips
        #: (ArduPilot's attitude target is predicted for when a setpoint arrives); 0 in lockstep
        self.uplink_us = 0
        #: the link's one-way delay [us] for the failsafe's link-delay row and the pre-arm check: a live driver
        #: sets it from its TIMESYNC round trips (flightctl.autopilot_clock.one_way_delay_us); None: not known
        self.link_delay_us = None
        #: TIMESYNC round trips answered so far (the driver's count; the pre-arm check waits for two)
        self.link_round_trips = 0
        #: pre-mission thrust: 0, or on ArduPilot after arming a small one that lets it spool up
        self._idle_thrust = 0.0
        self.liftoff = Liftoff(self.log)
        self.touchdown = Touchdown()
        #: the samples not yet fused, each kind's newest time, the telemetry clock
        self.samples = SampleQueue(int(opts.reorder_s * 1e6))
        self.origin = None                 # first LOCAL_POSITION_NED: the mission's start point
        self.pos_ned = None
        self.streaming = False
        self.mission_done = False
        self._estimator_failed = False
        self.decision = None
        self.marker_us = None              # lockstep: simulation time of the last period marker [us]
        #: lockstep: a period marker came since the driver last ticked (the driver clears it)
        self.marker_pending = False
        self.heartbeat = HeartbeatSchedule(opts.heartbeat_hz)         # our HEARTBEAT's
        self.mission_started = False
        self.mission_t0_us = None
        self.last_tick = None              # (t_us, Tick) of the latest control tick
        #: every control tick's (t_us, Tick) when a list (a replay's per-tick record), else not kept
        self.tick_log: list | None = None
        self.record = FlightRecord()
        self.last_setpoint = None          # the latest tick's setpoint (the driver's status line)

    #: (views of the collaborators' state, under the names the drivers and tests read)
    records = _view("record", "rows")
    hb = _view("autopilot", "hb")
    acks = _view("autopilot", "acks")
    params = _view("autopilot", "params")
    statustext = _view("autopilot", "statustext")
    landed_state = _view("autopilot", "landed_state")
    pending = _view("samples", "pending")
    last_t_us = _view("samples", "last_t_us")
    ap_clock = _view("samples", "ap_clock")

    # ------------------------------------------------------------------------------ output
    def emit(self, data: bytes, request: bool = False) -> None:
        """Queue one encoded message for the driver; a dry run sends nothing but telemetry requests
        (``request``: SET_MESSAGE_INTERVAL, which commands no flight)."""
        if (self.opts.dry_run and not request) or not data:
            return
        self.outbox.append(data)

    def take_outbox(self) -> list:
        """The queued packets, in order (the outbox is emptied)."""
        out, self.outbox = self.outbox, []
        return out

    def flight(self):
        """The flight, as a generator of Wait and Send steps (:meth:`FlightSequence.flight`)."""
        return self.sequence.flight()

    def stop_check(self, what: str):
        """The error an operator stop ends a wait with, or None (:meth:`FlightSequence.stop_check`)."""
        return self.sequence.stop_check(what)

    def take_stops(self, n: int) -> bool:
        """The driver's count of operator stop requests (Ctrl-C, SIGTERM), handed over at its next step;
        everything decides with the count taken here. True when it is new (the driver records a stop marker)."""
        if n == self.stops_seen:
            return False
        self.stops_seen = n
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
        if name == "AttitudeSample":       # (as _take_sample, written out: the hot path of a replay)
            self.crash.on_attitude(e.t_us, e.euler_rad[0], e.euler_rad[1])
        self.samples.take(e, name, self.now_us)

    def _take_sample(self, e, name: str) -> None:
        """A sample of kind ``name``: to the queue (:class:`SampleQueue`), an attitude to the crash detector."""
        if name == "AttitudeSample":
            self.crash.on_attitude(e.t_us, e.euler_rad[0], e.euler_rad[1])
        self.samples.take(e, name, self.now_us)

    def _on_local_position(self, e: ev.LocalPosition) -> None:
        self.pos_ned = e.pos_ned_m
        if self.origin is None:
            self.origin = e.pos_ned_m
        if not self.mission_started:
            self.liftoff.on_pad(self.origin[2] - e.pos_ned_m[2])   # (how still the pad reads: lift-off's test)
        self.crash.on_position(e.t_us, self.origin[2] - e.pos_ned_m[2], e.vel_ned_m_s[2])

    def _on_heartbeat(self, e: ev.Heartbeat) -> None:
        ap = self.autopilot
        if not ap.follows(e):
            return
        h = self.crash.height_m
        on_ground = ap.landed_state == LANDED_ON_GROUND or (h is not None and h < self.crash.cfg.air_height_m)
        now = self.now_us
        pos = self.samples.last_t_us.get("PositionSample")
        # (a heartbeat within 1.5 s before, and a position within 0.5 s: no gap in which it could have landed)
        fresh = (ap.hb_rx_us is not None and now - ap.hb_rx_us < 1_500_000 and pos is not None
                 and now - pos[1] < 500_000)
        self.crash.on_armed(e.armed, on_ground, self.safety.disarm_requested, fresh)
        ap.heard(e, now)

    def _on_command_ack(self, e: ev.CommandAck) -> None:
        if self.autopilot.on_ack(e) and e.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            self.streams.on_ack(e.result)

    def _on_statustext(self, e: ev.StatusText) -> None:
        self.autopilot.statustext.append(e.text)
        self.log(f"autopilot: {e.text}")
        self.crash.on_statustext(e.text)

    def _on_timesync(self, e: ev.Timesync) -> None:
        # lockstep end-of-period marker (docs/sitl.md): simulation time in ns; one tick is due. (On a live link
        # the driver takes the TIMESYNC answers for its clock: flightctl.autopilot_clock, :meth:`route`.)
        if self._lockstep and e.tc1_ns == 0:
            self.marker_us = e.ts1_ns // 1000
            self.marker_pending = True

    def route(self, kind: type, handler) -> None:
        """Events of type ``kind`` go to the driver's ``handler(event)`` instead of the session's own handler
        (a live driver takes the TIMESYNC answers for its autopilot clock)."""
        self._event_handlers = {**self._event_handlers, kind: lambda _self, e: handler(e)}

    def lockstep_time_us(self) -> int | None:
        """In lockstep, the autopilot's clock now [us]: the period marker's time (the newest sample's before the
        first marker; None before any sample). A live driver has its own (flightctl.autopilot_clock)."""
        ap = self.samples.ap_clock
        if ap is None:
            return None
        return self.marker_us if self.marker_us is not None else ap[0]

    def telemetry_clock_us(self, now_us: int) -> int | None:
        """The telemetry clock (the newest sample's timestamp plus the time since it came,
        :attr:`SampleQueue.ap_clock`) at our time now_us [us] (None before any telemetry)."""
        ap = self.samples.ap_clock
        return None if ap is None else ap[0] + (now_us - ap[1])

    # ------------------------------------------------------------------------------ the tick
    def link_upkeep(self) -> None:
        """A live link, at a tick that knows the autopilot's clock (after its tick marker): our HEARTBEAT, when
        it is due (:class:`HeartbeatSchedule`, on Unix time: the tick's snapshot, so that a replay of the .tlog
        sends it at the same ticks), to the outbox (the driver adds its TIMESYNC request)."""
        if self.heartbeat.period_us and self.heartbeat.due(self.wall_offset_us + self.now_us):
            self.emit(self.codec.heartbeat())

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
        self.now_us = now_us
        record = self._tick_body(autopilot_now_us)
        self.safety.poll(self._command_now_us(), self.autopilot.hb)
        return self.take_outbox(), record

    def _tick_body(self, t_us: int | None):
        lockstep = self._lockstep
        if self.core is None:
            self._maybe_make_core()
        core = self.core
        if t_us is None or core is None:
            self._advance_lockstep()
            return None
        if self.mission_started and not self.liftoff.said and (self.streams.precise_altitude or not self.opts.dry_run):
            self._check_liftoff(core, t_us)
        try:
            core.on_samples(self.samples.release(self._fuse_all))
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
            self.emit(self.codec.encode_setpoint(sp))
            self.summary.setpoints_sent += 1
            if self._ardupilot and isinstance(sp, RatesSetpoint):
                self.ap_target.on_sent(t_us, sp.body_rates_frd_rad_s)
        elif lockstep:
            self._advance_lockstep()
        if self.opts.dry_run:
            # nothing is sent, so our U is not what the vehicle applies: the model-based filter assumes
            # hover thrust and no torque (the accelerometer and the autopilot's attitude then carry it)
            u_applied = self._hover_u
        core.on_actuators(u_applied, 0.0, t_us + lead_us)     # in force from its arrival
        # loop timing: wall time on a live link; simulation time in lockstep (where wall time only
        # says how fast the simulator runs)
        self.record.tick_times.append(t_us * 1e-6 if lockstep else self.now_us * 1e-6)
        self.last_setpoint = sp
        if self.mission_started:
            self.record.add(tick)
            return tick, sp, decision.state
        return None

    def _release_samples(self) -> list:
        """Samples due for fusion (:meth:`SampleQueue.release`: all of them in lockstep)."""
        return self.samples.release(self._fuse_all)

    def _maybe_make_core(self) -> None:
        """The core, at the first tick that knows the vehicle's position, the autopilot's clock and (but for the
        raw-sensor estimator) its heading: the mission's heading is the vehicle's newest attitude; without one it
        would be the profile's, and the vehicle would turn to it at take-off."""
        q = self.samples
        if self.origin is None or q.ap_clock is None or self.hb is None:
            return      # (and the autopilot's rules for the core, samples.flight_config, need its heartbeat)
        if self.opts.estimator != "sensor_ekf" and "AttitudeSample" not in q.last_t_us:
            return
        # a link's backlog: the filter must not start from it (an 11 s prediction on the ground overflowed its
        # covariance), nor the mission from an old position
        if q.drop_backlog() and self.pos_ned is not None:
            self.origin = self.pos_ned
        self.core = self._new_core()

    def _is_px4(self) -> bool:
        """The autopilot is PX4, by its heartbeat (its rules: flightctl.autopilots.px4). Read from the heartbeat,
        not from the sequence's choice: PX4 streams its telemetry unasked, so the core is often made first."""
        return self.hb is not None and self.hb.autopilot.lower() == "px4"

    def _new_core(self) -> FlightCore:
        """A new FlightCore from the pending samples and the mission's start point (:func:`flight_core`)."""
        return samples.flight_core(self.cfg, self.opts.estimator, self.opts.profile, self.opts.output,
                                   self.samples.pending, self.origin, self.samples.ap_clock[0],
                                   switching=self.opts.switching, ardupilot=self._ardupilot,
                                   explicit=self.opts.param_overrides, px4=self._is_px4())

    def _setpoint(self, tick, t_us):
        """Map the controller output to a Setpoint; return it and the U the estimator should assume
        (:class:`~flightctl.session.output.SetpointMapper`; before the mission, the idle setpoint)."""
        if not self.mission_started:
            idle = mapping.rates_setpoint((0.0, 0.0, 0.0), self._idle_thrust, t_us)
            return idle, (0.0, 0.0, 0.0, 0.0)
        if self.opts.setpoints is not None:
            return self.opts.setpoints.setpoint(self, tick, t_us)
        target = self._ardupilot_target if self._ardupilot else None
        hb = self.autopilot.hb
        px4_live = not self._lockstep and hb is not None and hb.autopilot == "PX4"
        return self.mapper.setpoint(tick, t_us, self.thrust, self._holds_on_pad(), target, px4_live)

    def _ardupilot_target(self, t_us: int) -> tuple:
        """ArduPilot's attitude target at t_us [quaternion w, x, y, z] (:class:`ArduPilotTarget`)."""
        last = self.last_tick
        return self.ap_target.at(t_us, 0 if self._lockstep else self.uplink_us,
                                 last[1].est.euler_rad if last is not None else (0.0, 0.0, 0.0))

    def _holds_on_pad(self) -> bool:
        """The vehicle is held level on the pad until lift-off (ArduPilot, with its fused altitude): a tilt asked
        for on the ground only winds up ArduPilot's rate integrators, which throw the vehicle over at lift-off."""
        return self._ardupilot and self.streams.precise_altitude and not self.liftoff.said

    def _check_liftoff(self, core, t_us: int | None = None) -> None:
        """Lift-off from the autopilot's altitude, told to the estimator and the mission (:class:`Liftoff`;
        t_us: this tick's time on the autopilot's clock [us]; None: the last tick's)."""
        if self.pos_ned is None or self.origin is None:
            return

        def mission_t_s():
            t = t_us if t_us is not None else self.last_tick[0] if self.last_tick else self.mission_t0_us
            return (t - self.mission_t0_us) * 1e-6
        self.liftoff.check(core.estimator, core.mission, self.origin[2] - self.pos_ned[2],
                           self.streams.precise_altitude, mission_t_s, self.streams.altitude_source)

    def _advance_lockstep(self) -> None:
        """In lockstep, a tick that streams no setpoint still lets simulation time advance: send
        the null setpoint (type_mask 0xC7: attitude, rates and thrust ignored; docs/sitl.md)."""
        if self._lockstep:
            t = self.marker_us or 0
            self.emit(self.codec.set_attitude_target(t // 1000, 0xC7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))

    # ------------------------------------------------------------------------------ landing
    def _touchdown_check(self, tick, t_us: int) -> None:
        """Landing: a descent stalled above the landing reference is a touchdown (:class:`Touchdown`): the
        motors idle, or the autopilot's land mode takes it."""
        pos = self.samples.last_t_us.get("PositionSample")
        fresh = pos is not None and self.now_us - pos[1] < TOUCHDOWN_FRESH_US
        verdict = self.touchdown.step(tick.est, tick.ref, t_us, fresh, self._hands_over_landing())
        if verdict is None:
            return
        gap_m = tick.ref.pos_ned_m[2] - tick.est.pos_ned_m[2]
        if verdict == IDLE:
            self.core.controller.idle = True
        self.log(f"touchdown: not descending for {TOUCHDOWN_STALL_S:.1f} s, {gap_m:.2f} m above the landing "
                 "reference: " + ("handing over" if verdict == HANDOVER else "motors to idle"))

    def _hands_over_landing(self) -> bool:
        hb = self.autopilot.hb
        return hands_over_landing(self._ardupilot, None if hb is None else hb.autopilot, self._lockstep)

    # ------------------------------------------------------------------------------ the flight's end
    def finish(self) -> None:
        """The summary's figures once the flight has ended (a crash is never a completed mission, however it
        ended: flightctl.safety.crash); the driver adds its link's own (forwarding) after this."""
        s = self.summary
        if self.crash.crashed:
            s.crashed, s.completed = True, False
            s.failsafe = s.failsafe or self.crash.reason
        rate_hz, jitter = self.record.timing(self.period_s)
        if rate_hz is not None:
            s.loop_rate_hz, s.tick_jitter_ms = rate_hz, jitter
        st = self.codec.stats
        s.link = {"rx_messages": st.rx_messages, "rx_dropped": st.rx_dropped, "rx_wrong_system": st.rx_wrong_system,
                  "rx_bad_crc": st.rx_bad_crc, "rx_garbage_bytes": st.rx_garbage_bytes}
        if self.core is not None:
            est = self.core.estimator
            s.estimator_rejected = {**est.rejected, "late": est.late, "duplicate": est.duplicates}
        s.metrics = self.record.metrics(self.core, self.rate_hz)

    # ------------------------------------------------------------------------------ what the sequence waits for

    def _needed_telemetry(self) -> tuple:
        """Sample kinds the estimator needs before arming (:func:`needed_telemetry`)."""
        return needed_telemetry(self.opts.estimator)

    # ------------------------------------------------------------------------------ safety
    def _failsafe_step(self, t_us: int, ap_now_us: int | None):
        """The failsafe's decision at the tick of time t_us [us] (autopilot clock), and its actions (land,
        disarm); ap_now_us: the autopilot's clock now (read once for the tick) [us]."""
        if self.mission_done and self.decision is not None:
            return self.decision          # landed and idle: leaving offboard now is expected
        if not self.opts.failsafe_enabled:
            self.decision = d = NO_FAILSAFE
            return d
        ap = self.autopilot
        hb = ap.hb
        pos, origin = self.pos_ned, self.origin
        home = None if pos is None or origin is None else (pos[0] - origin[0], pos[1] - origin[1], pos[2] - origin[2])
        q = self.samples
        altitude = "BaroSample" if "BaroSample" in q.last_t_us else "PositionSample"
        att_age, alt_age = q.ages_s("AttitudeSample", altitude, ap_now_us, self.now_us, self._lockstep)
        hb_age = None if ap.hb_rx_us is None or self._lockstep else (self.now_us - ap.hb_rx_us) * 1e-6
        fault = est_age = excursion = None
        if self.mission_started and self.last_tick is not None and origin is not None:
            fault, est_age, excursion = self.estimate_check.judge(
                self.last_tick[1], t_us, origin, self.core if self.opts.setpoints is None else None)
        # FailsafeInputs in field order (now_us, attitude_age_s, altitude_age_s, estimator_converged, mode,
        # in_offboard, armed, landed, pos_from_home_ned_m, stop_requests, in_land_mode): keywords cost 0.6 us,
        # and the dataclass's own constructor twice what flightctl.frozen.maker's does
        d = self.failsafe.update(_make_failsafe_inputs(
            t_us, att_age, alt_age, self._converged(),
            hb.mode if hb else "", bool(hb and hb.in_offboard), bool(hb and hb.armed),
            ap.landed_state == LANDED_ON_GROUND, home, self.stops_seen, bool(hb and hb.in_land_mode),
            self.crash.reason, hb_age, fault, estimate_age_s=est_age, excursion=excursion,
            link_delay_s=None if self.link_delay_us is None or self._lockstep else self.link_delay_us * 1e-6))
        if d.changed and d.state != NOMINAL:
            self.log(f"failsafe {d.state}: {d.reason}")
            if d.state in (LAND, HANDBACK) or (d.state == EXIT and self.stops_seen >= 2):
                self.summary.failsafe = self.summary.failsafe or d.reason
        if d.command_land:
            self.command_land()
        if d.request_disarm:
            self.safety.disarm(self._command_now_us())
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

    def command_land(self) -> None:
        """Command the autopilot's land mode now, re-sent until the heartbeat shows it (:class:`SafetyCommands`)."""
        self.safety.land(self._command_now_us(), self.autopilot.hb)

    def _command_now_us(self) -> int:
        """The time the safety commands' schedules run on [us]: simulation time in lockstep (so that a
        lockstep flight stays deterministic), else the clock snapshot."""
        if self._lockstep:
            return self.marker_us or 0
        return self.now_us


#: event type -> what FlightSession.on_event does with it (None: nothing; BodyRates, which the codec of a
#: session does not even make, and the events no branch takes); a subclass may take other tables (a replay's taps)
_EVENT_HANDLERS = {
    ev.LocalPosition: FlightSession._on_local_position, ev.Heartbeat: FlightSession._on_heartbeat,
    ev.CommandAck: FlightSession._on_command_ack, ev.StatusText: FlightSession._on_statustext,
    ev.Timesync: FlightSession._on_timesync, ev.AttitudeTarget: lambda s, e: s.ap_target.on_report(e),
    ev.ParamValue: lambda s, e: s.autopilot.params.__setitem__(e.name, e),
    ev.ExtendedSysState: lambda s, e: setattr(s.autopilot, "landed_state", e.landed_state),
    ev.SysStatus: lambda s, e: setattr(s.autopilot, "prearm_ok", e.prearm_ok),
    ev.AutopilotVersion: lambda s, e: setattr(s.autopilot, "version", e),
    ev.AutopilotEvent: lambda s, e: s.autopilot.events.append(e), ev.BodyRates: None}
FlightSession._sample_names, FlightSession._event_handlers = dict(_SAMPLE_NAMES), _EVENT_HANDLERS
