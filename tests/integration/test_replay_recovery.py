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
    a = replay_file(cut, _loader, ReplayOptions(estimator="raw"))
    b = replay_file(DFLOG, _loader, ReplayOptions(estimator="raw"))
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
