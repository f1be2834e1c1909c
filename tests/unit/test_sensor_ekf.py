"""Tests of flightctl.estimation.sensor_ekf.SensorEstimator on synthetic raw-sensor data.

Small deterministic generators (numpy Generator with fixed seeds) produce gyro, accelerometer,
magnetometer, barometer and position samples of a known motion; each test asserts one behaviour.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from flightctl.config import ConfigError, load_config
from flightctl.estimation.sensor_ekf import SensorEstimator
from flightctl.frames import rotation_body_to_ned, wrap_pi
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample

CFG = load_config().estimator.sensor_ekf
# The defaults are tuned for real 10 Hz barometers (0.3 m, prop wash); the synthetic barometer has 0.1 m
# of white noise at 50 Hz, and the 5 cm pre-flight altitude condition needs its honest sigma.
CFG_BARO = dataclasses.replace(CFG, baro_std_m=0.1)
G = CFG.gravity_m_s2
PARAMS = Path(__file__).resolve().parents[2] / "params"
MAG_NED = np.array([0.22, 0.03, 0.42])     # Earth field [gauss], NED (declination ~8 deg, dip ~62 deg)
DEG = math.pi / 180.0
IMU_DT_US = 5000                           # 200 Hz



def _rotvec_quat(hx: float, hy: float, hz: float) -> tuple:
    """Reference: quaternion exp of the *half* rotation vector (hx, hy, hz) [rad], (cos|h|, sin|h| h/|h|):
    the kernels' own ``_exp_half`` run by CPython (its plain function), for the compiled kernels to be
    checked against."""
    from flightctl.estimation import sensor_kernels as sk

    return tuple(float(v) for v in getattr(sk._exp_half, "py_func", sk._exp_half)(hx, hy, hz))

def _rot(euler) -> np.ndarray:
    return np.array(rotation_body_to_ned(*euler))


def _stream(duration_s, euler_fn, rates_fn, accel_ned_fn=None, alt_fn=None, gyro_bias=(0.0, 0.0, 0.0),
            gyro_noise=0.002, accel_noise=0.05, mag=True, mag_noise=0.002, baro_noise=0.1, baro_every=4,
            mag_every=4, pos_fn=None, pos_noise=0.02, pos_every=10, seed=1, t0_us=0):
    """Samples of a motion: euler_fn(t) -> ZYX Euler [rad], rates_fn(t) -> FRD body rates [rad/s],
    accel_ned_fn(t) -> NED acceleration [m/s^2], alt_fn(t) -> altitude [m], pos_fn(t) -> (N, E) [m].
    Returns a list of per-tick sample lists (IMU first), 200 Hz."""
    rng = np.random.default_rng(seed)
    ticks = []
    n = int(round(duration_s * 1e6 / IMU_DT_US))
    for k in range(n + 1):
        t_us = t0_us + k * IMU_DT_US
        t = k * IMU_DT_US * 1e-6
        r = _rot(euler_fn(t))
        a = np.zeros(3) if accel_ned_fn is None else np.asarray(accel_ned_fn(t), float)
        f = r.T @ (a - np.array([0.0, 0.0, G])) + rng.normal(0.0, accel_noise, 3)
        w = np.asarray(rates_fn(t), float) + np.asarray(gyro_bias) + rng.normal(0.0, gyro_noise, 3)
        tick = [ImuSample(t_us, tuple(w.tolist()), tuple(f.tolist()))]
        if mag and k % mag_every == 0:
            tick.append(MagSample(t_us, tuple((r.T @ MAG_NED + rng.normal(0.0, mag_noise, 3)).tolist())))
        if alt_fn is not None and k % baro_every == 0:
            tick.append(BaroSample(t_us, float(alt_fn(t) + rng.normal(0.0, baro_noise))))
        if pos_fn is not None and k % pos_every == 0:
            pn, pe = pos_fn(t)
            tick.append(PositionSample(t_us, pn + rng.normal(0.0, pos_noise), pe + rng.normal(0.0, pos_noise)))
        ticks.append(tick)
    return ticks


def _static(euler, **kw):
    return _stream(euler_fn=lambda t: euler, rates_fn=lambda t: (0.0, 0.0, 0.0), **kw)


def _run(est, ticks):
    for tick in ticks:
        est.process(tick)
    return est


def _mag_yaw(true_yaw: float, declination: float = 0.0) -> float:
    """The yaw a magnetometer heading gives for a true yaw: MAG_NED points east of true north by its own
    declination, which the estimator corrects only by the configured ``declination``."""
    return wrap_pi(true_yaw - math.atan2(MAG_NED[1], MAG_NED[0]) + declination)


def _snapshot(est):
    return (est._q, tuple(est._b), tuple(est._alt), tuple(est._hor), est.t_us, est._t_att, est._t_alt,
            est._t_hor, tuple(est._m), est.att_kf.P.copy(), est.alt_kf.P.copy(), est.hor_kf.P.copy(),
            est.late, dict(est.rejected))


def _assert_same(a, b):
    for u, v in zip(a, b):
        if isinstance(u, np.ndarray):
            assert np.array_equal(u, v)
        else:
            assert u == v


def _floats(x) -> list:
    """Every float (not bool) of a nested tuple / list / array, flattened."""
    if isinstance(x, np.ndarray):
        return x.ravel().tolist()
    if isinstance(x, (tuple, list)):
        return [f for v in x for f in _floats(v)]
    if isinstance(x, dict) or isinstance(x, bool) or x is None:
        return []
    return [float(x)]


def _assert_close(a, b):
    """Two snapshots equal: floats to 1e-12 relative, counters and flags exactly."""
    for u, v in zip(a, b):
        if isinstance(u, dict) or isinstance(u, (int, bool)) and not isinstance(u, float):
            assert u == v
        else:
            np.testing.assert_allclose(np.array(_floats(u)), np.array(_floats(v)), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------------------------- attitude
def test_level_at_rest_converges_within_two_seconds():
    est = SensorEstimator(CFG_BARO, (0.0, 0.0, 0.0), 0.3, 0)
    _run(est, _static((0.0, 0.0, 0.3), duration_s=2.0, alt_fn=lambda t: 0.0, mag=False))
    e = est.estimate()
    assert abs(e.euler_rad[0]) < 0.5 * DEG and abs(e.euler_rad[1]) < 0.5 * DEG
    assert abs(wrap_pi(e.euler_rad[2] - 0.3)) < 0.5 * DEG          # no magnetometer: yaw0 held
    assert est.converged(in_flight=False)
    assert est.converged(in_flight=True)
    assert max(abs(v) for v in e.euler_rates_rad_s) < 0.02
    assert abs(e.pos_ned_m[2]) < 0.1 and e.accel_dist_ned_m_s2 == (0.0, 0.0, 0.0)


def test_not_converged_before_any_imu_sample():
    est = SensorEstimator(CFG)
    assert not est.converged(in_flight=False)


def test_static_roll_of_20_degrees_is_estimated():
    truth = (20.0 * DEG, -5.0 * DEG, 1.0)
    est = SensorEstimator(CFG, yaw0_rad=1.0)
    _run(est, _static(truth, duration_s=3.0, mag=False))
    roll, pitch, yaw = est.estimate().euler_rad
    assert roll == pytest.approx(truth[0], abs=0.3 * DEG)
    assert pitch == pytest.approx(truth[1], abs=0.3 * DEG)
    assert yaw == pytest.approx(truth[2], abs=0.5 * DEG)


def test_tilt_error_is_corrected_by_the_accelerometer():
    """Start from a wrong tilt (a quaternion injected by hand): the gravity updates remove it."""
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=0.1, mag=False))
    est._rotate_ned(0.1, -0.08, 0.0)                 # ~6 deg / ~5 deg tilt error
    est.att_kf.P[0, 0] = est.att_kf.P[1, 1] = 0.1 ** 2
    _run(est, _static((0.0, 0.0, 0.0), duration_s=3.0, mag=False, t0_us=200_000))
    roll, pitch, _ = est.estimate().euler_rad
    assert abs(roll) < 0.5 * DEG and abs(pitch) < 0.5 * DEG


def test_yaw_rotation_with_gyro_bias_bias_estimated_and_yaw_tracks_magnetometer():
    rate, bias = 0.3, (0.01, -0.012, 0.02)
    est = SensorEstimator(CFG_BARO, yaw0_rad=0.0)
    ticks = _stream(30.0, euler_fn=lambda t: (0.0, 0.0, wrap_pi(rate * t)), rates_fn=lambda t: (0.0, 0.0, rate),
                    gyro_bias=bias, alt_fn=lambda t: 0.0)
    errs = []
    for k, tick in enumerate(ticks):
        est.process(tick)
        if k * IMU_DT_US >= 20_000_000:
            t = k * IMU_DT_US * 1e-6
            errs.append(wrap_pi(est.estimate().euler_rad[2] - _mag_yaw(rate * t)))
    b = est.gyro_bias_rad_s
    assert b[2] == pytest.approx(bias[2], abs=0.002)
    assert b[0] == pytest.approx(bias[0], abs=0.003) and b[1] == pytest.approx(bias[1], abs=0.003)
    assert max(abs(e) for e in errs) < 1.0 * DEG
    assert est.estimate().euler_rates_rad_s[2] == pytest.approx(rate, abs=0.01)   # bias-corrected rate
    assert est.converged(in_flight=False)


def test_without_magnetometer_yaw_integrates_the_gyro_from_yaw0():
    rate = 0.2
    est = SensorEstimator(CFG, yaw0_rad=-2.0)
    _run(est, _stream(5.0, euler_fn=lambda t: (0.0, 0.0, -2.0 + rate * t), rates_fn=lambda t: (0.0, 0.0, rate),
                      mag=False, gyro_noise=0.0))
    assert est.estimate().euler_rad[2] == pytest.approx(-2.0 + rate * 5.0, abs=0.5 * DEG)


def test_first_magnetometer_sample_sets_yaw_and_declination_is_applied():
    yaw = 2.5
    cfg = dataclasses.replace(CFG, declination_rad=0.2)
    est = SensorEstimator(cfg, yaw0_rad=0.0)
    _run(est, _static((0.0, 0.0, yaw), duration_s=0.2, mag_noise=0.0))
    expected = _mag_yaw(yaw, 0.2)
    assert est.estimate().euler_rad[2] == pytest.approx(expected, abs=0.2 * DEG)


def test_magnetometer_never_changes_roll_or_pitch():
    cfg = dataclasses.replace(CFG, gate_sigma=1e6, mag_min_interval_s=0.0)   # every heading update accepted
    est = SensorEstimator(cfg)
    ticks = _stream(2.0, euler_fn=lambda t: (10.0 * DEG, 4.0 * DEG, 0.3 * t), rates_fn=lambda t: (0.0, 0.0, 0.3),
                    mag=False, gyro_bias=(0.01, 0.01, 0.01))     # tilted and rotating: yaw and tilt correlate
    for i, mag in enumerate(((0.1, 0.5, -0.3), (-0.3, 0.1, 0.9), (0.0, -0.4, 0.1), (0.5, 0.0, -0.2))):
        _run(est, ticks[100 * i:100 * (i + 1)])
        p = est.att_P
        if i > 0:                  # correlate yaw with roll and pitch: a plain EKF update would then tilt
            p[0, 2] = p[2, 0] = 0.5 * math.sqrt(p[0, 0] * p[2, 2])
            p[1, 2] = p[2, 1] = -0.4 * math.sqrt(p[1, 1] * p[2, 2])
        before = est.estimate().euler_rad
        est.process([MagSample(est.t_us, mag)])                 # far from the true field
        after = est.estimate().euler_rad
        assert after[0] == pytest.approx(before[0], abs=1e-12)
        assert after[1] == pytest.approx(before[1], abs=1e-12)
        assert abs(wrap_pi(after[2] - before[2])) > 1e-3        # the heading did move
    assert not est.rejected


def test_magnetometer_corrects_a_yaw_error_without_tilting():
    est = SensorEstimator(CFG, yaw0_rad=0.0)
    truth = (5.0 * DEG, -3.0 * DEG, 1.2)
    _run(est, _static(truth, duration_s=1.0))
    est._rotate_ned(0.0, 0.0, 0.15)                            # 8.6 deg yaw error
    rp = est.estimate().euler_rad[:2]
    _run(est, _static(truth, duration_s=4.0, t0_us=1_005_000, seed=2))
    e = est.estimate().euler_rad
    assert abs(wrap_pi(e[2] - _mag_yaw(truth[2]))) < 1.0 * DEG
    assert e[0] == pytest.approx(rp[0], abs=0.3 * DEG) and e[1] == pytest.approx(rp[1], abs=0.3 * DEG)


def test_yaw_is_wrapped():
    est = SensorEstimator(CFG, yaw0_rad=3.1)
    _run(est, _stream(1.0, euler_fn=lambda t: (0.0, 0.0, wrap_pi(3.1 + 0.5 * t)), rates_fn=lambda t: (0.0, 0.0, 0.5),
                      mag=False))
    yaw = est.estimate().euler_rad[2]
    assert -math.pi < yaw <= math.pi
    assert yaw == pytest.approx(wrap_pi(3.6), abs=0.5 * DEG)


def test_accelerating_vehicle_skips_gravity_updates():
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=0.5, mag=False))
    skipped = est.accel_skipped
    # 1 g of vertical acceleration: |f| = 2 g, far beyond accel_skip_m_s2
    _run(est, _static((0.0, 0.0, 0.0), duration_s=0.5, mag=False, accel_ned_fn=lambda t: (0.0, 0.0, -G),
                      t0_us=505_000))
    assert est.accel_skipped > skipped + 5
    assert est.rejected["accel"] == 0


# ------------------------------------------------------------------------------------------- altitude
def _climb(t):
    """Smooth 5 m climb between t = 2 s and 6 s [m]; its acceleration is the second derivative."""
    if t < 2.0:
        return 0.0
    if t > 6.0:
        return 5.0
    return 2.5 * (1.0 - math.cos(math.pi * (t - 2.0) / 4.0))


def _climb_acc_down(t):
    if t < 2.0 or t > 6.0:
        return 0.0
    return -2.5 * (math.pi / 4.0) ** 2 * math.cos(math.pi * (t - 2.0) / 4.0)


def test_altitude_climb_is_tracked_with_less_noise_than_the_barometer():
    noise = 0.3
    ticks = _static((0.0, 0.0, 0.0), duration_s=10.0, alt_fn=_climb, baro_noise=noise, mag=False, seed=5,
                    accel_ned_fn=lambda t: (0.0, 0.0, _climb_acc_down(t)))
    est = SensorEstimator(CFG)
    err, raw = [], []
    for k, tick in enumerate(ticks):
        est.process(tick)
        t = k * IMU_DT_US * 1e-6
        if t >= 1.0:
            err.append(-est.estimate().pos_ned_m[2] - _climb(t))
            raw.extend(s.alt_m - _climb(t) for s in tick if isinstance(s, BaroSample))
    rms_est = float(np.sqrt(np.mean(np.square(err))))
    rms_raw = float(np.sqrt(np.mean(np.square(raw))))
    assert rms_est < 0.5 * rms_raw, (rms_est, rms_raw)
    assert -est.estimate().pos_ned_m[2] == pytest.approx(5.0, abs=0.2)
    assert abs(est.estimate().vel_ned_m_s[2]) < 0.15


def test_altitude_step_in_barometer_is_followed():
    """The barometer jumps by 3 m (a datum change): the gate rejects it, then the reset accepts it."""
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=2.0, alt_fn=lambda t: 0.0, mag=False))
    _run(est, _static((0.0, 0.0, 0.0), duration_s=6.0, alt_fn=lambda t: 3.0, mag=False, t0_us=2_005_000))
    assert est.rejected["baro"] >= CFG.gate_reset_count
    assert est.gate_resets["baro"] >= 1
    assert -est.estimate().pos_ned_m[2] == pytest.approx(3.0, abs=0.3)


def test_baro_outlier_is_rejected_and_counted():
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=2.0, alt_fn=lambda t: 0.0, mag=False, baro_noise=0.05))
    d = est.estimate().pos_ned_m[2]
    est.process([BaroSample(est.t_us, 50.0)])
    assert est.rejected["baro"] == 1
    assert est.estimate().pos_ned_m[2] == d


# ------------------------------------------------------------------------------------------- horizontal
def test_position_fixes_are_fused_and_held_without_them():
    est = SensorEstimator(CFG, start_ned_m=(1.0, -2.0, 0.0))
    _run(est, _static((0.0, 0.0, 0.0), duration_s=3.0, mag=False, pos_fn=lambda t: (1.0 + 0.5 * t, -2.0)))
    e = est.estimate()
    assert e.pos_ned_m[0] == pytest.approx(2.5, abs=0.1) and e.pos_ned_m[1] == pytest.approx(-2.0, abs=0.05)
    assert e.vel_ned_m_s[0] == pytest.approx(0.5, abs=0.15)
    held = SensorEstimator(CFG, start_ned_m=(1.0, -2.0, 0.0))
    _run(held, _static((0.0, 0.0, 0.0), duration_s=3.0, mag=False))
    p0 = held.hor_P[0, 0]
    _run(held, _static((0.0, 0.0, 0.0), duration_s=1.0, mag=False, t0_us=3_005_000))
    assert held.estimate().pos_ned_m[:2] == (1.0, -2.0)
    assert held.hor_P[0, 0] > p0 and held.hor_P[2, 2] > p0


# ------------------------------------------------------------------------------------------- robustness
def test_non_finite_samples_are_rejected_and_counted():
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=1.0, alt_fn=lambda t: 0.0, pos_fn=lambda t: (0.0, 0.0)))
    t = est.t_us + IMU_DT_US
    est.process([ImuSample(t, (math.nan, 0.0, 0.0), (0.0, 0.0, -G)),
                 ImuSample(t + 1, (0.0, 0.0, 0.0), (0.0, math.inf, -G)),
                 MagSample(t, (math.nan, 0.1, 0.4)),
                 BaroSample(t, math.nan),
                 PositionSample(t, 0.0, -math.inf)])
    assert dict(est.rejected) == {"imu": 2, "mag": 1, "baro": 1, "position": 1}
    _run(est, _static((0.0, 0.0, 0.0), duration_s=0.5, alt_fn=lambda t: 0.0, t0_us=t + 10_000))
    e = est.estimate()
    assert all(math.isfinite(v) for v in e.pos_ned_m + e.vel_ned_m_s + e.euler_rad + e.euler_rates_rad_s)
    assert est.converged(in_flight=True)



def test_converged_sees_a_non_finite_covariance_and_recovers_with_a_finite_one():
    """converged() checks the covariances' finiteness once per change of them (not at every call): a
    covariance replaced with a non-finite one is seen at once, and so is the filter's next change."""
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=1.0, mag=False, alt_fn=lambda t: 0.0))
    assert est.converged(in_flight=True)
    good = est.alt_kf.P
    bad = good.copy()
    bad[1, 2] = bad[2, 1] = math.nan                    # off the diagonal: only the finiteness check sees it
    est.alt_kf.P = bad
    assert not est.converged(in_flight=True) and not est.converged(in_flight=True)
    est.alt_kf.P = good
    assert est.converged(in_flight=True)
    p = est.att_kf.P.copy()
    p[0, 5] = p[5, 0] = math.inf
    est.att_kf.P = p
    assert not est.converged(in_flight=False)
    est2 = SensorEstimator(CFG)
    _run(est2, _static((0.0, 0.0, 0.0), duration_s=1.0, mag=False, alt_fn=lambda t: 0.0))
    assert est2.converged(in_flight=True)
    est2.att_kf.P[1, 4] = est2.att_kf.P[4, 1] = math.nan   # in place: seen at the filter's next change of P
    _run(est2, _static((0.0, 0.0, 0.0), duration_s=0.1, mag=False, t0_us=est2.t_us + IMU_DT_US))
    assert not est2.converged(in_flight=True)

