"""The Kalman estimator's prediction and time-group update as one compiled call (docs/architecture.md,
"The replay's per-message path and the kf estimator's kernels").

:func:`predict` evaluates the model input and runs the prediction kernel; :func:`group_update` builds the
measurement vector of one timestamp's samples, steps the ground-contact model, stacks H and R and runs the
innovation gate and update (:func:`flightctl.estimation.kernels.gate_update`); :func:`step` is the two in one
call, the usual case of a control tick (predict to the samples' time, then fuse them). They are compiled by
numba from the pure functions of :mod:`flightctl.estimation.kalman_math` (:func:`flightctl.jit.jit_calling`),
so each formula stays written once; in CPython that glue around the BLAS kernels cost about 16 us per control
tick of a replay. numba compiles without fast-math and calls the same libm, so the values are CPython's bit
for bit (``tests/unit/test_kalman_kernel.py``), and the matrix kernels are the same compiled functions
either way.

Each is pure and says whether it computed the usual case (``ok``); where not, the estimator runs its plain
Python steps, which are the reference: an Euler angle that is not finite (CPython's ``math.cos(inf)`` raises
where compiled code returns NaN), a group rejected by the gate or due for a gate reset, a lift-off. A kernel
that raises (a singular S, an infinite yaw) is likewise redone by the plain steps, which raise at the same
point and leave the same state. numba's disk cache does not notice an edit to a function compiled into
another file's kernel: after editing ``frames.py``, ``smc.py`` or ``kalman_math.py``, touch ``kalman_math.py``
and this module (or delete the ``.nbi``/``.nbc`` files).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from flightctl.compiled import body_rates_to_euler_rates as _body_rates_to_euler_rates
from flightctl.compiled import rotation_body_to_ned as _rotation_body_to_ned
from flightctl.compiled import wrap_pi as _wrap_pi
from flightctl.estimation import kalman_math as km
from flightctl.estimation.kernels import coupled_predict, gate_update, linear_predict
from flightctl.jit import JIT, jit, jit_calling

# the fields of smc.DesignModel that its angular_accel reads, as a named tuple numba can type
_Model = namedtuple("_Model", "inertia_kg_m2 a1 a2 a3 a4 a5 a6 a7 a8")

_thrust_gravity_accel = jit(km.thrust_gravity_accel)
_model_input = jit_calling(km.model_input, angular_accel=jit(km.angular_accel),
                           rotation_body_to_ned=_rotation_body_to_ned, thrust_gravity_accel=_thrust_gravity_accel)
_attitude_rows = jit_calling(km.attitude_rows, wrap_pi=_wrap_pi)
_baro_rows = jit(km.baro_rows)
_imu_rows = jit_calling(km.imu_rows, body_rates_to_euler_rates=_body_rates_to_euler_rates,
                        rotation_body_to_ned=_rotation_body_to_ned, accel_ned=jit(km.accel_ned),
                        upward_thrust=jit(km.upward_thrust), shadow_step=jit(km.shadow_step),
                        landed_step=jit(km.landed_step), thrust_gravity_accel=_thrust_gravity_accel)
_stack_rows = jit(km.stack_rows)
_wrap_state_yaw = jit_calling(km.wrap_state_yaw, wrap_pi=_wrap_pi)

# constants(): index of each value
_M, _G, _J, _A1, _DRAG, _GATE2, _R, _GROUND_D = 0, 1, 2, 5, 13, 16, 17, 22
_SIZE = 23


def constants(model, m_kg: float, g_m_s2: float, drag, gate2: float, r_by_group, ground_d_m: float):
    """The estimator's constants as the kernels take them: one float64 array (numba takes it faster than
    tuples), or a tuple of floats when the kernels run as Python (no numpy scalars in the plain arithmetic).

    0: m [kg]; 1: g [m/s^2]; 2-4: J [kg m^2] and 5-12: a1..a8 of the DesignModel model; 13-15: the linear drag
    per NED axis [1/s]; 16: gate_sigma^2; 17-21: the measurement variance of each sensor group in
    ``kalman_math.GROUP_BITS`` order; 22: the ground's down coordinate [m]."""
    values = [m_kg, g_m_s2, *model.inertia_kg_m2, *(getattr(model, f"a{i}") for i in range(1, 9)), *drag, gate2,
              *r_by_group, ground_d_m]
    values = [float(v) for v in values]
    assert len(values) == _SIZE
    return np.array(values, dtype=np.float64) if JIT else tuple(values)


@jit
def _model(c):
    return _Model((c[_J], c[_J + 1], c[_J + 2]), c[_A1], c[_A1 + 1], c[_A1 + 2], c[_A1 + 3], c[_A1 + 4],
                  c[_A1 + 5], c[_A1 + 6], c[_A1 + 7])


