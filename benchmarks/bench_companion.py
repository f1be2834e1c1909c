"""Benchmark of the companion's tick (not a test: prints figures, asserts nothing).

* per-tick compute: decode (codec.feed of the telemetry datagram of one tick, as on a UDP link) -> estimator
  -> controller -> mapping -> encode (SET_ATTITUDE_TARGET), p50 / p99 [us] (target p99 <= 200 us). The
  telemetry is a real flight's: what the companion received from the bundled SITL between two of its
  setpoints in the golden nominal flight (tests/data/golden/nominal/flight.tlog: HIGHRES_IMU and ATTITUDE
  every tick, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and ALTITUDE at 50 Hz, ...; not TIMESYNC, which the
  lockstep SITL sends every tick as its period marker and a live link carries at about 1 Hz), so the
  estimator takes off, flies and lands as in flight. Also printed: the p50 of each stage. The flight is fed ``--blocks`` times; the block with the lowest p99 is printed (the machines
  are shared: the least disturbed block), with the spread over blocks;
* telemetry-in to setpoint-out latency over loopback UDP against a pymavlink echo peer, p50 / p99 [ms]
  (target p99 <= 1 ms);
* the loop rate the wall-clock scheduler achieves at 200 Hz and 500 Hz with that work per tick;
* forwarding (``--forward-blocks``): the tick with the telemetry forwarded to a ground station over loopback UDP
  (flightctl.io.forward: queued in the pump, flushed after the tick: one sendto per datagram and a non-blocking
  read of what the station sent, filtered), against the same ticks without, in alternating blocks of one run,
  paced at 200 Hz as in flight: p50 / p99 of each and their ratios, and the flush's own cost. The station (its
  own process) drains its socket and sends a HEARTBEAT and a parameter read every 200 datagrams.

Usage: python benchmarks/bench_companion.py [--blocks 5] [--forward-blocks 4] [--forward-ticks 1200]
"""

from __future__ import annotations

import argparse
import socket
import time
from pathlib import Path

import numpy as np

from flightctl.config import load_config
from flightctl.control import mapping
from flightctl.core import FlightCore
from flightctl.io.tlog import scan_tlog
from flightctl.mavlink.codec import Codec
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample

SAMPLES = (ImuSample, AttitudeSample, PositionSample, BaroSample)


GOLDEN = Path(__file__).resolve().parents[1] / "tests" / "data" / "golden" / "nominal" / "flight.tlog"
_SET_ATTITUDE_TARGET = 82
_TIMESYNC = 111


