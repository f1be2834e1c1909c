"""Truth dynamics of the quadcopter (docs/model.md §3), NED world / FRD body, RK4 integration.

State (plain floats): position n, e, d [m], velocity v_n, v_e, v_d [m/s], ZYX Euler angles
phi, theta, psi [rad], FRD body rates p, q, r [rad/s], plus the four rotor speeds w_i [rad/s].

    m v_dot = -T R e_z - D (v - v_wind) + m g e_z
    J_x p_dot = (J_y - J_z) q r + tau_phi - s J_r q Omega_r - K_4 p|p|
    J_y q_dot = (J_z - J_x) p r + tau_theta + s J_r p Omega_r - K_5 q|q|
    J_z r_dot = (J_x - J_y) p q + tau_psi - K_6 r|r|
    (phi, theta, psi)_dot = W(phi, theta) (p, q, r)

with s = +1 for the paper's spin set (rotors 1 and 3 CW from above) and -1 for the mirror set.
Rotor commands are held constant over a control period (zero-order hold). With a motor time
constant tau_m > 0 each rotor follows w_dot = (w_cmd - w)/tau_m; this first-order lag is advanced
exactly over each physics step, and the RK4 step uses the rotor speeds at the step's midpoint
(second-order accurate, like the rest of the step's coupling to the rotors).

Ground contact (docs/model.md §3): d <= 0. While on the ground, d = 0 and any downward velocity is
removed; if the thrust cannot lift the weight, the vehicle rests (velocities, rates, roll and pitch
zero). A touchdown faster than ``crash_speed_m_s`` or a tilt beyond 90 degrees sets ``crashed``.
"""

from __future__ import annotations

import math

import numpy as np

from flightctl.jit import JIT, jit as _jit

_HALF_PI = 0.5 * math.pi


@_jit
def accel(vn, ve, vd, ph, th, ps, p, q, r, s_sum, s_roll, s_pitch, s_yaw, omega_r, wn, we, wd, c):
    """Derivative of (v_n, v_e, v_d, phi, theta, psi, p, q, r) (docs/model.md §3), the simulator's innermost
    loop: NED velocity [m/s], ZYX Euler angles [rad], FRD body rates [rad/s]; s_* are the
    rotor-speed-squared combinations of the mixer rows [rad^2/s^2], omega_r [rad/s], wind (NED) [m/s];
    c the constants of :class:`QuadDynamics` (``_c``). Returns a 9-tuple of rates (SI)."""
    thrust = c[0] * s_sum
    cf, sf = math.cos(ph), math.sin(ph)
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(ps), math.sin(ps)
    gyro = c[3] * omega_r
    cfst = cf * st
    sfq_cfr = sf * q + cf * r
    return (-((cfst * cp + sf * sp) * thrust + c[4] * (vn - wn)) * c[7],
            -((cfst * sp - sf * cp) * thrust + c[5] * (ve - we)) * c[7],
            (-(cf * ct) * thrust - c[6] * (vd - wd)) * c[7] + c[8],
            p + st / ct * sfq_cfr, cf * q - sf * r, sfq_cfr / ct,
            (c[9] * q * r + c[1] * s_roll - gyro * q - c[12] * p * abs(p)) * c[15],
            (c[10] * p * r + c[1] * s_pitch + gyro * p - c[13] * q * abs(q)) * c[16],
            (c[11] * p * q + c[2] * s_yaw - c[14] * r * abs(r)) * c[17])


