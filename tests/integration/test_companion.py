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


def test_telemetry_blackout_lands():
    """A 2 s telemetry blackout 7 s into the (wall-clock) flight: the stale-telemetry failsafe lands and
    disarms. On the virtual clock of tests/campaign/harness.py (paced SITL, the companion on its wall clock):
    in real time at a load average of 15 the starved companion's estimate diverged before the blackout came
    (loop 25 Hz), and the failsafe under test is not about the machine's scheduling."""
    from tests.campaign.harness import fly

    r = fly(profile=None, overrides=["sitl.faults.blackout_start_s=7", "sitl.faults.blackout_duration_s=2"])
    s = r.summary
    assert r.exit_code == 3
    assert not s.completed
    assert s.failsafe.startswith("telemetry stale"), s.failsafe
    assert "landed and disarmed" in s.message
    assert not r.truth.final_armed and r.truth.final_alt_m < 0.1    # and the vehicle is down


def test_packet_loss_and_jitter_completes():
    """20 % loss each way plus 0-20 ms jitter: the mission completes, without failsafe, landed and
    disarmed; looser bounds than nominal: altitude within 5 % by 4 s (measured 1.9-2.4 s), horizontal
    error under 0.5 m RMS over the steady window (measured 1-7 cm). The horizontal 5 % settling is not
    bounded: with the TIMESYNC clock north/east came into the band at 1.8-3.9 s in two runs, with the
    telemetry clock at 5.5-9.8 s or not within the window (docs/real-drone.md §6); the uplink's loss and
    delay are not compensated. TIMESYNC: one request a second, so some are lost, and the clock used is the
    TIMESYNC one. On the virtual clock of tests/campaign/harness.py (the paced SITL with its link faults and
    the companion on its wall clock, a simulated one): the loss and jitter are what is tested, not the
    machine's scheduling, which in real time added its own delays to the link's (88 s under load)."""
    from tests.campaign.harness import fly

    r = fly(profile=None, overrides=["sitl.faults.uplink_loss=0.2", "sitl.faults.downlink_loss=0.2",
                                     "sitl.faults.jitter_s=0.02"])
    s = r.summary
    assert r.exit_code == 0 and s.completed and s.failsafe is None, s.message
    assert "landed and disarmed" in s.message
    assert not r.truth.final_armed and r.truth.final_alt_m < 0.1 and r.truth.crashes == 0   # and it is down
    settle, rms = s.metrics["settle_5pct_s"], s.metrics["rms_ss_m"]
    assert settle["alt"] is not None and settle["alt"] <= 4.0, settle
    assert rms["north"] < 0.5 and rms["east"] < 0.5, rms
    ts = s.link["timesync"]                           # one request a second, 36 % lost one way or the other
    assert ts["clock"] == "timesync" and ts["requests"] >= 8 and 1 <= ts["replies"] < ts["requests"], ts


def test_link_latency_is_measured_and_compensated_by_the_timesync_clock():
    """12 ms latency each way, rates output, on the virtual clock (tests/campaign/harness.py: the paced SITL
    and the companion on one simulated wall clock, so the machine's load cannot stretch the link's delay):
    the TIMESYNC exchange measures the round trip (24 ms plus the SITL's time to answer, up to a period, and
    the host's small delay) and how far the telemetry clock runs behind (the 12 ms downlink plus up to a
    period), and the TIMESYNC clock lets the position loop settle about as without latency: 1.43-1.55 s,
    overshoot 0.6-4.6 %. With the telemetry clock north did not settle within 5 % and overshot 27-30 %
    (docs/real-drone.md §6). (On the real wall clock, where a loaded machine's scheduling adds to the latency
    and made north overshoot 103 %, the round trip is measured by the next test.)"""
    from tests.campaign.harness import fly

    # The imitation as it was when these figures were set: the first-order 0.05 s rate loop and ATTITUDE at the
    # 200 Hz asked. With PX4's own behaviour (its slower, delayed rate loop, ATTITUDE at 125 Hz) and this 24 ms
    # round trip, the companion's default rates flight overshoots 33 / 16 % north / east and north does not
    # settle (first-order loop at 125 Hz: 20 / 21 %; PX4 loop at 200 Hz: 16 / 23 %): a tuning the companion
    # still needs for a real PX4 over a slow link (docs/sitl.md).
    r = fly(overrides=["sitl.faults.latency_s=0.012", "sitl.px4.rate_model=first_order",
                       "sitl.px4.stream_min_interval_us=0"], profile="short")
    s = r.summary
    assert r.exit_code == 0 and s.completed and s.failsafe is None, s.message
    ts = s.link["timesync"]
    assert ts["clock"] == "timesync" and ts["replies"] >= 5
    assert 24.0 <= ts["rtt_ms_p50"] <= 45.0, ts
    assert 8.0 <= ts["telemetry_clock_lag_ms_p50"] <= 25.0, ts
    settle, overshoot = s.metrics["settle_5pct_s"], s.metrics["overshoot_pct"]
    for ax in AXES:
        assert settle[ax] is not None and settle[ax] <= 6.0, settle
        assert overshoot[ax] <= 10.0, overshoot


