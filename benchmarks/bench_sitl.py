"""Benchmark of the bundled SITL (figures only, no asserts).

The client arms (forced), streams body-rate SET_ATTITUDE_TARGET (a small loop on the telemetry: level through
body rates, 2 m through thrust) and switches to OFFBOARD, so the rate loop and the mixer run as in flight. At
``--speed max`` a 200 Hz wall-clock stream is only a few Hz of simulated time, so that run raises COM_OF_LOSS_T
(``--set sitl.px4.com_of_loss_t_s=60``) to keep the vehicle in OFFBOARD; the figures report how many
heartbeats showed it armed in OFFBOARD.

1. Real-time factor at ``--speed max`` with the full default telemetry (both PX4 links, 'onboard' and
   'normal' profiles) and the client streaming at 200 Hz (wall clock) while parsing the telemetry.
   Target >= 20x.
2. Real-time factor in ``--lockstep`` with the client sending one rate setpoint per 5 ms control period
   (200 Hz of simulated time, closed loop on the period marker).
3. CPU used by the SITL process at real-time pacing (``--speed 1``) with the same 200 Hz client, in % of one
   core (user + system time of the process / wall time). Target <= 10 %.

Run:  python benchmarks/bench_sitl.py [--sim-seconds 20] [--cpu-seconds 10]
The SITL runs as a subprocess (``python -m sitl``), the client in this process.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

ROOT = Path(__file__).resolve().parents[1]


class _Buf:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, b) -> None:
        self.frames.append(bytes(b))


def _udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind(("127.0.0.1", 0))
    return s


def _start_sitl(args: list[str], ports: tuple[int, int]) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "sitl", "--udp-out", f"127.0.0.1:{ports[0]},onboard",
           "--udp-out", f"127.0.0.1:{ports[1]},normal", *args]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Client:
    """pymavlink client: arms (forced), streams body-rate setpoints, switches to OFFBOARD once accepted.

    The setpoints close a simple loop on the telemetry (level the vehicle through body rates, hold 2 m with
    thrust), as a companion would, so the vehicle keeps flying whatever the speed-up.
    """

    def __init__(self, offboard_after: int) -> None:
        self.offboard_after = offboard_after
        self.buf = _Buf()
        self.mav = mavlink.MAVLink(self.buf, 255, 190)
        self.rx = mavlink.MAVLink(None, 255, 190)
        self.offboard = False
        self.armed = False
        self.setpoints = 0
        self.k = 0
        self.heartbeats = 0
        self.heartbeats_flying = 0  # armed and in OFFBOARD
        self.roll = self.pitch = 0.0
        self.alt = self.climb = 0.0

    def feed(self, data: bytes) -> list:
        msgs = self.rx.parse_buffer(data) or []
        for m in msgs:
            if m.get_type() == "HEARTBEAT":
                self.heartbeats += 1
                if m.base_mode & 128 and m.custom_mode == 6 << 16:
                    self.heartbeats_flying += 1
            elif m.get_type() == "ATTITUDE":
                self.roll, self.pitch = m.roll, m.pitch
            elif m.get_type() == "LOCAL_POSITION_NED":
                self.alt, self.climb = -m.z, -m.vz
            elif m.get_type() == "COMMAND_ACK" and m.result == 0:
                if m.command == 176:
                    self.offboard = True
                elif m.command == 400:
                    self.armed = True
        return msgs

    def next_datagram(self) -> bytes:
        """A body-rate setpoint (level through rates, 2 m altitude through thrust), plus arm / mode commands."""
        self.k += 1
        thrust = min(max(0.5 + 0.1 * (2.0 - self.alt) - 0.1 * self.climb, 0.3), 0.7)
        self.mav.set_attitude_target_send(0, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], -1.0 * self.roll, -1.0 * self.pitch,
                                          0.0, thrust)
        self.setpoints += 1
        if not self.armed and self.k % 20 == 1:
            self.mav.command_long_send(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)
        if self.armed and not self.offboard and self.k > self.offboard_after and self.k % 20 == 1:
            self.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
        out = b"".join(self.buf.frames)
        self.buf.frames.clear()
        return out


def _drain(socks, addr_of: dict, client: _Client | None = None) -> int:
    n = 0
    for i, s in enumerate(socks):
        while True:
            try:
                data, addr = s.recvfrom(65535)
            except BlockingIOError:
                break
            addr_of[s] = addr
            n += len(data)
            if client is not None and i == 0:
                client.feed(data)
    return n


def paced(extra: list[str], seconds_wall: float | None, sim_seconds: float | None) -> dict:
    """Run the SITL with a 200 Hz wall-clock rate-setpoint client; returns wall, sim and CPU figures."""
    socks = (_udp_socket(), _udp_socket())
    for s in socks:
        s.setblocking(False)
    ports = (socks[0].getsockname()[1], socks[1].getsockname()[1])
    args = list(extra)
    if sim_seconds is not None:
        args += ["--duration", str(sim_seconds)]
    proc = _start_sitl(args, ports)
    # the stream must run > 1 s of simulated time before OFFBOARD: 21 setpoints at 200 Hz wall is enough at
    # 50x, and the client keeps asking until the mode is accepted
    client = _Client(offboard_after=20)
    addr_of: dict = {}
    rx_bytes = 0
    t_start = time.monotonic()
    cpu0 = None
    next_sp = t_start
    try:
        while proc.poll() is None:
            now = time.monotonic()
            rx_bytes += _drain(socks, addr_of, client)
            if socks[0] in addr_of and now >= next_sp:
                socks[0].sendto(client.next_datagram(), addr_of[socks[0]])
                next_sp += 0.005
                if cpu0 is None:
                    cpu0 = (_cpu_s(proc.pid), now)
            if seconds_wall is not None and cpu0 is not None and now - cpu0[1] >= seconds_wall:
                cpu1 = _cpu_s(proc.pid)
                proc.terminate()
                proc.wait(10)
                return {"wall_s": now - cpu0[1], "cpu_s": cpu1 - cpu0[0], "rx_bytes": rx_bytes,
                        "offboard": f"{client.heartbeats_flying}/{client.heartbeats} heartbeats"}
            time.sleep(max(0.0, min(next_sp - time.monotonic(), 0.001)))
        out = proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for s in socks:
            s.close()
    m = re.search(r"stopped at t=([\d.]+) s after ([\d.]+) s wall", out)
    if not m:
        raise RuntimeError(f"no summary line in the SITL output:\n{out}")
    return {"sim_s": float(m.group(1)), "wall_s": float(m.group(2)), "rx_bytes": rx_bytes,
            "offboard": f"{client.heartbeats_flying}/{client.heartbeats} heartbeats"}


def lockstep(sim_seconds: float) -> dict:
    """Closed-loop lockstep: one rate setpoint per control period, sent when the period marker arrives."""
    socks = (_udp_socket(), _udp_socket())
    ports = (socks[0].getsockname()[1], socks[1].getsockname()[1])
    proc = _start_sitl(["--lockstep", "--duration", str(sim_seconds)], ports)
    socks[0].settimeout(10.0)
    socks[1].setblocking(False)
    client = _Client(offboard_after=250)  # 1.25 s of simulated time
    t0 = t_last = None
    try:
        while proc.poll() is None:
            try:
                data, addr = socks[0].recvfrom(65535)
            except socket.timeout:
                break
            _drain([socks[1]], {})
            msgs = client.feed(data)
            # each period ends with TIMESYNC(tc1 = 0): answer it with the next setpoint
            if msgs and msgs[-1].get_type() == "TIMESYNC" and msgs[-1].tc1 == 0:
                t_last = time.monotonic()
                if t0 is None:
                    t0 = t_last
                socks[0].sendto(client.next_datagram(), addr)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for s in socks:
            s.close()
    return {"sim_s": (client.setpoints - 1) * 0.005, "wall_s": t_last - t0,
            "offboard": f"{client.heartbeats_flying}/{client.heartbeats} heartbeats"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-seconds", type=float, default=60.0, help="simulated seconds of the --speed max run")
    ap.add_argument("--cpu-seconds", type=float, default=10.0, help="wall seconds of the CPU measurement")
    a = ap.parse_args()
    r = paced(["--speed", "max", "--set", "sitl.px4.com_of_loss_t_s=60", "--set", "sitl.px4.offboard_min_rate_hz=0.5"],
              None, a.sim_seconds)
    print(f"--speed max, full default telemetry, 200 Hz rate-setpoint client: {r['sim_s']:.1f} s simulated in "
          f"{r['wall_s']:.2f} s wall -> real-time factor {r['sim_s'] / r['wall_s']:.1f}x (target >= 20x); "
          f"client received {r['rx_bytes'] / 1e6:.1f} MB; armed in OFFBOARD in {r['offboard']}")
    r = lockstep(10.0)
    print(f"--lockstep, one rate setpoint per 5 ms period (closed loop): {r['sim_s']:.1f} s simulated in "
          f"{r['wall_s']:.2f} s wall -> real-time factor {r['sim_s'] / r['wall_s']:.1f}x; "
          f"armed in OFFBOARD in {r['offboard']}")
    r = paced(["--speed", "1"], a.cpu_seconds, None)
    print(f"--speed 1 (real time), 200 Hz rate-setpoint client: SITL CPU {r['cpu_s']:.2f} s over "
          f"{r['wall_s']:.1f} s wall -> {100 * r['cpu_s'] / r['wall_s']:.1f} % of one core (target <= 10 %); "
          f"armed in OFFBOARD in {r['offboard']}")


if __name__ == "__main__":
    main()
