"""The Cramér–Rao floor of the altitude estimate (flightctl.estimation.bound) and a run against it (floor)."""

import math

import numpy as np
import pytest

from flightctl.estimation.bound import (AltitudeBoundModel, altitude_bound_var, bound_model_from_config,
                                        constant_altitude_bound_var)
from flightctl.config import load_config
from flightctl.estimation.floor import efficiency, liftoff_time_s


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.mark.parametrize("sigma,rate,t", [(0.05, 50.0, 1.0), (0.05, 50.0, 3.0), (0.2, 10.0, 0.5), (0.01, 200.0, 2.0)])
def test_constant_altitude_with_white_baro_noise_is_sigma_squared_over_n(sigma, rate, t):
    # the only unknown is the (constant) height; the vehicle does not move (v0 = w = 0 known), baro only
    model = AltitudeBoundModel(baro_std_m=sigma, baro_rate_hz=rate, h0_std_m=None, v0_std_m_s=0.0, w_std_m_s2=0.0)
    n = int(round(t * rate))
    assert altitude_bound_var(model, t)[0] == pytest.approx(sigma ** 2 / n, rel=1e-12)
    assert constant_altitude_bound_var(sigma, n) == pytest.approx(sigma ** 2 / n, rel=1e-15)


def test_the_configured_sensors_give_the_documented_floor(cfg):
    # 5 cm baro at 50 Hz, 0.2 m/s^2 accelerometer at 200 Hz, unknown constant w: 8.8 / 7.0 / 5.9 mm at 3 / 5 / 7 s
    sig = np.sqrt(altitude_bound_var(bound_model_from_config(cfg), [3.0, 5.0, 7.0])) * 1000
    assert sig == pytest.approx([8.79, 7.01, 5.95], abs=0.01)
    # doubling every sigma doubles the floor (the information is linear in 1/sigma^2)
    sig2 = np.sqrt(altitude_bound_var(bound_model_from_config(cfg, noise_scale=2.0), [3.0, 5.0, 7.0])) * 1000
    assert sig2 == pytest.approx(2 * sig, rel=1e-9)


def test_more_information_never_raises_the_bound():
    base = AltitudeBoundModel(baro_std_m=0.05, baro_rate_hz=50.0)
    with_acc = AltitudeBoundModel(baro_std_m=0.05, baro_rate_hz=50.0, accel_std_m_s2=0.2, accel_rate_hz=200.0)
    prior = AltitudeBoundModel(baro_std_m=0.05, baro_rate_hz=50.0, w_std_m_s2=0.01)
    unknown_bias = AltitudeBoundModel(baro_std_m=0.05, baro_rate_hz=50.0, baro_bias_std_m=0.1)
    t = [0.5, 2.0, 5.0]
    b = altitude_bound_var(base, t)
    assert np.all(altitude_bound_var(with_acc, t) < b)
    assert np.all(altitude_bound_var(prior, t) < b)
    assert np.all(altitude_bound_var(unknown_bias, t) > b)


def test_no_data_and_no_prior_is_no_bound():
    model = AltitudeBoundModel(baro_std_m=0.05, baro_rate_hz=50.0, h0_std_m=None)
    assert math.isinf(altitude_bound_var(model, 0.01)[0])          # before the first baro sample
    assert math.isfinite(altitude_bound_var(model, 0.1)[0])


def test_liftoff_and_efficiency():
    t = np.arange(0, 1, 0.1)
    pos = np.zeros((10, 3))
    pos[4:, 2] = -0.01 * np.arange(1, 7)         # rises (NED down negative) from t = 0.4 s
    assert liftoff_time_s(t, pos, np.zeros(3)) == pytest.approx(0.4)
    assert liftoff_time_s(t, np.zeros((10, 3)), np.zeros(3)) is None
    assert efficiency(1e-4, [0.01, -0.01, None]) == pytest.approx(1.0)
    assert efficiency(1e-4, [0.02, -0.02]) == pytest.approx(0.25)
    assert efficiency(1e-4, [None]) is None