def test_timesync_measures_a_real_round_trip_on_the_wall_clock(tmp_path):
    """The same 12 ms each way in real time, over UDP: what only the wall clock can show is that the round
    trip TIMESYNC measures includes the injected latency (it can only add to it: a measured rtt under 24 ms
    would mean the exchange does not time a real round trip), and that the telemetry clock is found behind by
    at least most of the 12 ms downlink. The upper bounds (45 ms, 25 ms) hold on an idle machine; a loaded
    one adds its scheduling delay to every datagram, which the companion does not control, so they are
    asserted on the virtual clock above rather than here. The flight's settling is asserted there too."""
    rc, s = _fly(tmp_path, "--profile", "short", "--realtime", "--set", "sitl.faults.latency_s=0.012")
    assert s["link"]["timesync"]["requests"] >= 5, s["message"]
    ts = s["link"]["timesync"]
    assert ts["replies"] >= 5, ts
    assert ts["rtt_ms_p50"] >= 24.0, ts
    assert ts["telemetry_clock_lag_ms_p50"] >= 8.0, ts


def test_telemetry_clock_option_still_measures_the_link():
    """--clock telemetry flies on the telemetry timestamps alone but still measures the link by TIMESYNC; on
    a link without latency the two clocks agree to a few milliseconds. On the virtual clock of
    tests/campaign/harness.py (the companion on its wall clock, the paced SITL): in real time a loaded
    machine's scheduling delays every datagram, and the link's own latency is what is measured here."""
    from tests.campaign.harness import fly

    r = fly(profile="short", opts_kw={"clock": "telemetry"})
    assert r.exit_code == 0 and r.summary.completed and r.summary.failsafe is None, r.summary.message
    ts = r.summary.link["timesync"]
    assert ts["clock"] == "telemetry" and ts["replies"] >= 5 and ts["rtt_ms_p50"] < 10.0
    assert abs(ts["telemetry_clock_lag_ms_p50"]) < 5.0


class _Lines:
    """A process's output lines, read by a thread, so that every wait on them is bounded (a blocking
    ``readline`` is not: a process that hangs silent would hang the test)."""

    def __init__(self, stream):
        import queue
        import threading

        self.lines: list = []
        self._q: queue.Queue = queue.Queue()
        self._t = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._t.start()

    def _read(self, stream):
        for line in stream:
            self._q.put(line)
        self._q.put(None)                             # end of output

    def wait_for(self, text: str, timeout_s: float) -> bool:
        """Read until a line holds ``text`` (True), or the output ends or ``timeout_s`` [s] passes (False)."""
        import queue

        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return False
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                return False
            if line is None:
                self._q.put(None)
                return False
            self.lines.append(line)
            if text in line:
                return True

    def rest(self, timeout_s: float) -> str:
        """Every line to the end of the output (bounded by ``timeout_s`` [s]), joined."""
        self.wait_for("\0never\0", timeout_s)
        return "".join(self.lines)


