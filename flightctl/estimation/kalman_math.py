"""The per-sample arithmetic of the Kalman estimator (:mod:`flightctl.estimation.kalman`), as pure functions.

Plain floats and tuples in, new values out, no estimator object: :class:`~flightctl.estimation.kalman.KalmanEstimator`
calls them from Python, and :mod:`flightctl.estimation.kalman_kernel` compiles the same functions with numba
(:func:`flightctl.jit.jit_calling`) into one call per prediction and per time group, so each formula is written
once, here. State layout as in :mod:`flightctl.estimation.kernels` (attitude 0-5, then per NED axis position,
velocity, w at 6+3i, 7+3i, 8+3i). Units: [rad], [rad/s], [m], [m/s], [m/s^2], [N], [kg], [us] as named.
"""

from __future__ import annotations

import math

import numpy as np

from flightctl.frames import body_rates_to_euler_rates, rotation_body_to_ned, wrap_pi
from flightctl.model import DesignModel

NX = 15
_YAW = 4
_DOWN = 12                      # down position index; its velocity is 13

LP_ALPHA = 0.1                  # low-pass of the measured upward acceleration per IMU sample (~50 ms at 200 Hz)
LIFTOFF_FRACTION = 0.5
LIFTOFF_MIN_ACCEL_M_S2 = 0.3    # below this predicted climb acceleration the ratio test is noise
LIFTOFF_HEIGHT_M = 0.1
LIFTOFF_BARO_HEIGHT_M = 0.3     # a barometer reading this high (6 sigma of the default sensor) means airborne
TOUCHDOWN_HEIGHT_M = 0.02
TOUCHDOWN_MAX_CLIMB_M_S = 0.05  # no touchdown while the estimate climbs faster than this [m/s]

#: the sensor groups of one stacked update, by bit (1 angle, 2 position, 4 baro, 8 rate, 16 accel), stacked
#: in bit order; per group its rows' measured state indices are ROW_STATE[GROUP_FIRST[bit]:GROUP_FIRST[bit + 1]]
#: (an accelerometer row measures a = drag v + w: drag in the velocity column, 1 in the next)
GROUP_BITS = ("angle", "position", "baro", "rate", "accel")
ROW_STATE = (0, 2, 4, 6, 9, 12, 1, 3, 5, 7, 10, 13)
GROUP_FIRST = (0, 3, 5, 6, 9, 12)
ACCEL_BIT = 4

#: DesignModel.angular_accel as a function of (model, rates, u_torque, omega_r): the model is any object with
#: DesignModel's inertia_kg_m2 and a1..a8 (a named tuple in compiled code)
angular_accel = DesignModel.angular_accel


def thrust_gravity_accel(r_ned, u1_n: float, m_kg: float, g_m_s2: float) -> tuple:
    """Model acceleration [m/s^2, NED] of the thrust u1_n [N] along body -z of the rotation r_ned (body to
    NED, rows) on mass m_kg [kg], plus gravity g_m_s2 [m/s^2]."""
    k = u1_n / m_kg
    return (-k * r_ned[0][2], -k * r_ned[1][2], -k * r_ned[2][2] + g_m_s2)


def model_input(x, u_applied, omega_r: float, model, landed: bool, m_kg: float, g_m_s2: float) -> tuple:
    """u of the prediction (6-tuple) for the state x: the design-model angular accelerations [rad/s^2]
    from the applied torques U2..U4 [N m] of u_applied = (U1 [N], U2, U3, U4) and Omega_r [rad/s], then the
    thrust + gravity acceleration along the estimated attitude [m/s^2, NED] (zero on the ground, where
    the ground reaction balances it)."""
    ang = angular_accel(model, (x[1], x[3], x[5]), (u_applied[1], u_applied[2], u_applied[3]), omega_r)
    if landed:
        return ang + (0.0, 0.0, 0.0)
    return ang + thrust_gravity_accel(rotation_body_to_ned(x[0], x[2], x[_YAW]), u_applied[0], m_kg, g_m_s2)


