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
    res = replay_file(TLOG, _loader, ReplayOptions(estimator="raw"))
    assert not any("missing message types" in w for w in res.warnings), res.warnings
    assert res.info["imu_source"] == "RAW_IMU" and 49.0 < res.info["imu_rate_hz"] < 51.0
    c = compare_result(res)
    assert c["samples"] > 300 and c["window"].startswith("flight")
    assert c["roll_deg"]["rms"] < 1.5 and c["pitch_deg"]["rms"] < 1.5
    assert c["alt_m"]["rms"] < 0.5


def test_a_radio_rate_imu_is_named_in_one_line_and_no_figures_are_printed(tmp_path, capsys):
    path = _decimated(tmp_path, 5)
    rc = main(["replay", str(path), "--estimator", "raw", "--compare", "--quiet", "--out", str(tmp_path / "o")])
    out = capsys.readouterr()
    lines = [ln for ln in (out.out + out.err).splitlines() if "too low" in ln]
    assert lines == ["warning: IMU rate 10.0 Hz (RAW_IMU) is too low for the 'raw' estimator, which needs at "
                     "least 20 Hz: its estimate is not compared"]
    assert "RMS" not in out.out and "reference samples" not in out.out
    assert "1000000000" not in out.out + out.err
    assert rc == 0


@pytest.mark.parametrize("strip", [(27, 116, 129, 26), (29, 137, 143)], ids=["no-imu", "no-pressure"])
def test_a_log_without_imu_or_pressure_gives_no_figures_and_no_billion_seconds(tmp_path, capsys, strip):
    data = TLOG.read_bytes()
    out = bytearray()
    for r in scan_tlog(data).records:
        if r.msgid not in strip:
            out += data[r.offset:r.offset + 8 + len(r.packet)]
    p = tmp_path / "stripped.tlog"
    p.write_bytes(bytes(out))
    rc = main(["replay", str(p), "--estimator", "raw", "--compare", "--quiet", "--out", str(tmp_path / "o")])
    o = capsys.readouterr()
    assert "missing message types for the 'raw' estimator" in o.err
    assert "RMS" not in o.out and "1000000000" not in o.out + o.err
    assert "no figures: the 'raw' estimator did not run" in o.out
    assert rc == 0
