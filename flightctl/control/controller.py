"""Stateful wrapper around the pure sliding-mode laws of :mod:`flightctl.control.smc`.

It owns what persists between ticks: the super-twisting integrals, the idle latch at the end of a
landing, and nothing else. The outer (position/altitude) and inner (attitude) laws run in the same
200 Hz tick; the time-scale separation comes from the gains (docs/model.md §6). They run as one compiled call
(:func:`flightctl.control.smc_kernel.smc_laws`, compiled from the laws themselves); an input that is not
finite takes the plain laws (:meth:`SmcController._update_python`), as CPython's math raises there.
"""

from __future__ import annotations

import math
from dataclasses import replace

from flightctl.control.smc import attitude_law, position_law
from flightctl.control.smc_kernel import constants, law_code, smc_laws
from flightctl.frozen import maker
from flightctl.model import DesignModel
from flightctl.types import ControlOutput, Estimate, Reference

_make_output = maker(ControlOutput)     # ControlOutput(...), positional, at half the cost (flightctl.frozen)


class SmcController:
    """Sliding-mode controller producing U1..U4 from an :class:`Estimate` and a :class:`Reference`.

    Parameters
    ----------
    controller_cfg : ControllerConfig (switching law, per-axis gains, clamps, feed-forward flags).
    vehicle : VehicleConfig of the nominal vehicle (the model the controller believes in).
    idle_below_m : during a landing, idle the motors once the altitude is below this [m].
    use_disturbance : use the estimator's unmodelled-acceleration estimate as a feed-forward
        (only meaningful with the Kalman estimator; the raw path reports zeros).
    ground_down_m : down coordinate of the ground [m, NED] (the mission's start point).
    """

    def __init__(self, controller_cfg, vehicle, idle_below_m: float = 0.05, use_disturbance: bool = True,
                 ground_down_m: float = 0.0) -> None:
        self.cfg = controller_cfg
        self.law = controller_cfg.switching
        self.model = DesignModel.from_vehicle(vehicle)
        self._nominal_model = self.model
        #: the thrust scale k the laws fly with (the estimate's; 1: the configured mass)
        self.thrust_scale = 1.0
        self.max_tilt_rad = math.radians(controller_cfg.max_tilt_deg)
        self.idle_below_m = idle_below_m
        self.ground_down_m = ground_down_m
        self.use_dist = bool(use_disturbance and controller_cfg.disturbance_feedforward)
        # the laws' constants as the compiled tick takes them
        self._consts = constants(controller_cfg.axes, self.model, self.max_tilt_rad,
                                 controller_cfg.min_vertical_accel_g)
        self._law_code = law_code(self.law)
        #: resolve the desired tilt at the commanded heading (an attitude-setpoint output) instead of
        #: the current one (torque and rate outputs)
        self.tilt_at_commanded_heading = False
        self.reset()

    def reset(self) -> None:
        """Forget the integral states and the idle latch."""
        self.sta_pos = (0.0, 0.0, 0.0)
        self.sta_att = (0.0, 0.0, 0.0)
        self.idle = False
        #: (reference, idle output) of the last idle tick: the output depends on the reference's psi_d only, and
        #: at the end of a landing the mission gives the same (immutable) Reference on every tick
        self._idle_out = None

    def update(self, est: Estimate, ref: Reference, omega_r_rad_s: float, dt_s: float) -> ControlOutput:
        """One control tick: U1 [N], U2..U4 [N m] and the desired attitude [rad].

        omega_r_rad_s is the last *applied* Omega_r = w1 - w2 + w3 - w4 [rad/s] (docs/model.md §5 step 4).
        """
        if ref.landing and self.ground_down_m - est.pos_ned_m[2] < self.idle_below_m:
            self.idle = True
        if self.idle:
            if self._idle_out is None or self._idle_out[0] is not ref:
                self._idle_out = (ref, ControlOutput(self.model.u1_min_n, 0.0, 0.0, 0.0,
                                                     (0.0, 0.0, ref.yaw_rad), (0.0, 0.0, 0.0), True))
            return self._idle_out[1]
        if est.thrust_scale != self.thrust_scale:
            self._set_thrust_scale(est.thrust_scale)
        cfg = self.cfg
        if cfg.attitude_feedforward:
            rate_d = (ref.tilt_rate_ff_rad_s[0], ref.tilt_rate_ff_rad_s[1], ref.yaw_rate_rad_s)
            acc_d = (ref.tilt_accel_ff_rad_s2[0], ref.tilt_accel_ff_rad_s2[1], ref.yaw_accel_rad_s2)
        else:
            rate_d = acc_d = (0.0, 0.0, 0.0)
        ok, u1, u2, u3, u4, roll_d, pitch_d, nu, sta_pos, sta_att = smc_laws(
            est.pos_ned_m, est.vel_ned_m_s, est.accel_dist_ned_m_s2, est.euler_rad, est.euler_rates_rad_s,
            ref.pos_ned_m, ref.vel_ned_m_s, ref.acc_ned_m_s2, ref.yaw_rad, rate_d, acc_d, self._consts,
            self._law_code, self.sta_pos, self.sta_att, float(omega_r_rad_s), float(dt_s), self.use_dist,
            bool(self.tilt_at_commanded_heading))
        if not ok:
            # a non-finite input: the laws as CPython runs them (math.cos(inf) raises there)
            return self._update_python(est, ref, rate_d, acc_d, omega_r_rad_s, dt_s)
        self.sta_pos, self.sta_att = sta_pos, sta_att
        return _make_output(u1, u2, u3, u4, (roll_d, pitch_d, ref.yaw_rad), nu, False)

    def _set_thrust_scale(self, k: float) -> None:
        """Fly the laws with the thrust scale k [-] (:mod:`flightctl.estimation.thrust_scale`): the thrust that
        gives an acceleration is U1 = (m / k) a (:func:`flightctl.control.smc.position_law`), so the design
        model's mass becomes m / k; the rotors' thrust limits do not change with the mass."""
        self.thrust_scale = k
        self.model = replace(self._nominal_model, mass_kg=self._nominal_model.mass_kg / k)
        self._consts = constants(self.cfg.axes, self.model, self.max_tilt_rad, self.cfg.min_vertical_accel_g)

    def _update_python(self, est: Estimate, ref: Reference, rate_d: tuple, acc_d: tuple, omega_r_rad_s: float,
                       dt_s: float) -> ControlOutput:
        """The non-idle tick of :meth:`update` by the plain laws of :mod:`flightctl.control.smc` (the source
        :func:`flightctl.control.smc_kernel.smc_laws` is compiled from), with the desired Euler rates
        [rad/s] and accelerations [rad/s^2] of the attitude feed-forward."""
        cfg = self.cfg
        u1, roll_d, pitch_d, self.sta_pos = position_law(
            est, ref, cfg.axes, self.law, self.model, self.sta_pos, dt_s,
            self.max_tilt_rad, cfg.min_vertical_accel_g, self.use_dist,
            ref.yaw_rad if self.tilt_at_commanded_heading else None)
        att_d = (roll_d, pitch_d, ref.yaw_rad)
        u2, u3, u4, nu, self.sta_att = attitude_law(
            est, att_d, rate_d, acc_d, cfg.axes, self.law, self.model, omega_r_rad_s, self.sta_att, dt_s)
        return ControlOutput(u1, u2, u3, u4, att_d, nu, False)
