"""Recovery after a sensor gap: 20 s of IMU records cut out of log171.bin (tests/data/logs) at 120-140 s,
replayed with the raw-sensor estimator. The gap is warned about with its time and length; the
estimator re-initialises (tilt from the accelerometer, altitude from the barometer, yaw from the
magnetometer) and is back within 3 deg roll/pitch and 0.5 m of the uninterrupted replay's estimate
10 s after the gap; --compare reports the error after the fault as well."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from flightctl.config import load_config
from flightctl.replay.run import ReplayOptions, compare_result, replay_file

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit"))
from test_logs_damage import DFLOG, _cut_imu  # noqa: E402


def _loader(extra):
    return load_config(None, overrides=list(extra))


def test_back_within_3_deg_and_half_a_metre_10_s_after_a_20_s_imu_gap(tmp_path):
    cut = tmp_path / "cut.bin"
    _cut_imu(DFLOG, cut, 120.0, 140.0)
    a = replay_file(cut, _loader, ReplayOptions(estimator="sensor_ekf"))
    b = replay_file(DFLOG, _loader, ReplayOptions(estimator="sensor_ekf"))
    assert any("no IMU sample for 20.0" in w for w in a.warnings)
    ta, tb = a.ticks["t_us"], b.ticks["t_us"]
    after = (ta >= 150_000_000) & (ta <= 200_000_000)            # from 10 s after the gap on
    eb = np.column_stack([np.interp(ta[after], tb, np.unwrap(b.ticks["euler_rad"][:, k])) for k in range(2)])
    d = np.degrees(np.abs((a.ticks["euler_rad"][after, :2] - eb + np.pi) % (2 * np.pi) - np.pi))
    assert d.max() < 3.0, d.max(axis=0)
    dalt = np.abs(a.ticks["alt_m"][after] - np.interp(ta[after], tb, b.ticks["alt_m"]))
    assert dalt.max() < 0.5, dalt.max()
    c = compare_result(a)
    gap_faults = [f for f in c["faults"] if f.get("during_sensor_gap")]
    assert gap_faults and c["estimator_faults"] == 0               # reported, but the gap's, not a failure
    assert c["after_fault"] is not None and c["after_fault"]["window_s"][0] > 125.0


def _at_rest_truth(path, t0_s: float, t1_s: float) -> tuple:
    """From the log's own IMU and barometer records, t0..t1 [s] (the vehicle lying still after its crash):
    the tilt the accelerometer gives (roll, pitch [rad], from the mean specific force) and the mean barometric
    altitude [m]."""
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(path))
    acc, alt = [], []
    while True:
        m = log.recv_match(type=["IMU", "BARO"])
        if m is None:
            break
        t = m.TimeUS * 1e-6 if "TimeUS" in m.get_fieldnames() else m.TimeMS * 1e-3   # (Copter 3.3: TimeMS)
        if t0_s <= t <= t1_s:
            (acc.append((m.AccX, m.AccY, m.AccZ)) if m.get_type() == "IMU" else alt.append(m.Alt))
    fx, fy, fz = np.mean(acc, axis=0)
    return float(np.arctan2(-fy, -fz)), float(np.arctan2(fx, np.hypot(fy, fz))), float(np.mean(alt))


def test_after_the_crash_tumble_back_within_3_deg_and_half_a_metre():
    """log171's vehicle crashes at 238.9 s: it tumbles with the gyro past its 2000 deg/s range and ends upside
    down at 241.5 s. The raw estimator re-initialises (flightctl.estimation.tumble): from 246 s on its tilt is
    within 3 deg of the accelerometer's and its altitude within 0.5 m of the barometer's. Before, it was 10-15
    deg off in pitch for 8 s and its altitude went up and down by 10 m (the gravity and barometer gates
    rejecting, then resetting)."""
    r = replay_file(DFLOG, _loader, ReplayOptions(estimator="sensor_ekf", t_start_s=200.0))
    roll, pitch, baro = _at_rest_truth(DFLOG, 246.0, 254.0)
    t = r.ticks["t_us"]
    rest = (t >= 246_000_000) & (t <= 254_000_000)
    assert rest.sum() > 1000
    e = r.ticks["euler_rad"][rest]
    # the angle between the estimate's and the accelerometer's body-down direction (wrap-safe at 180 deg roll)
    def down(rl, pt):
        return np.column_stack([-np.sin(pt), np.sin(rl) * np.cos(pt), np.cos(rl) * np.cos(pt)])
    cos_err = np.clip(np.sum(down(e[:, 0], e[:, 1]) * down(np.array([roll]), np.array([pitch])), axis=1), -1, 1)
    assert abs(abs(np.degrees(roll)) - 180.0) < 5.0                 # it is upside down
    err_deg = np.degrees(np.arccos(cos_err))
    assert err_deg.max() < 3.0, err_deg.max()
    dalt = np.abs(r.ticks["alt_m"][rest] - baro)
    assert dalt.max() < 0.5, dalt.max()


def test_the_kf_estimator_never_goes_nan_after_the_crash():
    """log171, whole log, --estimator kf: through the crash's gimbal lock (pitch past 90 deg) the Euler-rate
    rows and the gate's reopened variances (1e28) took the filter to a roll of -1.5e30 rad, then NaN, and every
    setpoint after it was lost to a LinAlgError. Now it re-initialises from the newest measurements
    (KalmanEstimator._reinit): every tick's estimate is finite, and at rest after the crash its altitude is
    within 0.5 m of the barometer's."""
    lines: list = []
    r = replay_file(DFLOG, _loader, ReplayOptions(estimator="kf"), log=lines.append)
    for key in ("euler_rad", "alt_m"):
        assert np.isfinite(r.ticks[key]).all(), key
    assert not any("not sent" in ln for ln in lines)
    _, _, baro = _at_rest_truth(DFLOG, 246.0, 254.0)
    t = r.ticks["t_us"]
    rest = (t >= 246_000_000) & (t <= 254_000_000)
    assert rest.sum() > 1000 and np.abs(r.ticks["alt_m"][rest] - baro).max() < 0.5
