"""Unit tests of sitl.sensors (measurement models, streams, scheduling, fault hooks)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from sitl.sensors import SENSOR_NAMES, SensorSuite, specific_force_frd, wrap_pi

G = 9.81


def _cfg(**over):
    """sensors.yaml defaults as SimpleNamespace; ``over`` maps a sensor name to field overrides."""
    base = {
        "gyro": dict(noise_std=0.02, bias=(0.0, 0.0, 0.0), rate_hz=200.0),
        "accelerometer": dict(noise_std=0.20, bias=(0.0, 0.0, 0.0), rate_hz=200.0),
        "attitude": dict(noise_std=0.01, bias=(0.0, 0.0, 0.0), rate_hz=200.0),
        "barometer": dict(noise_std=0.05, bias=(0.0,), rate_hz=50.0),
        "position": dict(noise_std=0.02, bias=(0.0, 0.0), rate_hz=50.0),
    }
    for name, fields in over.items():
        if fields is None:
            base[name] = None
        else:
            base[name] = {**base[name], **fields}
    ns = {k: (None if v is None else SimpleNamespace(**v)) for k, v in base.items()}
    return SimpleNamespace(**ns)


def _zero_cfg():
    return _cfg(**{n: dict(noise_std=0.0) for n in SENSOR_NAMES})


def _suite(cfg=None, seed=1, **kw):
    cfg = cfg if cfg is not None else _cfg()
    return SensorSuite.from_config(cfg, np.random.default_rng(seed), **kw)


def _rot(phi, theta, psi):
    c, s = math.cos, math.sin
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    return rz @ ry @ rx


# --------------------------------------------------------------------------- truth pass-through
def test_zero_noise_zero_bias_returns_truth_exactly():
    s = _suite(_zero_cfg())
    rates = (0.1, -0.2, 0.3)
    f = (0.5, -0.4, -9.7)
    e = (0.05, -0.1, 2.5)
    for _ in range(10):
        assert s.gyro(rates) == rates
        assert s.accelerometer(f) == f
        assert s.attitude(e) == e
        assert s.barometer(12.5) == 12.5
        assert s.position(3.0, -4.0) == (3.0, -4.0)


def test_bias_shifts_mean():
    cfg = _cfg(
        gyro=dict(bias=(0.01, -0.02, 0.03)),
        barometer=dict(bias=(0.7,)),
        position=dict(bias=(-0.3, 0.4)),
    )
    s = _suite(cfg)
    n = 20000
    g = np.array([s.gyro((0.0, 0.0, 0.0)) for _ in range(n)])
    b = np.array([s.barometer(10.0) for _ in range(n)])
    p = np.array([s.position(1.0, 2.0) for _ in range(n)])
    # Standard error of the mean: sigma / sqrt(n) ~ 0.007 sigma; allow 5 standard errors.
    tol = 5.0 / math.sqrt(n)
    assert np.allclose(g.mean(axis=0), (0.01, -0.02, 0.03), atol=tol * 0.02)
    assert b.mean() == pytest.approx(10.7, abs=tol * 0.05)
    assert np.allclose(p.mean(axis=0), (0.7, 2.4), atol=tol * 0.02)


@pytest.mark.parametrize("noise_scale", [1.0, 2.5])
def test_sample_std_matches_sigma(noise_scale):
    s = _suite(noise_scale=noise_scale)
    n = 20000
    samples = {
        "gyro": np.array([s.gyro((0.0, 0.0, 0.0)) for _ in range(n)]),
        "accelerometer": np.array([s.accelerometer((0.0, 0.0, -G)) for _ in range(n)]),
        "attitude": np.array([s.attitude((0.0, 0.0, 0.0)) for _ in range(n)]),
        "barometer": np.array([s.barometer(0.0) for _ in range(n)])[:, None],
        "position": np.array([s.position(0.0, 0.0) for _ in range(n)]),
    }
    sig = {"gyro": 0.02, "accelerometer": 0.20, "attitude": 0.01, "barometer": 0.05,
           "position": 0.02}
    for name, x in samples.items():
        expected = sig[name] * noise_scale
        assert s.noise_std(name) == pytest.approx(expected)
        # Relative std error of a std estimate is 1/sqrt(2n) = 0.5 %; 3 % is 6 of them.
        rel = x.std(axis=0) / expected - 1.0
        assert np.all(np.abs(rel) < 0.03), (name, rel)


def test_same_seed_identical_sequences():
    a, b, c = _suite(seed=5), _suite(seed=5), _suite(seed=6)
    def seq(s):
        return [(s.gyro((0.0, 0.0, 0.0)), s.barometer(1.0), s.position(0.0, 0.0))
                for _ in range(5000)]

    sa, sb, sc = seq(a), seq(b), seq(c)
    assert sa == sb
    assert sa != sc


def test_streams_are_independent():
    """Changing the barometer's sigma or rate, disabling the attitude sensor or sampling the
    accelerometer does not change the gyro's sequence."""
    ref = _suite(seed=9)
    other = _suite(_cfg(barometer=dict(noise_std=5.0, rate_hz=10.0), attitude=None), seed=9)
    assert other.enabled == ("gyro", "accelerometer", "barometer", "position")
    g_ref, g_other = [], []
    for k in range(10000):
        g_ref.append(ref.gyro((0.0, 0.0, 0.0)))
        g_other.append(other.gyro((0.0, 0.0, 0.0)))
        if k % 3 == 0:
            other.barometer(0.0)
            other.accelerometer((0.0, 0.0, -G))
    assert g_ref == g_other