def test_late_samples_are_counted_and_dropped():
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=0.5, alt_fn=lambda t: 0.0))
    snap = _snapshot(est)
    t = est.t_us
    est.process([ImuSample(t - 1000, (1.0, 1.0, 1.0), (0.0, 0.0, -G)), BaroSample(t - 1, 10.0),
                 MagSample(t - 5000, (0.0, 1.0, 0.0)), AttitudeSample(t - 5000, (1.0, 1.0, 1.0))])
    assert est.late == 3                                        # AttitudeSample is ignored, not counted
    assert not est.rejected
    _assert_same(snap[:12], _snapshot(est)[:12])


def test_attitude_samples_are_ignored():
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=0.5, mag=False))
    snap = _snapshot(est)
    est.process([AttitudeSample(est.t_us + 10, (0.5, 0.5, 0.5))])
    _assert_same(snap, _snapshot(est))


def test_samples_in_any_order_give_the_same_result():
    ticks = _static((3.0 * DEG, 0.0, 0.4), duration_s=1.0, alt_fn=lambda t: 0.0)
    a, b = SensorEstimator(CFG), SensorEstimator(CFG)
    for i in range(0, len(ticks), 10):
        batch = [s for tick in ticks[i:i + 10] for s in tick]
        a.process(batch)
        b.process(list(reversed(batch)))
    _assert_same(_snapshot(a), _snapshot(b))


