"""Benchmark (not a test): the kf estimator's stage of the companion tick alone, for A/B comparisons of two trees.

Prints the p50 of FlightCore.on_samples, of FlightCore.step and of the codec's decode (the machine's reference)
per tick of the golden nominal flight, best of 5 blocks.

Usage: PYTHONPATH=. python benchmarks/bench_estimator_stage.py [LABEL], in each tree by turns
(docs/performance.md §11).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_companion as bc  # noqa: E402

from flightctl.config import load_config  # noqa: E402
from flightctl.core import FlightCore  # noqa: E402
from flightctl.mavlink.codec import Codec  # noqa: E402


def main() -> None:
    cfg = load_config()
    flight = bc._flight_ticks(bc.GOLDEN)
    best = [1e9, 1e9, 1e9]                # on_samples, step, decode [us]
    for _ in range(5):
        codec, core = Codec(target_system=1, target_component=1), FlightCore(cfg, "kf", profile="short")
        t_last = 0
        costs = []
        for k, data in enumerate(flight):
            t0 = time.perf_counter_ns()
            samples = [e for e in codec.feed(data, datagram=True) if isinstance(e, bc.SAMPLES)]
            if samples:
                t_last = max(t_last, max(e.t_us for e in samples))
            t1 = time.perf_counter_ns()
            core.on_samples(samples)
            t2 = time.perf_counter_ns()
            out = core.step(t_last).out
            t3 = time.perf_counter_ns()
            core.on_actuators((out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm), 0.0)
            if k == 0:
                core.start_mission(t_last)
            costs.append((t2 - t1, t3 - t2, t1 - t0))
        p50 = np.percentile(np.array(costs[1:]) / 1e3, 50, axis=0)
        best = [min(b, float(v)) for b, v in zip(best, p50)]
    label = sys.argv[1] if len(sys.argv) > 1 else "this tree"
    print(f"{label}: on_samples p50 {best[0]:.1f} us, step p50 {best[1]:.1f} us, decode p50 {best[2]:.1f} us, "
          f"on_samples/decode {best[0] / best[2]:.3f}")


if __name__ == "__main__":
    main()