def test_caller_rng_not_advanced():
    rng = np.random.default_rng(4)
    ref = np.random.default_rng(4).random()
    s = SensorSuite.from_config(_cfg(), rng)
    for _ in range(5000):
        s.gyro((0.0, 0.0, 0.0))
    assert rng.random() == ref


def test_disabled_sensor_raises_and_is_never_due():
    s = _suite(_cfg(position=None))
    with pytest.raises(RuntimeError, match="disabled"):
        s.position(0.0, 0.0)
    assert not s.is_due("position", 0, 1000.0)
    s2 = _suite(disabled=("gyro",))
    with pytest.raises(RuntimeError, match="disabled"):
        s2.gyro((0.0, 0.0, 0.0))


# --------------------------------------------------------------------------- specific force
def test_specific_force_at_rest_level():
    assert specific_force_frd((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), G) == (0.0, 0.0, -G)
    # Yaw does not matter at rest.
    f = specific_force_frd((0.0, 0.0, 0.0), (0.0, 0.0, 1.234), G)
    assert f == pytest.approx((0.0, 0.0, -G), abs=1e-12)


def test_specific_force_analytic_cases():
    # Pitched 90 deg nose up at rest: body x points up, the support force is along +x.
    f = specific_force_frd((0.0, 0.0, 0.0), (0.0, math.pi / 2, 0.0), G)
    assert f == pytest.approx((G, 0.0, 0.0), abs=1e-12)
    # Rolled 90 deg right at rest: body y points down, the support force is along -y.
    f = specific_force_frd((0.0, 0.0, 0.0), (math.pi / 2, 0.0, 0.0), G)
    assert f == pytest.approx((0.0, -G, 0.0), abs=1e-12)
    # Free fall: zero specific force whatever the attitude.
    f = specific_force_frd((0.0, 0.0, G), (0.3, -0.7, 2.0), G)
    assert f == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # Level, yawed 90 deg (nose east), accelerating north at 2 m/s^2: north is body -y.
    f = specific_force_frd((2.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2), G)
    assert f == pytest.approx((0.0, -2.0, -G), abs=1e-12)


def test_specific_force_matches_rotation_matrix():
    rng = np.random.default_rng(0)
    for _ in range(50):
        e = rng.uniform(-math.pi, math.pi, 3) * np.array([1.0, 0.5, 1.0])
        a = rng.normal(0.0, 5.0, 3)
        expected = _rot(*e).T @ (a - np.array([0.0, 0.0, G]))
        got = specific_force_frd(tuple(a), tuple(e), G)
        assert np.allclose(got, expected, atol=1e-12)


