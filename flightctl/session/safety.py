"""A flight session's safety actions: the failsafe's step at each tick and the commands it retries.

A mixin of :class:`flightctl.session.flight.FlightSession` (no I/O): the failsafe's inputs (telemetry ages,
estimator health, mode, armed, home distance, operator stops, the crash detector's verdict, the estimate's own
faults) to the pure state machine of :mod:`flightctl.safety.failsafe`; its land and disarm commands, re-sent
until the heartbeat shows them (:mod:`flightctl.safety.commands`), on simulation time in lockstep.
"""

from __future__ import annotations

from flightctl.frozen import maker
from flightctl.safety.commands import EXPIRED
from flightctl.safety.failsafe import (EXIT, HANDBACK, LAND, NOMINAL, FailsafeDecision, FailsafeInputs,
                                       estimate_fault)
from flightctl.safety.limits import GROUND_M, box_excursion
from flightctl.session.options import LANDED_ON_GROUND

_make_failsafe_inputs = maker(FailsafeInputs)
#: the decision of every tick with the failsafe off (the study's runs: keep streaming whatever happens)
_NO_FAILSAFE = FailsafeDecision(0, NOMINAL, None, False, True, False, False, True, None, False)


class SafetyActions:
    """The failsafe and the safety commands of a :class:`~flightctl.session.flight.FlightSession` (module
    docstring)."""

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
        fault = est_age = excursion = None
        if self.mission_started and self.last_tick is not None and origin is not None:
            tick = self.last_tick[1]
            est = tick.est
            p = est.pos_ned_m
            fault = estimate_fault(est.euler_rad, est.euler_rates_rad_s, (p[0] - origin[0], p[1] - origin[1],
                                   p[2] - origin[2]), est.vel_ned_m_s, self.opts.failsafe)
            est_age = (t_us - est.t_us) * 1e-6
            excursion = self._excursion(tick)
        # FailsafeInputs in field order (now_us, attitude_age_s, altitude_age_s, estimator_converged, mode,
        # in_offboard, armed, landed, pos_from_home_ned_m, stop_requests, in_land_mode): keywords cost 0.6 us,
        # and the dataclass's own constructor twice what flightctl.frozen.maker's does
        d = self.failsafe.update(_make_failsafe_inputs(
            t_us, att_age, alt_age, self._converged(),
            hb.mode if hb else "", bool(hb and hb.in_offboard), bool(hb and hb.armed),
            self.landed_state == LANDED_ON_GROUND, home, self._stops_seen, bool(hb and hb.in_land_mode),
            self.crash.reason, hb_age, fault, estimate_age_s=est_age, excursion=excursion,
            link_delay_s=None if self.link_delay_us is None or self._lockstep else self.link_delay_us * 1e-6))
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

    def _excursion(self, tick) -> str | None:
        """How far the tick's estimate is outside the mission's box, when by more than the mission's limit
        (:func:`flightctl.safety.limits.box_excursion`); judged, as the mission's end check judges it, only while
        the reference is in the air, and not for a setpoint source (which judges its own flight)."""
        core = self.core
        if self.opts.setpoints is not None or core is None:
            return None
        box = self._mission_box
        if box is None or box[0] is not core:          # (a new core: the mission moved to where the vehicle is)
            pts = core.mission.waypoints_ned_m
            lo, hi = tuple(min(q[i] for q in pts) for i in range(3)), tuple(max(q[i] for q in pts) for i in range(3))
            self._mission_box = box = (core, lo, hi)
        _, lo, hi = box
        if not tick.ref.pos_ned_m[2] < hi[2] - GROUND_M:       # (NED down: the ground is the largest down)
            return None
        return box_excursion(tick.est.pos_ned_m, lo, hi, self.opts.mission_limits)

    #: (core, lo, hi) of the mission's box, NED [m] (:meth:`_excursion`)
    _mission_box = None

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
