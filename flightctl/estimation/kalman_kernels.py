"""The kf estimator's arithmetic (:mod:`flightctl.estimation.kalman`), compiled by numba.

Everything the filter computes per sample is here, written once and compiled (:func:`flightctl.jit.jit`;
without numba the same functions run as Python): the per-sample functions (the model input, the measurement
rows, the ground-contact model), the matrix kernels (the prediction, with the attitude -> thrust coupling in
flight, the innovation gate and filterpy's ``KalmanFilter.update`` formula), and the usual prediction and
time-group update fused into one call each (:func:`predict`, :func:`group_update`, :func:`step`). The
estimator's Python takes the rare branches (a rejection, a gate reset, a lift-off, a non-finite state) by
calling the same functions one at a time, so there is no second copy of any formula.

Why compiled: on 15 x 15 matrices and a dozen 3-vectors numpy's and CPython's cost is the call, not the
arithmetic (filterpy's ``update`` is a dozen numpy calls and a deepcopy: 23 us per tick, compiled 3; the
per-sample glue cost another 16 us per control tick of a replay). The .tlog replay's target (at least
0.75 x pymavlink's own parse rate, docs/performance.md) is not met without it.

State layout (15 states): attitude (phi, phi_dot, theta, theta_dot, psi, psi_dot) [rad, rad/s] in 0-5, then
per NED axis (position, velocity, unmodelled acceleration w) [m, m/s, m/s^2] in 6-8 (north), 9-11 (east),
12-14 (down). Units elsewhere as named: [rad], [rad/s], [m], [m/s], [m/s^2], [N], [kg], [us]. Every function is
pure (arrays and tuples in, new values out) except :func:`wrap_state_yaw`.

Compiled code returns NaN where CPython's ``math.cos(inf)`` raises; the kernels therefore check the angles
their trigonometry reads and leave a non-finite state to the estimator (``ok`` False), which raises as
CPython does. numba compiles without fast-math and calls the same libm, so the compiled values equal the
Python ones to rounding (``tests/unit/test_kalman_kernels.py`` compares them with a tolerance). numba's disk
cache does not notice an edit to a function compiled in from another file: after editing ``frames.py`` or
``model.py``, touch this module (or delete its ``.nbi``/``.nbc`` files).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from flightctl.compiled import body_rates_to_euler_rates, rotation_body_to_ned, wrap_pi
from flightctl.jit import JIT, jit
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

#: DesignModel.angular_accel as a function of (model, rates, u_torque, omega_r), the model a :data:`Model`
angular_accel = jit(DesignModel.angular_accel)
#: the fields of DesignModel that its angular_accel reads, as a named tuple numba can type (:func:`_model`)
Model = namedtuple("Model", "inertia_kg_m2 a1 a2 a3 a4 a5 a6 a7 a8")


@jit
def thrust_gravity_accel(r_ned, u1_n: float, m_kg: float, g_m_s2: float) -> tuple:
    """Model acceleration [m/s^2, NED] of the thrust u1_n [N] along body -z of the rotation r_ned (body to
    NED, rows) on mass m_kg [kg], plus gravity g_m_s2 [m/s^2]."""
    k = u1_n / m_kg
    return (-k * r_ned[0][2], -k * r_ned[1][2], -k * r_ned[2][2] + g_m_s2)


@jit
def model_input(x, u_applied, omega_r: float, model, landed: bool, m_kg: float, g_m_s2: float) -> tuple:
    """u of the prediction (6-tuple) for the state x: the design-model angular accelerations [rad/s^2]
    from the applied torques U2..U4 [N m] of u_applied = (U1 [N], U2, U3, U4) and Omega_r [rad/s], then the
    thrust + gravity acceleration along the estimated attitude [m/s^2, NED] (zero on the ground, where
    the ground reaction balances it)."""
    ang = angular_accel(model, (x[1], x[3], x[5]), (u_applied[1], u_applied[2], u_applied[3]), omega_r)
    if landed:
        return ang + (0.0, 0.0, 0.0)
    return ang + thrust_gravity_accel(rotation_body_to_ned(x[0], x[2], x[_YAW]), u_applied[0], m_kg, g_m_s2)


@jit
def wrap_state_yaw(x) -> None:
    """Wrap the yaw x[4] [rad] of the state array x to (-pi, pi], in place, where it is outside (the one
    function here that changes its argument)."""
    yaw = x[_YAW]
    if not -math.pi < yaw <= math.pi:
        x[_YAW] = wrap_pi(yaw)


@jit
def attitude_rows(x, euler_rad) -> tuple:
    """Measurement rows of an AHRS attitude euler_rad = (roll, pitch, yaw) [rad] for the state x: the yaw
    unwrapped to within pi of the estimate's (the innovation is wrapped)."""
    return (euler_rad[0], euler_rad[1], x[_YAW] + wrap_pi(euler_rad[2] - x[_YAW]))