def _flight_ticks(path: Path) -> list:
    """The telemetry the companion received per tick in a recorded flight: one datagram (the vehicle's
    frames concatenated) per interval between two of the companion's SET_ATTITUDE_TARGETs."""
    records = scan_tlog(path.read_bytes()).records
    vehicle = next(r.sysid for r in records if r.msgid == 0)     # the first HEARTBEAT is the vehicle's
    ticks, frames = [], []
    for r in records:
        if r.sysid == vehicle:
            if r.msgid != _TIMESYNC:
                frames.append(r.packet)
        elif r.msgid == _SET_ATTITUDE_TARGET and frames:
            ticks.append(b"".join(frames))
            frames = []
    return ticks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--forward-blocks", type=int, default=4,
                    help="blocks with and without forwarding (alternating), each paced at 200 Hz; 0: skip")
    ap.add_argument("--forward-ticks", type=int, default=1200, help="ticks per forwarding block (the flight's first)")
    args = ap.parse_args()
    cfg = load_config()
    v = cfg.vehicle
    thrust = mapping.ThrustCalibration.from_model(v.mass_kg, v.gravity_m_s2, v.u1_max_n)
    limits = mapping.SetpointLimits()
    flight = _flight_ticks(GOLDEN)

    def new_stack():
        codec = Codec(target_system=1, target_component=1)
        core = FlightCore(cfg, "kf", profile="short")
        return codec, core

    def tick(codec, core, data_in: bytes, t_last: list, split: list | None = None) -> bytes:
        t0 = time.perf_counter_ns()
        samples = [e for e in codec.feed(data_in, datagram=True) if isinstance(e, SAMPLES)]
        if samples:
            t_last[0] = max(t_last[0], max(e.t_us for e in samples))
        t1 = time.perf_counter_ns()
        core.on_samples(samples)
        t_us = t_last[0]
        t2 = time.perf_counter_ns()
        tk = core.step(t_us)
        out = tk.out
        t3 = time.perf_counter_ns()
        rates = mapping.body_rate_setpoint((0.0, 0.0, 0.0), (out.u2_nm, out.u3_nm, out.u4_nm), 0.0, v.inertia_kg_m2,
                                           v.rotor_inertia_kg_m2, 1.0, 0.05, 0.005, limits.rate_max_rad_s)
        sp, _ = mapping.clamp_setpoint(mapping.rates_setpoint(rates, thrust.normalize(out.u1_n), t_us), limits)
        data = codec.encode_setpoint(sp)
        core.on_actuators((out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm), 0.0)
        if split is not None:
            split.append((t1 - t0, t2 - t1, t3 - t2, time.perf_counter_ns() - t3))
        return data

    blocks = []
    for _ in range(args.blocks):
        codec, core = new_stack()
        t_last = [0]
        costs, split = [], []
        for k, data_in in enumerate(flight):
            t0 = time.perf_counter_ns()
            tick(codec, core, data_in, t_last, split)
            costs.append((time.perf_counter_ns() - t0) / 1000.0)
            if k == 0:
                core.start_mission(t_last[0])
        c = np.array(costs[1:])
        stages = np.percentile(np.array(split[1:]) / 1000.0, 50, axis=0)
        blocks.append((np.percentile(c, 99), np.percentile(c, 50), c.max(), tuple(stages)))
    p99, p50, worst, stages = min(blocks)
    print(f"per-tick decode -> estimator -> controller -> encode ({len(flight)} ticks of a recorded flight, "
          f"best of {args.blocks} blocks): p50 {p50:.0f} us, p99 {p99:.0f} us, max {worst:.0f} us "
          f"(target p99 <= 200 us); p99 over the blocks {min(b[0] for b in blocks):.0f}-{max(b[0] for b in blocks):.0f} us")
    print("   p50 per stage: decode {:.0f} us, estimator {:.0f} us, guidance + controller {:.0f} us, "
          "mapping + clamp + encode {:.0f} us".format(*stages))
    def airborne():
        """A fresh stack fed the first 2 s of the flight (off the ground), and the ticks that follow."""
        codec, core = new_stack()
        t_last = [0]
        for k, data_in in enumerate(flight[:400]):
            tick(codec, core, data_in, t_last)
            if k == 0:
                core.start_mission(t_last[0])
        return codec, core, t_last, flight[400:]

    # latency over loopback: a peer sends the telemetry, we tick and answer; the peer measures the round trip
    codec, core, t_last, rest = airborne()
    a, b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    a.settimeout(1.0)
    b.settimeout(1.0)
    lat = []
    try:
        for data_in in rest[:1000]:
            t0 = time.perf_counter_ns()
            b.sendto(data_in, a.getsockname())
            data, peer = a.recvfrom(4096)
            a.sendto(tick(codec, core, data, t_last), peer)
            b.recvfrom(4096)
            lat.append((time.perf_counter_ns() - t0) / 1e6)
    finally:
        a.close()
        b.close()
    lat = np.array(lat)
    print(f"telemetry-in to setpoint-out over loopback: p50 {np.percentile(lat, 50):.3f} ms, "
          f"p99 {np.percentile(lat, 99):.3f} ms (target p99 <= 1 ms)")

    for rate in (200.0, 500.0):
        codec, core, t_last, rest = airborne()
        period = 1.0 / rate
        n = min(int(rate * 2), len(rest))
        start = time.perf_counter()
        nxt = start
        for k in range(n):
            tick(codec, core, rest[k], t_last)
            nxt += period
            delay = nxt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        achieved = n / (time.perf_counter() - start)
        print(f"loop rate at {rate:.0f} Hz: achieved {achieved:.1f} Hz over {n} ticks")

    if args.forward_blocks > 0:
        _bench_forward(flight[:args.forward_ticks], new_stack, tick, args.forward_blocks)


