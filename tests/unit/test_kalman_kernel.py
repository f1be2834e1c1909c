"""The Kalman estimator's compiled steps (flightctl.estimation.kalman_kernel) equal the plain functions they are
compiled from (flightctl.estimation.kalman_math) bit for bit, and the estimator ends in the same state with
them as with its plain steps, through the rare branches too (rejections, gate resets, lift-off, touchdown,
non-finite states).

What could differ is numba's arithmetic and libm calls (cos, sin, fmod), the typing of mixed int/float
expressions, and the handling of non-finite values. With NUMBA_DISABLE_JIT=1 the kernels run as Python: the
kernel-level comparisons are then trivially true, the estimator-level ones still compare the one-call path
with the plain steps.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.config import load_config
from flightctl.estimation import kalman, kalman_kernel as kk, kalman_math as km
from flightctl.estimation.kalman import KalmanEstimator
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample
from tests.unit.bits import bits

CFG = load_config()
G = CFG.vehicle.gravity_m_s2
M = CFG.vehicle.mass_kg
EST = KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, 0.0), 0.0, 0, on_ground=True)
CONSTS = EST._consts

small = st.floats(-3.0, 3.0)
vec = st.tuples(small, small, small)
angle = st.floats(-1.4, 1.4)
yaw = st.floats(-12.0, 12.0)
thrust = st.floats(0.0, 40.0)
u_applied = st.tuples(thrust, small, small, small)
#: a state: attitude (angle, rate) pairs, then per axis (position, velocity, w)
state = st.tuples(angle, small, angle, small, yaw, small, *([small] * 9))
shadow = st.tuples(st.tuples(small, small), st.tuples(small, small), st.tuples(small, small))


def _arr(x):
    return np.array(x, dtype=float)


def _spd(seed, n=15):
    a = np.random.default_rng(seed).normal(size=(n, n))
    return a @ a.T * 1e-3 + 1e-4 * np.eye(n)


def _plain(v):
    """A kernel result with its arrays as lists, for bits()."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return tuple(_plain(e) for e in v)
    return v


# ----------------------------------------------------------------------------- the compiled pure functions
@settings(max_examples=300, deadline=None)
@given(x=state, u=u_applied, omega_r=st.floats(-900.0, 900.0), landed=st.booleans())
def test_compiled_model_input_equals_the_plain_function(x, u, omega_r, landed):
    got = kk._model_input(_arr(x), u, omega_r, kk._model(CONSTS), landed, M, G)
    assert bits(got) == bits(km.model_input(list(x), u, omega_r, EST.model, landed, M, G))
    assert bits(km.model_input(list(x), u, omega_r, EST.model, landed, M, G)[:3]) == bits(
        EST.model.angular_accel((x[1], x[3], x[5]), u[1:], omega_r))


@settings(max_examples=300, deadline=None)
@given(x=state, eul=st.tuples(angle, angle, yaw), y=yaw)
def test_compiled_attitude_rows_and_yaw_wrap_equal_the_plain_functions(x, eul, y):
    assert bits(kk._attitude_rows(_arr(x), eul)) == bits(km.attitude_rows(list(x), eul))
    a, b = _arr(x), _arr(x)
    a[4] = b[4] = y
    kk._wrap_state_yaw(a)
    km.wrap_state_yaw(b)
    assert bits(a.tolist()) == bits(b.tolist())
    assert -math.pi < a[4] <= math.pi


@settings(max_examples=500, deadline=None)
@given(x=state, gyro=vec, f=st.tuples(small, small, st.floats(-20.0, 0.0)), t_us=st.integers(0, 10**9),
       dt_us=st.integers(1, 50_000), has_last=st.booleans(), landed=st.booleans(), a_up_lp=small,
       h_meas=st.floats(-1.0, 1.0), sh=shadow, sh_s=st.floats(0.0, 3.0), sh_dt2=st.floats(0.0, 0.1),
       u1=thrust, ground_d=st.floats(-0.5, 0.5), down=st.floats(-0.3, 0.5))
def test_compiled_imu_rows_equal_the_plain_function(x, gyro, f, t_us, dt_us, has_last, landed, a_up_lp, h_meas,
                                                     sh, sh_s, sh_dt2, u1, ground_d, down):
    x = x[:12] + (down,) + x[13:]           # near the ground: lift-off and touchdown both happen
    args = (gyro, f, t_us + dt_us, has_last, t_us, landed, a_up_lp, h_meas, sh, sh_s, sh_dt2, u1, M, G, ground_d)
    assert bits(kk._imu_rows(_arr(x), *args)) == bits(km.imu_rows(list(x), *args))