@_jit
def rk4_step(x, s_sum, s_roll, s_pitch, s_yaw, omega_r, wn, we, wd, c, h):
    """One classic RK4 step of h [s] of the 12-state x (tuple: NED position [m], NED velocity [m/s],
    ZYX Euler angles [rad], FRD body rates [rad/s]) with the rotor inputs held (see :func:`accel`).
    The derivative does not depend on position, so the stages carry the other nine states and the
    positions integrate the stage velocities. Returns the new 12-tuple (no ground contact, no wrap)."""
    h2 = 0.5 * h
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11]
    k1 = accel(a0, a1, a2, a3, a4, a5, a6, a7, a8, s_sum, s_roll, s_pitch, s_yaw, omega_r, wn, we, wd, c)
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = (
        a0 + h2 * k1[0], a1 + h2 * k1[1], a2 + h2 * k1[2], a3 + h2 * k1[3], a4 + h2 * k1[4],
        a5 + h2 * k1[5], a6 + h2 * k1[6], a7 + h2 * k1[7], a8 + h2 * k1[8])
    k2 = accel(b0, b1, b2, b3, b4, b5, b6, b7, b8, s_sum, s_roll, s_pitch, s_yaw, omega_r, wn, we, wd, c)
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = (
        a0 + h2 * k2[0], a1 + h2 * k2[1], a2 + h2 * k2[2], a3 + h2 * k2[3], a4 + h2 * k2[4],
        a5 + h2 * k2[5], a6 + h2 * k2[6], a7 + h2 * k2[7], a8 + h2 * k2[8])
    k3 = accel(c0, c1, c2, c3, c4, c5, c6, c7, c8, s_sum, s_roll, s_pitch, s_yaw, omega_r, wn, we, wd, c)
    d0, d1, d2, d3, d4, d5, d6, d7, d8 = (
        a0 + h * k3[0], a1 + h * k3[1], a2 + h * k3[2], a3 + h * k3[3], a4 + h * k3[4],
        a5 + h * k3[5], a6 + h * k3[6], a7 + h * k3[7], a8 + h * k3[8])
    k4 = accel(d0, d1, d2, d3, d4, d5, d6, d7, d8, s_sum, s_roll, s_pitch, s_yaw, omega_r, wn, we, wd, c)
    h6 = h / 6.0
    return (x[0] + h6 * (a0 + 2.0 * (b0 + c0) + d0),
            x[1] + h6 * (a1 + 2.0 * (b1 + c1) + d1),
            x[2] + h6 * (a2 + 2.0 * (b2 + c2) + d2),
            a0 + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            a1 + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            a2 + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            a3 + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
            a4 + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
            a5 + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
            a6 + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
            a7 + h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]),
            a8 + h6 * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8]))


@_jit
def hold_steps(x, w, cmd, tau_m, winds, c, h, kt, mg, crash_speed, on_ground, crashed):
    """Physics steps of h [s] with the rotor commands cmd [rad/s] held, one per row of winds (NED air
    velocity [m/s], shape (n, 3)): the motor lag (exact, rotor speeds at each step's midpoint), the
    RK4 step (:func:`rk4_step`), ground contact, the yaw wrap to (-pi, pi] and the crash test of
    :class:`QuadDynamics` (module docstring). x (12-tuple, SI) and w (4-tuple [rad/s]) are the state
    and rotor speeds before; kt [N s^2/rad^2], mg the weight [N], crash_speed [m/s].
    Returns (x, x before the last step, rotor speeds, on_ground, crashed)."""
    w1, w2, w3, w4 = w
    c1, c2, c3, c4 = cmd
    half = math.exp(-0.5 * h / tau_m) if tau_m > 0.0 else 0.0
    full = half * half
    x_prev = x
    for k in range(winds.shape[0]):
        if tau_m > 0.0:
            m1, m2, m3, m4 = (c1 + (w1 - c1) * half, c2 + (w2 - c2) * half,
                              c3 + (w3 - c3) * half, c4 + (w4 - c4) * half)
            w1, w2, w3, w4 = (c1 + (w1 - c1) * full, c2 + (w2 - c2) * full,
                              c3 + (w3 - c3) * full, c4 + (w4 - c4) * full)
        else:
            m1, m2, m3, m4 = c1, c2, c3, c4
            w1, w2, w3, w4 = c1, c2, c3, c4
        s1, s2, s3, s4 = m1 * m1, m2 * m2, m3 * m3, m4 * m4
        s_sum = s1 + s2 + s3 + s4
        xn = rk4_step(x, s_sum, s4 - s2, s1 - s3, -s1 + s2 - s3 + s4, m1 - m2 + m3 - m4,
                      winds[k, 0], winds[k, 1], winds[k, 2], c, h)
        n_, e_, d_, vn, ve, vd, ph, th, ps, p, q, r = xn
        if d_ >= 0.0 or on_ground:                     # ground contact (docs/model.md §3)
            if d_ < 0.0:
                on_ground = False
            else:
                if not on_ground and vd > crash_speed:
                    crashed = True
                on_ground = True
                d_ = 0.0
                if vd > 0.0:
                    vd = 0.0
                if kt * s_sum * math.cos(ph) * math.cos(th) <= mg:
                    vn = ve = vd = ph = th = p = q = r = 0.0
        if ps > math.pi or ps <= -math.pi:             # frames.wrap_pi
            a = np.fmod(ps + math.pi, 2.0 * math.pi)     # exact, like math.fmod
            if a <= 0.0:
                a += 2.0 * math.pi
            ps = a - math.pi
        x_prev = x
        x = (n_, e_, d_, vn, ve, vd, ph, th, ps, p, q, r)
        if not crashed and (abs(ph) > _HALF_PI or abs(th) > _HALF_PI
                            or not math.isfinite(n_ + e_ + d_ + vn + ve + vd + ph + th + ps + p + q + r)):
            crashed = True
    return x, x_prev, (w1, w2, w3, w4), on_ground, crashed