#: the ground station of :func:`_bench_forward`: prints its UDP port, drains its socket, answers every 200th
#: datagram with a HEARTBEAT and a PARAM_REQUEST_READ, and stops when its stdin closes
_STATION = r"""
import select, socket, sys
from pymavlink.dialects.v20 import ardupilotmega as mavlink
class Buf:
    data = b""
    def write(self, b):
        self.data += bytes(b)
buf = Buf()
enc = mavlink.MAVLink(buf, 255, 190)
enc.heartbeat_send(6, 8, 0, 0, 4)
enc.param_request_read_send(1, 1, b"MPC_THR_HOVER", -1)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
n = 0
while True:
    r, _, _ = select.select([s, sys.stdin], [], [], 1.0)
    if sys.stdin in r:
        break
    if s in r:
        _, addr = s.recvfrom(65535)
        n += 1
        if n % 200 == 1:
            s.sendto(buf.data, addr)
"""


def _bench_forward(flight: list, new_stack, tick, n_blocks: int) -> None:
    """Tick p99 with and without forwarding to a loopback ground station, alternating blocks (module docstring)."""
    import subprocess
    import sys

    from flightctl.io.forward import Forwarder

    # the ground station runs in its own process (a thread here would take the GIL from the ticks it measures)
    station = subprocess.Popen([sys.executable, "-c", _STATION], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               text=True)
    port = int(station.stdout.readline())
    fwd = Forwarder([f"udpout:127.0.0.1:{port}"])
    # per block: the tick's wall p50 / p99, its thread-CPU p99 (which leaves out the time the thread was preempted
    # on the shared machine and includes the system calls) and the p99 lateness of the tick's start against its
    # 200 Hz schedule (what a long flush after the previous tick would show) [us]
    results = {False: [], True: []}
    flush_wall, flush_cpu = [], []
    cpu = time.thread_time_ns
    try:
        for b in range(2 * n_blocks):
            forward = b % 2 == 1
            codec, core = new_stack()
            t_last = [0]
            wall, cpu_us, late = [], [], []
            nxt = time.perf_counter()
            for k, data_in in enumerate(flight):
                # as the companion at 200 Hz: wait for the tick's time, the pump queues what it read, the tick
                # decides and sends the setpoint, then the forwarder flushes (sends to the station, reads from it)
                nxt += 0.005
                delay = nxt - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                t0, c0 = time.perf_counter_ns(), cpu()
                late.append(max(0.0, t0 * 1e-3 - nxt * 1e6))
                if forward:
                    fwd.queue(data_in)
                tick(codec, core, data_in, t_last)
                wall.append((time.perf_counter_ns() - t0) / 1000.0)
                cpu_us.append((cpu() - c0) / 1000.0)
                if forward:
                    t1, c1 = time.perf_counter_ns(), cpu()
                    fwd.flush()
                    flush_wall.append((time.perf_counter_ns() - t1) / 1000.0)
                    flush_cpu.append((cpu() - c1) / 1000.0)
                if k == 0:
                    core.start_mission(t_last[0])
            w = np.array(wall[1:])
            results[forward].append((float(np.percentile(w, 50)), float(np.percentile(w, 99)),
                                     float(np.percentile(cpu_us[1:], 99)), float(np.percentile(late[1:], 99))))
    finally:
        fwd.close()
        station.stdin.close()
        try:
            station.wait(5.0)
        except subprocess.TimeoutExpired:
            station.kill()
            station.wait()
    on, off = np.median(np.array(results[True]), axis=0), np.median(np.array(results[False]), axis=0)
    print(f"forwarding to a loopback ground station (median of {n_blocks} alternating blocks each way, {len(flight)} "
          f"ticks at 200 Hz per block), with / without [us]: tick p50 {on[0]:.0f} / {off[0]:.0f} "
          f"(ratio {on[0] / off[0]:.2f}), p99 {on[1]:.0f} / {off[1]:.0f} (ratio {on[1] / off[1]:.2f}); tick thread-CPU "
          f"p99 {on[2]:.0f} / {off[2]:.0f} (ratio {on[2] / off[2]:.2f}); tick start late p99 {on[3]:.0f} / {off[3]:.0f}")
    fw, fc = np.array(flush_wall), np.array(flush_cpu)
    print(f"   the flush after each tick (send to the station, read from it): wall p50 {np.percentile(fw, 50):.0f} us, "
          f"p99 {np.percentile(fw, 99):.0f} us; thread-CPU p50 {np.percentile(fc, 50):.0f} us, p99 "
          f"{np.percentile(fc, 99):.0f} us; {fwd.to_gcs_datagrams} datagrams forwarded, {fwd.to_gcs_dropped} dropped, "
          f"{fwd.from_gcs_frames} frames from the station passed, blocked {dict(fwd.blocked)}")

if __name__ == "__main__":
    main()
