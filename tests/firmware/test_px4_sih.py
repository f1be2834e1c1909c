"""flightctl against real PX4 SITL (SIH quadrotor x): the paper's profile in each output mode PX4 accepts,
the refusal of the one it does not and of a rates law unstable on PX4's identified rate loop, and what the companion sees of PX4's link (its own heartbeat heard, no
STATUSTEXT on an onboard link, PX4's extra messages framed, not garbage).

The firmware is found as tests/firmware/harness.py says (FLIGHTCTL_PX4_BIN, FLIGHTCTL_FIRMWARE_DIR,
../shared/firmware); without one these tests skip with the reason. Each flight takes a fresh PX4 instance
(about 5 s to boot) so that one flight's end (a landing, a failsafe) never starts the next; every instance
is stopped by its fixture.

One flight per output mode is shared by ``test_px4_flight_completes_safely`` (must pass) and
``test_px4_flight_meets_targets`` (the settling and overshoot targets; marked as failing until they are met,
so that it fails loudly the day it passes and the mark must go). The figures of five
consecutive flights per mode are in docs/real-drone.md with the command that reproduces them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from tests.firmware import harness

VEHICLE = ["--params-file", "vehicle=params/vehicles/px4-sih-quadx.yaml",
           "--params-file", "controller=params/vehicles/px4-sih-quadx-controller.yaml",
           "--params-file", "estimator=params/vehicles/px4-sih-quadx-estimator.yaml"]
#: EKF2's height settles for about 10 s after 'Ready for takeoff' (on the pad its z moved 0.1-0.2 m)
SETTLE_S = 8.0


@pytest.fixture
def px4(px4_build, tmp_path):
    fw = harness.start_px4(px4_build, tmp_path / "px4")
    try:
        yield fw
    finally:
        fw.stop()
        assert not fw.alive()


def _fly(fw, tmp_path, *args, timeout_s=150):
    out = tmp_path / "flight"
    proc = subprocess.run([sys.executable, "-m", "flightctl", "--connect", fw.url, "--record", str(out),
                           "--json", str(tmp_path / "s.json"), *args], capture_output=True, text=True,
                          timeout=timeout_s, cwd=harness.REPO)
    summary = json.loads((tmp_path / "s.json").read_text()) if (tmp_path / "s.json").exists() else None
    return proc, summary


def test_actuator_output_refused_before_arming_naming_firmware_and_mode(px4, tmp_path):
    proc, s = _fly(px4, tmp_path, "--output", "actuator", timeout_s=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if "refused" in ln and ln.startswith("flightctl:")]
    assert len(lines) == 1, proc.stdout
    assert "PX4 1." in lines[0] and "--output actuator" in lines[0] and "SET_ACTUATOR_CONTROL_TARGET" in lines[0]
    assert s is not None and not s["completed"] and s["setpoints_sent"] == 0
    assert "Arming" not in px4.log() and "armed" not in px4.log().lower().replace("disarmed", "")
    # the link as the companion saw it: its own onboard-controller heartbeat went out, PX4 sent no STATUSTEXT
    # to this (non-GCS) link, and nothing was garbage
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(tmp_path / "flight" / "flight.tlog"), dialect="common")
    ours = texts = 0
    while (msg := m.recv_match(blocking=False)) is not None:
        if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 245:
            ours += 1
            assert msg.type == 18 and msg.autopilot == 8
        elif msg.get_type() == "STATUSTEXT" and msg.get_srcSystem() != 245:
            texts += 1
    assert ours >= 1 and texts == 0, (ours, texts)
    assert s["link"]["rx_garbage_bytes"] == 0


#: the paper vehicle's roll law, the bundled controller's (flightctl flies PX4's rate loop with other gains)
PAPER_ROLL_LAW = ("--set", "controller.axes.roll.lambda_per_s=16", "--set", "controller.axes.roll.k=20",
                  "--set", "controller.axes.roll.boundary_layer=0.3")


def test_rates_with_a_law_unstable_on_px4s_identified_loop_refused_before_arming(px4, tmp_path):
    """The PX4 SIH vehicle file (its identified rate loop) with the paper vehicle's roll law set explicitly (it
    wins over the gains flightctl flies PX4's rate loop with), which is unstable on that loop
    (flightctl.control.loop_margin; PX4's first flights with it flipped): refused on real PX4 before anything
    is armed or streamed, one line, exit 2."""
    proc, s = _fly(px4, tmp_path, "--output", "rates", *VEHICLE[:2], *PAPER_ROLL_LAW, timeout_s=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("flightctl: --output rates refused")]
    assert len(lines) == 1, proc.stdout
    assert "roll law" in lines[0] and "identified on PX4" in lines[0] and "unstable" in lines[0]
    assert s is not None and not s["completed"] and s["refused"] and s["setpoints_sent"] == 0
    assert "Arming" not in px4.log() and "armed" not in px4.log().lower().replace("disarmed", "")


@pytest.fixture(scope="module", params=["rates", "attitude"])
def px4_flight(request, px4_build, tmp_path_factory):
    """One flight of the paper's profile per output mode, on a fresh PX4 SIH (stopped afterwards); the tests
    below read its summary."""
    tmp = tmp_path_factory.mktemp(f"px4-{request.param}")
    fw = harness.start_px4(px4_build, tmp / "px4")
    try:
        time.sleep(SETTLE_S)
        proc, s = _fly(fw, tmp, "--output", request.param, *VEHICLE)
    finally:
        fw.stop()
    assert not fw.alive()
    return request.param, proc, s


def test_px4_flight_completes_safely(px4_flight):
    """Flown, not crashed, landed and disarmed, tilt within 20 deg; PX4's extra messages framed, not garbage."""
    output, proc, s = px4_flight
    text = proc.stdout + proc.stderr
    assert s is not None, text
    assert s["link"]["rx_garbage_bytes"] == 0, s["link"]
    assert s["completed"] and s["failsafe"] is None and not s.get("crashed"), text[-3000:]
    assert "landed and disarmed" in s["message"]
    assert s["peak_tilt_deg"] <= 20.0, s["peak_tilt_deg"]


@pytest.mark.xfail(strict=True, reason="not met on PX4 SIH with its default simulated GPS: on PX4's estimate, "
                   "north/east settle in 4.7-10 s or never with every loop flown; and on the vehicle they are out of "
                   "reach by a bound that holds for any controller: PX4's estimate moved 0.11-0.34 m (the larger "
                   "of north and east) against SIH's truth within the targets' window (3-10 s) in 13 of 13 flights, "
                   "so the estimate and the vehicle cannot both stay in the 5 cm band (that needs <= 10 cm). The "
                   "cause is EKF2 filtering SIH's white GPS error (0.2 m per 8 Hz fix): python -m "
                   "tests.firmware.px4_gps, python -m tests.firmware.px4_truth --bound; docs/real-drone.md, Real "
                   "PX4, where the wander comes from")
def test_px4_flight_meets_targets(px4_flight):
    """The targets of the paper's profile: 5 % band by 3.0 s and overshoot <= 5 % on north, east, altitude."""
    output, proc, s = px4_flight
    assert s is not None and s["completed"]
    for axis in ("north", "east", "alt"):
        assert s["overshoot_pct"][axis] <= 5.0, (axis, s["overshoot_pct"])
        t = s["settle_5pct_s"][axis]
        assert t is not None and t <= 3.0, (axis, s["settle_5pct_s"])
