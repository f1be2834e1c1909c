"""The companion's release from the pad on the bundled ArduPilot (lockstep, in process): like ArduCopter it has
no ALTITUDE, so the companion takes its altitude from LOCAL_POSITION_NED and holds the vehicle level on the pad
until that reads lift-off (docs/real-drone.md, ArduPilot's start). The mission's north/east steps wait for it."""

from __future__ import annotations

import json
import re

import pytest

from flightctl.cli import main

AXES = ("north", "east", "alt")
#: ArduCopter's EKF-like position output of the imitation (sitl.estimate), as smooth as the firmware's
FUSED = "sitl.ardupilot.ekf_time_constant_s=5"
#: its raw sensors instead (a barometer's 5 cm of noise in LOCAL_POSITION_NED)
RAW = "sitl.ardupilot.ekf_time_constant_s=0"


def _fly(tmp_path, capsys, *args):
    out = tmp_path / "summary.json"
    rc = main(["--in-process", "--no-record", "--autopilot", "ardupilot", *args, "--json", str(out)])
    text = capsys.readouterr()
    return rc, json.loads(out.read_text()), text.out + text.err


def _liftoff_s(log: str) -> float:
    m = re.search(r"lift-off at mission time ([0-9.]+) s", log)
    assert m, log
    return float(m.group(1))


@pytest.mark.parametrize("output", ["rates", "attitude"])
def test_release_from_the_pad_meets_the_targets_on_the_smooth_estimate(tmp_path, capsys, output):
    """Before the north/east steps waited for lift-off, the reference ran 0.6 s ahead while the vehicle was held
    on the pad, and its release caught it up near the tilt clamp: rates 23.9 deg (north 2.46 s), attitude 21.9 deg
    (2.68 s); with ALTITUDE (no hold) 14.3 / 16.1 deg. Now 14.7 / 16.0 deg, north 2.42 / 2.36 s."""
    rc, s, log = _fly(tmp_path, capsys, "--output", output, "--set", FUSED)
    assert rc == 0 and s["completed"] and s["failsafe"] is None, s["message"]
    assert "ALTITUDE request DENIED: using LOCAL_POSITION_NED" in log
    assert s["peak_tilt_deg"] <= 20.0, s["peak_tilt_deg"]
    assert "lift-off: the north/east steps start now" in log
    assert 0.3 < _liftoff_s(log) < 1.2                   # (the spool-up's climb off the pad)
    for ax in AXES:
        assert s["settle_5pct_s"][ax] is not None and s["settle_5pct_s"][ax] <= 3.0, s["settle_5pct_s"]
        assert s["overshoot_pct"][ax] <= 5.0, s["overshoot_pct"]


def test_lift_off_is_not_read_in_a_noisy_altitudes_noise(tmp_path, capsys):
    """With its raw sensors the imitation's LOCAL_POSITION_NED is a barometer (5 cm of noise): 8 cm above the first
    sample was read at mission time 0.03 s, with the vehicle on the pad. Judged against the pad's own noise
    (4 sigma), lift-off is read once the vehicle climbs (0.80 s)."""
    rc, s, log = _fly(tmp_path, capsys, "--output", "rates", "--set", RAW)
    assert rc == 0 and s["completed"], s["message"]
    assert _liftoff_s(log) > 0.3


def test_lift_off_is_read_with_an_estimator_that_has_no_ground_model(tmp_path, capsys):
    """The raw-sensor estimator has no ground model to leave: lift-off was read only for an estimator that had
    one, so on ArduPilot without ALTITUDE this flight stayed held level, its north/east steps never started."""
    rc, s, log = _fly(tmp_path, capsys, "--output", "rates", "--estimator", "sensor_ekf")
    assert "lift-off: the north/east steps start now" in log
    assert 0.3 < _liftoff_s(log) < 1.2
    assert rc == 0 and s["completed"], s["message"]
