"""The kf estimator's fused compiled calls (flightctl.estimation.kalman_kernels.predict, group_update, step) make
the decisions the estimator's step-by-step Python makes (the gate, a gate reset due, a lift-off, a non-finite
state) and leave it in the same state to rounding, through the rare branches too (rejections, gate resets,
lift-off, touchdown, non-finite states); and the compiled model input is the design model's.

Both ways call the same compiled functions, so what is compared is the decision logic, which the fused calls
restate: floats with a tolerance (1e-12 relative), counters, flags and exceptions exactly.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.config import load_config
from flightctl.estimation import kalman, kalman_kernels as kk
from flightctl.estimation.kalman import KalmanEstimator
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample

CFG = load_config()
G = CFG.vehicle.gravity_m_s2
M = CFG.vehicle.mass_kg
EST = KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, 0.0), 0.0, 0, on_ground=True)

small = st.floats(-3.0, 3.0)
thrust = st.floats(0.0, 40.0)
u_applied = st.tuples(thrust, small, small, small)
angle = st.floats(-1.4, 1.4)
yaw = st.floats(-12.0, 12.0)
#: a state: attitude (angle, rate) pairs, then per axis (position, velocity, w)
state = st.tuples(angle, small, angle, small, yaw, small, *([small] * 9))


@settings(max_examples=200, deadline=None)
@given(x=state, u=u_applied, omega_r=st.floats(-900.0, 900.0), landed=st.booleans())
def test_model_input_is_the_design_models_acceleration(x, u, omega_r, landed):
    got = kk.model_input_array(np.array(x), u, omega_r, EST._consts, landed).tolist()
    np.testing.assert_allclose(got[:3], EST.model.angular_accel((x[1], x[3], x[5]), u[1:], omega_r),
                               rtol=1e-12, atol=1e-12)
    if landed:
        assert got[3:] == [0.0, 0.0, 0.0]


def test_stacked_rows_follow_the_group_order():
    """H and R of every sensor combination: groups in bit order, unit rows (the accelerometer's: drag and 1),
    each group's variance on the diagonal, the row bounds contiguous."""
    for mask in range(1, 32):
        h, r, starts, ends = kk.stack_rows(mask, EST.drag, EST._r_by_group)
        rows = [b for b in range(5) if mask >> b & 1 for _ in range(kk.GROUP_FIRST[b + 1] - kk.GROUP_FIRST[b])]
        assert h.shape == (len(rows), 15) and np.array_equal(np.diag(r), [EST._r_by_group[b] for b in rows])
        assert ends[-1] == len(rows) and np.array_equal(starts[1:], ends[:-1]) and starts[0] == 0
        for row, b in enumerate(rows):
            want = 2 if b == kk.ACCEL_BIT else 1
            assert 1 <= np.count_nonzero(h[row]) <= want and h[row].max() == 1.0, (mask, row)


# ----------------------------------------------------------------------------- the estimator, both ways
def _without_kernels(monkeypatch):
    """Make the estimator take its plain steps every time (the kernels report that they computed nothing)."""
    monkeypatch.setattr(kk, "predict", lambda *a: (False, None, None, None, None))
    monkeypatch.setattr(kk, "group_update", lambda *a: (False,))
    monkeypatch.setattr(kk, "step", lambda *a: (False,))


def _state(est):
    """(floats, everything else) of the estimator's state."""
    kf = est.kf
    arrays = [kf.x, kf.P, kf.x_prior, kf.P_prior, kf.x_post, kf.P_post]
    sh = est._shadow
    floats = np.concatenate([a.ravel() for a in arrays] + [np.array(
        [est._a_up_lp, est._h_meas, *sh[0], *sh[1], *sh[2], est._shadow_s, est._shadow_dt2])])
    return (floats, (est.t_us, est.late, est.duplicates, dict(est.rejected), dict(est.gate_resets),
                     {k: v for k, v in est._consecutive.items() if v}, est._landed, est._imu_t_us, est.u_applied,
                     est.omega_r))


def _same(a, b, where) -> None:
    """Two _state()s equal: the floats to 1e-12 relative (NaN where NaN), the rest exactly."""
    if not (isinstance(a, tuple) and isinstance(a[0], np.ndarray)):
        assert a == b, where          # None (a step that went through) or (exception type, message)
        return
    np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-12, equal_nan=True, err_msg=str(where))
    assert a[1] == b[1], where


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
        _same(a, b, k)
    landed = [s[1][6] for s in fast]
    final = fast[-1]
    # the flight went through what it is meant to exercise
    assert landed[0] and not all(landed) and landed[-1], "lift-off and touchdown"
    assert final[1][3].get("position", 0) >= 10 and final[1][4].get("position", 0) >= 1, "rejections and a gate reset"


@pytest.mark.parametrize("bad", [math.inf, math.nan])
@pytest.mark.parametrize("where", [0, 4, 13])
@pytest.mark.parametrize("landed", [False, True])
def test_non_finite_states_take_the_plain_steps(bad, where, landed, monkeypatch):
    """A diverged state: the estimator raises where CPython's math raises (math.cos(inf), wrap_pi(inf)) and is
    left in the same state either way, or computes NaNs either way (which the end of process() turns into a
    restart)."""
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
    assert len(ests[0]) == len(ests[1])
    raised = [o for o in ests[0] if isinstance(o, tuple) and o[0] is ValueError]
    if math.isinf(bad) and where in (0, 4) and not landed:
        assert raised, "an infinite angle raises as CPython's math does"
    for k, (a, b) in enumerate(zip(*ests)):
        _same(a, b, k)


def test_copied_estimators_stay_independent():
    """deepcopy (used by callers to try a step) still copies everything the kernels read."""
    ticks = _flight(4, outliers=False)
    a = KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, 0.0), 0.0, 0, on_ground=True)
    _fly(a, ticks[:300])
    b = copy.deepcopy(a)
    for k, (sa, sb) in enumerate(zip(_fly(a, ticks[300:]), _fly(b, ticks[300:]))):
        assert np.array_equal(sa[0], sb[0]) and sa[1] == sb[1], k
