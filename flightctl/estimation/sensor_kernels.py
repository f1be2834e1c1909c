"""Compiled per-sample kernels of the raw-sensor estimator (:mod:`flightctl.estimation.sensor_ekf`).

The estimator's nominal state lives in one float64 array (layout below) that these kernels update in
place: the IMU step (quaternion integration, rotation matrix, the lazily accumulated covariance terms,
the altitude/position integration and the gravity window's sum), the coast without IMU data, the
error injection, and the attitude filter's F and Q over the accumulated interval. They are the
Python-float code they replace, written out in the same operation order (numba compiles without
fast-math, so there is no reassociation and no fused multiply-add): the results are bit-identical
with and without numba (``tests/unit/test_sensor_ekf.py::test_kernels_match_python``). The 6 x 6
covariance algebra stays filterpy's (``KalmanFilter.predict`` / ``update``), whose matrix products go
through numpy's BLAS. Why compiled: the per-IMU-sample work is a few dozen float operations, which
cost about 7 us in CPython and 1 us as one compiled call (docs/architecture.md).

State layout (indices into the array):

=========  ==============================================================================
0-3        q, unit quaternion FRD -> NED (w, x, y, z)
4-12       R(q), row-major rotation matrix FRD -> NED
13-15      gyro bias b [rad/s, FRD]
16-24      M = -sum R dt, row-major (the attitude covariance's accumulated transition block)
25         T_att, interval accumulated for the attitude covariance [s]
26-28      altitude nominal: down [m], down velocity [m/s], vertical accelerometer bias [m/s^2]
29-32      north [m], vN [m/s], east [m], vE [m/s]
33         last down acceleration used [m/s^2]
34, 35     T_alt, T_hor, intervals accumulated for the altitude / north-east covariances [s]
36-38      sum of R f over the current gravity window (NED) [m/s^2]
39-41      last finite gyro sample [rad/s, FRD] (zeros before the first)
42-44      last finite specific-force sample [m/s^2, FRD]
45, 46     time of the last IMU sample [us] (an integer, exact in a float64), 1.0 once there is one
47         samples in the current gravity window
48         1.0 once roll and pitch are initialised
49-51      constants: gravity [m/s^2], max_imu_gap_s [us], accel_update_every (set once by the estimator)
52-56      the last full gravity window: mean R f (NED) [m/s^2], its norm and | norm - gravity | [m/s^2]
=========  ==============================================================================
"""

from __future__ import annotations

import math

import numpy as np

from flightctl.compiled import body_rates_to_euler_rates as _body_rates_to_euler_rates
from flightctl.compiled import quaternion_multiply as _quaternion_multiply
from flightctl.jit import jit


Q, R, B, M, T_ATT, ALT, HOR, A_D, T_ALT, T_HOR, ACC = 0, 4, 13, 16, 25, 26, 29, 33, 34, 35, 36
G_RAW, F_RAW, T_IMU, HAS_IMU, ACC_N, TILT, GRAV, GAP_US, ACC_EVERY, WINDOW = 39, 42, 45, 46, 47, 48, 49, 50, 51, 52
SIZE = 57
# imu_sample's result, bit flags
IMU_REJECTED, IMU_GAP, IMU_INIT_TILT, IMU_GRAVITY = 1, 2, 4, 8


@jit
def set_rotation(st):
    """st[4:13] = R(q) of st[0:4] (the float formulas of ``sensor_ekf._rotation``)."""
    w, x, y, z = st[0], st[1], st[2], st[3]
    st[4] = 1.0 - 2.0 * (y * y + z * z)
    st[5] = 2.0 * (x * y - w * z)
    st[6] = 2.0 * (x * z + w * y)
    st[7] = 2.0 * (x * y + w * z)
    st[8] = 1.0 - 2.0 * (x * x + z * z)
    st[9] = 2.0 * (y * z - w * x)
    st[10] = 2.0 * (x * z - w * y)
    st[11] = 2.0 * (y * z + w * x)
    st[12] = 1.0 - 2.0 * (x * x + y * y)


@jit
def _translate(st, dt, a_d):
    """Altitude nominal over dt [s] with down acceleration a_d; north/east on their velocities."""
    st[33] = a_d
    st[26] += (st[27] + 0.5 * a_d * dt) * dt
    st[27] += a_d * dt
    st[34] += dt
    st[29] += st[30] * dt
    st[31] += st[32] * dt
    st[35] += dt


@jit
def _accumulate_m(st, dt):
    for i in range(9):
        st[16 + i] -= st[4 + i] * dt
    st[25] += dt


