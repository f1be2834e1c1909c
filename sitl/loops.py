"""Control laws of the emulated autopilot: attitude loop, first-order rate loop, position controller.

Pure mathematics on plain floats (they run at up to the physics rate): no messaging, no clock.
World frame NED, body frame FRD, quaternions (w, x, y, z) rotating FRD into NED (flightctl.frames).

Rate loop (docs/model.md §10 b). The body rates are made to follow the first-order response
``w_dot = (w_sp - w) / tau_rate`` *exactly at the loop's sample instants*: over one loop period ``T`` with the
torque held, the angular acceleration commanded is

    alpha = (w_sp - w) (1 - exp(-T / tau_rate)) / T

so that ``w(t + T) = w_sp + (w(t) - w_sp) exp(-T / tau_rate)``, and the torque is the rigid-body inverse of
docs/model.md §3 (``J alpha`` plus cancellation of the coupling, gyroscopic and rotational-drag terms, evaluated
at the rates predicted for the middle of the period, ``w + alpha T / 2``, because with the paper's large rotor
inertia the gyroscopic coupling ``J_r Omega_r`` is stiff and a start-of-period evaluation is visibly wrong):

    tau_p = J_x alpha_p - (J_y - J_z) q r + s J_r q Omega_r + K_4 p|p|
    tau_q = J_y alpha_q - (J_z - J_x) p r - s J_r p Omega_r + K_5 q|q|
    tau_r = J_z alpha_r - (J_x - J_y) p q + K_6 r|r|

The mixer's saturation (docs/model.md §5) then limits what is achieved, as on a real vehicle.

Attitude loop (PX4 ``AttitudeControl``): tilt first, then a weighted share of the yaw error;
``q_e = q^-1 q_d`` (shortest way), ``w_sp = 2 K (q_e.x, q_e.y, q_e.z) + psi_dot_ff R^T e_z``, clipped to the
rate limits.

Position loop (PX4 ``PositionControl``, simplified): P on position to a velocity setpoint (limited), PI on
velocity to an acceleration setpoint, then the thrust vector ``T = hover (a - g e_z) / g`` (normalised thrust),
tilt-limited, gives the collective thrust ``|T|`` and the attitude (body z along ``-T``, heading ``psi_sp``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightctl.frames import quaternion_multiply

__all__ = ["RigidBodyModel", "quat_mul", "quat_conj", "quat_yaw", "quat_from_dcm", "quat_from_two_vectors",
           "YAW_WEIGHT", "attitude_rate_setpoint",
           "rate_loop_torque_nm", "roll_pitch_priority", "gyro_yaw_limit_nm", "PositionController", "thrust_vector_attitude",
           "vertical_thrust"]


@dataclass(frozen=True)
class RigidBodyModel:
    """Rigid-body constants the rate loop inverts (docs/model.md §3).

    Attributes
    ----------
    jx, jy, jz : float
        Principal moments of inertia, FRD [kg m^2].
    jr : float
        Rotor inertia [kg m^2].
    spin : float
        +1 for the paper's spin set (rotors 1 and 3 CW), -1 for the mirror set.
    k4, k5, k6 : float
        Rotational drag coefficients [N m s^2/rad^2].
    kt : float
        Thrust coefficient K_T [N s^2/rad^2].
    kd : float
        Drag-torque coefficient K_d [N m s^2/rad^2].
    """

    jx: float
    jy: float
    jz: float
    jr: float
    spin: float
    k4: float
    k5: float
    k6: float
    kt: float = 1.0
    kd: float = 1.0

    @classmethod
    def from_vehicle(cls, vehicle) -> "RigidBodyModel":
        """Constants of a VehicleConfig (flightctl.config)."""
        jx, jy, jz = vehicle.inertia_kg_m2
        k4, k5, k6 = vehicle.rotational_drag_nm_s2_per_rad2
        return cls(jx, jy, jz, vehicle.rotor_inertia_kg_m2, 1.0 if vehicle.front_rear_spin_cw else -1.0, k4, k5, k6,
                   vehicle.thrust_coeff_n_s2_per_rad2, vehicle.drag_torque_coeff_nm_s2_per_rad2)


quat_mul = quaternion_multiply    #: Hamilton product ``a b`` of two (w, x, y, z) quaternions (flightctl.frames)


def quat_conj(q) -> tuple:
    """Conjugate (inverse of a unit quaternion)."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_yaw(yaw_rad: float) -> tuple:
    """Level attitude with heading ``yaw_rad`` [rad] as a (w, x, y, z) quaternion."""
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))