def test_estimate_at_does_not_change_the_filter_and_extrapolates():
    rate = 0.4
    est = SensorEstimator(CFG, yaw0_rad=0.0)
    _run(est, _stream(1.0, euler_fn=lambda t: (0.0, 0.0, rate * t), rates_fn=lambda t: (0.0, 0.0, rate),
                      mag=False, alt_fn=lambda t: 0.0, gyro_noise=0.0))
    snap = _snapshot(est)
    now = est.estimate()
    ahead = est.estimate_at(est.t_us + 50_000)
    far = est.estimate_at(est.t_us + 1_000_000)
    _assert_same(snap, _snapshot(est))
    assert est.estimate() == now
    assert ahead.t_us == est.t_us + 50_000
    assert wrap_pi(ahead.euler_rad[2] - now.euler_rad[2]) == pytest.approx(rate * 0.05, abs=1e-3)
    assert wrap_pi(far.euler_rad[2] - now.euler_rad[2]) == pytest.approx(rate * 0.1, abs=1e-3)   # capped
    assert est.estimate_at(est.t_us - 1000) == now


def test_imu_gap_is_not_integrated_and_is_counted():
    est = SensorEstimator(CFG, yaw0_rad=0.0)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=1.0, mag=False, gyro_noise=0.0))
    yaw0 = est.estimate().euler_rad[2]
    t = est.t_us + 500_000                                      # 0.5 s gap > max_imu_gap_s
    est.process([ImuSample(t, (0.0, 0.0, 2.0), (0.0, 0.0, -G))])
    assert est.gaps == 1
    assert est.t_us == t
    assert abs(wrap_pi(est.estimate().euler_rad[2] - yaw0)) < 1e-9     # 2 rad/s x 0.5 s not integrated
    p_yaw = est.att_P[2, 2]
    est.predict_to(t + 1_000_000)                               # no IMU for 1 s: integrate 0.1 s at most
    assert wrap_pi(est.estimate().euler_rad[2] - yaw0) == pytest.approx(2.0 * CFG.max_imu_gap_s, abs=1e-6)
    assert est.att_P[2, 2] > p_yaw
    est.process([ImuSample(t + 1_000_000 + IMU_DT_US, (0.0, 0.0, 0.0), (0.0, 0.0, -G))])
    assert est.gaps == 2


