"""Sliding-mode control laws of Darwito & Agustina (2023), corrected (docs/model.md §4, §6; A#20-29).

Error convention e = x_d - x (paper Eq. 18), sliding surface s = e_dot + lambda e (A#21), and for an
axis x_ddot = f + b u the law u = (1/b)[x_ddot_d - f + lambda e_dot + k sw(s)] (A#22: the printed
signs are unstable). Switching functions ``sw``:

* ``sign``: sgn(s), the paper's law; in discrete time it chatters at amplitude ~ k Ts (A#36);
* ``sat``: sat(s/Phi), the boundary-layer law; inside the layer it is a PD law;
* ``super_twisting``: the second-order sliding mode k1 |s|^(1/2) sgn(s) + v, v_dot = k2 sgn(s)
  (Levant 1993), with v clamped to +-k as anti-windup. It is continuous in s, so it does not
  chatter like sgn(s); it goes beyond the paper.

Everything here is a pure function of its arguments (state in, state out); the only state, the
super-twisting integrals, is passed in and returned. Units: translational axes in m, m/s, m/s^2;
angular axes in rad, rad/s, rad/s^2; U1 in N and U2..U4 in N m (FRD).
"""

from __future__ import annotations

import math

from flightctl.frames import tilt_from_accel, wrap_pi
from flightctl.model import DesignModel

SWITCHING_LAWS = ("sign", "sat", "super_twisting")
AXES = ("north", "east", "altitude", "roll", "pitch", "yaw")


def switching(s: float, law: str, boundary_layer: float) -> float:
    """sgn(s) for ``sign``; sat(s/Phi) for ``sat`` (Phi = boundary_layer, the unit of s)."""
    if law == "sign":
        return (s > 0.0) - (s < 0.0)
    x = s / boundary_layer
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


def axis_law(e: float, e_dot: float, acc_ref: float, gains, law: str, v_sta: float, dt_s: float) -> tuple:
    """Virtual acceleration nu = x_ddot_d + lambda e_dot + (switching term) for one axis.

    Parameters
    ----------
    e, e_dot : tracking error x_d - x and its rate (axis units, per s).
    acc_ref : reference acceleration x_ddot_d (axis units per s^2).
    gains : AxisGains (lambda_per_s, k, boundary_layer, sta_k1, sta_k2).
    law : one of SWITCHING_LAWS.
    v_sta : super-twisting integral state (axis units per s^2); unused by sign/sat.
    dt_s : tick period [s], for the super-twisting integral.

    Returns
    -------
    (nu, v_sta_next, s)
    """
    s = e_dot + gains.lambda_per_s * e
    if law == "super_twisting":
        sg = (s > 0.0) - (s < 0.0)
        term = gains.sta_k1 * math.sqrt(abs(s)) * sg + v_sta
        v_next = v_sta + gains.sta_k2 * sg * dt_s
        v_next = min(max(v_next, -gains.k), gains.k)
    else:
        term = gains.k * switching(s, law, gains.boundary_layer)
        v_next = v_sta
    return acc_ref + gains.lambda_per_s * e_dot + term, v_next, s