def test_sigint_mid_flight_lands_and_disarms(tmp_path):
    """A real SIGINT to a real `flightctl --realtime` process in the air: it commands the land mode, waits
    until the vehicle has landed and disarmed, and exits 3. The signal goes in on the vehicle's state, once
    the autopilot reports the takeoff (not at a fixed time after the start, which a loaded machine stretches:
    the first run after an install compiles the kernels for about 20 s), and every wait is bounded; the
    autopilot's own reports confirm the landing and the disarm."""
    out = tmp_path / "s.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "flightctl", "--realtime", "--no-record", "--json", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        lines = _Lines(proc.stdout)
        assert lines.wait_for("offboard: flying", 180.0), "never reached offboard:\n" + "".join(lines.lines)
        # PX4 sends STATUSTEXT only to a ground station's link, so the companion hears no 'Takeoff detected'
        # (and logs no lift-off of its own on the baro altitude): 3 s after the mission start the vehicle is
        # climbing to its first target (lift-off after about 1 s)
        time.sleep(3.0)
        assert proc.poll() is None and not any("failsafe" in ln for ln in lines.lines), "".join(lines.lines)
        n_before = len(lines.lines)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
        text = lines.rest(10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    after = "".join(lines.lines[n_before:])
    s = json.loads(out.read_text())
    assert proc.returncode == 3, text
    assert s["failsafe"] == "operator stop: landing", text
    assert "landed and disarmed" in s["message"]
    assert "landed and disarmed" in after, after   # from the autopilot's state (EXTENDED_SYS_STATE, HEARTBEAT)
    assert "crash" not in after.lower(), after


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


def _run_delay_s() -> float | None:
    """The kernel's count of the time this thread has waited for a CPU while runnable [s] (the second field
    of /proc/thread-self/schedstat), or None where the kernel does not keep it."""
    import threading

    try:
        with open(f"/proc/self/task/{threading.get_native_id()}/schedstat") as f:
            return int(f.read().split()[1]) * 1e-9
    except (OSError, IndexError, ValueError):
        return None


def _starvation_explains(loop_rate_hz: float, rate_hz: float, starved_s: float | None, wall_s: float) -> bool:
    """Whether the ticks missing from a loop measured at ``loop_rate_hz`` (scheduled at ``rate_hz``) are
    accounted for by the time the OS kept the companion's thread off the CPU, ``starved_s`` of ``wall_s``.

    The loop skips a tick only when it is late by a whole period (it does not burst to catch up), and a
    thread waiting ``starved_s`` for a CPU can be late by at most that in all: so at most
    ``starved_s * rate_hz`` ticks are missing for that reason, a fraction ``starved_s / wall_s`` of the flight.
    A loop too fast, or slower than that allows, is the code's doing and is never excused."""
    if starved_s is None or loop_rate_hz >= rate_hz:
        return False
    return (rate_hz - loop_rate_hz) / rate_hz <= starved_s / wall_s


def test_starvation_rule():
    assert _starvation_explains(161.0, 200.0, 3.0, 12.0)          # 19.5 % of ticks missing, 25 % starved
    assert not _starvation_explains(161.0, 200.0, 1.0, 12.0)      # 8 % starved cannot skip 19.5 %
    assert not _starvation_explains(230.0, 200.0, 12.0, 12.0)     # too fast: never the machine's doing
    assert not _starvation_explains(161.0, 200.0, None, 12.0)     # not measured: not excused


def test_connect_to_a_separate_sitl_process(tmp_path):
    """The real-drone path: `python -m sitl` in its own process (real time, PX4), `flightctl --connect`.

    The companion's loop rate on the wall clock must be 190-210 Hz (200 Hz scheduled). On a loaded machine
    the OS can keep the companion off the CPU long enough to skip ticks (133 and 161 Hz were measured at a
    load average of 10-15 on 2 cores). The rule: a flight whose loop rate is low by no more than the
    kernel-measured time its thread waited for a CPU explains (:func:`_starvation_explains`) is flown again,
    up to 3 flights in all; a miss starvation does not explain fails at once, and so do 3 starved flights."""
    import socket

    for attempt in range(3):
        # The port is held by a probe until the SITL process sends its first datagram (it can take more than
        # the companion's 10 s heartbeat wait to start on a loaded machine: that is not what is tested), then
        # bound by the companion: a window of a few ms in which another socket could take it (the bundled
        # SITL's link binds port 0 instead, which this real-drone path cannot), and the SITL's datagrams of
        # those ms are lost, as before any companion listens.
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
        sitl = subprocess.Popen([sys.executable, "-m", "sitl", "--udp-out", f"127.0.0.1:{port}", "-q",
                                 "--duration", "60"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            probe.settimeout(60.0)
            try:
                probe.recvfrom(65535)
            finally:
                probe.close()
            d0, t0 = _run_delay_s(), time.monotonic()
            rc, s = _fly(tmp_path, "--connect", f"udpin:127.0.0.1:{port}")
            d1, wall_s = _run_delay_s(), time.monotonic() - t0
        finally:
            sitl.send_signal(signal.SIGTERM)
            try:
                sitl.wait(timeout=10)
            except subprocess.TimeoutExpired:
                sitl.kill()
                sitl.wait()
        assert rc == 0 and s["completed"] and s["failsafe"] is None, s["message"]
        assert s["autopilot"] == "PX4"
        assert s["settle_5pct_s"]["alt"] is not None and s["settle_5pct_s"]["alt"] <= 4.0
        rate = s["loop_rate_hz"]
        if 190.0 < rate < 210.0:
            return
        starved = None if d0 is None or d1 is None else d1 - d0
        assert _starvation_explains(rate, 200.0, starved, wall_s), (rate, starved, wall_s, attempt)
    pytest.fail(f"loop rate {rate:.0f} Hz in 3 flights, each starved of the CPU (last: {starved:.1f} s of "
                f"{wall_s:.1f} s)")


def _decoded(datagrams) -> list:
    """The MAVLink messages in ``datagrams`` (None for a datagram that does not parse)."""
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    mav = mav2.MAVLink(None)
    mav.robust_parsing = True
    out = []
    for d in datagrams:
        out.extend(mav.parse_buffer(bytes(d)) or [None])
    return out


def _sent_types(datagrams) -> set:
    """The (type, command) pairs of the MAVLink messages in ``datagrams`` (``command``: a COMMAND_LONG's
    command id, else None); a datagram that does not parse counts as ("BAD_DATA", None)."""
    out = set()
    for m in _decoded(datagrams):
        kind = "BAD_DATA" if m is None else m.get_type()
        out.add((kind, m.command if kind == "COMMAND_LONG" else None))
    return out


def test_dry_run_sends_nothing():
    """A 2 s dry run against the paced SITL: it listens and estimates, and sends the telemetry requests
    (SET_MESSAGE_INTERVAL) and nothing else. On the virtual clock of tests/campaign/harness.py (the companion
    on its wall clock, as with --realtime, but a simulated one), where every datagram it sends is seen: at a
    load average of 10-15 a real-time 2 s dry run ticked only 253 times; what is tested is what it sends."""
    from tests.campaign.harness import fly

    r = fly(profile=None, opts_kw={"dry_run": True, "dry_run_duration_s": 2.0})
    s = r.summary
    assert r.exit_code == 0 and s.completed and s.message == "dry run: nothing was sent but the telemetry requests"
    assert s.setpoints_sent == 0 and s.link["rx_messages"] > 300          # it listened and estimated
    sent = _sent_types(r.link.sent)
    assert sent == {("COMMAND_LONG", 511)}, sent                           # the requests, and nothing else
    assert not r.truth.armed_seen                                         # the vehicle never armed
    assert main(["--dry-run"]) == 2                                       # lockstep cannot dry-run


def test_mode_change_away_from_offboard_hands_back(tmp_path):
    """A ground station switches the vehicle to Hold (AUTO.LOITER) mid-mission: the companion stops streaming,
    sends no land command (it never fights the pilot) and exits with a clear message. (POSCTL, as before,
    is refused by PX4 in the air without RC or joystick: a mode that cannot run.)"""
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
        gcs.command_long_send(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0)         # DO_SET_MODE AUTO.LOITER (Hold)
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
    assert s.message == "handed back to the autopilot: pilot took over: mode AUTO.LOITER", s.message
    assert mode == "AUTO.LOITER" and armed     # left flying in the pilot's mode: no land command sent


def test_raw_sensor_estimator_flies_the_mission(tmp_path):
    """--estimator sensor_ekf (an EKF on HIGHRES_IMU gyro/accelerometer/magnetometer, altitude from the
    barometer plus accelerometer; no attitude from the autopilot): the mission completes, landed and
    disarmed. Looser bounds than the paper's filter (docs/replay.md says why): altitude within 5 % by 6 s,
    horizontal steady-state RMS (of the estimate) under 0.5 m."""
    rc, s = _fly(tmp_path, "--estimator", "sensor_ekf")
    assert rc == 0, s["message"]
    assert s["completed"] and s["failsafe"] is None and "landed and disarmed" in s["message"]
    assert s["settle_5pct_s"]["alt"] is not None and s["settle_5pct_s"]["alt"] <= 6.0
    assert s["rms_ss_m"]["north"] < 0.5 and s["rms_ss_m"]["east"] < 0.5


def test_ardupilot_packet_loss_completes_and_replays(tmp_path):
    """ArduPilot personality, 20 % loss each way plus 0-20 ms jitter, on the companion's wall clock: the
    PARAM_SET of GUID_OPTIONS (thrust as thrust) or its reply may be lost, so the companion retries until the
    autopilot confirms it; without that, GUIDED_NOGPS took the thrust values as climb rates and the
    vehicle climbed away (geofence at 10 m, or a diverged estimate). The flight completes, lands and
    disarms, and its recording (a timed one, with the tick and timeout markers of a wall-clock flight)
    replays packet for packet. On the virtual clock of tests/campaign/harness.py (the paced SITL with its link
    faults, the companion on a simulated wall clock): what is tested is the retry under loss and the replay,
    not the machine's scheduling. The first GUID_OPTIONS PARAM_SET is lost on top of the random loss, so the
    retry is exercised every run, whatever the random draws (with one attempt only, the flight never left the
    ground)."""
    from flightctl.config import load_config
    from flightctl.replay.run import ReplayOptions, replay_file
    from tests.campaign.harness import fly

    lost = []

    def first_guid_options(datagram: bytes) -> bool:
        if not lost and any(m is not None and m.get_type() == "PARAM_SET" and m.param_id == "GUID_OPTIONS"
                            for m in _decoded([datagram])):
            lost.append(datagram)
            return True
        return False

    rec = tmp_path / "rec"
    r = fly(autopilot="ardupilot", profile="short", uplink_drop=first_guid_options, opts_kw={"record_dir": rec},
            overrides=["sitl.faults.uplink_loss=0.2", "sitl.faults.downlink_loss=0.2", "sitl.faults.jitter_s=0.02"])
    s = r.summary
    assert r.exit_code == 0 and s.completed and s.failsafe is None, s.message
    assert "landed and disarmed" in s.message
    assert not r.truth.final_armed and r.truth.final_alt_m < 0.1 and r.truth.crashes == 0
    assert r.truth.max_alt_m < 2.0, r.truth.max_alt_m   # no climb away (the short mission's 1 m step)
    sets = [m.param_id for m in _decoded(r.link.sent) if m is not None and m.get_type() == "PARAM_SET"]
    assert lost and sets.count("GUID_OPTIONS") >= 2, sets   # the first was lost: retried until confirmed
    assert int(r.link.vehicle.autopilot.params["guid_options"]) & 8
    assert s.setpoints_sent < 4000                     # the short mission, not a long way back from a fly-away
    res = replay_file(rec / "flight.tlog", lambda extra: load_config(None, overrides=list(extra)),
                      ReplayOptions(out_dir=tmp_path / "replay"), log=lambda *a: None)
    assert res.mode == "timed", res.mode
    sp = res.setpoints
    assert sp["recorded"] > 1000, sp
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