def test_zero_and_negative_dt_are_harmless():
    est = SensorEstimator(CFG)
    _run(est, _static((0.0, 0.0, 0.0), duration_s=0.5, mag=False))
    t = est.t_us
    snap = _snapshot(est)
    est.predict_to(t)
    est.predict_to(t - 100)
    _assert_same(snap, _snapshot(est))
    before = est.estimate().euler_rad
    est.process([ImuSample(t, (5.0, 5.0, 5.0), (0.0, 0.0, -G))])   # same timestamp: nothing integrated
    assert est.t_us == t and est.late == 0
    assert est.estimate().euler_rad == pytest.approx(before, abs=1e-3)   # 5 rad/s x 5 ms would be 0.025


def test_set_actuators_is_a_no_op():
    est = SensorEstimator(CFG)
    snap = _snapshot(est)
    est.set_actuators((10.0, 0.1, 0.1, 0.1), 300.0)
    _assert_same(snap, _snapshot(est))


def test_covariances_stay_symmetric_positive_definite():
    est = SensorEstimator(CFG)
    _run(est, _stream(5.0, euler_fn=lambda t: (0.2 * math.sin(t), 0.1 * math.cos(2 * t), 0.3 * t),
                      rates_fn=lambda t: (0.2 * math.cos(t), 0.0, 0.3), alt_fn=lambda t: 0.0,
                      pos_fn=lambda t: (0.0, 0.0)))
    for p in (est.att_P, est.alt_P, est.hor_P):
        assert np.all(np.isfinite(p))
        assert np.abs(p - p.T).max() <= 1e-12 * np.abs(p).max()
        assert np.linalg.eigvalsh(0.5 * (p + p.T)).min() > 0.0