@jit
def baro_rows(alt_m: float, ground_d_m: float) -> tuple:
    """(measured down position [m], measured height above the ground [m]) of a barometric altitude alt_m [m]
    with the ground at down = ground_d_m [m]."""
    return -alt_m, ground_d_m + alt_m


@jit
def accel_ned(r_ned, f_frd, g_m_s2: float) -> tuple:
    """Measured acceleration [m/s^2, NED]: the specific force f_frd [m/s^2, FRD] rotated by r_ned (body to
    NED, rows), plus gravity g_m_s2."""
    f0, f1, f2 = f_frd[0], f_frd[1], f_frd[2]
    r0, r1, r2 = r_ned[0], r_ned[1], r_ned[2]
    return (r0[0] * f0 + r0[1] * f1 + r0[2] * f2,
            r1[0] * f0 + r1[1] * f1 + r1[2] * f2,
            r2[0] * f0 + r2[1] * f1 + r2[2] * f2 + g_m_s2)


@jit
def upward_thrust(u1_n: float, roll_rad: float, pitch_rad: float) -> float:
    """Vertical (up) component [N] of the thrust u1_n [N] at the given roll and pitch."""
    return u1_n * math.cos(roll_rad) * math.cos(pitch_rad)


@jit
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


@jit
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


@jit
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


@jit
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



@jit
def tilt_jacobian(phi_rad, theta_rad, psi_rad, k_m_s2):
    """d(thrust acceleration, NED)/d(roll, pitch, yaw) for thrust acceleration k along body z
    (k = -U1/m [m/s^2]): a 3 x 3 array, rows N, E, D, columns roll, pitch, yaw [m/s^2/rad]."""
    cf, sf = math.cos(phi_rad), math.sin(phi_rad)
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    cp, sp = math.cos(psi_rad), math.sin(psi_rad)
    k = k_m_s2
    jac = np.empty((3, 3))
    jac[0, 0] = k * (-sf * st * cp + cf * sp)
    jac[0, 1] = k * (cf * ct * cp)
    jac[0, 2] = k * (-cf * st * sp + sf * cp)
    jac[1, 0] = k * (-sf * st * sp - cf * cp)
    jac[1, 1] = k * (cf * ct * sp)
    jac[1, 2] = k * (cf * st * cp + sf * sp)
    jac[2, 0] = k * (-sf * ct)
    jac[2, 1] = k * (-cf * st)
    jac[2, 2] = 0.0
    return jac


@jit
def add_tilt_coupling(f, jac, dt_s):
    """F plus the first-order effect of an attitude error on the thrust acceleration over dt_s [s]
    (the EKF Jacobian block): for NED axis i and Euler angle a, position row 6+3i gets
    (dt^2/2, dt^3/6) jac[i, a] in the (angle, rate) columns (2a, 2a+1), velocity row 7+3i gets
    (dt, dt^2/2) jac[i, a]. Returns a new array."""
    fj = f.copy()
    h2 = 0.5 * dt_s * dt_s
    h3 = dt_s * dt_s * dt_s / 6.0
    for i in range(3):
        r = 6 + 3 * i
        for a in range(3):
            j = jac[i, a]
            fj[r, 2 * a] += j * h2
            fj[r, 2 * a + 1] += j * h3
            fj[r + 1, 2 * a] += j * dt_s
            fj[r + 1, 2 * a + 1] += j * h2
    return fj


