"""A lockstep flight's .tlog, as log tools read it: stamped in simulated time, with GPS_RAW_INT in it.

The lockstep SITL runs several times faster than real time; stamped in wall time, its .tlog squeezed a 10 s
flight into about 1.5 s of log time. Stamped in simulated time, the log time of every record follows the
autopilot's own clock (the ATTITUDE time_boot_ms it carries), and pymavlink's mavflighttime finds the time in
the air from GPS_RAW_INT.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import subprocess
import sys

import pytest
from pymavlink import mavutil

from flightctl.cli import main


@pytest.fixture(scope="module")
def lockstep_flight(tmp_path_factory):
    rec = tmp_path_factory.mktemp("lockstep-tlog") / "flight"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["--in-process", "--profile", "short", "--seed", "2", "--record", str(rec),
                   "--json", str(rec / "summary.json")])
    summary = json.loads((rec / "summary.json").read_text())
    assert rc == 0 and summary["completed"], summary["message"]
    (rec / "stdout.txt").write_text(out.getvalue())
    return rec


def test_the_summary_says_mission_completed_once(lockstep_flight):
    lines = (lockstep_flight / "stdout.txt").read_text().splitlines()
    said = [line for line in lines if "completed" in line and "settle" not in line]
    assert said == ["mission completed: landed and disarmed"], lines[-6:]


def _messages(path, types):
    log = mavutil.mavlink_connection(str(path))
    out = []
    while True:
        m = log.recv_match(type=types)
        if m is None:
            return out
        out.append(m)


def test_lockstep_tlog_time_spans_the_simulated_flight(lockstep_flight):
    msgs = _messages(lockstep_flight / "flight.tlog", ["ATTITUDE", "TIMESYNC"])
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    markers = [m for m in msgs if m.get_type() == "TIMESYNC" and m.tc1 == 0]   # lockstep period markers
    assert len(att) > 500 and len(markers) > 1000
    sim_span_s = (markers[-1].ts1 - markers[0].ts1) * 1e-9
    log_span_s = markers[-1]._timestamp - markers[0]._timestamp
    assert sim_span_s > 10.0                       # the whole short mission (10 s) and its run-up
    assert log_span_s == pytest.approx(sim_span_s, abs=0.01)
    # every ATTITUDE's record time is its own sample time (simulation clock) to within one control period
    t0_log, t0_boot = att[0]._timestamp, att[0].time_boot_ms * 1e-3
    worst = max(abs((m._timestamp - t0_log) - (m.time_boot_ms * 1e-3 - t0_boot)) for m in att)
    assert worst <= 0.011


def test_mavflighttime_finds_time_in_the_air(lockstep_flight):
    # the short hop's ground speed peaks near 0.5 m/s, far under mavflighttime's 3 m/s default threshold
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavflighttime", "--groundspeed", "0.15",
                          str(lockstep_flight / "flight.tlog")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    m = re.search(r"Total time in air: (\d+):(\d\d)", out.stdout)
    assert m, out.stdout
    assert int(m.group(1)) * 60 + int(m.group(2)) > 0, out.stdout
