"""What each decoded event does to a flight session's state: the telemetry's bookkeeping and the autopilot's word.

A mixin of :class:`flightctl.session.flight.FlightSession` (no I/O), whose ``on_event`` dispatches by type
through the two tables here (a sample's kind, an event's handler): a heartbeat chooses and follows the
autopilot; acks, parameters, status texts and the landed state are kept for the sequence; in lockstep a
TIMESYNC with tc1 = 0 is the simulator's period marker. The ages of the newest samples (the failsafe's
staleness inputs) and the telemetry clock are read here too.
"""

from __future__ import annotations

from flightctl.mavlink import events as ev
from flightctl.session.options import (COMPANION_SYSID, LANDED_ON_GROUND, MAV_AUTOPILOT_INVALID,
                                       MAV_CMD_SET_MESSAGE_INTERVAL, MAV_COMP_ID_AUTOPILOT1, VEHICLE_TYPES,
                                       TargetError)
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample

_SAMPLES = (ImuSample, AttitudeSample, PositionSample, BaroSample, MagSample)


class SessionEvents:
    """The event handlers of a :class:`~flightctl.session.flight.FlightSession` (module docstring)."""

    #: sample type -> its kind's name, and event type -> handler (:data:`_SAMPLE_NAMES`, :data:`_EVENT_HANDLERS`;
    #: a subclass may take other tables, e.g. a replay's taps)
    _sample_names: dict = None        # (set after the class, below)
    _event_handlers: dict = None

    def _on_local_position(self, e: ev.LocalPosition) -> None:
        self.pos_ned = e.pos_ned_m
        if self.origin is None:
            self.origin = e.pos_ned_m
        if not self.mission_started:
            self.liftoff.on_pad(self.origin[2] - e.pos_ned_m[2])   # (how still the pad reads: lift-off's test)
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
            self.crash.on_armed(e.armed, on_ground, self.safety.disarm_requested, fresh)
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
        if e.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            self.streams.on_ack(e.result)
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
        self.ap_target.on_report(e)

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
        if self.ap_clock is None:
            return None
        return self.marker_us if self.marker_us is not None else self.ap_clock[0]

    def telemetry_clock_us(self, now_us: int) -> int | None:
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



#: sample type -> its kind's name (FlightSession.last_t_us keys); the samples of :data:`_SAMPLES`
_SAMPLE_NAMES = {k: k.__name__ for k in _SAMPLES}
#: event type -> what FlightSession._on_event does with it (None: nothing; BodyRates, which the codec of a
#: Companion does not even make, and the events no branch takes)
_EVENT_HANDLERS = {ev.LocalPosition: SessionEvents._on_local_position, ev.Heartbeat: SessionEvents._on_heartbeat,
                   ev.CommandAck: SessionEvents._on_command_ack, ev.StatusText: SessionEvents._on_statustext,
                   ev.ParamValue: SessionEvents._on_param_value, ev.ExtendedSysState: SessionEvents._on_extended_sys_state,
                   ev.SysStatus: SessionEvents._on_sys_status, ev.Timesync: SessionEvents._on_timesync,
                   ev.AttitudeTarget: SessionEvents._on_attitude_target, ev.AutopilotEvent: SessionEvents._on_autopilot_event,
                   ev.AutopilotVersion: SessionEvents._on_autopilot_version, ev.BodyRates: None}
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


SessionEvents._sample_names, SessionEvents._event_handlers = _SAMPLE_NAMES, _EVENT_HANDLERS
