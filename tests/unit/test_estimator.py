"""Properties of flightctl.estimation.kalman.KalmanEstimator (docs/model.md §8, §13).

Covariance health under arbitrary multi-rate sample streams, no-op inputs, timestamp ordering,
late samples, innovation gating, yaw wrapping, and the consistency (NEES) of the filters on seeded
closed-loop flights of the bundled simulator.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightctl.config import load_config
from flightctl.core import FlightCore
from flightctl.estimation import kalman_kernels as kernels
from flightctl.estimation.kalman import KalmanEstimator
from flightctl.frames import wrap_pi
from flightctl.simulate import Scenario, simulate
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample

CFG = load_config()
G = CFG.vehicle.gravity_m_s2

# The sample-set strategies are large by design (a batch of every sensor kind); newer hypothesis
# versions flag that as a health-check failure (large_base_example), which says nothing about the code.
_SUPPRESS = [HealthCheck.too_slow, HealthCheck.data_too_large]
if hasattr(HealthCheck, "large_base_example"):
    _SUPPRESS.append(HealthCheck.large_base_example)
SET = settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=_SUPPRESS)


def _est(start=(0.0, 0.0, -1.0), yaw0=0.0, t0_us=0):
    return KalmanEstimator(CFG.estimator, CFG.vehicle, start, yaw0, t0_us)


def _snapshot(est):
    return (est.att.x.copy(), est.att.P.copy(), est.trn.x.copy(), est.trn.P.copy(), est.t_us, est.late,
            dict(est.rejected))


def _assert_same(a, b):
    for u, v in zip(a, b):
        if isinstance(u, np.ndarray):
            assert np.array_equal(u, v)
        else:
            assert u == v


def _assert_cov_ok(p, what):
    assert np.all(np.isfinite(p)), what
    scale = np.abs(p).max()
    assert np.abs(p - p.T).max() <= 1e-9 * scale, (what, np.abs(p - p.T).max(), scale)
    assert np.linalg.eigvalsh(0.5 * (p + p.T)).min() > -1e-12, (what, np.linalg.eigvalsh(p))


# --------------------------------------------------------------------------- strategies
_f = lambda lo, hi: st.floats(min_value=lo, max_value=hi, allow_nan=False)  # noqa: E731


def _sample(kind, t_us, draw_vals):
    if kind == "imu":
        return ImuSample(t_us, draw_vals[0:3], draw_vals[3:6])
    if kind == "att":
        return AttitudeSample(t_us, draw_vals[0:3])
    if kind == "pos":
        return PositionSample(t_us, draw_vals[0], draw_vals[1])
    return BaroSample(t_us, draw_vals[0])


@st.composite
def sample_of(draw, t_us):
    kind = draw(st.sampled_from(["imu", "att", "pos", "baro"]))
    if kind == "imu":
        vals = (draw(_f(-2, 2)), draw(_f(-2, 2)), draw(_f(-2, 2)),
                draw(_f(-5, 5)), draw(_f(-5, 5)), draw(_f(-20, 0)))
    elif kind == "att":
        vals = (draw(_f(-0.6, 0.6)), draw(_f(-0.6, 0.6)), wrap_pi(draw(_f(-math.pi, math.pi))))
    elif kind == "pos":
        vals = (draw(_f(-3, 3)), draw(_f(-3, 3)))
    else:
        vals = (draw(_f(-0.5, 3)),)
    return _sample(kind, t_us, vals)


@st.composite
def operations(draw):
    """A random sequence of process / predict_to / set_actuators calls with increasing base time."""
    ops = []
    t = 0
    for _ in range(draw(st.integers(1, 25))):
        t += draw(st.integers(0, 30000))
        what = draw(st.sampled_from(["process", "process", "process", "predict", "actuators"]))
        if what == "process":
            n = draw(st.integers(0, 6))
            samples = [draw(sample_of(max(0, t + draw(st.integers(-20000, 5000))))) for _ in range(n)]
            ops.append(("process", samples))
        elif what == "predict":
            ops.append(("predict", t))
        else:
            ops.append(("actuators", (draw(_f(0.66, 29.43)), draw(_f(-4, 4)), draw(_f(-4, 4)),
                                      draw(_f(-0.8, 0.8))), draw(_f(-50, 50))))
    return ops


def _apply(est, op):
    if op[0] == "process":
        est.process(op[1])
    elif op[0] == "predict":
        est.predict_to(op[1])
    else:
        est.set_actuators(op[1], op[2])


# --------------------------------------------------------------------------- covariance health
@SET
@given(ops=operations(), start_d=st.sampled_from([0.0, -1.0]), yaw0=_f(-math.pi, math.pi))
def test_covariances_stay_symmetric_psd(ops, start_d, yaw0):
    est = _est((0.0, 0.0, start_d), yaw0)
    for op in ops:
        _apply(est, op)
        _assert_cov_ok(est.att.P, ("att", op[0]))
        _assert_cov_ok(est.trn.P, ("trn", op[0]))
        assert np.all(np.isfinite(est.att.x)) and np.all(np.isfinite(est.trn.x))
        assert -math.pi < est.att.x[4] <= math.pi


# --------------------------------------------------------------------------- no-ops
def _hover_samples(t_us, rng, yaw=0.0, n=0.0, e=0.0, h=1.0, with_slow=True):
    out = [ImuSample(t_us, tuple(rng.normal(0, 0.02, 3)), tuple(np.array([0, 0, -G]) + rng.normal(0, 0.2, 3))),
           AttitudeSample(t_us, (float(rng.normal(0, 0.01)), float(rng.normal(0, 0.01)),
                                 wrap_pi(yaw + float(rng.normal(0, 0.01)))))]
    if with_slow:
        out += [PositionSample(t_us, n + float(rng.normal(0, 0.02)), e + float(rng.normal(0, 0.02))),
                BaroSample(t_us, h + float(rng.normal(0, 0.05)))]
    return out


def _warm(est, rng, until_us=500_000, **kw):
    for t in range(est.t_us + 5000, until_us + 1, 5000):
        est.process(_hover_samples(t, rng, with_slow=(t % 20000 == 0), **kw))


@SET
@given(ops=operations(), back=st.integers(0, 10**6))
def test_empty_process_and_past_predict_are_noops(ops, back):
    est = _est()
    _warm(est, np.random.default_rng(0), 100_000)
    for op in ops:
        _apply(est, op)
        before = _snapshot(est)
        est.process([])
        _assert_same(before, _snapshot(est))
        est.predict_to(est.t_us - back)
        _assert_same(before, _snapshot(est))
    # the comparison is sensitive: a real prediction does change P
    before = _snapshot(est)
    est.predict_to(est.t_us + 5000)
    assert not np.array_equal(before[1], est.att.P)
    assert not np.array_equal(before[3], est.trn.P)


# --------------------------------------------------------------------------- ordering
@st.composite
def sample_sets(draw):
    """Samples with distinct (timestamp, kind), within 0.2 s after the filter time."""
    keys = draw(st.sets(st.tuples(st.integers(1, 40).map(lambda k: 5000 * k),
                                  st.sampled_from(["imu", "att", "pos", "baro"])), min_size=1, max_size=30))
    samples = []
    for t, kind in sorted(keys):
        s = draw(sample_of(t))
        while _kind(s) != kind:      # redraw values of the wanted kind
            s = draw(sample_of(t))
        samples.append(s)
    return samples


def _kind(s):
    return {ImuSample: "imu", AttitudeSample: "att", PositionSample: "pos", BaroSample: "baro"}[type(s)]


@SET
@given(data=st.data(), samples=sample_sets(), start_d=st.sampled_from([0.0, -1.0]))
def test_shuffled_batch_equals_sorted_batch(data, samples, start_d):
    shuffled = data.draw(st.permutations(samples))
    a, b = _est((0.0, 0.0, start_d)), _est((0.0, 0.0, start_d))
    a.process(sorted(samples, key=lambda s: s.t_us))
    b.process(list(shuffled))
    _assert_same(_snapshot(a), _snapshot(b))
    assert a.t_us == max(s.t_us for s in samples)
    assert a.late == 0


@st.composite
def batches_with_repeats(draw):
    """A batch in any order with repeated (timestamp, kind) pairs (other values) and late samples, and the
    filter time (the estimator is warmed up to 100 ms first)."""
    samples = []
    for _ in range(draw(st.integers(1, 24))):
        samples.append(draw(sample_of(5000 * draw(st.integers(14, 40)))))    # 70..200 ms: some late
        if draw(st.booleans()) and samples:                                    # a repeat of one drawn before
            like = draw(st.sampled_from(samples))
            s = draw(sample_of(like.t_us))
            while type(s) is not type(like):
                s = draw(sample_of(like.t_us))
            samples.append(s)
    return draw(st.permutations(samples))


@SET
@given(batch=batches_with_repeats())
def test_a_batch_with_repeats_and_late_samples_is_each_time_alone_in_order(batch):
    """process() of one batch equals, bit for bit, one call per timestamp in time order with the first
    sample of each kind at that time (in the batch's order); the other samples of that kind and time
    are counted in ``duplicates``, and every sample (repeats too) older than the filter time in ``late``."""
    rng = np.random.default_rng(4)
    a = _est()
    _warm(a, rng, 100_000)
    b = copy.deepcopy(a)
    a.process(list(batch))
    first, repeats, late = {}, 0, 0
    for s in batch:
        if s.t_us < b.t_us:
            late += 1
        elif (s.t_us, type(s)) in first:
            repeats += 1
        else:
            first[(s.t_us, type(s))] = s
    for t in sorted({t for t, _ in first}):
        b.process([s for (ts, _), s in first.items() if ts == t])
    _assert_same(_snapshot(a)[:5], _snapshot(b)[:5])
    assert dict(a.rejected) == dict(b.rejected) and dict(a.gate_resets) == dict(b.gate_resets)
    assert a.late == b.late + late and a.duplicates == b.duplicates + repeats == repeats
    assert a.landed() == b.landed()


def test_late_samples_are_counted_and_ignored():
    rng = np.random.default_rng(1)
    est = _est()
    _warm(est, rng, 200_000)
    before = _snapshot(est)
    # plausible values (inside the gates), so that applying them would visibly move the estimate
    late = [PositionSample(150_000, 0.03, -0.03), BaroSample(100_000, 1.08),
            AttitudeSample(199_999, (0.02, -0.02, 0.02)),
            ImuSample(195_000, (0.03, -0.03, 0.03), (0.2, -0.2, -G + 0.3))]
    est.process(late)
    assert est.late == 4
    _assert_same(before[:5], _snapshot(est)[:5])
    assert dict(est.rejected) == before[6]
    # mixed batch: the late ones are dropped, the current ones applied exactly as if alone
    twin = copy.deepcopy(est)
    fresh = _hover_samples(205_000, rng)
    est.process(late[:2] + fresh)
    twin.process(fresh)
    assert est.late == 6 and twin.late == 4
    _assert_same(_snapshot(est)[:5], _snapshot(twin)[:5])
    # a sample exactly at the filter time is not late
    est.process([BaroSample(205_000, 1.0)])
    assert est.late == 6


# --------------------------------------------------------------------------- gating
def test_gating_rejects_outlier_and_accepts_normal_samples():
    rng = np.random.default_rng(2)
    est = _est()
    _warm(est, rng, 500_000)
    assert sum(est.rejected.values()) == 0           # 0.5 s of nominal samples: none rejected
    t = est.t_us + 5000
    twin = copy.deepcopy(est)
    est.process([PositionSample(t, 10.0, 0.0)])
    twin.predict_to(t)
    assert est.rejected["position"] == 1
    np.testing.assert_allclose(est.trn.x, twin.trn.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.trn.P, twin.trn.P, rtol=0, atol=1e-15)
    # an outlier in one sensor group does not block another group of the same update
    t += 5000
    twin, idle = copy.deepcopy(est), copy.deepcopy(est)
    est.process([PositionSample(t, 0.0, -10.0), BaroSample(t, 1.1)])
    twin.process([BaroSample(t, 1.1)])
    idle.predict_to(t)
    assert est.rejected["position"] == 2 and "baro" not in est.rejected
    np.testing.assert_allclose(est.trn.x, twin.trn.x, rtol=0, atol=1e-12)
    assert est.trn.x[6] < idle.trn.x[6] - 1e-4          # the baro (h = 1.1 m) pulled d up
    # a normal (3 cm off) fix is accepted and pulls the estimate towards it
    t += 5000
    twin = copy.deepcopy(est)
    est.process([PositionSample(t, 0.03, -0.03)])
    twin.predict_to(t)
    assert est.rejected["position"] == 2
    assert est.trn.x[0] > twin.trn.x[0] + 1e-6
    assert est.trn.x[3] < twin.trn.x[3] - 1e-6


def test_a_gate_reset_reopens_the_filter_so_it_follows_a_step_it_kept_rejecting():
    """A filter sure of a wrong attitude (the AHRS steps to 15 deg pitch, as when a tilted vehicle is
    set level by the ground at touchdown) rejects the angles, then after the gate reset must follow
    them: within 0.25 s the pitch estimate is within 1 deg of the measurement and the rejections stop."""
    rng = np.random.default_rng(3)
    est = _est()
    _warm(est, rng, 500_000)
    step = math.radians(15.0)
    pitch = []
    for t in range(est.t_us + 5000, est.t_us + 250_001, 5000):
        gyro = tuple(rng.normal(0, 0.02, 3))
        accel = tuple(np.array([0, 0, -G]) + rng.normal(0, 0.2, 3))
        est.process([ImuSample(t, gyro, accel), AttitudeSample(t, (float(rng.normal(0, 0.01)),
                                                                  step + float(rng.normal(0, 0.01)), 0.0))])
        pitch.append(est.att.x[2])
    assert est.gate_resets["angle"] >= 1
    assert abs(pitch[-1] - step) < math.radians(1.0)
    rejected = est.rejected["angle"]
    tilted = [AttitudeSample(est.t_us + 5000 * k, (0.0, step, 0.0)) for k in range(1, 21)]
    for s_ in tilted:
        est.process([s_])
    assert est.rejected["angle"] == rejected          # converged: nothing rejected any more


# --------------------------------------------------------------------------- yaw wrapping
@settings(SET, max_examples=25)
@given(yaw0=_f(math.pi - 0.3, math.pi), delta=_f(-0.3, 0.3), near_minus_pi=st.booleans())
def test_yaw_estimate_moves_the_short_way_across_pi(yaw0, delta, near_minus_pi):
    if near_minus_pi:
        yaw0, delta = wrap_pi(-yaw0 + 1e-9), -delta
    meas = wrap_pi(yaw0 + delta)
    est = _est((0.0, 0.0, 0.0), yaw0)
    rng = np.random.default_rng(4)
    lo, hi = min(0.0, delta), max(0.0, delta)
    tol = 0.3 * abs(delta) + 5e-3          # overshoot of the rate state, plus gyro noise
    for k in range(1, 101):
        t = 5000 * k
        est.process([ImuSample(t, tuple(rng.normal(0, 0.02, 3)), (0.0, 0.0, -G)),
                     AttitudeSample(t, (0.0, 0.0, meas))])
        y = est.att.x[4]
        assert -math.pi < y <= math.pi
        progress = wrap_pi(y - yaw0)
        assert lo - tol <= progress <= hi + tol, (k, y, yaw0, meas)
    assert abs(wrap_pi(est.att.x[4] - meas)) < 0.02 * abs(delta) + 5e-3
    assert abs(est.att.x[5]) < 0.05


# --------------------------------------------------------------------------- NEES
NEES_SEEDS = (1, 2, 3)
NEES_DURATION_S = 8.0
NEES_NAMES = ("roll", "pitch", "yaw", "north", "east")


def _nees_run(seed):
    """Fly kf/sat with the bundled simulator, logging the estimator's x and P at every tick.

    The simulator logs the truth of the same tick (the estimator was just predicted to it)."""
    log = []
    orig = FlightCore.step

    def step(self, t_us):
        tick = orig(self, t_us)
        e = self.estimator
        log.append((e.att.x.copy(), np.diag(e.att.P).copy(), e.trn.x.copy(), np.diag(e.trn.P).copy()))
        return tick

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(FlightCore, "step", step)
        rec = simulate(CFG, "kf", "sat", Scenario(seed=seed, duration_s=NEES_DURATION_S))
    assert not rec.crashed and len(log) == len(rec.t_s)
    ax = np.array([r[0] for r in log])
    ap = np.array([r[1] for r in log])
    tx = np.array([r[2] for r in log])
    tp = np.array([r[3] for r in log])
    err = np.column_stack([rec.euler_rad[:, 0] - ax[:, 0], rec.euler_rad[:, 1] - ax[:, 2],
                           [wrap_pi(a - b) for a, b in zip(rec.euler_rad[:, 2], ax[:, 4])],
                           rec.pos_ned_m[:, 0] - tx[:, 0], rec.pos_ned_m[:, 1] - tx[:, 3]])
    var = np.column_stack([ap[:, 0], ap[:, 2], ap[:, 4], tp[:, 0], tp[:, 3]])
    assert np.all(var > 0)
    return rec.t_s, err ** 2 / var


@pytest.fixture(scope="module")
def nees_runs():
    return {seed: _nees_run(seed) for seed in NEES_SEEDS}


def test_nees_mean_per_dof(nees_runs):
    for seed, (_, nees) in nees_runs.items():
        mean = nees.mean(axis=0)
        assert np.all(mean < 3.0), (seed, dict(zip(NEES_NAMES, mean.round(3))))
        # and not absurdly pessimistic either (P far too large would hide a broken filter)
        assert np.all(mean > 0.05), (seed, dict(zip(NEES_NAMES, mean.round(3))))


def test_nees_tail_and_no_sustained_divergence(nees_runs):
    pooled = np.vstack([nees for _, nees in nees_runs.values()])
    p99 = np.percentile(pooled, 99, axis=0)
    assert np.all(p99 < 15.0), dict(zip(NEES_NAMES, p99.round(2)))
    for seed, (t, nees) in nees_runs.items():
        p99 = np.percentile(nees, 99, axis=0)
        assert np.all(p99 < 20.0), (seed, dict(zip(NEES_NAMES, p99.round(2))))
        # a filter whose P collapses shows up as a growing NEES: bound every 2 s window's mean
        n = int(round(2.0 / (t[1] - t[0])))
        c = np.vstack([np.zeros(nees.shape[1]), np.cumsum(nees, axis=0)])
        window_means = (c[n:] - c[:-n]) / n
        worst = window_means.max(axis=0)
        assert np.all(worst < 8.0), (seed, dict(zip(NEES_NAMES, worst.round(2))))


@pytest.mark.parametrize("dt_us", [1, 997, 4032, 5000, 100_000])
@pytest.mark.parametrize("landed", [False, True])
def test_closed_form_transition_equals_van_loan(dt_us, landed):
    """F and B in closed form (used for every interval, however irregular) equal the numerical
    discretisation; Q is cached per 10 us of interval, within 15 us / dt (relative) of the exact one."""
    from flightctl.config import load_config
    from flightctl.estimation.kalman import KalmanEstimator

    cfg = load_config(None)
    k = KalmanEstimator(cfg.estimator, cfg.vehicle)
    f, b = k._transition(dt_us, landed)
    f_ref, b_ref, q_ref = k._van_loan(dt_us, landed)
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b, b_ref, rtol=0, atol=1e-12)
    q = k._matrices(dt_us, landed)[2]
    if dt_us >= 997:
        big = np.abs(q_ref) > 1e-6 * np.abs(q_ref).max()
        assert np.all(np.abs(q - q_ref)[big] <= 15.0 / dt_us * np.abs(q_ref)[big] + 1e-18)
        if dt_us % 1000 == 0:
            np.testing.assert_array_equal(q, q_ref)


@SET
@given(st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_group_nis_equals_the_linear_solve(n, seed):
    """The gate's closed-form NIS of a group equals y_g^T S_g^-1 y_g solved by numpy, inside a bigger S."""
    from flightctl.estimation.kalman_kernels import block_nis

    rng = np.random.default_rng(seed)
    a_mat = rng.normal(size=(6, 6))
    s = a_mat @ a_mat.T + 0.1 * np.eye(6)            # symmetric positive definite
    y = rng.normal(size=6)
    a = int(rng.integers(0, 6 - n + 1))
    want = float(y[a:a + n] @ np.linalg.solve(s[a:a + n, a:a + n], y[a:a + n]))
    assert block_nis(y, s, a, a + n) == pytest.approx(want, rel=1e-9)


def test_tilt_coupling_is_the_jacobian_of_the_thrust_acceleration():
    """The EKF coupling block is dt times d(thrust + gravity acceleration)/d(roll, pitch, yaw) in the
    velocity rows (checked against central differences), and 0.5 dt^2 times it in the position rows."""
    est = _est()
    est._landed = False
    est.set_actuators((16.0, 0.0, 0.0, 0.0), 0.0)
    est.kf.x[[0, 2, 4]] = (0.1, -0.2, 0.7)
    dt = 0.005
    x = est.kf.x
    jac = kernels.tilt_jacobian(x[0], x[2], x[4], -est.u_applied[0] / est.m)
    d = kernels.add_tilt_coupling(np.zeros((15, 15)), jac, dt)
    eps = 1e-6
    for j, col in enumerate((0, 2, 4)):
        plus, minus = copy.deepcopy(est), copy.deepcopy(est)
        plus.kf.x[col] += eps
        minus.kf.x[col] -= eps
        fd = (np.array(plus._thrust_gravity_accel()) - np.array(minus._thrust_gravity_accel())) / (2 * eps)
        for i, p in enumerate((6, 9, 12)):
            assert d[p + 1, col] == pytest.approx(dt * fd[i], abs=1e-7), (i, j)
            assert d[p, col] == pytest.approx(0.5 * dt * dt * fd[i], abs=1e-9), (i, j)
            assert d[p + 1, col + 1] == pytest.approx(0.5 * dt * dt * fd[i], abs=1e-9), (i, j)


# --------------------------------------------------------------------------- time-stamped inputs
def _flying(t0_us=0):
    est = _est(t0_us=t0_us)
    est._landed = False
    est.kf.x[[0, 2, 4]] = (0.05, -0.03, 0.4)
    est.kf.x[[1, 3, 5]] = (0.2, -0.1, 0.05)
    return est


U_A, U_B = (16.0, 0.05, -0.02, 0.01), (12.0, -0.04, 0.03, 0.0)


def test_input_stamped_at_the_filter_time_applies_at_once():
    """set_actuators at (or before) the filter time, or without a time, is the plain latest input."""
    a, b, c = _flying(1000), _flying(1000), _flying(1000)
    a.set_actuators(U_A, 10.0)
    b.set_actuators(U_A, 10.0, 1000)
    c.set_actuators(U_A, 10.0, 500)
    for e in (a, b, c):
        assert e.u_applied == U_A and e.omega_r == 10.0 and not e._inputs
        e.predict_to(6000)
    assert np.array_equal(a.kf.x, b.kf.x) and np.array_equal(a.kf.P, c.kf.P)


def test_queued_input_switches_at_its_time_stamp():
    """An input stamped ahead of the filter time is used from its stamp on: predicting across it equals
    predicting to the stamp, switching the input there, and predicting on; estimate_at extrapolates the
    same way without changing the filter."""
    queued, manual = _flying(), _flying()
    queued.set_actuators(U_A, 0.0)
    manual.set_actuators(U_A, 0.0)
    queued.set_actuators(U_B, 0.0, 3000)
    assert queued.u_applied == U_A                      # not yet in force
    before = queued.kf.x.copy()
    est = queued.estimate_at(8000)
    assert np.array_equal(queued.kf.x, before) and queued.t_us == 0
    queued.predict_to(8000)
    manual.predict_to(3000)
    manual.set_actuators(U_B, 0.0)
    manual.predict_to(8000)
    np.testing.assert_allclose(queued.kf.x, manual.kf.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(queued.kf.P, manual.kf.P, rtol=0, atol=1e-15)
    assert queued.u_applied == U_B and not queued._inputs
    np.testing.assert_allclose(est.pos_ned_m, queued.kf.x[[6, 9, 12]], atol=1e-12)
    np.testing.assert_allclose(est.vel_ned_m_s, queued.kf.x[[7, 10, 13]], atol=1e-12)
    np.testing.assert_allclose(est.euler_rad, queued.kf.x[[0, 2, 4]], atol=1e-12)


def test_a_newer_stamp_supersedes_later_queued_inputs_and_the_queue_is_bounded():
    from flightctl.estimation.kalman import _MAX_PENDING_INPUTS

    est = _flying()
    est.set_actuators(U_A, 0.0, 5000)
    est.set_actuators(U_B, 0.0, 4000)                 # an older stamp after a newer one: it wins from 4000 on
    assert [t for t, *_ in est._inputs] == [4000]
    for k in range(_MAX_PENDING_INPUTS + 10):
        est.set_actuators(U_A if k % 2 else U_B, 0.0, 10_000 + 5000 * k)
    assert len(est._inputs) == _MAX_PENDING_INPUTS


@SET
@given(st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_update_kernels_equal_filterpys_update(m, seed):
    """The compiled update (kernels.joseph_update, and the gate_update used in flight) gives filterpy's
    KalmanFilter.update to rounding, on random priors and measurements; gate_update's NIS are the
    groups' y^T S^-1 y."""
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(seed)
    nx = 15
    a_mat = rng.normal(size=(nx, nx))
    p = a_mat @ a_mat.T + 0.01 * np.eye(nx)
    x = rng.normal(size=nx)
    h = rng.normal(size=(m, nx))
    r = np.diag(rng.uniform(0.01, 1.0, size=m))
    z = rng.normal(size=m)
    kf = KalmanFilter(dim_x=nx, dim_z=m)
    kf.x, kf.P = x.copy(), p.copy()
    kf.update(z, R=r, H=h)
    for got_x, got_p in (kernels.joseph_update(x, p, z, h, r),
                         kernels.gate_update(h, r, x, p, z, np.array([0]), np.array([m]))[1:]):
        np.testing.assert_allclose(got_x, kf.x, rtol=1e-9, atol=1e-9 * np.abs(kf.x).max())
        np.testing.assert_allclose(got_p, kf.P, rtol=1e-9, atol=1e-9 * np.abs(kf.P).max())
    starts = np.arange(m)
    nis = kernels.gate_update(h, r, x, p, z, starts, starts + 1)[0]
    s = h @ p @ h.T + r
    y = z - h @ x
    np.testing.assert_allclose(nis, y * y / np.diag(s), rtol=1e-9)


@SET
@given(st.integers(0, 2**31 - 1))
def test_predict_kernel_equals_filterpys_predict(seed):
    """The compiled prediction (kernels.linear_predict, which the estimator uses on the ground in place of
    filterpy's KalmanFilter.predict) gives filterpy's predict on random F, B, Q, x, P and u; and an
    estimator step on the ground leaves the filter, priors included, where filterpy's predict leaves it."""
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(seed)
    nx = 15
    f, b, q = rng.normal(size=(nx, nx)), rng.normal(size=(nx, 6)), rng.normal(size=(nx, nx))
    a_mat = rng.normal(size=(nx, nx))
    p, x, u = a_mat @ a_mat.T, rng.normal(size=nx), rng.normal(size=6)
    kf = KalmanFilter(dim_x=nx, dim_z=1, dim_u=6)
    kf.x, kf.P = x.copy(), p.copy()
    kf.predict(u=u, B=b, F=f, Q=q)
    got_x, got_p = kernels.linear_predict(f, f, b, q, x, p, u)
    np.testing.assert_allclose(got_x, kf.x, rtol=1e-12, atol=1e-12 * np.abs(kf.x).max())
    np.testing.assert_allclose(got_p, kf.P, rtol=1e-12, atol=1e-12 * np.abs(kf.P).max())
    est = KalmanEstimator(CFG.estimator, CFG.vehicle, (0.0, 0.0, 0.0), 0.3, 0, on_ground=True)
    est.kf.x = est.kf.x + 0.01 * rng.normal(size=nx)
    est.set_actuators((0.5 * CFG.vehicle.mass_kg * G, 0.01, -0.02, 0.003), 10.0)
    ref = copy.deepcopy(est)
    est.predict_to(7000)
    fm, bm, qm = ref._matrices(7000, True)
    ref.kf.predict(u=ref._model_input(ref.kf.x.tolist()), B=bm, F=fm, Q=qm)
    assert est.landed()
    for got, want in ((est.kf.x, ref.kf.x), (est.kf.P, ref.kf.P), (est.kf.x_prior, ref.kf.x_prior),
                      (est.kf.P_prior, ref.kf.P_prior)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


@SET
@given(st.lists(st.tuples(st.sampled_from([0, 96, 144, 192, 16, 224, 5]),      # flat: P[0,0], P[6,6], ...
                          st.sampled_from([math.nan, math.inf, 0.0, 0.0024, 0.0025000000000000005, 0.0026,
                                           0.99, 1.0, 2.0])), max_size=5), st.booleans())
def test_converged_kernel_is_the_covariance_test(entries, in_flight):
    """kernels.covariance_converged (KalmanEstimator.converged) is the test written out in numpy: all of P
    finite, then the position variances below 1 m^2 in flight, or the north position's and the roll's below
    (5 cm)^2 and (0.05 rad)^2 before take-off, the limits themselves excluded."""
    p = np.eye(15) * 1e-4
    for k, v in entries:
        p.flat[k] = v
    if in_flight:
        want = bool(np.all(np.isfinite(p)) and p[6, 6] < 1.0 and p[9, 9] < 1.0 and p[12, 12] < 1.0)
    else:
        want = bool(np.all(np.isfinite(p)) and p[6, 6] < 0.05 ** 2 and p[0, 0] < 0.05 ** 2)
    assert kernels.covariance_converged(p, in_flight) == want
    est = _est()
    est.kf.P = p
    assert est.converged(in_flight) is want


def test_a_measurement_reported_twice_is_fused_once():
    """ATTITUDE and ATTITUDE_QUATERNION of one attitude estimate (same kind, same time stamp) update the
    filter exactly as the sample alone does, and the repeat is counted; a later sample still fuses."""
    once, twice = _est(), _est()
    att = AttitudeSample(5000, (0.01, -0.02, 0.03))
    once.process([att])
    twice.process([att, AttitudeSample(5000, (0.0101, -0.0199, 0.0301))])
    np.testing.assert_array_equal(once.kf.x, twice.kf.x)
    np.testing.assert_array_equal(once.kf.P, twice.kf.P)
    assert twice.duplicates == 1 and once.duplicates == 0
    p_before = twice.kf.P[0, 0]
    twice.process([AttitudeSample(10000, (0.01, -0.02, 0.03))])
    assert twice.kf.P[0, 0] < p_before and twice.duplicates == 1