def wrap_state_yaw(x) -> None:
    """Wrap the yaw x[4] [rad] of the state array x to (-pi, pi], in place, where it is outside (the one
    function here that changes its argument)."""
    yaw = x[_YAW]
    if not -math.pi < yaw <= math.pi:
        x[_YAW] = wrap_pi(yaw)


def attitude_rows(x, euler_rad) -> tuple:
    """Measurement rows of an AHRS attitude euler_rad = (roll, pitch, yaw) [rad] for the state x: the yaw
    unwrapped to within pi of the estimate's (the innovation is wrapped)."""
    return (euler_rad[0], euler_rad[1], x[_YAW] + wrap_pi(euler_rad[2] - x[_YAW]))


def baro_rows(alt_m: float, ground_d_m: float) -> tuple:
    """(measured down position [m], measured height above the ground [m]) of a barometric altitude alt_m [m]
    with the ground at down = ground_d_m [m]."""
    return -alt_m, ground_d_m + alt_m


def accel_ned(r_ned, f_frd, g_m_s2: float) -> tuple:
    """Measured acceleration [m/s^2, NED]: the specific force f_frd [m/s^2, FRD] rotated by r_ned (body to
    NED, rows), plus gravity g_m_s2."""
    f0, f1, f2 = f_frd[0], f_frd[1], f_frd[2]
    r0, r1, r2 = r_ned[0], r_ned[1], r_ned[2]
    return (r0[0] * f0 + r0[1] * f1 + r0[2] * f2,
            r1[0] * f0 + r1[1] * f1 + r1[2] * f2,
            r2[0] * f0 + r2[1] * f1 + r2[2] * f2 + g_m_s2)


def upward_thrust(u1_n: float, roll_rad: float, pitch_rad: float) -> float:
    """Vertical (up) component [N] of the thrust u1_n [N] at the given roll and pitch."""
    return u1_n * math.cos(roll_rad) * math.cos(pitch_rad)


def shadow_step(landed: bool, has_last: bool, last_t_us: int, t_us: int, a_meas, shadow, shadow_s: float,
                shadow_dt2: float, up_n: float, weight_n: float) -> tuple:
    """The accelerometer's integral while the filter holds the vehicle on the ground.

    While held on the ground with the thrust above the nominal weight, the measured NED acceleration is
    integrated. On the pad the accelerometer reads the ground reaction, so this stays at zero (plus noise)
    until the vehicle really moves; at lift-off it is the motion that the detection's lag missed
    (``KalmanEstimator._reopen_after_liftoff``). Below the nominal weight it is reset.

    shadow : per NED axis (displacement [m], velocity [m/s]); shadow_s : time integrated [s]; shadow_dt2 :
    sum of squared IMU intervals [s^2]. a_meas : measured NED acceleration, gravity removed [m/s^2], of the
    IMU sample at t_us [us]; last_t_us : the previous IMU sample's time (has_last False: none). up_n : the
    upward thrust [N]; weight_n : the nominal weight [N]. In flight nothing changes; on the ground below
    the weight (or at the first sample) everything restarts at zero. Returns (shadow, shadow_s, shadow_dt2).
    """
    if not landed:
        return shadow, shadow_s, shadow_dt2
    if not has_last or up_n <= weight_n:
        return ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)), 0.0, 0.0
    dt = (t_us - last_t_us) * 1e-6
    n, e, d = shadow[0], shadow[1], shadow[2]
    return ((n[0] + (n[1] * dt + 0.5 * a_meas[0] * dt * dt), n[1] + a_meas[0] * dt),
            (e[0] + (e[1] * dt + 0.5 * a_meas[1] * dt * dt), e[1] + a_meas[1] * dt),
            (d[0] + (d[1] * dt + 0.5 * a_meas[2] * dt * dt), d[1] + a_meas[2] * dt)), \
        shadow_s + dt, shadow_dt2 + dt * dt


