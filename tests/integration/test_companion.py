"""The companion against the bundled SITL over real UDP on 127.0.0.1 (issue 4 acceptance).

Lockstep flights (deterministic, faster than real time) for every output mode and personality;
real-time flights for the link faults that lockstep cannot carry (loss, jitter, blackout). Each
flight runs `flightctl` in-process through its CLI entry point and reads the JSON summary; the SITL
runs in a thread of the same process and is stopped by the CLI before it returns.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from flightctl.cli import main

AXES = ("north", "east", "alt")


def _fly(tmp_path, *args):
    out = tmp_path / "summary.json"
    rc = main([*args, "--json", str(out)])
    return rc, json.loads(out.read_text())


@pytest.mark.parametrize("autopilot,output", [
    ("px4", "rates"), ("px4", "attitude"), ("px4", "actuator"), ("ardupilot", "rates"), ("ardupilot", "attitude"),
])
def test_default_mission_lockstep(tmp_path, autopilot, output):
    rc, s = _fly(tmp_path, "--autopilot", autopilot, "--output", output)
    assert rc == 0, s["message"]
    assert s["completed"] and s["failsafe"] is None
    assert "landed and disarmed" in s["message"]
    assert s["autopilot"].lower() == autopilot
    for ax in AXES:                                    # within 5 % of the 1 m step by 4 s
        assert s["settle_5pct_s"][ax] is not None and s["settle_5pct_s"][ax] <= 4.0, (ax, s["settle_5pct_s"])
    assert s["setpoints_sent"] > 2000
    assert s["link"]["rx_dropped"] == 0
    assert s["link"]["timesync"]["clock"] == "lockstep" and s["link"]["timesync"]["requests"] == 0


def test_lockstep_is_deterministic(tmp_path):
    _, a = _fly(tmp_path, "--output", "rates", "--seed", "3")
    _, b = _fly(tmp_path, "--output", "rates", "--seed", "3")
    for key in ("settle_5pct_s", "rms_ss_m", "overshoot_pct", "tv_rate"):
        assert a[key] == b[key], key


def test_records_tlog_and_table(tmp_path):
    rec = tmp_path / "rec"
    rc, s = _fly(tmp_path, "--record", str(rec))
    assert rc == 0
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(rec / "flight.tlog"))
    types = set()
    while True:
        m = log.recv_match()
        if m is None:
            break
        types.add(m.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "HIGHRES_IMU", "SET_ATTITUDE_TARGET", "COMMAND_LONG"} <= types
    assert main(["plot", str(rec / "flight.csv")]) == 0
    assert (rec / "flight_position.png").exists()


def test_every_flight_is_recorded_unless_told_not_to(tmp_path, monkeypatch):
    """Without --record a flight still writes its .tlog and table, into a new flights/<UTC date-time>
    directory (under $FLIGHTCTL_FLIGHTS_DIR); --no-record writes nothing; both together are refused."""
    import datetime

    from flightctl.cli import flight_dir_name

    monkeypatch.setenv("FLIGHTCTL_FLIGHTS_DIR", str(tmp_path))
    assert flight_dir_name(datetime.datetime(2026, 12, 15, 3, 4, 5)) == "20261215-030405"
    rc, _ = _fly(tmp_path, "--profile", "short")
    assert rc == 0
    flights = sorted((tmp_path / "flights").iterdir())
    assert len(flights) == 1
    assert (flights[0] / "flight.tlog").stat().st_size > 10_000 and (flights[0] / "flight.csv").exists()
    rc, _ = _fly(tmp_path, "--profile", "short", "--no-record")
    assert rc == 0 and len(list((tmp_path / "flights").iterdir())) == 1
    assert main(["--no-record", "--record", str(tmp_path / "x")]) == 2


def test_telemetry_blackout_lands(tmp_path):
    rc, s = _fly(tmp_path, "--realtime", "--set", "sitl.faults.blackout_start_s=7",
                 "--set", "sitl.faults.blackout_duration_s=2")
    assert rc == 3
    assert not s["completed"]
    assert s["failsafe"].startswith("telemetry stale")
    assert "landed and disarmed" in s["message"]


def test_packet_loss_and_jitter_completes(tmp_path):
    """20 % loss each way plus 0-20 ms jitter: the mission completes, without failsafe, landed and
    disarmed; looser bounds than nominal: altitude within 5 % by 4 s (measured 1.9-2.4 s), horizontal
    error under 0.5 m RMS over the steady window (measured 1-7 cm). The horizontal 5 % settling is not
    bounded: with the TIMESYNC clock north/east came into the band at 1.8-3.9 s in two runs, with the
    telemetry clock at 5.5-9.8 s or not within the window (docs/real-drone.md §6); the uplink's loss and
    delay are not compensated. TIMESYNC: one request a second, so some are lost, and the clock used is the
    TIMESYNC one."""
    rc, s = _fly(tmp_path, "--realtime", "--set", "sitl.faults.uplink_loss=0.2",
                 "--set", "sitl.faults.downlink_loss=0.2", "--set", "sitl.faults.jitter_s=0.02")
    assert rc == 0 and s["completed"] and s["failsafe"] is None, s["message"]
    assert s["settle_5pct_s"]["alt"] is not None and s["settle_5pct_s"]["alt"] <= 4.0
    assert s["rms_ss_m"]["north"] < 0.5 and s["rms_ss_m"]["east"] < 0.5
    ts = s["link"]["timesync"]                        # one request a second, 36 % lost one way or the other
    assert ts["clock"] == "timesync" and ts["requests"] >= 8 and 1 <= ts["replies"] < ts["requests"]


def test_link_latency_is_measured_and_compensated_by_the_timesync_clock(tmp_path):
    """12 ms latency each way, real time, rates output: the TIMESYNC exchange measures the round trip (24 ms
    plus the SITL's time to answer) and how far the telemetry clock runs behind (the 12 ms downlink), and the
    TIMESYNC clock lets the position loop settle about as without latency: measured 1.41-1.43 s in 8 of 10
    runs and 3.97 and 4.05 s in two (late dips out of the short profile's 2.5 cm band), overshoot 2-5 %. With
    the telemetry clock north did not settle within 5 % and overshot 27-30 % (docs/real-drone.md §6)."""
    rc, s = _fly(tmp_path, "--profile", "short", "--realtime", "--set", "sitl.faults.latency_s=0.012")
    assert rc == 0 and s["completed"] and s["failsafe"] is None, s["message"]
    ts = s["link"]["timesync"]
    assert ts["clock"] == "timesync" and ts["replies"] >= 5
    assert 24.0 <= ts["rtt_ms_p50"] <= 45.0, ts
    assert 8.0 <= ts["telemetry_clock_lag_ms_p50"] <= 25.0, ts
    for ax in AXES:
        assert s["settle_5pct_s"][ax] is not None and s["settle_5pct_s"][ax] <= 6.0, s["settle_5pct_s"]
        assert s["overshoot_pct"][ax] <= 10.0, s["overshoot_pct"]


def test_telemetry_clock_option_still_measures_the_link(tmp_path):
    """--clock telemetry flies on the telemetry timestamps alone but still measures the link by TIMESYNC; on
    a link without latency the two clocks agree to a few milliseconds."""
    rc, s = _fly(tmp_path, "--profile", "short", "--realtime", "--clock", "telemetry")
    assert rc == 0 and s["completed"] and s["failsafe"] is None, s["message"]
    ts = s["link"]["timesync"]
    assert ts["clock"] == "telemetry" and ts["replies"] >= 5 and ts["rtt_ms_p50"] < 10.0
    assert abs(ts["telemetry_clock_lag_ms_p50"]) < 5.0


def test_sigint_mid_flight_lands_and_disarms(tmp_path):
    out = tmp_path / "s.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "flightctl", "--realtime", "--json", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        deadline = time.monotonic() + 30.0
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "offboard: flying" in line:
                break
        else:
            pytest.fail("never reached offboard:\n" + "".join(lines))
        time.sleep(4.0)
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    s = json.loads(out.read_text())
    assert proc.returncode == 3, rest
    assert s["failsafe"] == "operator stop: landing"
    assert "landed and disarmed" in s["message"]


def test_garbage_and_wrong_system_are_dropped_and_counted():
    """Random datagrams and a foreign vehicle's heartbeats sent to the companion's port during a
    lockstep flight: the flight completes, nothing is hijacked, and the link counters show them.
    (The noise starts once the companion has chosen the SITL's system id. A second autopilot heard before
    arming stops a flight that names none, tests/integration/test_companion_faults.py: here it is named,
    --target-system 1.)"""
    import random
    import socket
    import threading

    from pymavlink.dialects.v20 import ardupilotmega as mav2

    from flightctl.companion import Companion, CompanionOptions
    from flightctl.config import load_config
    from flightctl.io.link import Link
    from sitl.server import SitlServer, UdpLinkSpec

    cfg = load_config()
    link = Link("udpin:127.0.0.1:0")                  # the OS picks the port as it binds
    port = link.local_port
    srv = SitlServer(cfg, lockstep=True, speed=0.0, udp_links=[UdpLinkSpec("o", "127.0.0.1", port, 0, "onboard")],
                     tcp_port=0, stats_interval_s=0.0)
    srv.open()
    sim = threading.Thread(target=srv.run, daemon=True)
    sim.start()
    stop = threading.Event()

    class _Buf:
        data = b""

        def write(self, b):
            self.data += b

    def noise():
        while comp.codec.target_system == 0 and not stop.is_set():   # after the lock onto the SITL
            time.sleep(0.01)
        rng = random.Random(7)
        buf = _Buf()
        foreign = mav2.MAVLink(buf, srcSystem=42, srcComponent=1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.is_set():
                s.sendto(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))), ("127.0.0.1", port))
                buf.data = b""
                foreign.heartbeat_send(2, 12, 1, 0, 3)
                s.sendto(buf.data, ("127.0.0.1", port))
                time.sleep(0.01)

    noisy = threading.Thread(target=noise, daemon=True)
    try:
        comp = Companion(cfg, link, CompanionOptions(tick_source="telemetry", target_system=1), log=lambda _: None)
        noisy.start()
        s = comp.run()
    finally:
        stop.set()
        noisy.join(2.0)
        srv.request_stop()
        sim.join(5.0)
        link.close()
    assert s.completed and s.failsafe is None, s.message
    assert s.autopilot == "PX4"
    assert s.link["rx_garbage_bytes"] > 0 and s.link["rx_wrong_system"] > 0


def test_connect_to_a_separate_sitl_process(tmp_path):
    """The real-drone path: `python -m sitl` in its own process (real time, PX4), `flightctl --connect`."""
    import socket

    # (the port is looked up, then bound by the companion: a window of a few tens of ms in which another
    # socket could take it; the bundled SITL's link binds port 0 instead, which this real-drone path cannot)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    sitl = subprocess.Popen([sys.executable, "-m", "sitl", "--udp-out", f"127.0.0.1:{port}", "-q",
                             "--duration", "60"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        rc, s = _fly(tmp_path, "--connect", f"udpin:127.0.0.1:{port}")
    finally:
        sitl.send_signal(signal.SIGTERM)
        try:
            sitl.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sitl.kill()
            sitl.wait()
    assert rc == 0 and s["completed"] and s["failsafe"] is None, s["message"]
    assert s["autopilot"] == "PX4" and 190.0 < s["loop_rate_hz"] < 210.0
    assert s["settle_5pct_s"]["alt"] is not None and s["settle_5pct_s"]["alt"] <= 4.0


def test_dry_run_sends_nothing(tmp_path):
    rc, s = _fly(tmp_path, "--realtime", "--dry-run", "--dry-run-duration", "2")
    assert rc == 0 and s["completed"] and s["message"] == "dry run: nothing was sent but the telemetry requests"
    assert s["setpoints_sent"] == 0 and s["link"]["rx_messages"] > 300   # it listened and estimated
    assert main(["--dry-run"]) == 2                                       # lockstep cannot dry-run


def test_mode_change_away_from_offboard_hands_back(tmp_path):
    """A ground station switches the vehicle to POSCTL mid-mission: the companion stops streaming,
    sends no land command (it never fights the pilot) and exits with a clear message."""
    import socket
    import threading

    from pymavlink.dialects.v20 import ardupilotmega as mav2

    from flightctl.companion import Companion, CompanionOptions
    from flightctl.config import load_config
    from flightctl.io.link import Link
    from sitl.server import SitlServer, UdpLinkSpec

    cfg = load_config()
    # the ground station's socket is bound from the start and kept: a port only looked up here could be
    # taken by another socket (one of the SITL's own) before the pilot sends from it
    gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs_sock.bind(("127.0.0.1", 0))
    gcs_port = gcs_sock.getsockname()[1]
    link = Link("udpin:127.0.0.1:0")
    port = link.local_port
    srv = SitlServer(cfg, lockstep=True, speed=0.0, tcp_port=0, stats_interval_s=0.0,
                     udp_links=[UdpLinkSpec("o", "127.0.0.1", port, 0, "onboard"),
                                UdpLinkSpec("gcs", "127.0.0.1", gcs_port, 0, "normal")])
    srv.open()
    sim = threading.Thread(target=srv.run, daemon=True)
    sim.start()
    comp = Companion(cfg, link, CompanionOptions(tick_source="telemetry"), log=lambda _: None)
    done = threading.Event()

    class _Buf:
        data = b""

        def write(self, b):
            self.data += b

    def pilot():
        while not comp.mission_started and not done.is_set():
            time.sleep(0.01)
        t0 = srv.vehicle.t_us
        while srv.vehicle.t_us - t0 < 3_000_000 and not done.is_set():   # 3 s of simulated flight
            time.sleep(0.005)
        buf = _Buf()
        gcs = mav2.MAVLink(buf, srcSystem=255, srcComponent=190)
        gcs.command_long_send(1, 1, 176, 0, 1, 3, 0, 0, 0, 0, 0)         # DO_SET_MODE POSCTL (main mode 3)
        gcs_sock.sendto(buf.data, ("127.0.0.1", srv.udp_ports["gcs"]))

    gcs_thread = threading.Thread(target=pilot, daemon=True)
    gcs_thread.start()
    try:
        s = comp.run()
        mode, armed = srv.vehicle.autopilot.mode.name, srv.vehicle.autopilot.armed
    finally:
        done.set()
        gcs_thread.join(5.0)
        srv.request_stop()
        sim.join(5.0)
        link.close()
        gcs_sock.close()
    assert not s.completed
    assert s.message == "handed back to the autopilot: pilot took over: mode POSCTL", s.message
    assert mode == "POSCTL" and armed          # left flying in the pilot's mode: no land command sent


def test_raw_sensor_estimator_flies_the_mission(tmp_path):
    """--estimator raw (an EKF on HIGHRES_IMU gyro/accelerometer/magnetometer, altitude from the
    barometer plus accelerometer; no attitude from the autopilot): the mission completes, landed and
    disarmed. Looser bounds than the paper's filter (docs/replay.md says why): altitude within 5 % by 6 s,
    horizontal steady-state RMS (of the estimate) under 0.5 m."""
    rc, s = _fly(tmp_path, "--estimator", "raw")
    assert rc == 0, s["message"]
    assert s["completed"] and s["failsafe"] is None and "landed and disarmed" in s["message"]
    assert s["settle_5pct_s"]["alt"] is not None and s["settle_5pct_s"]["alt"] <= 6.0
    assert s["rms_ss_m"]["north"] < 0.5 and s["rms_ss_m"]["east"] < 0.5


def test_ardupilot_packet_loss_completes_and_replays(tmp_path):
    """ArduPilot personality, 20 % loss each way plus 0-20 ms jitter, real time: the PARAM_SET of
    GUID_OPTIONS (thrust as thrust) or its reply may be lost, so the companion retries until the
    autopilot confirms it; without that, GUIDED_NOGPS took the thrust values as climb rates and the
    vehicle climbed away (geofence at 10 m, or a diverged estimate). The flight completes, lands and
    disarms, and its recording replays packet for packet."""
    from flightctl.config import load_config
    from flightctl.replay.run import ReplayOptions, replay_file

    rec = tmp_path / "rec"
    rc, s = _fly(tmp_path, "--autopilot", "ardupilot", "--profile", "short", "--realtime", "--record", str(rec),
                 "--set", "sitl.faults.uplink_loss=0.2", "--set", "sitl.faults.downlink_loss=0.2",
                 "--set", "sitl.faults.jitter_s=0.02")
    assert rc == 0 and s["completed"] and s["failsafe"] is None, s["message"]
    assert "landed and disarmed" in s["message"]
    assert s["setpoints_sent"] < 4000                  # the short mission, not a long way back from a fly-away
    res = replay_file(rec / "flight.tlog", lambda extra: load_config(None, overrides=list(extra)),
                      ReplayOptions(out_dir=tmp_path / "replay"), log=lambda *a: None)
    sp = res.setpoints
    assert (sp["matched"] + sp["close"], sp["mismatched"], sp["missed"], sp["extra"]) == (sp["recorded"], 0, 0, 0), sp


def test_estimator_exception_lands_instead_of_crashing(tmp_path, monkeypatch):
    """A diverged estimate makes the controller's maths raise (math.cos(inf)): the companion sends nothing
    computed from it, commands the land mode and ends landed, with no exception."""
    from flightctl.core import FlightCore

    orig = FlightCore.step
    calls = {"n": 0}

    def step(self, t_us, predict=True):
        tick = orig(self, t_us, predict)
        if self.controller.idle is False and tick.t_s > 3.0:
            calls["n"] += 1
            raise ValueError("math domain error")
        return tick

    monkeypatch.setattr(FlightCore, "step", step)
    rc, s = _fly(tmp_path, "--profile", "short")
    assert calls["n"] >= 1
    assert rc == 3 and not s["completed"], s["message"]
    assert s["failsafe"] == "estimator not converged"
    assert "landed and disarmed" in s["message"]
    assert s["setpoints_refused"] >= 1


def test_status_line_on_a_terminal(tmp_path, capsys, monkeypatch):
    """On a terminal the companion keeps one status line: phase, altitude, attitude, U1..U4, link rate and
    drops, setpoints, loop jitter."""
    import re
    import sys

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert main(["--in-process", "--profile", "short", "--no-record"]) == 0
    lines = [ln.strip() for ln in capsys.readouterr().err.split("\r") if " t=" in ln]
    assert len(lines) > 50 and lines[0].startswith("pre ")
    assert {ln.split()[0] for ln in lines} > {"pre", "land"}
    pat = re.compile(r"t=\s*[\d.]+s h=\s*-?[\d.]+m att=\(.*\)deg U=\(\s*[\d.]+N,[+-][\d.]+,[+-][\d.]+,[+-][\d.]+\)Nm "
                     r"rx=\s*\d+/s drop=\d+ sent=\d+ jit=\s*[\d.]+ms")
    assert all(pat.search(ln) for ln in lines), lines[:3]
    assert any(float(re.search(r"rx=\s*(\d+)/s", ln).group(1)) > 500 for ln in lines)   # ~1,000 msg/s in flight
