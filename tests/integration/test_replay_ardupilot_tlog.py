"""A .tlog a ground station recorded from a real ArduCopter (the firmware's own SITL, tests/data/logs,
see SOURCES.md): ArduPilot streams RAW_IMU / SCALED_IMU2 and SCALED_PRESSURE, not HIGHRES_IMU and
ALTITUDE. The raw-sensor estimator runs on them; at radio rates (10 Hz) it says the IMU is too slow,
in one line with both rates, and no figure is printed for an estimator that did not run."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightctl.cli import main
from flightctl.config import load_config
from flightctl.io.tlog import scan_tlog
from flightctl.replay.run import ReplayOptions, compare_result, replay_file

TLOG = Path(__file__).resolve().parents[1] / "data" / "logs" / "ardupilot_copter47_sitl_guided_raw_imu_50hz.tlog"
_IMU_AND_PRESSURE = (27, 116, 129, 26, 29, 137, 143)


def _loader(extra):
    return load_config(None, overrides=list(extra))


def _decimated(tmp_path: Path, keep_every: int) -> Path:
    """The log with only every n-th IMU and pressure record: what a 10 Hz telemetry radio gives."""
    data = TLOG.read_bytes()
    out, seen = bytearray(), {}
    for r in scan_tlog(data).records:
        if r.msgid in _IMU_AND_PRESSURE:
            seen[r.msgid] = seen.get(r.msgid, 0) + 1
            if seen[r.msgid] % keep_every:
                continue
        out += data[r.offset:r.offset + 8 + len(r.packet)]
    p = tmp_path / f"radio_{keep_every}.tlog"
    p.write_bytes(bytes(out))
    return p


def test_raw_estimator_on_ardupilot_raw_imu_and_scaled_pressure():
    res = replay_file(TLOG, _loader, ReplayOptions(estimator="sensor_ekf"))
    assert not any("missing message types" in w for w in res.warnings), res.warnings
    assert res.info["imu_source"] == "RAW_IMU" and 49.0 < res.info["imu_rate_hz"] < 51.0
    c = compare_result(res)
    assert c["samples"] > 300 and c["window"].startswith("flight")
    assert c["roll_deg"]["rms"] < 1.5 and c["pitch_deg"]["rms"] < 1.5
    assert c["alt_m"]["rms"] < 0.5


def test_a_radio_rate_imu_is_named_in_one_line_and_no_figures_are_printed(tmp_path, capsys):
    path = _decimated(tmp_path, 5)
    rc = main(["replay", str(path), "--estimator", "sensor_ekf", "--compare", "--quiet", "--out", str(tmp_path / "o")])
    out = capsys.readouterr()
    lines = [ln for ln in (out.out + out.err).splitlines() if "too low" in ln]
    assert lines == ["warning: IMU rate 10.0 Hz (RAW_IMU) is too low for the 'sensor_ekf' estimator, which needs at "
                     "least 20 Hz: its estimate is not compared"]
    assert "RMS" not in out.out and "reference samples" not in out.out
    assert "1000000000" not in out.out + out.err
    assert rc == 0


@pytest.mark.parametrize("strip", [(27, 116, 129, 26)], ids=["no-imu"])
def test_a_log_without_imu_gives_no_figures_and_no_billion_seconds(tmp_path, capsys, strip):
    data = TLOG.read_bytes()
    out = bytearray()
    for r in scan_tlog(data).records:
        if r.msgid not in strip:
            out += data[r.offset:r.offset + 8 + len(r.packet)]
    p = tmp_path / "stripped.tlog"
    p.write_bytes(bytes(out))
    rc = main(["replay", str(p), "--estimator", "sensor_ekf", "--compare", "--quiet", "--out", str(tmp_path / "o")])
    o = capsys.readouterr()
    assert "missing message types for the 'sensor_ekf' estimator" in o.err
    assert "RMS" not in o.out and "1000000000" not in o.out + o.err
    assert "no figures: the 'sensor_ekf' estimator did not run" in o.out
    assert rc == 0


def test_foreign_log_has_no_mission_metrics_and_its_figures_no_mission(tmp_path, capsys):
    """A pilot-flown log never flew the paper mission: the JSON has no settling/overshoot/rms_ss, and the
    figures are the dry run's own (our estimate and the autopilot's on the log's clock), not the flight
    figures with the mission's 1 m reference and final target."""
    import json

    rc = main(["replay", str(TLOG), "--estimator", "sensor_ekf", "--compare", "--quiet", "--out", str(tmp_path / "o"),
               "--plot", str(tmp_path / "fig"), "--json", str(tmp_path / "s.json")])
    out = capsys.readouterr().out
    d = json.loads((tmp_path / "s.json").read_text())
    assert not any(k in d for k in ("settle_5pct_s", "overshoot_pct", "rms_ss_m"))
    assert d["mission_metrics"].startswith("not reported: a dry run")
    names = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert names == ["replay_altitude.png", "replay_attitude.png", "replay_compare.png"]
    assert "replay_position.png" not in out and rc == 0


def test_roll_is_unwrapped_across_180_deg():
    import numpy as np

    from flightctl.replay.figures import unwrap_deg

    a = np.radians([170.0, 179.0, -179.0, -170.0])
    assert unwrap_deg(a) == pytest.approx([170.0, 179.0, 181.0, 190.0])