@jit
def _exp_half(hx, hy, hz):
    """exp of the half rotation vector (hx, hy, hz) [rad] as a unit quaternion (w, x, y, z):
    (cos|h|, sin|h| h / |h|), by its series below |h| = 1e-4."""
    n2 = hx * hx + hy * hy + hz * hz
    if n2 < 1e-8:
        c, s = 1.0 - 0.5 * n2, 1.0 - n2 / 6.0
    else:
        a = math.sqrt(n2)
        c, s = math.cos(a), math.sin(a) / a
    return c, hx * s, hy * s, hz * s


@jit
def _set_product(st, p, q):
    """st's attitude <- normalise(p (x) q) (:func:`flightctl.frames.quaternion_multiply` of (w, x, y, z)
    quaternions), and its rotation matrix with it (:func:`set_rotation`)."""
    w, x, y, z = _quaternion_multiply(p, q)
    k = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    st[0], st[1], st[2], st[3] = w * k, x * k, y * k, z * k
    set_rotation(st)


@jit
def imu_step(st, dt, g0, g1, g2, f0, f1, f2, grav, propagate, accumulate):
    """One IMU sample (gyro g [rad/s], specific force f [m/s^2], FRD).

    ``propagate``: integrate q over dt [s] with the bias-corrected rate, q <- normalise(q (x) exp(w dt/2)),
    refresh R, accumulate M and T_att, and integrate the altitude with a_d = (R f)_D + grav - b_a and
    north/east on their velocities. ``accumulate``: add R f (with the new R) to the gravity window."""
    if propagate:
        h = 0.5 * dt
        _set_product(st, (st[0], st[1], st[2], st[3]),
                     _exp_half(h * (g0 - st[13]), h * (g1 - st[14]), h * (g2 - st[15])))
        _accumulate_m(st, dt)
        _translate(st, dt, st[10] * f0 + st[11] * f1 + st[12] * f2 + grav - st[28])
    if accumulate:
        st[36] += st[4] * f0 + st[5] * f1 + st[6] * f2
        st[37] += st[7] * f0 + st[8] * f1 + st[9] * f2
        st[38] += st[10] * f0 + st[11] * f1 + st[12] * f2


@jit
def coast(st, dt):
    """dt [s] without IMU data: attitude held (M and T_att still accumulate), altitude and north/east on
    their velocities."""
    _accumulate_m(st, dt)
    _translate(st, dt, 0.0)


@jit
def imu_sample(st, t, t_filter, g0, g1, g2, f0, f1, f2):
    """The common path of one IMU sample at t [us] (gyro g [rad/s], specific force f [m/s^2], FRD), the
    filter being at t_filter [us]; returns bit flags (IMU_*). A non-finite sample: IMU_REJECTED, nothing
    changed. An interval from the last sample longer than the gap (or no last sample): no integration, a
    :func:`coast` to t (if after t_filter; not before the first sample: IMU_GAP marks a real gap) and a new
    gravity window; otherwise, if t > t_filter, the :func:`imu_step` over (t - t_filter) 1e-6 s, which
    also adds R f to the gravity window once the tilt is initialised. The sample becomes the last one
    (st[39:47]). Before the tilt initialisation: IMU_INIT_TILT (the caller initialises it from f);
    after it the window's count grows, and when it reaches accel_update_every: IMU_GRAVITY, the window's
    mean, its norm and the norm's deviation from gravity in st[52:57], and a new window. The caller
    sets the filter time to t when t > t_filter."""
    if not math.isfinite(g0 + g1 + g2 + f0 + f1 + f2):
        return IMU_REJECTED
    flags = 0
    propagate = False
    if st[46] == 0.0 or t - st[45] > st[50]:
        if st[46] != 0.0:
            flags |= IMU_GAP
            dt = (t - t_filter) * 1e-6
            if dt > 0.0:                      # (before the first IMU sample: time only, no growth)
                coast(st, dt)
        st[36] = 0.0
        st[37] = 0.0
        st[38] = 0.0
        st[47] = 0.0
    elif t > t_filter:
        propagate = True
    st[45] = t
    st[46] = 1.0
    st[39], st[40], st[41], st[42], st[43], st[44] = g0, g1, g2, f0, f1, f2
    tilt = st[48] != 0.0
    if propagate or tilt:
        imu_step(st, (t - t_filter) * 1e-6, g0, g1, g2, f0, f1, f2, st[49], propagate, tilt)
    if not tilt:
        return flags | IMU_INIT_TILT
    st[47] += 1.0
    if st[47] >= st[51]:
        n = st[47]
        sn, se, sd = st[36] / n, st[37] / n, st[38] / n
        st[36] = 0.0
        st[37] = 0.0
        st[38] = 0.0
        st[47] = 0.0
        norm = math.sqrt(sn * sn + se * se + sd * sd)
        st[52], st[53], st[54], st[55], st[56] = sn, se, sd, norm, abs(norm - st[49])
        flags |= IMU_GRAVITY
    return flags