# ------------------------------------------------------------------------------------------- config
@pytest.mark.parametrize("key, value, expected", [
    ("gyro_noise_rad_s", -0.1, ["key 'estimator.sensor_ekf.gyro_noise_rad_s'", "in rad/s/sqrt(Hz) > 0",
                                "got -0.1"]),
    ("accel_update_every", 0, ["key 'estimator.sensor_ekf.accel_update_every'", "an integer within [1, 1000]"]),
    ("baro_std_m", "high", ["key 'estimator.sensor_ekf.baro_std_m'", "a number in m > 0", "(str)"]),
    ("max_imu_gap_s", 20, ["key 'estimator.sensor_ekf.max_imu_gap_s'", "within (0, 10]"]),
    ("declination", 0.1, ["key 'estimator.sensor_ekf.declination'", "unknown key", "allowed keys: gravity_m_s2"]),
])
def test_bad_sensor_ekf_value_names_the_file_and_key(tmp_path, key, value, expected):
    params = tmp_path / "params"
    shutil.copytree(PARAMS, params)
    path = params / "estimator.yaml"
    data = yaml.safe_load(path.read_text())
    data["sensor_ekf"][key] = value
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ConfigError) as info:
        load_config(params)
    msg = str(info.value)
    assert msg.startswith(str(path) + ": "), msg
    for part in expected:
        assert part in msg, (part, msg)