@jit
def linear_predict(f, fp, b, q, x, p, u):
    """Kalman prediction x' = F x + B u, P' = Fp P Fp^T + Q; with Fp = F it is filterpy's
    ``KalmanFilter.predict`` (fading memory alpha = 1: the same products in the same order;
    ``tests/unit/test_estimator.py`` checks it against filterpy's own ``predict``). Returns (x', P')."""
    return f @ x + b @ u, fp @ p @ fp.T + q


@jit
def coupled_predict(f, b, q, x, p, u, k_m_s2, dt_s):
    """EKF prediction in flight: x' = F x + B u (the input evaluated at the estimate), and
    P' = Fj P Fj^T + Q with Fj = F plus the tilt coupling of the thrust acceleration k = -U1/m
    [m/s^2] at the estimated attitude (:func:`add_tilt_coupling`). Returns (x', P')."""
    fj = add_tilt_coupling(f, tilt_jacobian(x[0], x[2], x[4], k_m_s2), dt_s)
    return linear_predict(f, fj, b, q, x, p, u)


@jit
def all_finite(a):
    """True when every element of the 2-D array a is finite (``np.all(np.isfinite(a))``)."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


#: the arming condition's variances: position (5 cm)^2 [m^2] and roll (0.05 rad)^2 [rad^2] (1 sigma); in flight a
#: position variance of 1 m^2 is divergence
ARM_POS_VAR_M2 = 0.05 ** 2
ARM_ROLL_VAR_RAD2 = 0.05 ** 2
FLIGHT_POS_VAR_M2 = 1.0


@jit
def covariance_converged(p, in_flight):
    """The Kalman estimator's health from its covariance p (15 x 15, the state layout above): every element
    finite, and in flight the north, east and down position variances below FLIGHT_POS_VAR_M2; before
    take-off the north position's below ARM_POS_VAR_M2 and the roll's below ARM_ROLL_VAR_RAD2."""
    if not all_finite(p):
        return False
    if in_flight:
        return p[6, 6] < FLIGHT_POS_VAR_M2 and p[9, 9] < FLIGHT_POS_VAR_M2 and p[12, 12] < FLIGHT_POS_VAR_M2
    return p[6, 6] < ARM_POS_VAR_M2 and p[0, 0] < ARM_ROLL_VAR_RAD2


@jit
def block_nis(y, s, a, b):
    """Normalised innovation squared y_g^T S_g^-1 y_g of rows a..b-1 of the innovation y and its
    covariance S (blocks of 1-3 rows by the adjugate of the symmetric block, larger by a solve)."""
    n = b - a
    if n == 1:
        return y[a] * y[a] / s[a, a]
    if n == 2:
        y0, y1 = y[a], y[a + 1]
        s00, s01, s11 = s[a, a], s[a, a + 1], s[a + 1, a + 1]
        return (s11 * y0 * y0 - 2.0 * s01 * y0 * y1 + s00 * y1 * y1) / (s00 * s11 - s01 * s01)
    if n == 3:
        y0, y1, y2 = y[a], y[a + 1], y[a + 2]
        s00, s01, s02 = s[a, a], s[a, a + 1], s[a, a + 2]
        s11, s12, s22 = s[a + 1, a + 1], s[a + 1, a + 2], s[a + 2, a + 2]
        c00, c01, c02 = s11 * s22 - s12 * s12, s02 * s12 - s01 * s22, s01 * s12 - s02 * s11
        c11, c12, c22 = s00 * s22 - s02 * s02, s01 * s02 - s00 * s12, s00 * s11 - s01 * s01
        det = s00 * c00 + s01 * c01 + s02 * c02
        return (c00 * y0 * y0 + c11 * y1 * y1 + c22 * y2 * y2
                + 2.0 * (c01 * y0 * y1 + c02 * y0 * y2 + c12 * y1 * y2)) / det
    yb = y[a:b].copy()
    return float(yb @ np.linalg.solve(np.ascontiguousarray(s[a:b, a:b]), yb))


@jit
def joseph_update(x, p, z, h, r):
    """Kalman measurement update of (x, P) with z = H x + v, v ~ N(0, R), as filterpy's
    ``KalmanFilter.update`` computes it: y = z - H x, S = H P H^T + R, K = P H^T S^-1, x' = x + K y,
    P' = (I - K H) P (I - K H)^T + K R K^T (Joseph form). Returns (x', P')."""
    pht = p @ h.T
    k = pht @ np.linalg.inv(h @ pht + r)
    i_kh = np.eye(x.shape[0]) - k @ h
    return x + k @ (z - h @ x), i_kh @ p @ i_kh.T + k @ r @ k.T


