"""Compiled numerical kernels of the Kalman estimator (:mod:`flightctl.estimation.kalman`).

The estimator's state layout (15 states): attitude (phi, phi_dot, theta, theta_dot, psi, psi_dot)
[rad, rad/s] in 0-5, then per NED axis (position, velocity, unmodelled acceleration w) [m, m/s,
m/s^2] in 6-8 (north), 9-11 (east), 12-14 (down).

They are the arithmetic of one filter step: the prediction (filterpy's ``predict`` formula on the
ground; in flight the EKF prediction with the attitude -> thrust coupling, as filterpy's ``predict``
takes a single F for the state and the covariance), the innovation gate, and
the measurement update, which is filterpy's ``KalmanFilter.update`` formula (Joseph form, the same
operations in the same order; ``tests/unit/test_estimator.py`` checks it against filterpy's own
``update``). On 15 x 15 matrices numpy's cost is its per-call overhead, not the arithmetic (filterpy's
``update`` is a dozen numpy calls and a deepcopy: 23 us per tick, compiled 3), so they are compiled by
numba (:mod:`flightctl.jit`); without numba the same code runs as Python. Every function is pure:
arrays in, new arrays out.
"""

from __future__ import annotations

import math

import numpy as np

from flightctl.jit import jit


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


def warm_up() -> None:
    """Compile every kernel now (or load it from numba's on-disk cache: about 10 s the first time after an
    install, 0.3 s afterwards), so that no flight stalls at its first estimator step."""
    nx = 15
    f, p, q, x = np.eye(nx), np.eye(nx), np.zeros((nx, nx)), np.zeros(nx)
    coupled_predict(f, np.zeros((nx, 6)), q, x, p, np.zeros(6), -9.81, 0.005)
    linear_predict(f, f, np.zeros((nx, 6)), q, x, p, np.zeros(6))
    all_finite(p)
    covariance_converged(p, True)
    h = np.eye(3, nx)
    gate_update(h, np.eye(3), x, p, np.zeros(3), np.array([0]), np.array([3]))
    joseph_update(x, p, np.zeros(3), h, np.eye(3))
