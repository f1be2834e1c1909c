"""The Kalman estimator never goes NaN: a state or covariance past the plausible bounds
(flightctl.estimation.kalman.implausible_state, one test per case) makes it start again from the newest
measurements (KalmanEstimator._reinit)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightctl.config import load_config
from flightctl.estimation import kalman as km
from flightctl.estimation.kalman import KalmanEstimator
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample

CFG = load_config()
G = CFG.vehicle.gravity_m_s2


def _good():
    x = [0.1, 0.2, -0.1, 0.0, 3.0, 0.1, 10.0, 1.0, 0.1, -5.0, 0.5, 0.0, -20.0, -0.3, 0.0]
    return x, [0.01] * km.NX


def test_a_plausible_state_passes():
    assert km.implausible_state(*_good()) is None
    x, p = _good()
    x[0] = math.pi + 0.3                       # a flip carries the unwrapped roll a little past pi
    assert km.implausible_state(x, p) is None


@pytest.mark.parametrize("index,value,what", [
    (0, math.nan, "not finite"), (12, math.inf, "not finite"),
    (0, -1.5e30, "attitude"), (2, 3.54, "attitude"),
    (1, 150.0, "Euler rates"), (5, -118.0, "Euler rates"),
    (6, 2e6, "position"), (10, 5e3, "position"), (14, 1e4, "position"),
])
def test_each_implausible_state_is_named(index, value, what):
    x, p = _good()
    x[index] = value
    assert what in km.implausible_state(x, p)


@pytest.mark.parametrize("value,what", [(math.nan, "not finite"), (2.9e28, "variance")])
def test_an_implausible_variance_is_named(value, what):
    x, p = _good()
    p[7] = value
    assert what in km.implausible_state(x, p)


def _hover_samples(t_us, euler=(0.05, -0.02, 1.0), pos=(3.0, -2.0), alt=4.0):
    return [AttitudeSample(t_us, euler), PositionSample(t_us, *pos), BaroSample(t_us, alt),
            ImuSample(t_us, (0.0, 0.0, 0.0), (0.0, 0.0, -G))]


def test_a_diverged_filter_starts_again_from_the_newest_measurements():
    est = KalmanEstimator(CFG.estimator, CFG.vehicle, (3.0, -2.0, -4.0), 1.0, 0, on_ground=False)
    for k in range(1, 50):
        est.process(_hover_samples(k * 5_000))
    assert est.reinits == 0
    est.kf.x[0] = -1.5e30                      # what log171's crash did to it
    est.kf.P[7, 7] = 2.9e28
    est.process(_hover_samples(50 * 5_000, euler=(3.0, 0.3, -2.0), pos=(3.5, -2.5), alt=1.2))
    assert est.reinits == 1 and "attitude" in est.reinit_reason
    e = est.estimate()
    assert all(map(math.isfinite, e.euler_rad + e.euler_rates_rad_s + e.pos_ned_m + e.vel_ned_m_s))
    assert e.euler_rad == pytest.approx((3.0, 0.3, -2.0))
    assert e.pos_ned_m == pytest.approx((3.5, -2.5, -1.2)) and e.vel_ned_m_s == (0.0, 0.0, 0.0)
    assert np.isfinite(est.kf.P).all() and est.kf.P.max() < 1e3
    for k in range(51, 400):                   # and it filters on from there
        est.process(_hover_samples(k * 5_000, euler=(3.0, 0.3, -2.0), pos=(3.5, -2.5), alt=1.2))
    assert est.reinits == 1 and est.estimate().euler_rad == pytest.approx((3.0, 0.3, -2.0), abs=0.01)
    # but a divergence in flight is the failsafe's: never converged in flight again; on the ground it may be
    assert not est.converged(in_flight=True) and est.converged(in_flight=False)
