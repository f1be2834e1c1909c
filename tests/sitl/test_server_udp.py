"""Integration tests over loopback UDP/TCP: a pymavlink client against the SITL server running in a thread (or a
subprocess for the command line). 127.0.0.1 only, ephemeral ports, bounded waits."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.sitl.helpers import (KEY, NULL_SETPOINT_MASK, MavPeer, UdpClient, config, lockstep_run, sitl_server,
                                wait_until)

ROOT = Path(__file__).resolve().parents[2]
OFFBOARD = 6 << 16
AUTO_LAND = (6 << 24) | (4 << 16)
AUTO_RTL = (5 << 24) | (4 << 16)


@pytest.fixture
def client():
    c = UdpClient()
    yield c
    c.close()


def heartbeat(client: UdpClient, timeout_s: float = 5.0):
    hb = client.wait_type("HEARTBEAT", timeout_s)
    assert hb is not None, "no HEARTBEAT from the SITL"
    return hb


def gcs_hello(client: UdpClient) -> None:
    """Announce the client as a ground station: PX4 sends STATUSTEXT only to a link that did."""
    client.mav.heartbeat_send(6, 8, 0, 0, 4)
    client.send()


def statustexts(messages) -> list[str]:
    """STATUSTEXT texts, chunks (same id > 0) joined."""
    out, parts = [], {}
    for m in messages:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            out.append(m.text)
            continue
        parts.setdefault(m.id, []).append(m.text)
        if len(m.text) < 50:
            out.append("".join(parts.pop(m.id)))
    return out


def setpoint(client: UdpClient, thrust: float, mask: int = 7, rates=(0.0, 0.0, 0.0)) -> None:
    client.mav.set_attitude_target_send(0, 1, 1, mask, [1.0, 0.0, 0.0, 0.0], *rates, thrust)


def stream_until(client: UdpClient, seconds: float, thrust: float = 0.3, rate_hz: float = 50.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        setpoint(client, thrust)
        client.send()
        client.pump(1.0 / rate_hz)


# ------------------------------------------------------------------------------------------------ commands
def test_every_supported_command_is_acknowledged_and_unsupported_gets_unsupported(client):
    with sitl_server(config(), client.port, speed=4.0):
        heartbeat(client)
        expected = [
            (400, (1,), 0),                   # arm
            (511, (30, 50_000), 0),           # SET_MESSAGE_INTERVAL
            (510, (30,), 0),                  # GET_MESSAGE_INTERVAL
            (512, (148,), 0),                 # REQUEST_MESSAGE AUTOPILOT_VERSION
            (520, (1,), 0),                   # REQUEST_AUTOPILOT_CAPABILITIES
            (176, (1, 4, 3), 0),              # DO_SET_MODE AUTO.LOITER
            (22, (0, 0, 0, 0, 0, 0, float("nan")), 0),  # NAV_TAKEOFF (MIS_TAKEOFF_ALT)
            (21, (), 0),                      # NAV_LAND
            (20, (), 0),                      # NAV_RETURN_TO_LAUNCH
            (176, (1, 6), 1),                 # OFFBOARD without a stream: TEMPORARILY_REJECTED
            (31010, (), 3),                   # MAV_CMD_USER_1: UNSUPPORTED
            (183, (1, 1500), 3),              # DO_SET_SERVO: UNSUPPORTED
        ]
        for cmd, params, result in expected:
            ack = client.command(cmd, *params)
            assert ack is not None, f"no COMMAND_ACK for {cmd}"
            assert (ack.command, ack.result, ack.target_system, ack.target_component) == (cmd, result, 255, 190)
        client.mav.command_int_send(1, 1, 5, 512, 0, 0, 242, 0, 0, 0, 0, 0, 0.0)  # GLOBAL_INT: PX4's only frame
        client.send()
        assert client.wait_type("COMMAND_ACK", 3.0, lambda m: m.command == 512).result == 0
        assert client.wait_type("HOME_POSITION", 3.0) is not None
        client.mav.command_int_send(1, 1, 5, 31011, 0, 0, 0, 0, 0, 0, 0, 0, 0.0)
        client.send()
        assert client.wait_type("COMMAND_ACK", 3.0, lambda m: m.command == 31011).result == 3
        assert any(m.get_type() == "AUTOPILOT_VERSION" for m in client.messages)


def test_offboard_before_streaming_is_refused_then_accepted(client):
    # real-time pacing: at x4 a 125 ms stall of this process (a loaded CI machine) was a 0.5 s gap in
    # simulated time, which restarts the SITL's proof-of-life stream, and OFFBOARD was refused
    with sitl_server(config(), client.port, speed=1.0):
        heartbeat(client)
        gcs_hello(client)
        assert client.command(400, 1).result == 0  # armed in Hold: OFFBOARD must be able to run now
        ack = client.command(176, 1, 6)
        assert ack.result == 1  # TEMPORARILY_REJECTED
        client.pump(0.3)
        assert any(m.get_type() == "STATUSTEXT" and "Offboard" in m.text for m in client.messages)
        assert heartbeat(client).custom_mode != OFFBOARD
        stream_until(client, 2.0)  # 2 s of simulated time
        setpoint(client, 0.3)
        client.send()
        ack = client.command(176, 1, 6)
        assert ack.result == 0
        assert heartbeat(client, 3.0).custom_mode == OFFBOARD


def test_setpoint_blackout_triggers_the_failsafe_and_the_vehicle_lands_lockstep(client):
    """Lockstep: the client arms, streams, switches to OFFBOARD and climbs, then sends only null setpoints
    (type_mask 0xC7: they advance time but are no proof of life). The failsafe must follow COM_OF_LOSS_T = 1 s
    later: PX4's default COM_OBL_RC_ACT 0 (Position) has no RC here, so it is Return; straight above home Return
    does not climb, it lands there and disarms, and PX4 goes back to the mode last asked for (OFFBOARD)."""
    def climb(k):
        if k == 1:
            client.mav.heartbeat_send(6, 8, 0, 0, 4)  # a ground station: PX4 sends it STATUSTEXT
            client.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        if k == 250:
            client.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
        setpoint(client, 0.62)
        return client.take()

    with sitl_server(config(), client.port, lockstep=True) as srv:
        v = srv.vehicle
        assert lockstep_run(client, climb, 500) == 500
        acks = [(m.command, m.result) for m in client.messages if m.get_type() == "COMMAND_ACK"]
        assert acks == [(400, 0), (176, 0)]
        t_last_sp = v.t_us
        assert -v.dyn.x[2] > 1.0, "the vehicle should have climbed in OFFBOARD"
        failsafe_us = []

        def blackout(k):
            if not failsafe_us and v.autopilot.failsafe:
                failsafe_us.append(v.t_us)
            if not v.autopilot.armed:
                return None
            setpoint(client, 0.0, mask=NULL_SETPOINT_MASK)
            return client.take()

        lockstep_run(client, blackout, 6000)
        assert not v.autopilot.armed and v.autopilot.landed and v.dyn.x[2] == 0.0
        texts = statustexts(client.messages)
        assert all(t.endswith("\t") for t in texts)  # PX4's texts end in a tab
        texts = [t.rstrip("\t") for t in texts]
        assert "Failsafe activated" in texts and any(t.startswith("RTL: start return at ") for t in texts)
        assert texts.index("Landing detected") < texts.index("Disarmed by landing")
        assert failsafe_us and 1.0e6 < failsafe_us[0] - t_last_sp <= 1.1e6
        assert abs(v.dyn.x[0]) < 0.5 and abs(v.dyn.x[1]) < 0.5  # landed at home (the take-off point)
        modes = [m.custom_mode for m in client.messages if m.get_type() == "HEARTBEAT"]
        assert OFFBOARD in modes and AUTO_RTL in modes and AUTO_LAND not in modes
        assert v.autopilot.mode.name == "OFFBOARD"  # after the disarm: the mode last asked for
        states = [m.landed_state for m in client.messages if m.get_type() == "EXTENDED_SYS_STATE"]
        assert 4 in states and states[-1] == 1  # LANDING, then ON_GROUND
        lockstep_run(client, lambda k: setpoint(client, 0.0, mask=NULL_SETPOINT_MASK) or client.take(), 250)
        hb = [m for m in client.messages if m.get_type() == "HEARTBEAT"][-1]
        # disarmed, failsafe cleared; not ready (UNINIT): OFFBOARD without setpoints cannot be armed in
        assert hb.system_status == 0 and not hb.base_mode & 128 and hb.custom_mode == OFFBOARD


def test_link_blackout_fault_triggers_the_failsafe(client):
    cfg = config("sitl.faults.blackout_start_s=4.0", "sitl.faults.blackout_duration_s=2.0")
    with sitl_server(cfg, client.port, speed=5.0) as srv:
        heartbeat(client)
        assert client.command(400, 1).result == 0
        stream_until(client, 0.3)
        assert client.command(176, 1, 6).result == 0
        stream_until(client, 0.8, thrust=0.6)  # the blackout starts at t = 4 s (simulated)
        assert wait_until(lambda: srv.vehicle.t_s > 6.2, 3.0)
        stream_until(client, 0.2, thrust=0.6)
        assert srv.vehicle.autopilot.mode.name == "AUTO.RTL" and srv.vehicle.autopilot.failsafe
        assert srv.faults.blackout_drops > 0
        hb = heartbeat(client, 2.0)
        assert hb.custom_mode == AUTO_RTL and hb.system_status == 5  # CRITICAL: failsafe
        seen_ms = [m.time_boot_ms for m in client.messages if m.get_type() == "ATTITUDE"]
        assert any(t < 4000 for t in seen_ms) and any(t >= 6000 for t in seen_ms)
        assert not any(4000 <= t < 6000 for t in seen_ms)  # nothing came through the blackout


# ------------------------------------------------------------------------------------------------ robustness
def test_random_datagrams_and_broken_frames_neither_crash_nor_stall(client):
    rng = np.random.default_rng(1234)
    good = MavPeer()
    good.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    valid = good.take()
    hb_times = []

    def pump(timeout_s):
        for m in client.pump(timeout_s):
            if m.get_type() == "HEARTBEAT":
                hb_times.append(time.monotonic())

    with sitl_server(config(), client.port, speed=4.0) as srv:
        heartbeat(client)
        t0 = time.monotonic()
        sent = 0
        for burst in range(10):
            for _ in range(1000):
                n = int(rng.integers(1, 300))
                client.send(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
                sent += 1
            for cut in range(2, len(valid), 7):  # truncated frames
                client.send(valid[:cut])
            for i in range(1, len(valid)):  # one corrupted byte each
                bad = bytearray(valid)
                bad[i] ^= 0x5A
                client.send(bytes(bad))
            client.send(rng.integers(0, 256, 40, dtype=np.uint8).tobytes() + valid)  # garbage, then a frame
            pump(0.15)
        assert sent == 10_000
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            pump(0.1)
        # heartbeats kept coming (1 Hz simulated = 4 Hz wall): no gap of more than 2 s, none missing at the end
        gaps = np.diff([t0] + hb_times + [time.monotonic()])
        assert gaps.max() < 2.0, f"heartbeats stalled for {gaps.max():.1f} s"
        assert len(hb_times) >= 4
        ack = client.command(400, 1)
        assert ack is not None and ack.result == 0  # still serving commands
        c = srv.stats()["links"]["test"]
        assert c["garbage_bytes"] > 100_000 and c["truncated"] > 0 and c["bad_crc"] > 0
        assert c["frames_in"] >= 1
        assert sum(m.get_type() == "AUTOPILOT_VERSION" for m in client.messages) >= 1


def test_tcp_link_serves_mavlink():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    dead = UdpClient()
    try:
        with sitl_server(config(), dead.port, speed=4.0, tcp_port=port):
            s = socket.create_connection(("127.0.0.1", port), timeout=5.0)
            peer = MavPeer()
            got = []
            try:
                end = time.monotonic() + 5.0
                sent = False
                while time.monotonic() < end and not any(m.get_type() == "COMMAND_ACK" for m in got):
                    data = s.recv(65536)
                    got += peer.rx.parse_buffer(data) or []
                    if not sent and any(m.get_type() == "HEARTBEAT" for m in got):
                        peer.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                        frame = peer.take()
                        s.sendall(frame[:9])  # split across segments on purpose
                        time.sleep(0.05)
                        s.sendall(frame[9:])
                        sent = True
            finally:
                s.close()
            acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
            assert acks and acks[0].command == 400 and acks[0].result == 0
    finally:
        dead.close()


def test_the_remote_follows_the_peer_like_px4(client):
    other = UdpClient()  # the configured remote: never answers
    try:
        with sitl_server(config(), other.port, speed=4.0) as srv:
            heartbeat(other)
            client.mav.heartbeat_send(6, 8, 0, 0, 0)
            client.send(addr=("127.0.0.1", srv.udp_ports["test"]))
            assert heartbeat(client, 3.0) is not None
            junk_sender = UdpClient()
            try:  # garbage from a third address must not steal the link
                junk_sender.send(b"\x00" * 50, addr=("127.0.0.1", srv.udp_ports["test"]))
                time.sleep(0.2)
                assert heartbeat(client, 3.0) is not None
            finally:
                junk_sender.close()
    finally:
        other.close()


# ------------------------------------------------------------------------------------------------ lockstep
def lockstep_flight(seed: int) -> list[bytes]:
    """A fixed setpoint sequence in lockstep; returns every datagram the client received."""
    c = UdpClient()
    try:
        def respond(k):
            if k == 1:
                c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            if k == 230:
                c.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
            if k < 400:
                setpoint(c, 0.6)
            else:
                setpoint(c, 0.52, mask=128, rates=(0.05 * np.sin(k / 30.0), 0.0, 0.0))
            return c.take()

        with sitl_server(config(f"sim.seed={seed}", "sim.wind.kind=turbulence"), c.port, lockstep=True):
            assert lockstep_run(c, respond, 600) == 600
            assert c.wait(lambda m: m.get_type() == "TIMESYNC" and m.tc1 == 0, 5.0) is not None  # last period
        return list(c.datagrams)
    finally:
        c.close()


def test_lockstep_is_bit_identical_for_the_same_seed_and_setpoints():
    a = lockstep_flight(7)
    b = lockstep_flight(7)
    assert len(a) > 600 and a == b
    peer = MavPeer()
    msgs = peer.decode(a)
    times = [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]
    assert times == sorted(times) and times[-1] == 3000  # simulation time: 600 periods of 5 ms
    assert any(m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD for m in msgs)
    assert lockstep_flight(8) != a  # another seed: other noise


def test_lockstep_refuses_link_faults():
    from sitl.server import ServerError, SitlServer

    with pytest.raises(ServerError, match="lockstep"):
        SitlServer(config("sitl.faults.uplink_loss=0.1"), lockstep=True, udp_links=[]).open()


# ------------------------------------------------------------------------------------------------ signing
def test_signing_rejects_unsigned_commands_when_a_key_is_set(client):
    signed = UdpClient(signing_key=KEY, link_id=3)
    wrong = UdpClient(signing_key=bytes(range(32)), link_id=4)
    try:
        with sitl_server(config(), client.port, speed=4.0, signing_key=KEY) as srv:
            hb = heartbeat(client)
            raw = client.datagrams[-1]
            assert raw[0] == 0xFD and raw[2] & 1  # the vehicle signs its output
            assert client.command(400, 1, timeout_s=1.0) is None
            assert not srv.vehicle.autopilot.armed
            port = srv.udp_ports["test"]
            wrong.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            wrong.send(addr=("127.0.0.1", port))
            time.sleep(0.3)
            assert not srv.vehicle.autopilot.armed
            c = srv.stats()["links"]["test"]
            assert c["unsigned_rejected"] >= 1 and c["bad_signature"] >= 1
            signed.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            signed.send(addr=("127.0.0.1", port))
            ack = signed.wait_type("COMMAND_ACK", 3.0, lambda m: m.command == 400)
            assert ack is not None and ack.result == 0 and srv.vehicle.autopilot.armed
            assert hb.get_srcSystem() == 1
    finally:
        signed.close()
        wrong.close()


# ------------------------------------------------------------------------------------------------ command line
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_cli_serves_and_exits_cleanly_on_signal(client, sig):
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "--udp-out", f"127.0.0.1:{client.port}", "--speed", "2"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        hb = heartbeat(client, 15.0)
        assert hb.autopilot == 12
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert f"{signal.Signals(sig).name} received, stopping" in out and "stopped at t=" in out


def test_flightctl_sitl_subcommand_runs_the_sitl(client):
    from flightctl.cli import main

    assert main(["sitl", "--udp-out", f"127.0.0.1:{client.port}", "--speed", "max", "--duration", "2",
                 "--autopilot", "ardupilot", "-q"]) == 0
    hbs = []
    while True:
        new = client.pump(0.2)
        if not new:
            break
        hbs += [m for m in new if m.get_type() == "HEARTBEAT"]
    assert len(hbs) >= 2 and hbs[0].autopilot == 3


def test_cli_reports_parameter_errors(capsys):
    from sitl.cli import main

    assert main(["--set", "sitl.px4.com_obl_rc_act=12", "--duration", "1"]) == 2
    assert "sitl.px4.com_obl_rc_act" in capsys.readouterr().err


def test_lockstep_timesync_request_tells_the_time_without_advancing_it(client):
    with sitl_server(config(), client.port, lockstep=True) as srv:
        lockstep_run(client, lambda k: setpoint(client, 0.0, mask=NULL_SETPOINT_MASK) or client.take(), 10)
        assert client.wait(lambda m: m.get_type() == "TIMESYNC" and m.tc1 == 0, 5.0) is not None
        client.marker_pending = True
        t_us = srv.vehicle.t_us
        client.mav.timesync_send(0, 42)
        client.send()
        reply = client.wait_type("TIMESYNC", 3.0, lambda m: m.tc1 != 0)
        assert reply is not None and (reply.tc1, reply.ts1) == (t_us * 1000, 42) and t_us == 50_000
        time.sleep(0.2)
        assert srv.vehicle.t_us == t_us