class QuadDynamics:
    """Rigid-body quadcopter truth model; :meth:`step` advances it by one physics step.

    Parameters
    ----------
    vehicle : VehicleConfig (flightctl.config) of the *true* vehicle.
    mass_scale : factor on the true mass (model mismatch studies); inertia is unchanged.
    crash_speed_m_s : touchdown speed above which the landing counts as a crash [m/s].
    """

    def __init__(self, vehicle, mass_scale: float = 1.0, crash_speed_m_s: float = 2.0) -> None:
        self.m = vehicle.mass_kg * mass_scale
        self.g = vehicle.gravity_m_s2
        self.l = vehicle.arm_length_m
        self.kt = vehicle.thrust_coeff_n_s2_per_rad2
        self.kd = vehicle.drag_torque_coeff_nm_s2_per_rad2
        self.jx, self.jy, self.jz = vehicle.inertia_kg_m2
        self.jr = vehicle.rotor_inertia_kg_m2
        self.dn, self.de, self.dd = vehicle.linear_drag_n_s_per_m
        self.k4, self.k5, self.k6 = vehicle.rotational_drag_nm_s2_per_rad2
        self.spin = 1.0 if vehicle.front_rear_spin_cw else -1.0
        self.tau_m = vehicle.motor_time_constant_s
        self.crash_speed_m_s = crash_speed_m_s
        jx, jy, jz = self.jx, self.jy, self.jz
        #: constants of :meth:`derivative`, precomputed (index = use there)
        self._c = tuple(float(v) for v in (self.kt, self.l * self.kt, self.spin * self.kd, self.spin * self.jr,
                   self.dn, self.de, self.dd, 1.0 / self.m, self.g,
                   jy - jz, jz - jx, jx - jy, self.k4, self.k5, self.k6, 1.0 / jx, 1.0 / jy, 1.0 / jz))
        self.x = [0.0] * 12
        # compile (or load from numba's cache) now, not at the first step of a real-time run
        rk4_step(tuple(self.x), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self._c, 1e-3)
        hold_steps(tuple(self.x), (0.0,) * 4, (0.0,) * 4, 0.0, np.zeros((1, 3)), self._c, 1e-3, self.kt,
                   1.0, 1.0, True, False)
        self.rotor_rad_s = [vehicle.min_speed_rad_s] * 4
        self._x_prev, self._dt_s = None, 1.0
        self.on_ground = True
        self.crashed = False

    def reset(self, pos_ned_m=(0.0, 0.0, 0.0), euler_rad=(0.0, 0.0, 0.0)) -> None:
        """Put the vehicle at rest at a position [m, NED] with an attitude [rad]."""
        self.x = [float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2]), 0.0, 0.0, 0.0,
                  float(euler_rad[0]), float(euler_rad[1]), float(euler_rad[2]), 0.0, 0.0, 0.0]
        self.on_ground = pos_ned_m[2] >= 0.0
        self.crashed = False
        self._x_prev = None

    def derivative(self, x, s1, s2, s3, s4, omega_r, wind):
        """Full 12-state derivative (position rates first) for squared rotor speeds s_i
        [rad^2/s^2], Omega_r [rad/s] and wind (NED) [m/s] (docs/model.md §3)."""
        return tuple(x[3:6]) + accel(*[float(v) for v in x[3:12]], s1 + s2 + s3 + s4, s4 - s2, s1 - s3,
                                     -s1 + s2 - s3 + s4, float(omega_r), float(wind[0]), float(wind[1]),
                                     float(wind[2]), self._c)

    def step(self, rotor_cmd_rad_s, wind_ned_m_s, dt_s: float) -> None:
        """Advance by dt_s [s] with rotor speed commands [rad/s] and wind velocity (NED) [m/s]."""
        self.step_hold(rotor_cmd_rad_s, ((wind_ned_m_s[0], wind_ned_m_s[1], wind_ned_m_s[2]),), dt_s)

    def step_hold(self, rotor_cmd_rad_s, winds_ned_m_s, dt_s: float) -> None:
        """Advance by len(winds_ned_m_s) steps of dt_s [s] with the rotor speed commands [rad/s] held
        (a control period's zero-order hold), step k in wind winds_ned_m_s[k] (NED) [m/s]; the same
        as that many :meth:`step` calls, compiled as one loop (:func:`hold_steps`)."""
        x, x_prev, w, self.on_ground, self.crashed = hold_steps(
            tuple(self.x), tuple(self.rotor_rad_s), tuple(rotor_cmd_rad_s), self.tau_m,
            np.array(winds_ned_m_s, dtype=np.float64).reshape(-1, 3), self._c, dt_s, self.kt, self.m * self.g,
            self.crash_speed_m_s, self.on_ground, self.crashed)
        if not JIT:      # run as Python, the loop's numpy wind and fmod leave numpy scalars: plain floats
            x, x_prev, w = ([float(v) for v in t] for t in (x, x_prev, w))
        self.x, self._x_prev, self._dt_s = list(x), list(x_prev), dt_s
        self.rotor_rad_s = list(w)

    @property
    def accel_ned_m_s2(self) -> tuple:
        """NED acceleration over the last physics step (velocity difference / step) [m/s^2]; zero after
        :meth:`reset`. The accelerometer's specific force is made from it (sitl.sensors)."""
        x, xp = self.x, self._x_prev
        if xp is None:
            return (0.0, 0.0, 0.0)
        inv = 1.0 / self._dt_s
        return ((x[3] - xp[3]) * inv, (x[4] - xp[4]) * inv, (x[5] - xp[5]) * inv)

    # Convenience views (tuples, SI) for sensors, logs and tests.
    @property
    def pos_ned_m(self) -> tuple:
        """Position (n, e, d) [m]."""
        return tuple(self.x[0:3])

    @property
    def vel_ned_m_s(self) -> tuple:
        """Velocity (v_n, v_e, v_d) [m/s]."""
        return tuple(self.x[3:6])

    @property
    def euler_rad(self) -> tuple:
        """ZYX Euler angles (roll, pitch, yaw) [rad]."""
        return tuple(self.x[6:9])

    @property
    def rates_frd_rad_s(self) -> tuple:
        """FRD body rates (p, q, r) [rad/s]."""
        return tuple(self.x[9:12])
