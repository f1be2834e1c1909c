"""flightctl against real ArduCopter SITL (found as tests/firmware/harness.py says; skipped with the reason when
there is none): the paper profile with rate and with attitude setpoints, meeting the flight targets, over the
firmware's TCP link and over a serial line (a socat pty pair on ArduCopter's SERIAL1), and the refusal of
actuator setpoints before arming.

The session's one ArduCopter instance (it boots in about 40 s) serves these tests, as it serves the conformance
probe and identify: the ``arducopter`` fixture (tests/firmware/shared.py) hands it over disarmed on the pad, in
its boot mode, with its boot parameters and a fresh link, as a real companion would find it. One flight per
output mode here (the CI budget); ``python -m tests.firmware.arducopter --flights 5`` flies the five-flight
series of docs/real-drone.md.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.firmware.arducopter import REPO, autopilot_figures, figure_failures, fly, target_failures

#: the output modes flown against the targets here; every other mode of flightctl is refused on ArduCopter
FLOWN_OUTPUTS = ("rates", "attitude")


def _flight(fw, output, tmp_path, url=None):
    rc, s, text = fly(url or fw.url, output, tmp_path)
    assert s is not None, text[-3000:]
    return rc, s, text


def _assert_targets(s, text, rec_dir):
    """The targets of a flight, as flightctl measured it (its estimate, on its ticks) and as the autopilot
    itself saw it (its LOCAL_POSITION_NED and ATTITUDE on its own timestamps: a loaded machine's late ticks do
    not enter them)."""
    assert target_failures(s) == [], text[-3000:]
    ap = autopilot_figures(rec_dir)
    assert figure_failures(ap) == [], (ap, text[-3000:])


def test_every_output_mode_is_flown_here_or_refused_by_arducopter():
    from flightctl.autopilots import ardupilot as apm
    from flightctl.companion import OUTPUTS

    assert set(OUTPUTS) == set(FLOWN_OUTPUTS) | set(apm.REFUSED_OUTPUTS)
    assert not set(FLOWN_OUTPUTS) & set(apm.REFUSED_OUTPUTS)


def test_rates_flight_meets_the_targets(arducopter, tmp_path):
    rc, s, text = _flight(arducopter, "rates", tmp_path)
    _assert_targets(s, text, tmp_path / "rec")
    assert rc == 0 and s["autopilot"] == "ArduPilot"
    # what the companion negotiated, in one line each
    assert "ALTITUDE request DENIED: using LOCAL_POSITION_NED (32) -z" in text
    assert "EXTENDED_SYS_STATE left ON_GROUND" in text


def test_attitude_flight_meets_the_targets(arducopter, tmp_path):
    rc, s, text = _flight(arducopter, "attitude", tmp_path)
    _assert_targets(s, text, tmp_path / "rec")
    assert rc == 0
    # every attitude setpoint used all of the body-rate fields or none (ArduCopter drops the others)
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(tmp_path / "rec" / "flight.tlog"))
    masks = set()
    while (msg := m.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        masks.add(msg.type_mask & 7)
    assert masks and masks <= {0, 7}, masks


def test_actuator_output_is_refused_before_arming(arducopter, tmp_path):
    rc, s, text = _flight(arducopter, "actuator", tmp_path)
    assert rc == 2 and not s["completed"] and s["refused"]
    lines = [ln for ln in text.splitlines() if "does not accept --output actuator" in ln]
    assert lines and "ArduPilot" in lines[0] and "actuator" in lines[0]
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(tmp_path / "rec" / "flight.tlog"))
    sent = []
    while (msg := m.recv_match(type=["COMMAND_LONG", "SET_ACTUATOR_CONTROL_TARGET", "SET_ATTITUDE_TARGET"])) is not None:
        if msg.get_srcSystem() == 245:
            sent.append(msg.get_type() if msg.get_type() != "COMMAND_LONG" else msg.command)
    assert 400 not in sent and "SET_ACTUATOR_CONTROL_TARGET" not in sent, sent


def test_rates_flight_over_a_serial_line(arducopter, arducopter_pty, tmp_path):
    """The companion on a UART: ArduCopter's SERIAL1 at 921600 baud through a pty pair."""
    if arducopter_pty is None:
        pytest.skip("socat is not installed (apt-get install socat)")
    _, companion_end = arducopter_pty
    rc, s, text = _flight(arducopter, "rates", tmp_path, url=f"{companion_end},921600")
    _assert_targets(s, text, tmp_path / "rec")
    assert rc == 0 and s["link"]["rx_messages"] > 1000


def test_kill_9_of_the_companion_in_flight_leaves_the_vehicle_level_and_holding(arducopter, tmp_path):
    """Issue 17 F7 on the real firmware: flightctl (rates output) is killed with SIGKILL in the hover; ArduPilot
    holds the last setpoint for GUID_TIMEOUT (0.2 s, set by flightctl), then levels and holds its altitude."""
    import signal

    from pymavlink import mavutil

    from tests.firmware.arducopter import VEHICLE_ARGS

    cmd = [sys.executable, "-u", "-m", "flightctl", "--connect", arducopter.url, "--output", "rates", *VEHICLE_ARGS,
           "--no-record"]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    out = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            ln = proc.stdout.readline()
            if not ln:
                break
            out.append(ln)
            if "mission starts" in ln:
                break
        assert any("mission starts" in ln for ln in out), "".join(out)
        time.sleep(5.0)                      # in the hover at 1 m, on the way north-east
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
        proc.stdout.close()
    m = mavutil.mavlink_connection(arducopter.url, source_system=250, source_component=190)
    try:
        assert m.wait_heartbeat(timeout=10) is not None
        for mid in (30, 32):
            m.mav.command_long_send(m.target_system, m.target_component, 511, 0, mid, 50_000, 0, 0, 0, 0, 0)
        tilt, heights, texts, armed = [], [], [], []
        end = time.monotonic() + 8.0
        while time.monotonic() < end:
            msg = m.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "STATUSTEXT", "HEARTBEAT"], blocking=True,
                               timeout=1.0)
            if msg is None:
                continue
            k = msg.get_type()
            if k == "ATTITUDE":
                tilt.append(math.degrees(math.acos(min(1.0, math.cos(msg.roll) * math.cos(msg.pitch)))))
            elif k == "LOCAL_POSITION_NED":
                heights.append(-msg.z)
            elif k == "STATUSTEXT":
                texts.append(msg.text)
            elif msg.get_srcComponent() == 1:
                armed.append(bool(msg.base_mode & 128))
        assert tilt and heights and armed
        assert max(tilt[len(tilt) // 4:]) < 10.0, max(tilt)       # levelled (after the first 2 s)
        assert min(heights) > 0.5 and all(armed), (min(heights), armed)     # held in the air, armed
        assert not any("Hit ground" in t or "rash" in t for t in texts), texts
    finally:
        # put the vehicle down for whoever flies next
        for _ in range(10):
            m.mav.command_long_send(m.target_system, m.target_component, 176, 0, 1, 9, 0, 0, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if hb is not None and hb.custom_mode == 9:
                break
        end = time.monotonic() + 40
        while time.monotonic() < end:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if hb is not None and hb.get_srcComponent() == 1 and not hb.base_mode & 128:
                break
        m.close()
