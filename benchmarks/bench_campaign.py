"""Benchmark of ``flightctl campaign``'s engine (not a test: prints figures, asserts nothing).

Prints, for N study runs of the default mission (kf_sat, seeds 1..N):
* the study called directly (``iter_study`` in a loop, warm): runs/s, the reference;
* the campaign serially (``--workers 0``: the same runs through run_batch and the results table): the
  per-run overhead against the direct call (target <= 10 %);
* the campaign on the engine's embedded LocalCluster (``engine.start_client``) of 1 and of 2 workers (started
  and warmed before the clock starts): runs/s, and the ratio 2 workers / 1 worker (target >= 1.8x on 2 cores),
  the per-run overhead of 1 worker against the direct call, and each worker's resident memory after the runs;
* each engine figure is compared with the direct loop timed just before and just after it;
* the machine's load average before and after (on a shared machine the ratio is only meaningful when the
  load is under the core count).

Usage: nice -n 19 python benchmarks/bench_campaign.py [--runs 64] [--batch 8]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--batch", type=int, default=8)
    args = ap.parse_args()

    from flightctl.campaign import engine, runner
    from flightctl.campaign.spec import campaign_from_options
    from flightctl.campaign.table import ResultsTable
    from flightctl.config import load_config
    from flightctl.simulate import Scenario
    from flightctl.study import iter_study

    cfg = load_config()
    n = args.runs
    campaign = campaign_from_options("study", f"1-{n}", batch=args.batch)
    print(f"load average before: {os.getloadavg()}; {os.cpu_count()} cores; {n} runs, batch {args.batch}")
    runner.warm(cfg)

    def direct() -> float:
        t0 = time.perf_counter()
        for seed in range(1, n + 1):
            for _ in iter_study(cfg, ["kf_sat"], Scenario(seed=seed)):
                pass
        return time.perf_counter() - t0

    # The machine's speed drifts by 10-15 % over minutes, so each engine figure is compared with the direct
    # loop run just before and just after it, not with one reference at the start.
    with tempfile.TemporaryDirectory() as tmp:
        before = direct()
        print(f"direct study: {n / before:.2f} runs/s ({1000 * before / n:.1f} ms per run)")
        res = engine.run_campaign(campaign, cfg, ResultsTable(Path(tmp) / "s.parquet"), workers=0,
                                  say=lambda s: None)
        after = direct()
        print(f"campaign, serial: {n / res.wall_s:.2f} runs/s; overhead per run vs direct "
              f"{100 * (2 * res.wall_s / (before + after) - 1):+.1f} % (direct {n / after:.2f} runs/s after)")
        rates = {}
        for workers in (1, 2):
            # the engine's own cluster (engine.start_client: its Dask settings), started and warmed first
            client, cluster = engine.start_client(workers=workers, dashboard=False)
            try:
                client.run(runner.warm, cfg)
                before = direct()
                res = engine.run_campaign(campaign, cfg, ResultsTable(Path(tmp) / f"w{workers}.parquet"),
                                          client=client, dashboard=False, say=lambda s: None)
                after = direct()
                rss = client.run(lambda: __import__("psutil").Process().memory_info().rss)
            finally:
                client.close()
                cluster.close()
            rates[workers] = n / res.wall_s
            extra = (f"; overhead per run vs direct {100 * (2 * res.wall_s / (before + after) - 1):+.1f} %"
                     if workers == 1 else f"; ratio to 1 worker {rates[2] / rates[1]:.2f}x, to direct "
                     f"{rates[2] * (before + after) / (2 * n):.2f}x")
            print(f"campaign, {workers} worker{'s' if workers > 1 else ''}: {rates[workers]:.2f} runs/s{extra} "
                  f"(direct {n / before:.2f} / {n / after:.2f} runs/s around it); "
                  f"memory per worker {', '.join(f'{v / 2**20:.0f} MiB' for v in rss.values())}")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
