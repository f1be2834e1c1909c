"""What a flight session's setpoint mapping needs besides the mapping itself (``FlightSession._setpoint``).

A mixin of :class:`flightctl.session.flight.FlightSession` (no I/O): ArduPilot's attitude target, moved by the
body rates sent since its last ATTITUDE_TARGET (:mod:`flightctl.autopilots.ardupilot`); lift-off told to the
estimator from the autopilot's fused altitude; and, in lockstep, the null setpoint of a tick that streams
nothing, which lets simulation time advance.
"""

from __future__ import annotations

from flightctl.autopilots import ardupilot as apm
from flightctl.control import mapping
from flightctl.session.options import LIFTOFF_BACKSTOP_M, liftoff_height_m


class SetpointOutput:
    """The setpoint mapping's helpers of a :class:`~flightctl.session.flight.FlightSession` (module docstring)."""

    def _holds_on_pad(self) -> bool:
        """The vehicle is held level on the pad until lift-off (ArduPilot, with its fused altitude): a tilt asked
        for on the ground only winds up ArduPilot's rate integrators, which throw the vehicle over at lift-off."""
        return self._ardupilot and self._precise_altitude and not self._airborne_said

    def _check_liftoff(self, core, t_us: int | None = None) -> None:
        """With the autopilot's own fused altitude as the measurement (LOCAL_POSITION_NED, GLOBAL_POSITION_INT:
        centimetres, not a barometer's decimetres), lift-off is when it reads LIFTOFF_MEASURED_M above the pad
        (or 4 standard deviations of its reading on the pad, if larger: :func:`liftoff_height_m`):
        tell the estimator, whose own test (thrust against the measured climb, or 0.3 m of barometer) lags it
        by half a second on ArduPilot, where the vehicle climbs slowly off the pad; and start the mission's
        north/east steps if they waited for it (t_us: this tick's time on the autopilot's clock [us]; None: the
        last tick's)."""
        est = core.estimator
        if self.pos_ned is None or self.origin is None:
            return
        if not self._precise_altitude:
            if hasattr(est, "declare_airborne"):
                self._liftoff_backstop(est)
            return
        pad = self._pad_height
        if self.origin[2] - self.pos_ned[2] - pad.mean > liftoff_height_m(pad.std):
            self._airborne_said = True
            if t_us is None:
                t_us = self.last_tick[0] if self.last_tick else self.mission_t0_us
            t_s = (t_us - self.mission_t0_us) * 1e-6
            self.log(f"lift-off at mission time {t_s:.2f} s")
            if core.mission.horizontal_held:
                core.mission.release_horizontal(t_s)
                self.log(f"lift-off: the north/east steps start now, at mission time {t_s:.2f} s")
            if hasattr(est, "declare_airborne") and est.declare_airborne():
                self.log(f"lift-off: {self.altitude_source} reads {self.origin[2] - self.pos_ned[2]:.3f} m "
                         "above the pad: estimator leaves its ground model")

    def _liftoff_backstop(self, est) -> None:
        """With a barometer-grade altitude source (PX4's ALTITUDE), a flight (not a dry run) still has the
        autopilot's fused position (LOCAL_POSITION_NED): once it reads LIFTOFF_BACKSTOP_M above the pad while the
        estimator still holds the vehicle on the ground, the estimator's own test has missed the lift-off, so
        it is told. With 60 % of the datagrams lost each way that test once lagged the real lift-off by 0.8 s:
        the estimate stayed on the pad while the vehicle climbed 0.65 m, the position loop wound its thrust up
        to 1.8 times the weight and its tilt to 16 deg, and the vehicle flew 1.2 m past its target. The margin
        is well above the test's own 0.1 m of estimated height, which it meets first in a flight without
        faults (the vehicle then is still within a centimetre of the pad)."""
        h_m = self.origin[2] - self.pos_ned[2]
        if h_m > LIFTOFF_BACKSTOP_M:
            self._airborne_said = True
            if est.declare_airborne():
                self.log(f"lift-off missed by the estimator: the autopilot's position reads {h_m:.2f} m above the "
                         "pad: estimator leaves its ground model")

    def _ardupilot_target(self, t_us: int) -> tuple:
        """ArduPilot's attitude target at t_us (autopilot clock) [quaternion w, x, y, z]: the newest
        ATTITUDE_TARGET turned by the rates sent since; without ATTITUDE_TARGET, integrated from the
        attitude at the mission's start (said once)."""
        at, sent = self.attitude_target, self._rates_sent
        if at is not None:
            # for when this setpoint arrives (the uplink's delay), with ArduPilot's rate shaping
            up_us = 0 if self._lockstep else self.uplink_us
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

    def _advance_lockstep(self) -> None:
        """In lockstep, a tick that streams no setpoint still lets simulation time advance: send
        the null setpoint (type_mask 0xC7: attitude, rates and thrust ignored; docs/sitl.md)."""
        if self._lockstep:
            t = self.marker_us or 0
            self._emit(self.codec.set_attitude_target(t // 1000, 0xC7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))