@jit
def gate_update(h, r, x, p, z, starts, ends):
    """Innovation gate and update of a stacked measurement z = H x + v, v ~ N(0, R), in one call, for
    the usual case that every group passes its gate (the prior's S is computed once). Group g is rows
    starts[g]..ends[g]-1; its NIS y_g^T S_g^-1 y_g uses the group's full block of S = H P H^T + R
    (:func:`block_nis`). Returns (NIS per group, x', P'), x', P' as :func:`joseph_update` computes
    them for the whole z; the caller discards them if a group fails its gate."""
    y = z - h @ x
    pht = p @ h.T
    s = h @ pht + r
    nis = np.empty(starts.shape[0])
    for g in range(starts.shape[0]):
        nis[g] = block_nis(y, s, starts[g], ends[g])
    k = pht @ np.linalg.inv(s)
    i_kh = np.eye(x.shape[0]) - k @ h
    return nis, x + k @ y, i_kh @ p @ i_kh.T + k @ r @ k.T


# constants(): index of each value
_M, _G, _J, _A1, _DRAG, _GATE2, _R, _GROUND_D = 0, 1, 2, 5, 13, 16, 17, 22
_SIZE = 23


def constants(model, m_kg: float, g_m_s2: float, drag, gate2: float, r_by_group, ground_d_m: float):
    """The estimator's constants as the kernels take them: one float64 array (numba takes it faster than
    tuples), or a tuple of floats when the kernels run as Python (no numpy scalars in the plain arithmetic).

    0: m [kg]; 1: g [m/s^2]; 2-4: J [kg m^2] and 5-12: a1..a8 of the DesignModel model; 13-15: the linear drag
    per NED axis [1/s]; 16: gate_sigma^2; 17-21: the measurement variance of each sensor group in
    ``GROUP_BITS`` order; 22: the ground's down coordinate [m]."""
    values = [m_kg, g_m_s2, *model.inertia_kg_m2, *(getattr(model, f"a{i}") for i in range(1, 9)), *drag, gate2,
              *r_by_group, ground_d_m]
    values = [float(v) for v in values]
    assert len(values) == _SIZE
    return np.array(values, dtype=np.float64) if JIT else tuple(values)


def with_mass(consts, m_kg: float):
    """consts (:func:`constants`) with the mass replaced by m_kg [kg] (the thrust scale's effective mass): the
    array changed in place, a tuple rebuilt."""
    if isinstance(consts, tuple):
        return consts[:_M] + (float(m_kg),) + consts[_M + 1:]
    consts[_M] = m_kg
    return consts


@jit
def _model(c):
    return Model((c[_J], c[_J + 1], c[_J + 2]), c[_A1], c[_A1 + 1], c[_A1 + 2], c[_A1 + 3], c[_A1 + 4],
                  c[_A1 + 5], c[_A1 + 6], c[_A1 + 7])


