"""Where a replay's time goes, per module (a profile, not a test: prints figures, asserts nothing).

Replays one log with ``cProfile`` ``--repeat`` times (after one warm-up replay) and prints the internal time
summed per module of this tree, per installed package, and for everything else (builtins and generated code),
as the mean over the repeats. Run it in two worktrees to compare two commits module by module
(docs/performance.md §15).

Usage: PYTHONPATH=$PWD python benchmarks/profile_replay.py [--log PATH] [--estimator sensor_ekf] [--rate 200]
"""

from __future__ import annotations

import argparse
import collections
import cProfile
import pstats
from pathlib import Path

ULG = Path(__file__).resolve().parents[1] / "tests/data/logs/px4_auavx21_handheld_pyulog_sample.ulg"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, default=ULG)
    ap.add_argument("--estimator", default="sensor_ekf", help="(a tree older than 2026-12-25 calls it 'raw')")
    ap.add_argument("--rate", type=float, default=200.0, help="control rate [Hz]")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--top", type=int, default=30)
    args = ap.parse_args()

    from flightctl.config import load_config
    from flightctl.replay.run import ReplayOptions, replay_file

    def loader(extra):
        return load_config(None, overrides=list(extra))

    def once():
        replay_file(args.log, loader, ReplayOptions(estimator=args.estimator, rate_hz=args.rate))

    once()                                   # warm: the compiled kernels, the imports
    root = str(Path.cwd()) + "/"
    per_module: collections.Counter = collections.Counter()
    for _ in range(args.repeat):
        prof = cProfile.Profile()
        prof.enable()
        once()
        prof.disable()
        for (filename, _line, _name), (_cc, _nc, tottime, _ct, _callers) in pstats.Stats(prof).stats.items():
            if filename.startswith(root):
                key = filename[len(root):]
            elif "site-packages/" in filename:
                key = "package " + filename.split("site-packages/")[-1].split("/")[0]
            else:
                key = "other (builtins, generated code)"
            per_module[key] += tottime / args.repeat
    for key, seconds in per_module.most_common(args.top):
        print(f"{seconds * 1e3:8.1f} ms  {key}")
    print(f"{sum(per_module.values()) * 1e3:8.1f} ms  total ({args.log.name}, {args.estimator}, {args.rate:.0f} Hz)")


if __name__ == "__main__":
    main()