def landed_step(landed: bool, a_up_lp: float, a_up_meas: float, up_n: float, m_kg: float, g_m_s2: float,
                ground_d_m: float, down_m: float, v_down_m_s: float, h_meas_m: float) -> tuple:
    """Ground-contact state of the model after one IMU sample, from thrust, height and the measured acceleration.

    On the ground the ground reaction balances the forces, so the model input is zero and the accelerometer
    says nothing about w. Lift-off is declared when the thrust exceeds the nominal weight and the low-passed
    measured upward acceleration reaches half of what the model predicts, once that prediction exceeds
    0.3 m/s^2 (or the height estimate exceeds 0.1 m, or the barometer reads more than 0.3 m): thrust alone
    cannot tell a heavier-than-modelled vehicle still on the pad from one climbing. Touchdown: height
    estimate within 2 cm of the ground, not climbing faster than 0.05 m/s, and the ground visibly holding
    the vehicle up (below).

    a_up_lp : low-passed measured upward acceleration [m/s^2] before the sample, a_up_meas the sample's;
    up_n : upward thrust [N]; m_kg, g_m_s2 : nominal mass and gravity; ground_d_m : the ground's down
    coordinate [m]; down_m, v_down_m_s : the estimate's down position [m] and velocity [m/s]; h_meas_m :
    the latest barometric height above the ground [m]. Returns (landed, a_up_lp, lift-off now)."""
    a_up_lp += LP_ALPHA * (a_up_meas - a_up_lp)
    h = ground_d_m - down_m
    predicted = up_n / m_kg - g_m_s2
    if landed:
        if (predicted > LIFTOFF_MIN_ACCEL_M_S2 and a_up_lp > LIFTOFF_FRACTION * predicted) \
                or h > LIFTOFF_HEIGHT_M or h_meas_m > LIFTOFF_BARO_HEIGHT_M:
            return False, a_up_lp, True
        return True, a_up_lp, False
    # Touchdown: near the ground, not climbing, and the ground visibly holding the vehicle up (the thrust
    # would make it sink at least 0.3 m/s^2, the accelerometer sees less than half of that). Thrust below
    # the weight alone is not enough: just after lift-off the altitude loop dips below hover thrust for a
    # tick or two, and a false touchdown there reopens the whole translational covariance.
    touchdown = h < TOUCHDOWN_HEIGHT_M and v_down_m_s > -TOUCHDOWN_MAX_CLIMB_M_S \
        and predicted < -LIFTOFF_MIN_ACCEL_M_S2 and a_up_lp > LIFTOFF_FRACTION * predicted
    return touchdown, a_up_lp, False


def imu_rows(x, gyro_frd, f_frd, t_us: int, has_last: bool, last_t_us: int, landed: bool, a_up_lp: float,
             h_meas_m: float, shadow, shadow_s: float, shadow_dt2: float, u1_n: float, m_kg: float,
             g_m_s2: float, ground_d_m: float) -> tuple:
    """What one IMU sample at t_us [us] (gyro [rad/s, FRD], specific force [m/s^2, FRD]) gives with the prior
    state x: the Euler-rate rows, the accelerometer rows (measured minus model acceleration, NED [m/s^2],
    used in flight only), and the ground-contact state after it (:func:`shadow_step`, :func:`landed_step`;
    the other arguments as there). Returns (rate rows, accel rows, landed, lift-off now, a_up_lp, shadow,
    shadow_s, shadow_dt2)."""
    rates = body_rates_to_euler_rates(x[0], x[2], gyro_frd[0], gyro_frd[1], gyro_frd[2])
    rm = rotation_body_to_ned(x[0], x[2], x[_YAW])
    a = accel_ned(rm, f_frd, g_m_s2)
    up = upward_thrust(u1_n, x[0], x[2])
    shadow, shadow_s, shadow_dt2 = shadow_step(landed, has_last, last_t_us, t_us, a, shadow, shadow_s,
                                               shadow_dt2, up, m_kg * g_m_s2)
    landed_now, a_up_lp, liftoff = landed_step(landed, a_up_lp, -a[2], up, m_kg, g_m_s2, ground_d_m, x[_DOWN],
                                               x[_DOWN + 1], h_meas_m)
    u = thrust_gravity_accel(rm, u1_n, m_kg, g_m_s2)
    return (rates, (a[0] - u[0], a[1] - u[1], a[2] - u[2]), landed_now, liftoff, a_up_lp, shadow, shadow_s,
            shadow_dt2)