@jit
def model_input_array(x, u_applied, omega_r, consts, landed):
    """:func:`model_input` as an array, with the model and m, g from consts (:func:`constants`): one cheap call
    from Python (a named tuple argument costs more to pass than the arithmetic)."""
    return np.array(model_input(x, u_applied, omega_r, _model(consts), landed, consts[_M], consts[_G]))


@jit
def _attitude_finite(x):
    """The angles the trigonometry of a step reads are finite."""
    return math.isfinite(x[0]) and math.isfinite(x[2]) and math.isfinite(x[4])


@jit
def predict(f, b, q, x, p, u_applied, omega_r, consts, landed, dt_us):
    """One prediction of (x, P) over dt_us [us] with F, B, Q of that interval, the applied (U1 [N],
    U2..U4 [N m]) u_applied and Omega_r [rad/s] (:func:`model_input`): in flight the EKF step
    (:func:`coupled_predict`), on the ground filterpy's predict (:func:`linear_predict`).

    Returns (ok, x', P', x_prior, P_prior): x' with its yaw wrapped, and the priors as filterpy's predict
    leaves them (in flight x' and P' themselves, on the ground copies taken before the wrap); ``ok`` False
    (and x, P as given) when, in flight, an Euler angle is not finite."""
    if not landed and not _attitude_finite(x):
        return False, x, p, x, p
    m, g = consts[_M], consts[_G]
    u = np.array(model_input(x, u_applied, omega_r, _model(consts), landed, m, g))
    if landed:
        x1, p1 = linear_predict(f, f, b, q, x, p, u)
        x_prior, p_prior = x1.copy(), p1.copy()
    else:
        x1, p1 = coupled_predict(f, b, q, x, p, u, -u_applied[0] / m, dt_us * 1e-6)
        x_prior, p_prior = x1, p1
    wrap_state_yaw(x1)
    return True, x1, p1, x_prior, p_prior


@jit
def group_update(x, p, u1_n, consts, kinds, euler, north_m, east_m, alt_m, gyro, accel, t_us, has_last, last_t_us,
                 landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2, pending):
    """The stacked, gated update of one timestamp's samples, from the prior (x, P).

    kinds : which samples there are, bits 1 attitude (euler [rad]), 2 position (north_m, east_m [m]),
    4 barometer (alt_m [m]), 8 IMU at t_us [us] (gyro [rad/s], accel [m/s^2], FRD; the previous IMU sample at
    last_t_us, has_last False: none); the others' values are ignored. landed, a_up_lp, h_meas_m, shadow,
    shadow_s, shadow_dt2 : the ground-contact state before them (:func:`imu_rows`); u1_n : the
    applied thrust [N]; consts : :func:`constants`; pending : the sensor groups (``GROUP_BITS``)
    due for a gate reset. The measurement rows are stacked in group order (angle, position, baro, rate,
    accel; the accelerometer only in flight) and gated and fused by :func:`gate_update`.

    Returns (ok, x', P', landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2) after the update; ``ok``
    False (x, P and the state as given) where the plain steps must decide: an Euler angle not finite (IMU), a
    lift-off, a group due for a gate reset or rejected by the gate.
    """
    fail = (False, x, p, landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2)
    if kinds & 8 and not _attitude_finite(x):
        return fail
    z = np.empty(12)
    n = mask = 0
    if kinds & 1:
        z[0], z[1], z[2] = attitude_rows(x, euler)
        n, mask = 3, 1
    if kinds & 2:
        z[n], z[n + 1] = north_m, east_m
        n, mask = n + 2, mask | 2
    if kinds & 4:
        z[n], h_meas_m = baro_rows(alt_m, consts[_GROUND_D])
        n, mask = n + 1, mask | 4
    if kinds & 8:
        rates, acc, landed, liftoff, a_up_lp, shadow, shadow_s, shadow_dt2 = imu_rows(
            x, gyro, accel, t_us, has_last, last_t_us, landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2,
            u1_n, consts[_M], consts[_G], consts[_GROUND_D])
        if liftoff:
            return fail
        z[n], z[n + 1], z[n + 2] = rates
        n, mask = n + 3, mask | 8
        if not landed:
            z[n], z[n + 1], z[n + 2] = acc
            n, mask = n + 3, mask | 16
    if mask & pending:
        return fail
    drag = (consts[_DRAG], consts[_DRAG + 1], consts[_DRAG + 2])
    r_by_group = (consts[_R], consts[_R + 1], consts[_R + 2], consts[_R + 3], consts[_R + 4])
    h, r, starts, ends = stack_rows(mask, drag, r_by_group)
    nis, x_post, p_post = gate_update(h, r, x, p, z[:n].copy(), starts, ends)
    gate2 = consts[_GATE2]
    for g in range(starts.shape[0]):
        if nis[g] > gate2 * (ends[g] - starts[g]):
            return fail
    wrap_state_yaw(x_post)
    return True, x_post, p_post, landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2


