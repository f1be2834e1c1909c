"""flightctl identify against real firmware (PX4 SIH, ArduCopter SITL), at real time: one
identification flight per firmware. Each must fly within its limits, land, and write a vehicle file
whose measurements are physically plausible for that autopilot."""

from __future__ import annotations

import json

import pytest

from flightctl.cli import main
from flightctl.config import load_config
from tests.firmware import harness


def _identify(tmp_path, url):
    out, js = tmp_path / "vehicle.yaml", tmp_path / "identify.json"
    rc = main(["identify", "--connect", url, "--out", str(out), "--json", str(js), "--record", str(tmp_path / "rec")])
    s = json.loads(js.read_text()) if js.exists() else {}
    return rc, s, out


def _check(rc, s, out, autopilot, hover_range, tau_range):
    assert rc == 0, s
    r = s["result"]
    assert r["completed"] and r["abort"] is None and s["failsafe"] is None
    assert s["autopilot"] == autopilot
    assert r["max_tilt_deg"] <= 10.0
    assert 1.0 <= r["alt_range_m"][0] and r["alt_range_m"][1] <= 2.0
    assert hover_range[0] <= r["hover_thrust"] <= hover_range[1]
    # the thrust curve's zero crossing agrees with the hold's mean
    assert r["hover_thrust_fit"] == pytest.approx(r["hover_thrust"], abs=0.03)
    for axis in ("roll", "pitch"):
        f = r["rate_fits"][axis]
        assert tau_range[0] <= f["tau_s"] <= tau_range[1], (axis, f)
        assert 0.7 <= f["gain"] <= 1.3 and f["r2"] >= 0.6, (axis, f)
    for axis in ("roll", "pitch"):
        # attitude setpoints: the autopilot's own attitude loop (PX4 MC_ROLL_P 4 /s, ArduPilot's input shaping)
        f = r["attitude_fits"][axis]
        assert 0.05 <= f["tau_s"] + f["delay_s"] <= 0.6, (axis, f)
        assert 0.7 <= f["gain"] <= 1.3 and f["r2"] >= 0.6, (axis, f)
    for name in ("ATTITUDE", "HIGHRES_IMU", "LOCAL_POSITION_NED"):
        assert r["telemetry_hz"].get(name, 0) >= 20, r["telemetry_hz"]
    assert r["clock_lag_ms"] is not None
    ident = load_config(files={"vehicle": out}).vehicle.identification
    assert ident.autopilot == autopilot and ident.firmware != "unknown"
    assert ident.attitude_tau_s is not None and len(ident.attitude_tau_s) == 2
    return r


def test_identify_px4_sih(px4_build, tmp_path):
    with harness.start_px4(px4_build, tmp_path / "px4") as fw:
        rc, s, out = _identify(tmp_path, fw.url)
    _check(rc, s, out, "PX4", (0.35, 0.65), (0.02, 0.25))


def test_identify_arducopter(arducopter, tmp_path):
    """On the session's ArduCopter (tests/firmware/shared.py: handed over disarmed on the pad, armable, with its
    boot parameters)."""
    rc, s, out = _identify(tmp_path, arducopter.url)
    _check(rc, s, out, "ArduPilot", (0.25, 0.55), (0.01, 0.25))