# --------------------------------------------------------------------------- attitude wrapping
def test_yaw_wrapping():
    s = _suite(_zero_cfg())
    for yaw, expected in [(math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi),
                          (1.5 * math.pi, -0.5 * math.pi), (-1.5 * math.pi, 0.5 * math.pi),
                          (7.0, 7.0 - 2 * math.pi), (0.2, 0.2)]:
        r, p, y = s.attitude((0.1, -0.2, yaw))
        assert (r, p) == (0.1, -0.2)
        assert -math.pi < y <= math.pi
        assert y == pytest.approx(expected, abs=1e-12)
    # Yaw bias pushing across +pi wraps to the negative side.
    s = _suite(_cfg(attitude=dict(noise_std=0.0, bias=(0.0, 0.0, 0.2))))
    assert s.attitude((0.0, 0.0, math.pi - 0.1))[2] == pytest.approx(-math.pi + 0.1, abs=1e-12)
    # Noisy yaw near pi always stays in range.
    s = _suite(_cfg(attitude=dict(noise_std=0.5)))
    ys = [s.attitude((0.0, 0.0, math.pi))[2] for _ in range(2000)]
    assert all(-math.pi < y <= math.pi for y in ys)
    assert min(ys) < -2.0 and max(ys) > 2.0
    assert wrap_pi(-math.pi) == math.pi


# --------------------------------------------------------------------------- scheduling
def test_scheduling_integer_ticks():
    s = _suite()
    due_baro = [k for k in range(1000) if s.is_due("barometer", k, 1000.0)]
    assert due_baro == list(range(0, 1000, 20))
    due_gyro = [k for k in range(100) if s.is_due("gyro", k, 1000.0)]
    assert due_gyro == list(range(0, 100, 5))
    assert s.ticks_per_sample("position", 1000.0) == 20
    assert s.check_rates(1000.0) == {
        "gyro": 5, "accelerometer": 5, "attitude": 5, "barometer": 20, "position": 20
    }
    # No drift far into a long run (1 h at 1 kHz).
    k0 = 3_600_000
    assert s.is_due("barometer", k0, 1000.0) and not s.is_due("barometer", k0 + 1, 1000.0)


@pytest.mark.parametrize("rate", [300.0, 2000.0, 33.0])
def test_non_dividing_rate_raises(rate):
    s = _suite(_cfg(barometer=dict(rate_hz=rate)))
    with pytest.raises(ValueError, match="does not divide the physics rate"):
        s.is_due("barometer", 0, 1000.0)
    with pytest.raises(ValueError, match="barometer"):
        s.check_rates(1000.0)


# --------------------------------------------------------------------------- fault hooks
def test_dropout_and_spikes():
    n = 20000
    s = _suite(_zero_cfg(), dropout_prob={"gyro": 0.25}, spike_prob={"barometer": 0.1},
               spike_magnitude={"barometer": 3.0})
    g = [s.gyro((0.0, 0.0, 0.0)) for _ in range(n)]
    frac = sum(x is None for x in g) / n
    assert abs(frac - 0.25) < 0.02
    b = np.array([s.barometer(1.0) for _ in range(n)])
    spikes = np.abs(b - 1.0) > 1e-12
    assert abs(spikes.mean() - 0.1) < 0.015
    assert np.allclose(np.abs(b[spikes] - 1.0), 3.0)
    assert 0.4 < (b[spikes] > 1.0).mean() < 0.6
    # Position has no faults configured.
    assert all(s.position(1.0, 2.0) == (1.0, 2.0) for _ in range(100))


def test_faults_do_not_shift_noise_sequence():
    ref = _suite(seed=3)
    faulty = _suite(seed=3, dropout_prob=0.3)
    for _ in range(3000):
        a = ref.gyro((0.0, 0.0, 0.0))
        b = faulty.gyro((0.0, 0.0, 0.0))
        assert b is None or b == a
    # Faults can also be switched on later.
    ref.set_fault("barometer", dropout_prob=1.0)
    assert ref.barometer(0.0) is None
    with pytest.raises(ValueError):
        ref.set_fault("barometer", dropout_prob=1.5)
