"""Long SITL fuzz run: ``python -m tests.campaign.fuzz_sitl --frames 100000`` (docs/reliability.md).

Feeds hostile datagrams (tests/campaign/frames.py) to both personalities of the bundled SITL: the sans-IO endpoint
and the in-process lockstep server in simulated time, and (``--udp-frames``) a ``python -m sitl`` process over
loopback UDP in real time. Prints one line per run and exits 0 when every check passed, 1 otherwise, 2 on bad
arguments.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from tests.campaign.sitl_fuzz import fuzz_sans_io, fuzz_udp


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.campaign.fuzz_sitl", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000, help="datagrams per personality and target (sans-IO)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the datagrams and the simulation")
    ap.add_argument("--personality", choices=["px4", "ardupilot", "both"], default="both")
    ap.add_argument("--targets", default="sans-io,lockstep",
                    help="comma-separated: sans-io, lockstep (default both)")
    ap.add_argument("--udp-frames", type=int, default=0, help="datagrams per personality over UDP (0 = none)")
    ap.add_argument("--udp-rate", type=float, default=500.0, help="UDP datagrams per second")
    ap.add_argument("--json", metavar="PATH", help="write the reports as JSON")
    args = ap.parse_args(argv)
    targets = [t.strip() for t in args.targets.split(",") if t.strip()]
    if args.frames < 0 or args.udp_frames < 0 or not set(targets) <= {"sans-io", "lockstep"}:
        print("error: --frames/--udp-frames must be >= 0 and --targets a list of sans-io, lockstep", file=sys.stderr)
        return 2
    if args.json and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
        print(f"error: directory of {args.json} does not exist", file=sys.stderr)
        return 2
    logging.getLogger("sitl").setLevel(logging.ERROR)  # the fuzz makes the vehicle say a lot
    personalities = ["px4", "ardupilot"] if args.personality == "both" else [args.personality]
    reports = []
    for pers in personalities:
        for target in targets:
            if args.frames:
                r = fuzz_sans_io(pers, args.frames, args.seed, lockstep=target == "lockstep")
                reports.append(r)
                print(r.line(), flush=True)
        if args.udp_frames:
            r = fuzz_udp(pers, args.udp_frames, args.seed, rate_hz=args.udp_rate,
                         timeout_s=args.udp_frames / args.udp_rate + 60.0)
            reports.append(r)
            print(r.line(), flush=True)
    for r in reports:
        if r.first_death:
            print(f"first death ({r.personality} {r.target}):\n{r.first_death}\nframe: {r.first_death_frame}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump([{**r.__dict__, "ok": r.ok} for r in reports], f, indent=1)
    ok = all(r.ok for r in reports)
    print("all checks passed" if ok else "CHECKS FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        sys.exit(130)