def test_missing_sensor_ekf_key_is_named(tmp_path):
    params = tmp_path / "params"
    shutil.copytree(PARAMS, params)
    path = params / "estimator.yaml"
    data = yaml.safe_load(path.read_text())
    del data["sensor_ekf"]["mag_std_rad"]
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ConfigError) as info:
        load_config(params)
    assert "key 'estimator.sensor_ekf.mag_std_rad'" in str(info.value) and "missing" in str(info.value)


def test_every_sensor_ekf_yaml_line_states_its_unit():
    lines = (PARAMS / "estimator.yaml").read_text().splitlines()
    start = lines.index(next(ln for ln in lines if ln.startswith("sensor_ekf:")))
    body = [ln for ln in lines[start + 1:] if ln.startswith("  ")]
    assert len(body) == len(dataclasses.fields(CFG))
    for ln in body:
        assert "#" in ln and "[" in ln.split("#", 1)[1] and "]" in ln.split("#", 1)[1], ln


# ------------------------------------------------------------------------------------------- kernels
def test_yaw_update_kernel_is_the_joseph_form():
    """The compiled heading update of P is the Joseph-form update written out in numpy (to rounding)."""
    from flightctl.estimation import sensor_kernels as sk

    rng = np.random.default_rng(3)
    for _ in range(200):
        a = rng.normal(size=(6, 6))
        p = a @ a.T * float(rng.uniform(1e-6, 1.0))
        y, r_mag = float(rng.normal(0.0, 0.2)), float(rng.uniform(1e-4, 1e-2))
        pc = p[:, 2].copy()
        sv = pc[2] + r_mag
        k = pc / sv
        k[0] = k[1] = 0.0
        kpc = np.outer(k, pc)
        expected = p - kpc - kpc.T + sv * np.outer(k, k)
        got, dx = sk.yaw_update(p, y, r_mag)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(dx, k * y, rtol=1e-12, atol=1e-15)