def quat_from_dcm(r) -> tuple:
    """(w, x, y, z) quaternion of a rotation matrix ``r`` (row-major 3x3, FRD -> NED), w >= 0."""
    t = r[0][0] + r[1][1] + r[2][2]
    if t > 0.0:
        s = math.sqrt(t + 1.0) * 2.0
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2]) * 2.0
        q = ((r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif r[1][1] > r[2][2]:
        s = math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2]) * 2.0
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s)
    else:
        s = math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1]) * 2.0
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def quat_from_two_vectors(src, dst) -> tuple:
    """Shortest rotation (w, x, y, z) taking direction ``src`` to direction ``dst`` (PX4 ``Quaternion(src, dst)``)."""
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    dt = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dt < 0.0:
        a = (abs(src[0]), abs(src[1]), abs(src[2]))
        if a[0] < a[1]:
            axis = (1.0, 0.0, 0.0) if a[0] < a[2] else (0.0, 0.0, 1.0)
        else:
            axis = (0.0, 1.0, 0.0) if a[1] < a[2] else (0.0, 0.0, 1.0)
        cx = src[1] * axis[2] - src[2] * axis[1]
        cy = src[2] * axis[0] - src[0] * axis[2]
        cz = src[0] * axis[1] - src[1] * axis[0]
        w = 0.0
    else:
        w = dt + math.sqrt((src[0] ** 2 + src[1] ** 2 + src[2] ** 2) * (dst[0] ** 2 + dst[1] ** 2 + dst[2] ** 2))
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def _dcm_z(q) -> tuple:
    """Body z axis of attitude q expressed in NED (third column of R(q))."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)


#: PX4 MC_YAW_WEIGHT: share of the yaw error corrected together with the tilt.
YAW_WEIGHT = 0.4


def attitude_rate_setpoint(q, q_sp, gains_per_s, yaw_rate_ff_rad_s: float, max_rates_rad_s,
                           yaw_weight: float = YAW_WEIGHT) -> tuple:
    """Body-rate setpoint of the attitude loop (PX4 ``AttitudeControl::update``, tilt prioritised).

    The reduced setpoint ``q_red`` first aligns the thrust axis by the shortest rotation; only a fraction
    ``yaw_weight`` of the remaining yaw error is mixed in, and the yaw gain is divided by it, so a large yaw
    error never makes the vehicle tilt. Then ``q_e = q^-1 q_d``, ``w_sp = 2 K (q_e.x, q_e.y, q_e.z)`` (shortest
    way) plus the heading-rate feedforward ``psi_dot_ff R^T e_z``, clipped to the rate limits.

    Parameters
    ----------
    q : sequence of 4 float
        Current attitude (w, x, y, z), FRD -> NED.
    q_sp : sequence of 4 float
        Attitude setpoint (w, x, y, z); it is normalised.
    gains_per_s : sequence of 3 float
        Proportional gains roll, pitch, yaw [1/s] (PX4 MC_ROLL_P, MC_PITCH_P, MC_YAW_P).
    yaw_rate_ff_rad_s : float
        Heading-rate feedforward about the world down axis [rad/s] (0 for none).
    max_rates_rad_s : sequence of 3 float
        Limits on |p|, |q|, |r| [rad/s].
    yaw_weight : float, optional
        PX4 MC_YAW_WEIGHT, in (0, 1]. Default 0.4.

    Returns
    -------
    tuple of 3 float
        (p, q, r) setpoint, FRD [rad/s].
    """
    n = math.sqrt(q_sp[0] ** 2 + q_sp[1] ** 2 + q_sp[2] ** 2 + q_sp[3] ** 2)
    if not n > 0.0 or not math.isfinite(n):
        qd = tuple(q)
    else:
        qd = (q_sp[0] / n, q_sp[1] / n, q_sp[2] / n, q_sp[3] / n)
    yaw_w = min(max(yaw_weight, 0.0), 1.0)
    red = quat_from_two_vectors(_dcm_z(q), _dcm_z(qd))
    if abs(red[1]) > 1.0 - 1e-5 or abs(red[2]) > 1.0 - 1e-5:
        qd_red = qd
    else:
        qd_red = quat_mul(red, q)
    mw, _, _, mz = quat_mul(quat_conj(qd_red), qd)
    if mw < 0.0:
        mw, mz = -mw, -mz
    mw = min(max(mw, -1.0), 1.0)
    mz = min(max(mz, -1.0), 1.0)
    qd = quat_mul(qd_red, (math.cos(yaw_w * math.acos(mw)), 0.0, 0.0, math.sin(yaw_w * math.asin(mz))))
    w, x, y, z = quat_mul(quat_conj(q), qd)
    if w < 0.0:
        x, y, z = -x, -y, -z
    kz = gains_per_s[2] / yaw_w if yaw_w > 1e-4 else gains_per_s[2]
    out = [2.0 * gains_per_s[0] * x, 2.0 * gains_per_s[1] * y, 2.0 * kz * z]
    if yaw_rate_ff_rad_s:
        # world e_z expressed in the body frame: third row of R(q)
        qw, qx, qy, qz = q
        ez = (2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), qw * qw - qx * qx - qy * qy + qz * qz)
        out = [o + yaw_rate_ff_rad_s * e for o, e in zip(out, ez)]
    return tuple(min(max(o, -m), m) for o, m in zip(out, max_rates_rad_s))


def rate_loop_torque_nm(model: RigidBodyModel, rates_sp_rad_s, rates_rad_s, omega_r_rad_s: float,
                        tau_rate_s: float, dt_s: float) -> tuple:
    """Torque that makes the body rates follow the first-order response over one loop period (module docstring).

    Parameters
    ----------
    model : RigidBodyModel
    rates_sp_rad_s : sequence of 3 float
        Rate setpoint (p, q, r), FRD [rad/s].
    rates_rad_s : sequence of 3 float
        Current rates (p, q, r), FRD [rad/s].
    omega_r_rad_s : float
        Rotor-speed sum w1 - w2 + w3 - w4 of the last mix [rad/s] (gyroscopic term).
    tau_rate_s : float
        Time constant tau_rate [s], > 0.
    dt_s : float
        Loop period T [s], > 0 (the torque is held over it).

    Returns
    -------
    tuple of 3 float
        (U2, U3, U4) torque command, FRD [N m].
    """
    k = -math.expm1(-dt_s / tau_rate_s) / dt_s
    p, q, r = rates_rad_s
    ap = (rates_sp_rad_s[0] - p) * k
    aq = (rates_sp_rad_s[1] - q) * k
    ar = (rates_sp_rad_s[2] - r) * k
    m = model
    gyro = m.spin * m.jr * omega_r_rad_s
    # coupling terms at the rates predicted for the middle of the period (second-order accurate hold)
    h = 0.5 * dt_s
    p, q, r = p + h * ap, q + h * aq, r + h * ar
    return (m.jx * ap - (m.jy - m.jz) * q * r + gyro * q + m.k4 * p * abs(p),
            m.jy * aq - (m.jz - m.jx) * p * r - gyro * p + m.k5 * q * abs(q),
            m.jz * ar - (m.jx - m.jy) * p * q + m.k6 * r * abs(r))


def roll_pitch_priority(u1_n: float, u2_nm: float, u3_nm: float, u1_min_n: float, u1_max_n: float,
                        arm_length_m: float) -> tuple:
    """Roll and pitch before collective thrust, desaturated together, as the autopilots allocate.

    PX4's control allocation (air mode off) keeps the attitude torques when the rotors saturate: the collective
    thrust is lowered to make room for them at the top (never raised: a landing vehicle must be able to idle),
    and what still does not fit is scaled down in roll and pitch *together*, so the torque keeps its direction. The plain mixer
    (docs/model.md §5) clips each rotor on its own instead; on a tumbling vehicle (roll and pitch both far off)
    that turned the torque away from the error and, with the rotors on opposite limits, made a large rotor-speed
    sum whose gyroscopic torque on the other axis exceeded the authority: a 50 deg roll with 30 deg of pitch, 20 m
    up, tumbled past 85 deg and crashed in Land instead of levelling.

    Parameters
    ----------
    u1_n : float
        Collective thrust command [N].
    u2_nm, u3_nm : float
        Roll and pitch torque commands, FRD [N m].
    u1_min_n, u1_max_n : float
        Collective thrust at all rotors idle / at full speed [N] (4 K_T w_min^2, 4 K_T w_max^2).
    arm_length_m : float
        Centre to rotor axis, '+' layout [m]: a torque U needs a thrust difference U / l between the opposite
        rotors, each moving by U / (2 l).

    Returns
    -------
    tuple of 3 float
        (U1 [N], U2, U3 [N m]), U1 inside its limits, that the mixer produces without clipping roll or pitch;
        non-finite input unchanged (the mixer idles such a channel).
    """
    if not (math.isfinite(u1_n) and math.isfinite(u2_nm) and math.isfinite(u3_nm)):
        return u1_n, u2_nm, u3_nm
    need_n = max(abs(u2_nm), abs(u3_nm)) / (2.0 * arm_length_m)
    u1 = min(max(u1_n, u1_min_n), u1_max_n)
    if need_n <= 0.0:
        return u1, u2_nm, u3_nm
    half_n = 0.125 * (u1_max_n - u1_min_n)      # half the range of one rotor's thrust [N]
    u1 = max(min(u1, u1_max_n - 4.0 * min(need_n, half_n)), u1_min_n)   # thrust gives way, downwards only
    room_n = 0.25 * min(u1 - u1_min_n, u1_max_n - u1)
    k = 1.0 if need_n <= room_n else room_n / need_n
    return u1, u2_nm * k, u3_nm * k


def gyro_yaw_limit_nm(model: RigidBodyModel, rates_rad_s, u1_n: float, roll_pitch_torque_max_nm: float,
                      share: float = 0.5) -> float:
    """Largest yaw torque whose gyroscopic side effect stays within a share of the roll/pitch authority.

    A yaw torque U4 needs a rotor-speed difference ``Omega_r ~ U4 / (2 K_d w)`` (``w`` the mean rotor speed),
    and that makes a gyroscopic torque ``J_r Omega_r |w_pq|`` on the roll and pitch axes, which the rate loop
    must cancel. With the paper's rotor inertia (J_r = 0.013 kg m^2) full yaw torque would use all the roll /
    pitch authority at 0.4 rad/s, and the vehicle tumbles; so, like PX4's allocation, yaw gives way:

        |U4| <= share * U2_max * 2 K_d w / (J_r max(|p|, |q|))

    Parameters
    ----------
    model : RigidBodyModel
    rates_rad_s : sequence of 3 float
        Current body rates (p, q, r) [rad/s].
    u1_n : float
        Collective thrust command [N] (sets the mean rotor speed).
    roll_pitch_torque_max_nm : float
        Roll/pitch torque authority about hover, U2_max [N m].
    share : float, optional
        Fraction of the authority the gyroscopic torque may take. Default 0.5.

    Returns
    -------
    float
        Limit on |U4| [N m] (infinite when there is no gyroscopic coupling).
    """
    w_pq = max(abs(rates_rad_s[0]), abs(rates_rad_s[1]))
    if model.jr <= 0.0 or w_pq <= 1e-9:
        return math.inf
    w_mean = math.sqrt(max(u1_n, 1e-9) / (4.0 * model.kt))
    return share * roll_pitch_torque_max_nm * 2.0 * model.kd * w_mean / (model.jr * w_pq)


class PositionController:
    """Cascaded P (position) / PI (velocity) controller with per-axis modes; state: the velocity integrals.

    Parameters
    ----------
    kp_xy_per_s, kp_z_per_s : float
        Position gains [1/s].
    kv_xy_per_s, kv_z_per_s : float
        Velocity gains [1/s] (acceleration per velocity error).
    ki_xy_per_s2, ki_z_per_s2 : float
        Velocity integral gains [1/s^2].
    int_limit_xy_m_s2, int_limit_z_m_s2 : float, optional
        Clamp of the integral terms [m/s^2].
    """

    def __init__(self, kp_xy_per_s: float, kp_z_per_s: float, kv_xy_per_s: float, kv_z_per_s: float,
                 ki_xy_per_s2: float, ki_z_per_s2: float, int_limit_xy_m_s2: float = 3.0,
                 int_limit_z_m_s2: float = 4.0) -> None:
        self.kp = (kp_xy_per_s, kp_xy_per_s, kp_z_per_s)
        self.kv = (kv_xy_per_s, kv_xy_per_s, kv_z_per_s)
        self.ki = (ki_xy_per_s2, ki_xy_per_s2, ki_z_per_s2)
        self.ilim = (int_limit_xy_m_s2, int_limit_xy_m_s2, int_limit_z_m_s2)
        self.integral = [0.0, 0.0, 0.0]
        #: anti-windup: +1 when the last thrust output hit its maximum, -1 its minimum, 0 otherwise (the
        #: vertical integral then stops growing in the direction that would deepen the saturation)
        self.z_limit = 0

    def reset(self) -> None:
        """Zero the velocity integrals."""
        self.integral = [0.0, 0.0, 0.0]
        self.z_limit = 0

    def update(self, pos_ned_m, vel_ned_m_s, pos_sp_ned_m, vel_ff_ned_m_s, dt_s: float, max_speed_xy_m_s: float,
               max_climb_m_s: float, max_descent_m_s: float) -> tuple:
        """Acceleration setpoint, NED [m/s^2].

        Parameters
        ----------
        pos_ned_m, vel_ned_m_s : sequence of 3 float
            Estimated position [m] and velocity [m/s], NED.
        pos_sp_ned_m : sequence of 3 (float or None)
            Position setpoint per axis [m]; None: that axis is not position-controlled.
        vel_ff_ned_m_s : sequence of 3 (float or None)
            Velocity feedforward per axis [m/s]; None together with a None position: the axis is free
            (zero acceleration, integral frozen).
        dt_s : float
            Time since the last update [s].
        max_speed_xy_m_s, max_climb_m_s, max_descent_m_s : float
            Velocity-setpoint limits [m/s].

        Returns
        -------
        tuple of 3 float
            (a_n, a_e, a_d) [m/s^2]; ``a_d`` excludes gravity.
        """
        vsp = [0.0, 0.0, 0.0]
        free = [False, False, False]
        for i in range(3):
            p_sp, v_ff = pos_sp_ned_m[i], vel_ff_ned_m_s[i]
            if p_sp is None and v_ff is None:
                free[i] = True
                continue
            v = v_ff or 0.0
            if p_sp is not None:
                v += self.kp[i] * (p_sp - pos_ned_m[i])
            vsp[i] = v
        h = math.hypot(vsp[0], vsp[1])
        if h > max_speed_xy_m_s:
            vsp[0] *= max_speed_xy_m_s / h
            vsp[1] *= max_speed_xy_m_s / h
        vsp[2] = min(max(vsp[2], -max_climb_m_s), max_descent_m_s)
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            if free[i]:
                continue
            err = vsp[i] - vel_ned_m_s[i]
            if i == 2 and ((self.z_limit < 0 < err) or (self.z_limit > 0 > err)):
                acc[i] = self.kv[i] * err + self.integral[i]
                continue
            self.integral[i] = min(max(self.integral[i] + self.ki[i] * err * dt_s, -self.ilim[i]), self.ilim[i])
            acc[i] = self.kv[i] * err + self.integral[i]
        return tuple(acc)


def thrust_vector_attitude(acc_sp_ned_m_s2, yaw_sp_rad: float, hover_thrust: float, g_m_s2: float,
                           max_tilt_rad: float, min_thrust: float) -> tuple:
    """Attitude and collective thrust that realise an acceleration setpoint (module docstring).

    Parameters
    ----------
    acc_sp_ned_m_s2 : sequence of 3 float
        Acceleration setpoint, NED, gravity excluded [m/s^2].
    yaw_sp_rad : float
        Heading setpoint [rad].
    hover_thrust : float
        Normalised thrust that holds hover (MPC_THR_HOVER) [-].
    g_m_s2 : float
        Gravity [m/s^2].
    max_tilt_rad : float
        Tilt limit [rad].
    min_thrust : float
        Minimum normalised thrust [-].

    Returns
    -------
    (q_sp, thrust) : (tuple of 4 float, float)
        Attitude setpoint (w, x, y, z) and normalised collective thrust in [min_thrust, 1].
    """
    k = hover_thrust / g_m_s2
    tn, te = k * acc_sp_ned_m_s2[0], k * acc_sp_ned_m_s2[1]
    td = min(k * (acc_sp_ned_m_s2[2] - g_m_s2), -max(min_thrust, 1e-3))
    h = math.hypot(tn, te)
    h_max = -td * math.tan(max_tilt_rad)
    if h > h_max:
        tn, te = tn * h_max / h, te * h_max / h
    mag = math.sqrt(tn * tn + te * te + td * td)
    b3 = (-tn / mag, -te / mag, -td / mag)
    yc = (-math.sin(yaw_sp_rad), math.cos(yaw_sp_rad), 0.0)
    b1 = (yc[1] * b3[2] - yc[2] * b3[1], yc[2] * b3[0] - yc[0] * b3[2], yc[0] * b3[1] - yc[1] * b3[0])
    n1 = math.sqrt(b1[0] ** 2 + b1[1] ** 2 + b1[2] ** 2)
    b1 = (b1[0] / n1, b1[1] / n1, b1[2] / n1)
    b2 = (b3[1] * b1[2] - b3[2] * b1[1], b3[2] * b1[0] - b3[0] * b1[2], b3[0] * b1[1] - b3[1] * b1[0])
    r = ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))
    return quat_from_dcm(r), min(max(mag, min_thrust), 1.0)


def vertical_thrust(acc_sp_down_m_s2: float, hover_thrust: float, g_m_s2: float, cos_tilt: float,
                    min_thrust: float) -> float:
    """Normalised collective thrust for a vertical acceleration at the current tilt (climb-rate control).

    Parameters
    ----------
    acc_sp_down_m_s2 : float
        Vertical acceleration setpoint, down positive, gravity excluded [m/s^2].
    hover_thrust : float
        Normalised hover thrust [-].
    g_m_s2 : float
        Gravity [m/s^2].
    cos_tilt : float
        cos(roll) cos(pitch) of the current attitude [-] (clamped to >= 0.5).
    min_thrust : float
        Minimum normalised thrust [-].

    Returns
    -------
    float
        Thrust in [min_thrust, 1].
    """
    t = hover_thrust * (g_m_s2 - acc_sp_down_m_s2) / g_m_s2 / max(cos_tilt, 0.5)
    return min(max(t, min_thrust), 1.0)