@pytest.mark.parametrize("mask", range(1, 32))
def test_compiled_stack_rows_equal_the_plain_function(mask):
    got = kk._stack_rows(mask, EST.drag, EST._r_by_group)
    want = km.stack_rows(mask, EST.drag, EST._r_by_group)
    for g, w in zip(got, want):
        assert g.dtype == w.dtype and g.flags.c_contiguous and np.array_equal(g, w)
    h, r, starts, ends = want
    rows = [k for bit in range(5) if mask >> bit & 1 for k in [bit] * (km.GROUP_FIRST[bit + 1] - km.GROUP_FIRST[bit])]
    assert h.shape == (len(rows), 15) and np.array_equal(np.diag(r), [EST._r_by_group[b] for b in rows])
    assert ends[-1] == len(rows) and np.array_equal(starts[1:], ends[:-1])


# ----------------------------------------------------------------------------- the kernels against their bodies
def _group(kinds, eul, pos, alt, gyro, f, t_us, has_last, landed, a_up_lp, h_meas, sh, pending):
    return (kinds, eul, pos[0], pos[1], alt, gyro, f, t_us + 5000, has_last, t_us, landed, a_up_lp, h_meas, sh,
            0.01, 1e-4, pending)


group_args = st.tuples(st.integers(1, 15), st.tuples(angle, angle, yaw), st.tuples(small, small),
                       st.floats(-0.5, 3.0), vec, st.tuples(small, small, st.floats(-20.0, 0.0)),
                       st.integers(0, 10**9), st.booleans(), st.booleans(), small, st.floats(-1.0, 1.0), shadow,
                       st.integers(0, 31))


@settings(max_examples=200, deadline=None)
@given(x=state, seed=st.integers(0, 2**31 - 1), u=u_applied, omega_r=st.floats(-900.0, 900.0),
       landed=st.booleans(), dt_us=st.integers(1, 30_000), group=group_args)
def test_kernels_equal_their_python_bodies(x, seed, u, omega_r, landed, dt_us, group):
    if not kk.JIT:
        pytest.skip("numba is not compiling (the kernels already run as Python)")
    x, p = _arr(x), _spd(seed)
    f, b, q = EST._matrices(dt_us, landed)
    args = (f, b, q, x, p, u, omega_r, CONSTS, landed, dt_us)
    assert bits(_plain(kk.predict(*args))) == bits(_plain(kk.predict.py_func(*args)))
    g = _group(*group)
    args = (x, p, u[0], CONSTS, *g)
    assert bits(_plain(kk.group_update(*args))) == bits(_plain(kk.group_update.py_func(*args)))
    args = (f, b, q, x, p, u, omega_r, CONSTS, dt_us, *g)
    assert bits(_plain(kk.step(*args))) == bits(_plain(kk.step.py_func(*args)))


# ----------------------------------------------------------------------------- the estimator, both ways
def _without_kernels(monkeypatch):
    """Make the estimator take its plain steps every time (the kernels report that they computed nothing)."""
    fake = type("NoKernels", (), {})()
    fake.constants, fake.warm_up = kk.constants, kk.warm_up
    fake.predict = lambda *a: (False, None, None, None, None)
    fake.group_update = fake.step = lambda *a: (False,)
    monkeypatch.setattr(kalman, "kalman_kernel", fake)


def _state(est):
    kf = est.kf
    arrays = [kf.x, kf.P, kf.x_prior, kf.P_prior, kf.x_post, kf.P_post]
    return (bits([a.tolist() for a in arrays]), est.t_us, est.late, est.duplicates, dict(est.rejected),
            dict(est.gate_resets), {k: v for k, v in est._consecutive.items() if v}, est._landed,
            bits((est._a_up_lp, est._h_meas, est._shadow, est._shadow_s, est._shadow_dt2)), est._imu_t_us,
            est.u_applied, est.omega_r)