@jit
def _attitude_finite(x):
    """The angles the trigonometry of a step reads are finite."""
    return math.isfinite(x[0]) and math.isfinite(x[2]) and math.isfinite(x[4])


@jit
def predict(f, b, q, x, p, u_applied, omega_r, consts, landed, dt_us):
    """One prediction of (x, P) over dt_us [us] with F, B, Q of that interval, the applied (U1 [N],
    U2..U4 [N m]) u_applied and Omega_r [rad/s] (``kalman_math.model_input``): in flight the EKF step
    (:func:`kernels.coupled_predict`), on the ground filterpy's predict (:func:`kernels.linear_predict`).

    Returns (ok, x', P', x_prior, P_prior): x' with its yaw wrapped, and the priors as filterpy's predict
    leaves them (in flight x' and P' themselves, on the ground copies taken before the wrap); ``ok`` False
    (and x, P as given) when, in flight, an Euler angle is not finite."""
    if not landed and not _attitude_finite(x):
        return False, x, p, x, p
    m, g = consts[_M], consts[_G]
    u = np.array(_model_input(x, u_applied, omega_r, _model(consts), landed, m, g))
    if landed:
        x1, p1 = linear_predict(f, f, b, q, x, p, u)
        x_prior, p_prior = x1.copy(), p1.copy()
    else:
        x1, p1 = coupled_predict(f, b, q, x, p, u, -u_applied[0] / m, dt_us * 1e-6)
        x_prior, p_prior = x1, p1
    _wrap_state_yaw(x1)
    return True, x1, p1, x_prior, p_prior


@jit
def group_update(x, p, u1_n, consts, kinds, euler, north_m, east_m, alt_m, gyro, accel, t_us, has_last, last_t_us,
                 landed, a_up_lp, h_meas_m, shadow, shadow_s, shadow_dt2, pending):
    """The stacked, gated update of one timestamp's samples, from the prior (x, P).

    kinds : which samples there are, bits 1 attitude (euler [rad]), 2 position (north_m, east_m [m]),
    4 barometer (alt_m [m]), 8 IMU at t_us [us] (gyro [rad/s], accel [m/s^2], FRD; the previous IMU sample at
    last_t_us, has_last False: none); the others' values are ignored. landed, a_up_lp, h_meas_m, shadow,
    shadow_s, shadow_dt2 : the ground-contact state before them (``kalman_math.imu_rows``); u1_n : the
    applied thrust [N]; consts : :func:`constants`; pending : the sensor groups (``kalman_math.GROUP_BITS``)
    due for a gate reset. The measurement rows are stacked in group order (angle, position, baro, rate,
    accel; the accelerometer only in flight) and gated and fused by :func:`kernels.gate_update`.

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
        z[0], z[1], z[2] = _attitude_rows(x, euler)
        n, mask = 3, 1
    if kinds & 2:
        z[n], z[n + 1] = north_m, east_m
        n, mask = n + 2, mask | 2
    if kinds & 4:
        z[n], h_meas_m = _baro_rows(alt_m, consts[_GROUND_D])
        n, mask = n + 1, mask | 4
    if kinds & 8:
        rates, acc, landed, liftoff, a_up_lp, shadow, shadow_s, shadow_dt2 = _imu_rows(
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
    h, r, starts, ends = _stack_rows(mask, drag, r_by_group)
    nis, x_post, p_post = gate_update(h, r, x, p, z[:n].copy(), starts, ends)
    gate2 = consts[_GATE2]
    for g in range(starts.shape[0]):
        if nis[g] > gate2 * (ends[g] - starts[g]):
            return fail
    _wrap_state_yaw(x_post)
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


def warm_up(consts) -> None:
    """Compile :func:`predict`, :func:`group_update` and :func:`step` (or load them from numba's disk cache) for the
    argument types the estimator passes, so that no flight stalls at its first step."""
    nx = km.NX
    f, p, x = np.eye(nx), np.eye(nx), np.zeros(nx)
    u = (1.0, 0.0, 0.0, 0.0)
    z3, sh = (0.0, 0.0, 0.0), ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    b, q = np.zeros((nx, 6)), np.zeros((nx, nx))
    for landed in (False, True):
        predict(f, b, q, x, p, u, 0.0, consts, landed, 5000)
        group = (15, z3, 0.0, 0.0, 0.0, z3, z3, 0, landed, 0, landed, 0.0, 0.0, sh, 0.0, 0.0, 0)
        group_update(x, p, 1.0, consts, *group)
        step(f, b, q, x, p, u, 0.0, consts, 5000, *group)
