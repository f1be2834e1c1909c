"""Unit tests of sitl.wind (none, constant, 1-cos gust, Dryden turbulence)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from sitl.wind import Wind


def _cfg(**over):
    base = dict(
        kind="none",
        mean_ned_m_s=(0.0, 0.0, 0.0),
        gust_peak_ned_m_s=(2.828427, 2.828427, 0.0),
        gust_start_s=6.0,
        gust_duration_s=2.0,
        turbulence_intensity_m_s=1.0,
        turbulence_length_m=50.0,
        airspeed_m_s=2.0,
    )
    base.update(over)
    return SimpleNamespace(**base)


def _series(wind: Wind, n: int, dt: float) -> np.ndarray:
    return np.array([wind.velocity_ned(k * dt) for k in range(n)])


def _autocorr(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x) * len(x) / (len(x) - lag))


# --------------------------------------------------------------------------- deterministic kinds
def test_none_is_zero():
    cfg = _cfg(kind="none", mean_ned_m_s=(3.0, 1.0, 2.0))
    w = Wind.from_config(cfg, np.random.default_rng(0), 1e-3)
    for t in (0.0, 1.0, 6.5, 7.0, 100.0):
        assert w.velocity_ned(t) == (0.0, 0.0, 0.0)


def test_constant_equals_mean():
    mean = (1.5, -2.0, 0.25)
    w = Wind.from_config(_cfg(kind="constant", mean_ned_m_s=mean), np.random.default_rng(0), 1e-3)
    for t in (0.0, 6.0, 7.0, 50.0):
        assert w.velocity_ned(t) == mean


def test_gust_peak_and_zero_outside():
    cfg = _cfg(kind="gust")
    w = Wind.from_config(cfg, np.random.default_rng(0), 1e-3)
    mid = w.velocity_ned(7.0)
    assert mid == pytest.approx((2.828427, 2.828427, 0.0), abs=1e-12)
    assert math.hypot(mid[0], mid[1]) == pytest.approx(4.0, abs=1e-5)
    for t in (0.0, 5.999, 6.0, 8.0, 8.001, 20.0):
        assert w.velocity_ned(t) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # Quarter way: peak/2 (1 - cos(pi/2)) = peak/2.
    assert w.velocity_ned(6.5)[0] == pytest.approx(2.828427 / 2, rel=1e-12)


def test_gust_adds_mean():
    mean = (0.5, -1.0, 0.1)
    w = Wind.from_config(_cfg(kind="gust", mean_ned_m_s=mean), np.random.default_rng(0), 1e-3)
    assert w.velocity_ned(0.0) == mean
    assert w.velocity_ned(7.0) == pytest.approx((0.5 + 2.828427, -1.0 + 2.828427, 0.1), abs=1e-12)


def test_gust_is_continuous():
    w = Wind.from_config(_cfg(kind="gust"), np.random.default_rng(0), 1e-3)
    dt = 1e-4
    t = np.arange(5.0, 9.0, dt)
    v = np.array([w.velocity_ned(float(ti)) for ti in t])
    # Max slope of peak/2 (1-cos(2 pi t/d)) is peak pi/d ~ 4.44 m/s^2 -> jump <= ~4.5e-4 per step.
    max_jump = np.abs(np.diff(v, axis=0)).max()
    assert max_jump < 2.828427 * math.pi / 2.0 * dt * 1.01
    # Values at the edges go to zero from inside.
    eps = 1e-9
    assert w.velocity_ned(6.0 + eps)[0] == pytest.approx(0.0, abs=1e-9)
    assert w.velocity_ned(8.0 - eps)[0] == pytest.approx(0.0, abs=1e-9)


def test_bad_kind_raises():
    with pytest.raises(ValueError, match="kind"):
        Wind.from_config(_cfg(kind="hurricane"), np.random.default_rng(0), 1e-3)


# --------------------------------------------------------------------------- turbulence
# Short correlation times (T_u = L/V = 2 s) so 2000 s holds ~1000 correlation times: the sample
# std is then within ~2-3 % of sigma (1 sigma), so the 15 % band is robust but still able to fail.
_TURB = dict(
    kind="turbulence", turbulence_intensity_m_s=1.2, turbulence_length_m=20.0, airspeed_m_s=10.0
)


def test_turbulence_same_seed_identical_different_seed_differs():
    cfg = _cfg(**_TURB)
    a = _series(Wind.from_config(cfg, np.random.default_rng(7), 0.01), 3000, 0.01)
    b = _series(Wind.from_config(cfg, np.random.default_rng(7), 0.01), 3000, 0.01)
    c = _series(Wind.from_config(cfg, np.random.default_rng(8), 0.01), 3000, 0.01)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.all(np.abs(a - c).max(axis=0) > 0.05)


def test_turbulence_does_not_advance_caller_rng():
    rng = np.random.default_rng(3)
    ref = np.random.default_rng(3).random()
    w = Wind.from_config(_cfg(**_TURB), rng, 0.01)
    for k in range(5000):
        w.velocity_ned(k * 0.01)
    assert rng.random() == ref


@pytest.fixture(scope="module")
def long_run():
    dt = 0.01
    cfg = _cfg(**_TURB, mean_ned_m_s=(1.0, -2.0, 0.5))
    w = Wind.from_config(cfg, np.random.default_rng(2024), dt)
    v = _series(w, 200_000, dt)  # 2000 s at 100 Hz
    return w, v - np.array([1.0, -2.0, 0.5]), dt


def test_turbulence_std_and_mean(long_run):
    w, v, _ = long_run
    sig = np.array([1.2, 1.2, 0.6])
    assert w.sigma_ned_m_s == pytest.approx(tuple(sig))
    std = v.std(axis=0)
    assert np.all(np.abs(std / sig - 1.0) < 0.15), std
    assert np.all(np.abs(v.mean(axis=0)) < 0.15 * sig), v.mean(axis=0)


def test_turbulence_autocorrelation(long_run):
    w, v, dt = long_run
    v_air = w.airspeed_m_s
    lag = int(round(20.0 / v_air / dt))  # lag L/V
    rho_u = _autocorr(v[:, 0], lag)
    assert abs(rho_u - math.exp(-1.0)) < 0.08, rho_u
    # Lateral (second-order) form: (1 - tau/(2T)) exp(-tau/T) = 0.5 e^-1 at tau = T_v = L/V.
    rho_v = _autocorr(v[:, 1], lag)
    assert abs(rho_v - 0.5 * math.exp(-1.0)) < 0.08, rho_v
    # Vertical: L_w = L/2, so tau = L/V = 2 T_w gives (1 - 1) e^-2 = 0.
    rho_w = _autocorr(v[:, 2], lag)
    assert abs(rho_w) < 0.08, rho_w
    # Distinguish the forms: one step lag is near 1, and u is the longest-correlated.
    assert _autocorr(v[:, 0], 1) > 0.99


def test_turbulence_physics_rate_and_rk4_times():
    """At 1 kHz (tiny dt/T) the exact discretisation still gives the right std; RK4 stage
    times within a step return the held sample; repeated times are idempotent."""
    dt = 1e-3
    cfg = _cfg(
        kind="turbulence", turbulence_intensity_m_s=0.8, turbulence_length_m=4.0, airspeed_m_s=20.0
    )
    w = Wind.from_config(cfg, np.random.default_rng(11), dt)
    n = 200_000  # 200 s, T_u = 0.2 s
    out = np.empty((n, 3))
    for k in range(n):
        t = k * dt
        v0 = w.velocity_ned(t)
        assert w.velocity_ned(t + 0.5 * dt) == v0
        out[k] = v0
    assert np.all(np.abs(out.std(axis=0) / np.array([0.8, 0.8, 0.4]) - 1.0) < 0.1)
    assert w.velocity_ned((n - 1) * dt) == tuple(out[-1])


def test_turbulence_low_airspeed_clamped():
    cfg = _cfg(kind="turbulence", airspeed_m_s=0.0)
    w = Wind.from_config(cfg, np.random.default_rng(1), 1e-3)
    assert w.airspeed_m_s == 0.1
    v = w.velocity_ned(0.5)
    assert all(math.isfinite(x) for x in v)
