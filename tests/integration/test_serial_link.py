"""The serial link end to end: a socat pty pair stands in for the UART between a flight controller and a
companion computer; the bundled SITL serves one end (``python -m sitl --serial PATH,BAUD``), the companion
connects to the other (``--connect PATH,921600``, pymavlink over pyserial).

* lockstep: the SITL's period markers are MAVLink messages, so they travel over the serial stream as over UDP;
  the companion flies the short mission ticking on them, and it completes within its limits;
* real time, through the CLI exactly as a user types it: a dry run listens to the telemetry over the pty.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl.px4_rate import mapping_lag_s
from flightctl.cli import main
from flightctl.companion import Companion, CompanionOptions
from flightctl.config import load_config
from flightctl.io.link import Link

from .sent import assert_only_telemetry_requests


ROOT = Path(__file__).resolve().parents[2]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def pty_pair(tmp_path):
    """Two linked ptys, ``tmp_path/ap`` (the flight controller's end) and ``tmp_path/companion``."""
    assert shutil.which("socat"), "the serial tests need socat for their pty pair (apt-get install socat; .ci/run does)"
    ap, comp = tmp_path / "ap", tmp_path / "companion"
    socat = subprocess.Popen(["socat", "-d", "-d", f"pty,raw,echo=0,link={ap}", f"pty,raw,echo=0,link={comp}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        end = time.monotonic() + 10.0
        while not (ap.exists() and comp.exists()):
            assert socat.poll() is None, socat.stderr.read().decode(errors="replace")
            assert time.monotonic() < end, "socat made no pty pair within 10 s"
            time.sleep(0.05)
        yield ap, comp
    finally:
        _stop(socat)


def _sitl(ap: Path, *args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "sitl", "--serial", f"{ap},921600", "-q", *args], cwd=ROOT,
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_lockstep_mission_over_a_serial_pty_pair(pty_pair, tmp_path):
    ap, comp_end = pty_pair
    sitl = _sitl(ap, "--lockstep", "--seed", "5")
    link = None
    try:
        link = Link(f"{comp_end},921600")
        assert link.spec.kind == "serial" and link.spec.baud == 921600
        cfg = load_config()
        opts = CompanionOptions(tick_source="telemetry", profile="short", record_dir=tmp_path / "rec",
                                tau_rate_s=mapping_lag_s(cfg.sitl))
        summary = Companion(cfg, link, opts, log=lambda _line: None).run()
    finally:
        if link is not None:
            link.close()
        _stop(sitl)
    err = sitl.stderr.read().decode(errors="replace")
    assert summary.completed, (summary.message, err[-2000:])
    assert summary.failsafe is None and "landed and disarmed" in summary.message
    assert summary.setpoints_sent > 1500                  # the whole 10 s mission at 200 Hz, and its run-up
    assert summary.link["rx_dropped"] == 0 and summary.link["rx_bad_crc"] == 0
    assert summary.link["timesync"]["clock"] == "lockstep"
    for axis in ("north", "east", "alt"):                 # it flew the mission, not just the sequence
        assert summary.metrics["settle_5pct_s"][axis] is not None, summary.metrics["settle_5pct_s"]


def _wait_for_bytes(path: Path, timeout_s: float = 60.0) -> None:
    """Until the SITL at the other end of the pty sends: on a loaded machine it can take longer to start than
    the companion's 10 s wait for a heartbeat, which is not what is tested (what this reads is lost, as the
    SITL's output before any companion listens)."""
    import serial

    with serial.Serial(str(path), 921600, timeout=0.2) as port:
        end = time.monotonic() + timeout_s
        while not port.read(64):
            assert time.monotonic() < end, f"the SITL sent nothing on {path} within {timeout_s:.0f} s"


def test_cli_connect_over_serial_listens_in_a_dry_run(pty_pair, tmp_path, capsys):
    ap, comp_end = pty_pair
    sitl = _sitl(ap)                                    # real time, PX4: it streams without being asked
    try:
        _wait_for_bytes(comp_end)
        rc = main(["--connect", f"{comp_end},921600", "--dry-run", "--dry-run-duration", "3",
                   "--record", str(tmp_path / "rec"), "--json", str(tmp_path / "s.json")])
    finally:
        _stop(sitl)
    out = capsys.readouterr()
    s = json.loads((tmp_path / "s.json").read_text())
    assert rc == 0 and s["completed"], (s["message"], out.err[-2000:])
    assert s["message"] == "dry run: nothing was sent but the telemetry requests" and s["setpoints_sent"] == 0
    assert_only_telemetry_requests(tmp_path / "rec" / "flight.tlog")
    assert s["autopilot"].lower() == "px4"
    assert s["link"]["rx_messages"] > 500 and s["link"]["rx_bad_crc"] == 0     # ~350 messages/s for > 3 s


def test_sitl_serial_option_errors_are_one_line(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    missing = subprocess.run([sys.executable, "-m", "sitl", "--serial", str(tmp_path / "nothing")], cwd=ROOT,
                             env=env, capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "cannot open serial" in missing.stderr
    assert "Traceback" not in missing.stderr
    bad = subprocess.run([sys.executable, "-m", "sitl", "--serial", "/dev/x,fast"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "BAUD" in bad.stderr and "Traceback" not in bad.stderr