def position_law(est, ref, gains, law: str, model: DesignModel, sta: tuple, dt_s: float,
                 max_tilt_rad: float, min_up_g: float, use_dist: bool, tilt_yaw_rad: float | None = None) -> tuple:
    """Outer loop: U1 and the desired roll/pitch from north, east and altitude (Eqs. 28, 32-33).

    Parameters
    ----------
    est : Estimate (NED position/velocity [m, m/s], disturbance w [m/s^2], Euler angles [rad]).
    ref : Reference (NED pos/vel/acc, yaw).
    gains : the controller config's ``axes`` (north, east, altitude AxisGains).
    sta : super-twisting states (north, east, down) [m/s^2].
    max_tilt_rad : clamp on the desired tilt and the cos(phi)cos(theta) guard [rad].
    min_up_g : floor on the required upward specific force, in units of g.
    use_dist : add the estimated unmodelled acceleration w as a feed-forward.
    tilt_yaw_rad : heading at which the acceleration is resolved into roll and pitch [rad]; None =
        the current estimated heading (docs/model.md §6: torque outputs act on the body as it is). An
        attitude setpoint (roll_d, pitch_d, psi_d) sent whole to an autopilot passes psi_d.

    Returns
    -------
    (u1_n, roll_d_rad, pitch_d_rad, sta_next)
    """
    p, v, w = est.pos_ned_m, est.vel_ned_m_s, est.accel_dist_ned_m_s2
    if not use_dist:
        w = (0.0, 0.0, 0.0)
    nu_n, sn, _ = axis_law(ref.pos_ned_m[0] - p[0], ref.vel_ned_m_s[0] - v[0], ref.acc_ned_m_s2[0],
                           gains.north, law, sta[0], dt_s)
    nu_e, se, _ = axis_law(ref.pos_ned_m[1] - p[1], ref.vel_ned_m_s[1] - v[1], ref.acc_ned_m_s2[1],
                           gains.east, law, sta[1], dt_s)
    nu_d, sd, _ = axis_law(ref.pos_ned_m[2] - p[2], ref.vel_ned_m_s[2] - v[2], ref.acc_ned_m_s2[2],
                           gains.altitude, law, sta[2], dt_s)
    g = model.g_m_s2
    a_n = nu_n - model.a9 * v[0] - w[0]
    a_e = nu_e - model.a10 * v[1] - w[1]
    a_up = max(g - nu_d + model.a11 * v[2] + w[2], min_up_g * g)
    # Solve at the *current* heading (docs/model.md §6): while the vehicle is still turning to psi_d, the
    # commanded acceleration must be resolved in the body axes it actually has.
    yaw = est.euler_rad[2] if tilt_yaw_rad is None else tilt_yaw_rad
    roll_d, pitch_d = tilt_from_accel(a_n, a_e, a_up, yaw, max_tilt_rad)
    phi, theta = est.euler_rad[0], est.euler_rad[1]
    cc = max(math.cos(phi) * math.cos(theta), math.cos(max_tilt_rad))
    u1 = model.mass_kg * a_up / cc
    u1 = min(max(u1, model.u1_min_n), model.u1_max_n)
    return u1, roll_d, pitch_d, (sn, se, sd)


def attitude_law(est, att_des: tuple, att_rate_des: tuple, att_acc_des: tuple, gains, law: str,
                 model: DesignModel, omega_r: float, sta: tuple, dt_s: float) -> tuple:
    """Inner loop: U2, U3, U4 [N m] from roll, pitch and yaw (corrected Eqs. 29-31).

    att_des, att_rate_des, att_acc_des : desired Euler angles [rad], rates [rad/s] and
    accelerations [rad/s^2]; the yaw error is wrapped to (-pi, pi]. omega_r : last applied
    Omega_r [rad/s]. sta : super-twisting states (roll, pitch, yaw).

    Returns
    -------
    (u2, u3, u4, (nu_phi, nu_theta, nu_psi), sta_next)
    """
    ang, rates = est.euler_rad, est.euler_rates_rad_s
    e_phi = att_des[0] - ang[0]
    e_th = att_des[1] - ang[1]
    e_psi = wrap_pi(att_des[2] - ang[2])
    nu_phi, s0, _ = axis_law(e_phi, att_rate_des[0] - rates[0], att_acc_des[0], gains.roll, law, sta[0], dt_s)
    nu_th, s1, _ = axis_law(e_th, att_rate_des[1] - rates[1], att_acc_des[1], gains.pitch, law, sta[1], dt_s)
    nu_psi, s2, _ = axis_law(e_psi, att_rate_des[2] - rates[2], att_acc_des[2], gains.yaw, law, sta[2], dt_s)
    dphi, dth, dpsi = rates
    jx, jy, jz = model.inertia_kg_m2
    u2 = jx * (nu_phi - model.a1 * dth * dpsi - model.a3 * omega_r * dth - model.a2 * dphi * abs(dphi))
    u3 = jy * (nu_th - model.a4 * dphi * dpsi - model.a6 * omega_r * dphi - model.a5 * dth * abs(dth))
    u4 = jz * (nu_psi - model.a7 * dphi * dth - model.a8 * dpsi * abs(dpsi))
    return u2, u3, u4, (nu_phi, nu_th, nu_psi), (s0, s1, s2)