def stack_rows(mask: int, drag, r_by_group) -> tuple:
    """(H, R, first rows, end rows) of the stacked measurement of the sensor groups in mask (bits as
    GROUP_BITS), in bit order: H rows of unit entries (the accelerometer's: drag[i] [1/s] and 1), R the
    diagonal of each group's variance r_by_group[bit], and each group's row bounds as int arrays."""
    n = k = 0
    for bit in range(5):
        if mask >> bit & 1:
            n += GROUP_FIRST[bit + 1] - GROUP_FIRST[bit]
            k += 1
    h, r = np.zeros((n, NX)), np.zeros((n, n))
    starts, ends = np.zeros(k, np.int64), np.zeros(k, np.int64)
    row = g = 0
    for bit in range(5):
        if mask >> bit & 1:
            starts[g] = row
            for j in range(GROUP_FIRST[bit + 1] - GROUP_FIRST[bit]):
                s = ROW_STATE[GROUP_FIRST[bit] + j]
                if bit == ACCEL_BIT:
                    h[row, s], h[row, s + 1] = drag[j], 1.0
                else:
                    h[row, s] = 1.0
                r[row, row] = r_by_group[bit]
                row += 1
            ends[g] = row
            g += 1
    return h, r, starts, ends


#: bounds of a plausible state of the filter (:func:`implausible_state`): angles [rad] (roll is not wrapped, it
#: may pass pi a little in a flip; the AHRS pitch is within +-pi/2), Euler rates [rad/s] (past any gyro's range),
#: NED position [m] (far beyond any flight), velocity [m/s], unmodelled acceleration w [m/s^2], and the largest
#: variance of any state (sigma 1e4 in its unit)
PLAUSIBLE_ROLL_RAD, PLAUSIBLE_PITCH_RAD, PLAUSIBLE_RATE_RAD_S = 2.0 * math.pi, math.pi, 100.0
PLAUSIBLE_POS_M, PLAUSIBLE_VEL_M_S, PLAUSIBLE_W_M_S2, PLAUSIBLE_VAR = 1e6, 1e3, 1e3, 1e8


def implausible_state(x, p_diag) -> str | None:
    """Why the filter's state x (15 values, layout of the module docstring) and its variances p_diag (the
    diagonal of P) are no estimate any more, or None when they are one: a non-finite value, or one past the
    ``PLAUSIBLE_*`` bounds. A filter past them has diverged (log171's crash: the Euler-rate rows near 90 deg of
    pitch, the gate's reopened variances of 1e28, a roll of -1.5e30 rad, then NaN) and must start again."""
    for i in range(NX):
        if not (math.isfinite(x[i]) and math.isfinite(p_diag[i])):
            return "not finite"
    if abs(x[0]) > PLAUSIBLE_ROLL_RAD or abs(x[2]) > PLAUSIBLE_PITCH_RAD:
        return f"attitude ({x[0]:.3g}, {x[2]:.3g}) rad"
    if abs(x[1]) > PLAUSIBLE_RATE_RAD_S or abs(x[3]) > PLAUSIBLE_RATE_RAD_S or abs(x[5]) > PLAUSIBLE_RATE_RAD_S:
        return f"Euler rates ({x[1]:.3g}, {x[3]:.3g}, {x[5]:.3g}) rad/s"
    for k in (6, 9, 12):
        if abs(x[k]) > PLAUSIBLE_POS_M or abs(x[k + 1]) > PLAUSIBLE_VEL_M_S or abs(x[k + 2]) > PLAUSIBLE_W_M_S2:
            return f"position/velocity ({x[k]:.3g} m, {x[k + 1]:.3g} m/s)"
    for i in range(NX):
        if p_diag[i] > PLAUSIBLE_VAR:
            return f"variance {p_diag[i]:.3g} of state {i}"
    return None
