"""Benchmark of the companion's tick (not a test: prints figures, asserts nothing).

* per-tick compute: decode (codec.feed of one HIGHRES_IMU + ATTITUDE datagram, as on a UDP link) -> estimator ->
  controller -> mapping -> encode (SET_ATTITUDE_TARGET), p50 / p99 [us] (target p99 <= 200 us);
* telemetry-in to setpoint-out latency over loopback UDP against a pymavlink echo peer, p50 / p99 [ms]
  (target p99 <= 1 ms);
* the loop rate the wall-clock scheduler achieves at 200 Hz and 500 Hz with that work per tick.

Usage: python benchmarks/bench_companion.py [--ticks 3000]
"""

from __future__ import annotations

import argparse
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2

from flightctl.config import load_config
from flightctl.control import mapping
from flightctl.core import FlightCore
from flightctl.mavlink.codec import Codec
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample

SAMPLES = (ImuSample, AttitudeSample, PositionSample, BaroSample)


class _Sink:
    def __init__(self):
        self.buf = b""

    def write(self, b):
        self.buf += b


def _telemetry(t_us: int) -> bytes:
    sink = _Sink()
    m = mav2.MAVLink(sink, srcSystem=1, srcComponent=1)
    m.highres_imu_send(t_us, 0.0, 0.0, -9.81, 0.01, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0x1FFF)
    m.attitude_send(t_us // 1000, 0.01, -0.01, 1.57, 0.0, 0.0, 0.0)
    return sink.buf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=3000)
    args = ap.parse_args()
    cfg = load_config()
    v = cfg.vehicle
    codec = Codec(target_system=1, target_component=1)
    core = FlightCore(cfg, "kf")
    core.start_mission(0)
    thrust = mapping.ThrustCalibration.from_model(v.mass_kg, v.gravity_m_s2, v.u1_max_n)
    limits = mapping.SetpointLimits()

    def tick(t_us: int, telemetry: bytes | None = None) -> bytes:
        data_in = _telemetry(t_us) if telemetry is None else telemetry
        samples = [e for e in codec.feed(data_in, datagram=True) if isinstance(e, SAMPLES)]
        core.on_samples(samples)
        tk = core.step(t_us)
        out = tk.out
        rates = mapping.body_rate_setpoint((0.0, 0.0, 0.0), (out.u2_nm, out.u3_nm, out.u4_nm), 0.0, v.inertia_kg_m2,
                                           v.rotor_inertia_kg_m2, 1.0, 0.05, 0.005, limits.rate_max_rad_s)
        sp, _ = mapping.clamp_setpoint(mapping.rates_setpoint(rates, thrust.normalize(out.u1_n), t_us), limits)
        data = codec.encode_setpoint(sp)
        core.on_actuators((out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm), 0.0)
        return data

    costs = []
    for k in range(1, args.ticks + 1):
        telemetry = _telemetry(k * 5000)          # what the autopilot sends: encoded outside the timing
        t0 = time.perf_counter_ns()
        tick(k * 5000, telemetry)
        costs.append((time.perf_counter_ns() - t0) / 1000.0)
    c = np.array(costs[100:])
    print(f"per-tick decode -> estimator -> controller -> encode: p50 {np.percentile(c, 50):.0f} us, "
          f"p99 {np.percentile(c, 99):.0f} us (target p99 <= 200 us)")

    # latency over loopback: a peer sends telemetry, we tick and answer; the peer measures the round trip
    a, b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    a.settimeout(1.0)
    b.settimeout(1.0)
    lat = []
    t_us = (args.ticks + 1) * 5000
    for _ in range(1000):
        t_us += 5000
        t0 = time.perf_counter_ns()
        b.sendto(_telemetry(t_us), a.getsockname())
        data, peer = a.recvfrom(2048)
        samples = [e for e in codec.feed(data, datagram=True) if isinstance(e, SAMPLES)]
        core.on_samples(samples)
        tk = core.step(t_us)
        sp = mapping.rates_setpoint((0.0, 0.0, 0.0), thrust.normalize(tk.out.u1_n), t_us)
        a.sendto(codec.encode_setpoint(sp), peer)
        b.recvfrom(2048)
        lat.append((time.perf_counter_ns() - t0) / 1e6)
    a.close()
    b.close()
    lat = np.array(lat)
    print(f"telemetry-in to setpoint-out over loopback: p50 {np.percentile(lat, 50):.3f} ms, "
          f"p99 {np.percentile(lat, 99):.3f} ms (target p99 <= 1 ms)")

    for rate in (200.0, 500.0):
        period = 1.0 / rate
        n = int(rate * 2)
        start = time.perf_counter()
        nxt = start
        for k in range(n):
            tick(t_us + k * 5000)
            nxt += period
            delay = nxt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        t_us += n * 5000
        achieved = n / (time.perf_counter() - start)
        print(f"loop rate at {rate:.0f} Hz: achieved {achieved:.1f} Hz")


if __name__ == "__main__":
    main()