def _flight(seed, outliers=True):
    """(t_us, samples, actuators) per 5 ms tick of a hop: on the pad, a thrust ramp to lift-off, a climb, a
    hover with a position outlier burst (rejections, then a gate reset), a descent and a touchdown; IMU and
    attitude at every tick, position and barometer every fourth (at the previous tick's time)."""
    rng = np.random.default_rng(seed)
    ticks = []
    h = v = 0.0
    for k in range(1, 1400):
        t = 5000 * k
        ts = k * 0.005
        if ts < 0.5:
            a_cmd = 0.0
        elif ts < 1.5:
            a_cmd = 1.5
        elif ts < 3.0:
            a_cmd = -1.5 * v
        else:
            a_cmd = -0.4 - 1.5 * (v + 0.6)
        on_ground = h <= 0.0 and a_cmd <= 0.0
        if on_ground:
            v = 0.0
        else:
            v += a_cmd * 0.005
            h = max(0.0, h + v * 0.005)
        u1 = M * (G + (1.0 if ts < 0.5 and ts > 0.2 else a_cmd))
        acc = (0.0, 0.0, -(G + (0.0 if on_ground else a_cmd)))
        eul = (float(rng.normal(0, 0.01)), float(rng.normal(0, 0.01)), 3.1 + 0.2 * ts)   # yaw crosses pi
        eul = (eul[0], eul[1], math.remainder(eul[2], 2 * math.pi))
        samples = [ImuSample(t, tuple((rng.normal(0, 0.02, 3) + (0.0, 0.0, 0.2)).tolist()),
                             tuple((np.array(acc) + rng.normal(0, 0.2, 3)).tolist())),
                   AttitudeSample(t, eul)]
        if k % 4 == 0:
            n_out = 5.0 if outliers and 2.0 < ts < 2.0 + 0.02 * 14 else 0.0
            samples += [PositionSample(t - 5000, n_out + float(rng.normal(0, 0.02)), float(rng.normal(0, 0.02))),
                        BaroSample(t - 5000, h + float(rng.normal(0, 0.05)))]
        ticks.append((t, samples, (u1, 0.0, 0.0, 0.0)))
    return ticks


def _fly(est, ticks):
    states = []
    for t, samples, u in ticks:
        est.process(samples)
        est.set_actuators(u, 0.0)
        est.predict_to(t)
        states.append(_state(est))
    return states


@pytest.mark.parametrize("seed", [1, 2])
def test_the_estimator_with_kernels_equals_its_plain_steps(seed, monkeypatch):
    ticks = _flight(seed)
    fast = _fly(KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, 0.0), 3.1, 0, on_ground=True), ticks)
    with monkeypatch.context() as m:
        _without_kernels(m)
        plain = _fly(KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, 0.0), 3.1, 0, on_ground=True), ticks)
    for k, (a, b) in enumerate(zip(fast, plain)):
        assert a == b, k
    landed = [s[7] for s in fast]
    final = fast[-1]
    # the flight went through what it is meant to exercise
    assert landed[0] and not all(landed) and landed[-1], "lift-off and touchdown"
    assert final[4].get("position", 0) >= 10 and final[5].get("position", 0) >= 1, "rejections and a gate reset"


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
@pytest.mark.parametrize("where", [0, 2, 4, 13])
@pytest.mark.parametrize("landed", [False, True])
def test_non_finite_states_take_the_plain_steps(bad, where, landed, monkeypatch):
    """A diverged state: the estimator raises where the plain steps raise (math.cos(inf), wrap_pi(inf)) and
    is left in the same state, or computes the same NaNs."""
    ticks = _flight(3, outliers=False)[:40]
    ests = []
    for plain in (False, True):
        with monkeypatch.context() as m:
            if plain:
                _without_kernels(m)
            est = KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, 0.0), 0.3, 0, on_ground=True)
            _fly(est, ticks[:20])
            est._landed = landed
            est.kf.x[where] = bad
            outcome = []
            for t, samples, u in ticks[20:]:
                try:
                    with np.errstate(invalid="ignore"):     # numpy's matmul on NaN (the kernels as Python)
                        est.process(samples)
                        est.predict_to(t + 2000)
                    outcome.append(None)
                except (ArithmeticError, ValueError) as exc:
                    outcome.append((type(exc), str(exc)))
                outcome.append(_state(est))
            ests.append(outcome)
    assert ests[0] == ests[1]


def test_copied_estimators_stay_independent():
    """deepcopy (used by callers to try a step) still copies everything the kernels read."""
    ticks = _flight(4, outliers=False)
    a = KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, 0.0), 0.0, 0, on_ground=True)
    _fly(a, ticks[:300])
    b = copy.deepcopy(a)
    assert _fly(a, ticks[300:]) == _fly(b, ticks[300:])
