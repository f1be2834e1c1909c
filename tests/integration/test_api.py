"""flightctl.api: fly from a script; the control rate is one value; the example runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flightctl import api
from flightctl.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_rate_sets_the_tick_and_the_super_twisting_step_together(tmp_path):
    """--rate 100 with super-twisting: the companion ticks every 10 ms and the controller integrates 10 ms steps
    (before, the tick followed --rate and the step sim.control_rate_hz, 5 ms), the SITL's lockstep period is the
    same, and the summary reports the loop rate that really ran."""
    params = api.load_params(overrides=["controller.switching=super_twisting"], rate_hz=100)
    with api.connect(params, sitl="in-process") as vehicle:
        flight = vehicle.flight("short", record_dir=tmp_path / "rec", log=lambda line: None)
        summary = flight.run()
    comp = flight.companion
    assert summary.completed, summary.message
    assert comp.core.controller.cfg.switching == "super_twisting"
    assert comp.period_s == pytest.approx(0.01) and comp.core.dt_s == pytest.approx(0.01)
    assert summary.loop_rate_hz == pytest.approx(100.0, rel=1e-6)
    meta = json.loads((tmp_path / "rec" / "flight.meta.json").read_text())["options"]
    assert meta["rate_hz"] == 100.0 and "sim.control_rate_hz=100.0" in meta["param_overrides"]

    # the recording replays packet for packet: the replay rebuilds the same rate from the meta file
    from flightctl.replay.run import ReplayOptions, replay_file

    def loader(recorded):
        return api.load_params(overrides=recorded).cfg

    res = replay_file(tmp_path / "rec" / "flight.tlog", loader, ReplayOptions(out_dir=tmp_path / "replay"))
    sp = res.setpoints
    assert sp["compared"] == "bytes" and sp["recorded"] > 500
    assert sp["mismatched"] == sp["missed"] == sp["extra"] == 0


@pytest.mark.parametrize("rate", [50, 100])
def test_cli_rate_is_honoured_and_reported(tmp_path, capsys, rate):
    out = tmp_path / "s.json"
    rc = main(["--in-process", "--profile", "short", "--rate", str(rate), "--no-record", "-q", "--json", str(out)])
    s = json.loads(out.read_text())
    assert rc == 0 and s["completed"], s["message"]
    assert s["loop_rate_hz"] == pytest.approx(rate, rel=1e-6)
    assert f"loop {rate} Hz" in capsys.readouterr().out


def test_api_rejects_what_it_cannot_do_before_starting():
    with pytest.raises(api.UsageError, match="control rate"):
        api.load_params(rate_hz=0)
    with pytest.raises(api.UsageError, match="sitl="):
        api.connect(url="udpin:127.0.0.1:0", sitl="in-process")
    with api.connect(sitl="in-process") as vehicle:
        with pytest.raises(api.UsageError, match="unknown mission profile"):
            vehicle.flight("nosuch")
        with pytest.raises(api.UsageError, match="dry run"):
            vehicle.flight(dry_run=True)


def test_the_example_flies_from_python(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(ROOT)
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "fly_from_python.py"), "--profile", "short",
                        "--switching", "super_twisting"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "completed: True (mission completed: landed and disarmed)" in r.stdout
    assert "loop rate: 200 Hz" in r.stdout and "5 % settling time [s]: north" in r.stdout


def test_a_stop_before_the_mission_flies_is_exit_130_and_nothing_is_armed():
    with api.connect(sitl="in-process") as vehicle:
        flight = vehicle.flight("short", log=lambda line: None)
        flight.companion.stop_requests = 1          # Ctrl-C while waiting for the autopilot
        summary = flight.run(handle_signals=False)
    assert not summary.completed and summary.failsafe is None
    assert "stopped by the operator" in summary.message
    assert flight.companion.summary.setpoints_sent == 0
    assert api.exit_code(summary, interrupted=True) == 130
    assert api.exit_code(summary) == 1


def test_verbose_and_quiet(capsys):
    assert main(["--in-process", "--profile", "short", "--no-record", "-q"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 2 and out[0] == "mission completed: landed and disarmed" and out[1].startswith("settle 5% N/E/alt")
    assert main(["--in-process", "--profile", "short", "--no-record", "-v", "--set", "vehicle.mass_kg=1.5"]) == 0
    out = capsys.readouterr().out
    assert "params vehicle: " in out and "overrides: vehicle.mass_kg=1.5 sitl.autopilot=px4" in out
    assert "offboard: flying profile 'short'" in out and "tick jitter [ms]" in out


def test_a_flight_outside_the_missions_limits_is_not_completed():
    """The same lockstep flight completes within the default limits and does not with a 1 mm box margin: its
    small overshoot then leaves the box. The failsafe's mission-box row sees it in flight (the same limit,
    flightctl.safety.limits.box_excursion) and lands the vehicle, and the summary says so; exit code 3 (a
    failsafe)."""
    from flightctl.safety.limits import MissionLimits

    summaries = []
    for limits in (None, MissionLimits(max_excursion_m=0.001)):
        with api.connect(sitl="in-process") as vehicle:
            summaries.append(vehicle.fly("short", log=lambda line: None, limits=limits))
    ok, tight = summaries
    assert ok.completed, ok.message
    assert not tight.completed and not tight.crashed
    assert tight.failsafe.startswith("left the mission's box by"), tight.failsafe
    assert tight.message.startswith("failsafe: left the mission's box by") and "landed and disarmed" in tight.message
    assert api.exit_code(tight) == 3