@jit
def step(f, b, q, x, p, u_applied, omega_r, consts, dt_us, kinds, euler, north_m, east_m, alt_m, gyro, accel, t_us,
         has_last, last_t_us, landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2, pending):
    """:func:`predict` over dt_us [us] and then :func:`group_update` of the samples at its end, in one call
    (the arguments as there). Returns (ok, x_prior, P_prior, x', P', landed, a_up_lp, h_meas_m, shadow,
    shadow_s, shadow_dt2); ``ok`` False where either of the two is not ok."""
    ok, x1, p1, x_prior, p_prior = predict(f, b, q, x, p, u_applied, omega_r, consts, landed, dt_us)
    if not ok:
        return False, x, p, x, p, landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2
    ok, x_post, p_post, landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2 = group_update(
        x1, p1, u_applied[0], consts, kinds, euler, north_m, east_m, alt_m, gyro, accel, t_us, has_last, last_t_us,
        landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2, pending)
    return ok, x_prior, p_prior, x_post, p_post, landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2


_warmed = False


def warm_up(consts) -> None:
    """Compile every kernel (or load it from numba's disk cache: about 16 s the first time after an install,
    0.3 s afterwards) for the argument types the estimator passes, the fused calls and the functions its rare
    branches call one at a time, so that no flight stalls at its first step or its first rejection."""
    nx = NX
    f, p, q, x = np.eye(nx), np.eye(nx), np.zeros((nx, nx)), np.zeros(nx)
    u = (1.0, 0.0, 0.0, 0.0)
    z3, sh = (0.0, 0.0, 0.0), ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    b = np.zeros((nx, 6))
    model = _model(consts)
    for landed in (False, True):
        predict(f, b, q, x, p, u, 0.0, consts, landed, 5000)
        group = (15, z3, 0.0, 0.0, 0.0, z3, z3, 0, landed, 0, landed, 0.0, 0.0, sh, 0.0, 0.0, 0)
        group_update(x, p, 1.0, consts, *group)
        step(f, b, q, x, p, u, 0.0, consts, 5000, *group)
        model_input(x, u, 0.0, model, landed, 1.0, 9.81)
        model_input_array(x, u, 0.0, consts, landed)
        imu_rows(x, z3, z3, 5000, landed, 0, landed, 0.0, 0.0, sh, 0.0, 0.0, 1.0, 1.0, 9.81, 0.0)
    coupled_predict(f, b, q, x, p, np.zeros(6), -9.81, 0.005)
    linear_predict(f, f, b, q, x, p, np.zeros(6))
    covariance_converged(p, True)
    h = np.eye(3, nx)
    gate_update(h, np.eye(3), x, p, np.zeros(3), np.array([0]), np.array([3]))
    joseph_update(x, p, np.zeros(3), h, np.eye(3))
    attitude_rows(x, z3)
    baro_rows(0.0, 0.0)
    wrap_state_yaw(x)
    for mask in range(1, 32):
        stack_rows(mask, z3, (1.0, 1.0, 1.0, 1.0, 1.0))