@jit
def imu_hold(st, dt):
    """:func:`imu_step` (propagation only) over dt [s] with the last IMU sample (st[39:45])."""
    imu_step(st, dt, st[39], st[40], st[41], st[42], st[43], st[44], st[49], True, False)


@jit
def rotate_ned(st, tn, te, td):
    """q <- normalise(exp(dtheta / 2) (x) q) for a rotation vector dtheta = (tn, te, td) in NED [rad]."""
    _set_product(st, _exp_half(0.5 * tn, 0.5 * te, 0.5 * td), (st[0], st[1], st[2], st[3]))


@jit
def inject(st, dx, lim):
    """Move the attitude error dx = (dtheta_NED [rad], db [rad/s]) into the nominal state: the bias
    clamped to +-lim [rad/s] (Python's min(lim, max(-lim, v)), NaN included), then :func:`rotate_ned`."""
    for i in range(3):
        v = st[13 + i] + dx[3 + i]
        v = v if v > -lim else -lim
        st[13 + i] = v if v < lim else lim
    rotate_ned(st, dx[0], dx[1], dx[2])


@jit
def att_transition(st, f, q, qg_rate, qb_rate):
    """F and Q of the attitude error over the accumulated interval T = st[25], written into f and q (6 x 6;
    f's other entries are the identity's): F = [[I, M], [0, I]], Q = [[sg^2 T I + sb^2 T/3 M M^T,
    sb^2 T/2 M], [., sb^2 T I]]; then M and T_att are reset to zero."""
    t = st[25]
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = st[16], st[17], st[18], st[19], st[20], st[21], st[22], st[23], st[24]
    qb = qb_rate * t
    qg = qg_rate * t
    c = qb / 3.0
    a00 = c * (m0 * m0 + m1 * m1 + m2 * m2) + qg
    a01 = c * (m0 * m3 + m1 * m4 + m2 * m5)
    a02 = c * (m0 * m6 + m1 * m7 + m2 * m8)
    a11 = c * (m3 * m3 + m4 * m4 + m5 * m5) + qg
    a12 = c * (m3 * m6 + m4 * m7 + m5 * m8)
    a22 = c * (m6 * m6 + m7 * m7 + m8 * m8) + qg
    h = 0.5 * qb
    for i in range(3):
        for j in range(3):
            f[i, 3 + j] = st[16 + 3 * i + j]
            b = h * st[16 + 3 * i + j]
            q[i, 3 + j] = b
            q[3 + j, i] = b
            q[3 + i, 3 + j] = qb if i == j else 0.0
    q[0, 0], q[0, 1], q[0, 2] = a00, a01, a02
    q[1, 0], q[1, 1], q[1, 2] = a01, a11, a12
    q[2, 0], q[2, 1], q[2, 2] = a02, a12, a22
    for i in range(9):
        st[16 + i] = 0.0
    st[25] = 0.0


@jit
def yaw_update(p, y, r_mag):
    """The heading update of the attitude error covariance p (6 x 6) for the yaw innovation y [rad] of
    variance r_mag, H = e_3, with the gain rows of dN and dE zeroed (yaw only) and the Joseph form for that
    gain: P' = P - k pc^T - pc k^T + s k k^T (pc = P e_3, s = pc_3 + r_mag, k = pc / s). Returns (P', k y),
    elementwise in the order of the numpy expression it replaces (bit-identical)."""
    pc = p[:, 2].copy()
    sv = pc[2] + r_mag
    k = pc / sv
    k[0] = 0.0
    k[1] = 0.0
    out = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            out[i, j] = ((p[i, j] - k[i] * pc[j]) - k[j] * pc[i]) + sv * (k[i] * k[j])
    return out, k * y


_PITCH_LIMIT = 0.5 * math.pi - 1e-6      # (sensor_ekf._PITCH_LIMIT) Euler rates are singular at +-90 deg
_TWO_PI = 2.0 * math.pi


