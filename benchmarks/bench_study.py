"""Benchmark of the in-process study loop (not a test: prints figures, asserts nothing).

Prints, for the paper's 16 s mission (1 kHz physics, 200 Hz control, Kalman filters on, kf_sat):
* the wall time and real-time factor of a whole run (best of N), against the target of >= 50x real time;
* the per-tick cost of estimator + controller (FlightCore.on_samples + FlightCore.step), p50 and p99 [us];
* the split of the run between that core and everything else (physics, sensors, wind, mixer, logging),
  as ratios within the same run, which is what stays meaningful on a shared, noisy machine.

Usage: python benchmarks/bench_study.py [--runs 3] [--config kf_sat]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import flightctl.core as core_mod
from flightctl.config import load_config
from flightctl.simulate import CONFIGS, Scenario, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--config", default="kf_sat", choices=list(CONFIGS))
    args = ap.parse_args()
    cfg = load_config()
    est, law = CONFIGS[args.config]
    duration = cfg.mission.profiles[cfg.mission.default].duration_s

    walls = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        simulate(cfg, est, law, Scenario(), args.config)
        walls.append(time.perf_counter() - t0)
    best = min(walls)

    # Per-tick cost of the core, measured by wrapping its two entry points for one more run.
    tick_ns: list[int] = []
    orig_samples, orig_step = core_mod.FlightCore.on_samples, core_mod.FlightCore.step
    pending = [0]

    def on_samples(self, samples):
        t = time.perf_counter_ns()
        orig_samples(self, samples)
        pending[0] = time.perf_counter_ns() - t

    def step(self, t_us):
        t = time.perf_counter_ns()
        out = orig_step(self, t_us)
        tick_ns.append(pending[0] + time.perf_counter_ns() - t)
        return out

    core_mod.FlightCore.on_samples, core_mod.FlightCore.step = on_samples, step
    try:
        t0 = time.perf_counter()
        simulate(cfg, est, law, Scenario(), args.config)
        wall_instr = time.perf_counter() - t0
    finally:
        core_mod.FlightCore.on_samples, core_mod.FlightCore.step = orig_samples, orig_step
    us = np.array(tick_ns) / 1000.0
    core_s = us.sum() / 1e6

    print(f"mission: {duration:.0f} s, physics {cfg.sim.physics_rate_hz:.0f} Hz, control {cfg.sim.control_rate_hz:.0f} Hz, config {args.config}")
    print(f"wall time (best of {args.runs}): {best:.3f} s   real-time factor: {duration / best:.1f}x   (target >= 50x)")
    print(f"estimator + controller per tick: p50 {np.percentile(us, 50):.1f} us, p99 {np.percentile(us, 99):.1f} us, "
          f"max {us.max():.1f} us over {len(us)} ticks")
    print(f"share of the (instrumented) run: core {100 * core_s / wall_instr:.0f} %, "
          f"physics + sensors + wind + mixer + logging {100 * (1 - core_s / wall_instr):.0f} %")


if __name__ == "__main__":
    main()