def _reference_estimate(st: list, mode: int, dt: float, g: tuple) -> tuple:
    """The estimate as the estimator computed it in Python floats before the kernel (flightctl.frames)."""
    from flightctl.estimation.sensor_ekf import _PITCH_LIMIT
    from flightctl.frames import body_rates_to_euler_rates, quaternion_multiply, quaternion_to_euler

    q, b, hr, al = tuple(st[0:4]), st[13:16], st[29:33], st[26:29]
    if mode == 0:
        pos, vel = (hr[0], hr[2], al[0]), (hr[1], hr[3], al[1])
    else:
        a_d = 0.0
        if mode == 1:
            h = 0.5 * dt
            q = quaternion_multiply(q, _rotvec_quat(h * (g[0] - b[0]), h * (g[1] - b[1]), h * (g[2] - b[2])))
            a_d = st[33]
        pos = (hr[0] + hr[1] * dt, hr[2] + hr[3] * dt, al[0] + al[1] * dt + 0.5 * a_d * dt * dt)
        vel = (hr[1], hr[3], al[1] + a_d * dt)
    roll, pitch, yaw = quaternion_to_euler(*q)
    yaw = wrap_pi(yaw)
    th = pitch if pitch < _PITCH_LIMIT else _PITCH_LIMIT
    th = th if th > -_PITCH_LIMIT else -_PITCH_LIMIT
    rates = body_rates_to_euler_rates(roll, th, g[0] - b[0], g[1] - b[1], g[2] - b[2])
    return (roll, pitch, yaw) + rates + pos + vel


def test_estimate_kernel_follows_the_frames_conventions():
    """The compiled estimate is the flightctl.frames formulas (quaternion to Euler, body to Euler rates, yaw
    wrap) to rounding, for random states (pitch near +-90 deg and yaw near +-180 deg included) in the three
    modes."""
    from flightctl.estimation import sensor_kernels as sk
    from flightctl.estimation.sensor_ekf import _rotation
    from flightctl.frames import euler_to_quaternion

    rng = np.random.default_rng(9)
    for k in range(600):
        st = np.zeros(sk.SIZE)
        pitch = float(rng.choice([rng.uniform(-1.5, 1.5), math.copysign(math.pi / 2 - 1e-9, rng.normal())]))
        q = euler_to_quaternion(float(rng.uniform(-3.2, 3.2)), pitch, float(rng.choice([rng.uniform(-3.2, 3.2), math.pi])))
        st[0:4], st[4:13] = q, _rotation(*q)
        st[13:16] = rng.normal(0.0, 0.02, 3)
        st[26:34] = rng.normal(size=8)
        g = tuple(rng.normal(0.0, 1.0 if k % 2 else 1e-6, 3).tolist())
        mode, dt = k % 3, float(rng.uniform(0.0, 0.1))
        got, want = np.array(sk.estimate(st, mode, dt, *g)), np.array(_reference_estimate(st.tolist(), mode, dt, g))
        want[2] = got[2] + wrap_pi(want[2] - got[2])           # yaw: +-pi are the same heading
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9, err_msg=str(k))


_GLUE_KERNELS = ("set_rotation", "_translate", "_accumulate_m", "imu_step", "coast", "imu_sample", "imu_hold",
                 "rotate_ned", "inject", "att_transition", "yaw_update", "estimate", "estimate_ahead",
                 "estimate_now")


def _python_kernels(monkeypatch):
    """Replace every compiled sensor kernel by its plain function (``py_func``), which then calls the
    other plain ones through the module's globals."""
    from flightctl.estimation import sensor_kernels as sk

    for n in _GLUE_KERNELS:
        monkeypatch.setattr(sk, n, getattr(sk, n).py_func)