@jit
def estimate(st, mode, dt, g0, g1, g2):
    """The estimate as 12 floats: ZYX Euler angles [rad] (yaw in (-pi, pi]), Euler rates [rad/s] of the
    bias-corrected gyro g [rad/s, FRD] (pitch clamped off +-90 deg for the conversion), NED position [m]
    and velocity [m/s]. ``mode`` 0: at the filter time; 1: extrapolated by dt [s] with the gyro (q (x)
    exp(w dt / 2), not normalised) and the last down acceleration; 2: extrapolated by dt without IMU
    (attitude held, no acceleration). It calls the compiled frames.quaternion_multiply and
    body_rates_to_euler_rates; quaternion_to_euler and wrap_pi are written out (their min/max NaN semantics
    and math.fmod are not numba's) in their operation order."""
    w, x, y, z = st[0], st[1], st[2], st[3]
    b0, b1, b2 = st[13], st[14], st[15]
    if mode == 0:
        pn, pe, pd = st[29], st[31], st[26]
        vn, ve, vd = st[30], st[32], st[27]
    else:
        a_d = 0.0
        if mode == 1:
            h = 0.5 * dt
            w, x, y, z = _quaternion_multiply((w, x, y, z), _exp_half(h * (g0 - b0), h * (g1 - b1), h * (g2 - b2)))
            a_d = st[33]
        pn, pe = st[29] + st[30] * dt, st[31] + st[32] * dt
        pd = st[26] + st[27] * dt + 0.5 * a_d * dt * dt
        vn, ve, vd = st[30], st[32], st[27] + a_d * dt
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sp = 2.0 * (w * y - z * x)
    sp = sp if sp < 1.0 else 1.0                 # max(-1, min(1, s)) with Python's NaN semantics
    sp = sp if sp > -1.0 else -1.0
    pitch = math.asin(sp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    yw = np.fmod(yaw + math.pi, _TWO_PI)         # (math.fmod; exact, as every fmod)
    if yw <= 0.0:
        yw += _TWO_PI
    yaw = yw - math.pi
    th = pitch if pitch < _PITCH_LIMIT else _PITCH_LIMIT
    th = th if th > -_PITCH_LIMIT else -_PITCH_LIMIT
    dr, dp, dy = _body_rates_to_euler_rates(roll, th, g0 - b0, g1 - b1, g2 - b2)
    return (roll, pitch, yaw, dr, dp, dy, pn, pe, pd, vn, ve, vd)


@jit
def estimate_ahead(st, dt_us, t_filter, max_us):
    """:func:`estimate` extrapolated by min(dt_us, max_us) [us] from the filter time t_filter [us], with the
    last gyro sample: mode 1 while the last IMU sample is within the gap of t_filter, else 2."""
    if dt_us > max_us:
        dt_us = max_us
    mode = 1 if st[46] != 0.0 and t_filter - st[45] < st[50] else 2
    return estimate(st, mode, dt_us * 1e-6, st[39], st[40], st[41])


@jit
def estimate_now(st):
    """:func:`estimate` at the filter time (mode 0), Euler rates from the last gyro sample."""
    return estimate(st, 0, 0.0, st[39], st[40], st[41])


@jit
def state_finite(st):
    """Whether q, b, the altitude and the north/east nominal states are all finite: ``math.isfinite`` of
    their sum, in this order (an inf or NaN anywhere makes it non-finite; so would an overflow of the sum)."""
    return math.isfinite(st[0] + st[1] + st[2] + st[3] + st[13] + st[14] + st[15] + st[26] + st[27] + st[28]
                         + st[29] + st[30] + st[31] + st[32])


def warm_up() -> None:
    """Compile (or load from numba's disk cache) every kernel with the argument types the estimator uses."""
    st = np.zeros(SIZE)
    st[0] = 1.0
    imu_step(st, 0.004, 0.01, 0.0, 0.0, 0.0, 0.0, -9.8, 9.8, True, True)
    coast(st, 0.001)
    inject(st, np.zeros(6), 0.1)
    rotate_ned(st, 0.0, 0.0, 0.1)
    att_transition(st, np.eye(6), np.zeros((6, 6)), 1e-6, 1e-8)
    yaw_update(np.eye(6), 0.01, 1e-3)
    state_finite(st)
    st[50], st[51] = 1e4, 4.0
    imu_sample(st, 5, 0, 0.01, 0.0, 0.0, 0.0, 0.0, -9.8)
    imu_hold(st, 0.001)
    estimate_ahead(st, 1000, 5, 100_000)
    estimate_now(st)
    from flightctl.estimation.kalman_kernels import all_finite     # (the covariances' check in converged)

    all_finite(np.eye(6))
    for mode in (0, 1, 2):
        estimate(st, mode, 0.001, 0.0, 0.0, 0.0)
