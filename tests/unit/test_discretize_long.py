"""The kf's model discretised over a long interval stays finite and exact (a 20 s prediction step, as after
a first numba compile between two samples, made the on-ground Q non-finite and the flight never armed)."""

from __future__ import annotations

import numpy as np

from flightctl.config import load_config
from flightctl.estimation.kalman import KalmanEstimator
from flightctl.estimation.linalg import _van_loan, discretize

GROUND = np.array([[0.0, 1.0, 0.0], [0.0, -50.0, 0.0], [0.0, 0.0, 0.0]])
B = np.array([[0.0], [1.0], [0.0]])
G = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
QC = np.diag([0.04, 1e-5])


def test_a_long_interval_is_finite_and_equals_short_steps_composed():
    f, bd, qd = discretize(GROUND, B, G, QC, 20.0)
    assert np.isfinite(f).all() and np.isfinite(bd).all() and np.isfinite(qd).all()
    # the same 20 s as 2000 exact 10 ms steps composed by hand
    fs, bs, qs = _van_loan(GROUND, B, G, QC, 0.01)
    fa, ba, qa = np.eye(3), np.zeros((3, 1)), np.zeros((3, 3))
    for _ in range(2000):
        fa, ba, qa = fs @ fa, fs @ ba + bs, fs @ qa @ fs.T + qs
    assert np.allclose(f, fa, rtol=1e-9, atol=1e-12)
    assert np.allclose(bd, ba, rtol=1e-9, atol=1e-12)
    assert np.allclose(qd, qa, rtol=1e-9, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(qd) >= -1e-15)          # a covariance


def test_a_short_interval_is_unchanged():
    for dt in (0.001, 0.005, 0.05):
        got, ref = discretize(GROUND, B, G, QC, dt), _van_loan(GROUND, B, G, QC, dt)
        for x, y in zip(got, ref):
            assert np.array_equal(x, y)


def test_the_kf_predicts_over_20_s_on_the_ground():
    cfg = load_config(None)
    kf = KalmanEstimator(cfg.estimator, cfg.vehicle)
    for landed in (True, False):
        assert all(np.isfinite(m).all() for m in kf._van_loan(20_000_000, landed))
