"""Long hostile-autopilot run: ``python -m tests.campaign.hostile_run --seeds 1-3`` (docs/reliability.md).

Flies every scenario of :data:`tests.campaign.hostile.SCENARIOS` once per seed (the seed moves the SITL's noise
and which frames the faults hit), prints one line per flight and the totals: setpoints checked and out of
limits, tracebacks, flights that ended completed or in a defined failsafe. Exit 0 when every flight met the
target, 1 otherwise, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys

from tests.campaign.hostile import SCENARIOS, fly


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.campaign.hostile_run", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1", help="seeds, e.g. 1-3 or 1,4,7 (default 1)")
    ap.add_argument("--only", default="", help="run only scenarios whose name contains this text")
    args = ap.parse_args(argv)
    try:
        seeds = _seeds(args.seeds)
    except ValueError:
        print(f"error: --seeds {args.seeds!r}: expected e.g. 1-3 or 1,4,7", file=sys.stderr)
        return 2
    logging.getLogger("sitl").setLevel(logging.ERROR)
    flights = checked = bad = tracebacks = defined = 0
    failed = []
    for seed in seeds:
        for sc in SCENARIOS:
            if args.only not in sc.name:
                continue
            r = fly(dataclasses.replace(sc, seed=seed))
            print(f"seed {seed} {r.line()}", flush=True)
            flights += 1
            checked += r.setpoints_checked
            bad += r.bad_setpoints
            tracebacks += bool(r.traceback)
            defined += r.defined_end
            if not r.ok:
                failed.append(f"{sc.name} (seed {seed})")
    print(f"{flights} flights: {defined} ended completed or in a defined failsafe; {checked} setpoints checked, "
          f"{bad} non-finite or out of range; {tracebacks} tracebacks")
    if failed:
        print("not meeting the target: " + ", ".join(failed))
    return 0 if not failed else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        sys.exit(130)
