"""Benchmark (not a test): what flightctl.frozen.maker saves in the golden .tlog replay.

Counts the records built through ``maker`` during one replay, measures each record type's constructor and its
``maker`` constructor by turns in this process, and prints the saving against the replay's own time in this
process (a ratio, which holds on a loaded machine better than two timed replays do).

Usage: PYTHONPATH=. python benchmarks/bench_frozen.py   (docs/performance.md §11)
"""

from __future__ import annotations

import collections
import dataclasses
import sys
import timeit
from pathlib import Path

import flightctl.frozen as fz

counts: collections.Counter = collections.Counter()
_real = fz.maker


def _counting(cls):
    make = _real(cls)

    def counted(*args):
        counts[cls] += 1
        return make(*args)
    return counted


fz.maker = _counting          # before the modules that bind their constructors at import are imported
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_replay as br  # noqa: E402

from flightctl.config import load_config  # noqa: E402
from flightctl.replay.run import ReplayOptions, replay_file  # noqa: E402


def main() -> None:
    loader = lambda extra: load_config(None, overrides=list(extra))  # noqa: E731
    res = replay_file(br.TLOG, loader, ReplayOptions())
    ticks = len(res.ticks["t_us"])
    saved_us = 0.0
    for cls, n in sorted(counts.items(), key=lambda kv: -kv[1]):
        args = tuple(range(len(dataclasses.fields(cls))))
        make = _real(cls)
        ctor = fast = 1e9
        for _ in range(7):                      # by turns, best of 7
            ctor = min(ctor, timeit.timeit(lambda: cls(*args), number=20000) / 20000 * 1e6)
            fast = min(fast, timeit.timeit(lambda: make(*args), number=20000) / 20000 * 1e6)
        saved_us += n * (ctor - fast)
        print(f"{cls.__name__:18s} {n / ticks:5.2f} per tick  constructor {ctor:.3f} us  maker {fast:.3f} us")
    t = min(timeit.repeat(lambda: replay_file(br.TLOG, loader, ReplayOptions()), number=1, repeat=3))
    print(f"replay {t:.3f} s for {ticks} ticks ({t / ticks * 1e6:.1f} us per tick); maker saves {saved_us / 1e6:.3f} s"
          f" = {saved_us / ticks:.1f} us per tick = {saved_us / 1e6 / t * 100:.1f} % of the replay")


if __name__ == "__main__":
    main()