def test_estimator_with_all_kernels_as_python_is_the_same(monkeypatch):
    """The whole estimator (IMU glue, estimate, estimate_at included) with the compiled kernels and with
    every kernel run by CPython (``py_func``, what an install without numba runs) ends in the same state and
    gives the same estimates, to rounding."""
    from flightctl.jit import JIT

    if not JIT:
        pytest.skip("numba is not compiling (the kernels already run as Python)")
    ticks = _stream(3.0, euler_fn=lambda t: (0.2 * math.sin(t), 0.1 * math.cos(2 * t), 0.5 * t),
                    rates_fn=lambda t: (0.2 * math.cos(t), -0.2 * math.sin(2 * t), 0.5),
                    alt_fn=lambda t: 0.5 * t, pos_fn=lambda t: (0.1 * t, -0.2 * t), gyro_bias=(0.01, -0.01, 0.02))
    gap = ticks[:200] + ticks[260:]                   # an IMU gap (coast) in the middle

    def run():
        est = SensorEstimator(CFG_BARO, yaw0_rad=0.4)
        out = []
        for tick in gap:
            est.process(tick)
            out.append((est.estimate(), est.estimate_at(est.t_us + 2500), est.estimate_at(est.t_us + 200_000),
                         est.converged(False), est.converged(True)))
        est.predict_to(est.t_us + 7000)
        est.predict_to(est.t_us + 70_000)
        return _snapshot(est) + (est.gaps, est.accel_skipped, dict(est.gate_resets)), out

    compiled = run()
    _python_kernels(monkeypatch)
    python = run()
    _assert_close(compiled[0], python[0])
    def flat(x):                                      # (the plain kernels give numpy scalars: as floats)
        if isinstance(x, (tuple, list)) or dataclasses.is_dataclass(x):
            return [flat(v) for v in (dataclasses.astuple(x) if dataclasses.is_dataclass(x) else x)]
        return x if isinstance(x, bool) else float(x)

    assert len(compiled[1]) == len(python[1])
    for k, (u, v) in enumerate(zip(compiled[1], python[1])):
        u, v = flat(u), flat(v)
        assert [type(a) for a in u] == [type(b) for b in v] and [a for a in u if isinstance(a, bool)] == \
            [b for b in v if isinstance(b, bool)], f"tick {k}"
        np.testing.assert_allclose(np.array(_floats(u)), np.array(_floats(v)), rtol=1e-12, atol=1e-12,
                                   equal_nan=True, err_msg=f"tick {k}")
    assert compiled[0][-3] == 1


# ------------------------------------------------------------------ re-initialisation (gap, restart)
def test_a_long_imu_gap_and_a_clock_restart_re_initialise_the_filters():
    from flightctl.config import load_config
    from flightctl.estimation.sensor_ekf import SensorEstimator
    from flightctl.types import BaroSample, ImuSample

    cfg = load_config(None).estimator.sensor_ekf
    est = SensorEstimator(cfg)
    level = ((0.0, 0.0, 0.0), (0.0, 0.0, -cfg.gravity_m_s2))
    t = 1_000_000
    for _ in range(500):                                  # 2 s level at 250 Hz, baro 0 m
        t += 4_000
        est.process([ImuSample(t, *level)] + ([BaroSample(t, 0.0)] if t % 100_000 == 0 else []))
    assert est.reinits == 0
    # 20 s without IMU, then the vehicle tilted 20 deg in roll and 4 m up: back from the sensors at once
    import math
    s, c = math.sin(math.radians(20.0)), math.cos(math.radians(20.0))
    tilted = ((0.0, 0.0, 0.0), (0.0, -cfg.gravity_m_s2 * s, -cfg.gravity_m_s2 * c))
    t += 20_000_000
    for _ in range(250):
        t += 4_000
        est.process([ImuSample(t, *tilted)] + ([BaroSample(t, 4.0)] if t % 100_000 == 0 else []))
    assert est.reinits == 1
    e = est.estimate()
    assert abs(math.degrees(e.euler_rad[0]) - 20.0) < 1.0 and abs(-e.pos_ned_m[2] - 4.0) < 0.3
    # the autopilot restarts: its clock goes back to 0.5 s; the samples are fused, not dropped as late
    late = est.late
    t = 500_000
    for _ in range(250):
        t += 4_000
        est.process([ImuSample(t, *level)] + ([BaroSample(t, 1.0)] if t % 100_000 == 0 else []))
    assert est.reinits == 2 and est.late == late and est.t_us == t
    e = est.estimate()
    assert abs(math.degrees(e.euler_rad[0])) < 1.0 and abs(-e.pos_ned_m[2] - 1.0) < 0.3
