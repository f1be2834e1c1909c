"""Probe the imitation and the firmware of one personality, and compare them against the accepted list.

    python -m tests.conformance.compare px4                    # start both, probe both, print the problems
    python -m tests.conformance.compare ardupilot --save DIR   # also keep both fact sets as JSON
    python -m tests.conformance.compare px4 --imitation-json a.json --firmware-json b.json   # no probing
    python -m tests.conformance.compare px4 --update           # rewrite accepted/px4.yaml (see below)

``--update`` rewrites the accepted list to the differences found: entries that still hold keep their
reason, gone ones are dropped, new or changed ones get the reason ``TODO`` (the test refuses ``TODO``:
write the real reason before committing). Exit codes: 0 no problems, 1 problems, 2 usage error
(no firmware build, unreadable file).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tests.conformance import diff, targets
from tests.conformance.probe import probe

HEADER = {
    "px4": "# Accepted differences: the bundled imitation (python -m sitl) against real PX4 SITL (SIH).\n"
           "# One entry per fact key of tests/conformance/probe.py, sorted by key: the imitation's value, the\n"
           "# firmware's value, and why the difference is accepted. Remove an entry when the imitation is fixed\n"
           "# (tests/conformance/test_conformance.py fails on a stale entry). See docs/real-drone.md, Conformance.",
    "ardupilot": "# Accepted differences: the bundled imitation (python -m sitl --autopilot ardupilot) against real\n"
                 "# ArduCopter SITL. One entry per fact key of tests/conformance/probe.py, sorted by key: the\n"
                 "# imitation's value, the firmware's value, and why the difference is accepted. Remove an entry\n"
                 "# when the imitation is fixed (tests/conformance/test_conformance.py fails on a stale entry).\n"
                 "# See docs/real-drone.md, Conformance.",
}


def probe_both(personality: str, verbose: bool = False) -> tuple:
    """(imitation facts, firmware facts): the firmware boots while the imitation is probed."""
    build = targets.find_build(personality)
    if build is None:
        from tests.firmware import harness

        raise SystemExit(f"compare: {harness.missing_reason(targets.KINDS[personality])}")
    fw = targets.start_firmware(personality, build)
    started = time.monotonic()
    try:
        with targets.imitation(personality) as sim:
            imit = probe(sim.url, personality, verbose)
        targets.wait_ready(fw, started)
        return imit, probe(fw.url, personality, verbose)
    finally:
        fw.stop()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.conformance.compare", description=__doc__.split("\n")[0])
    ap.add_argument("personality", choices=("px4", "ardupilot"))
    ap.add_argument("--imitation-json", type=Path)
    ap.add_argument("--firmware-json", type=Path)
    ap.add_argument("--save", type=Path, help="directory to write imitation.json and firmware.json into")
    ap.add_argument("--update", action="store_true", help="rewrite the accepted list (new reasons: TODO)")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args(argv)
    if (a.imitation_json is None) != (a.firmware_json is None):
        print("compare: give both --imitation-json and --firmware-json, or neither", file=sys.stderr)
        return 2
    if a.imitation_json is not None:
        try:
            imit, fw = json.loads(a.imitation_json.read_text()), json.loads(a.firmware_json.read_text())
        except (OSError, ValueError) as e:
            print(f"compare: {e}", file=sys.stderr)
            return 2
    else:
        try:
            imit, fw = probe_both(a.personality, a.verbose)
        except SystemExit as e:
            print(e, file=sys.stderr)
            return 2
    if a.save is not None:
        a.save.mkdir(parents=True, exist_ok=True)
        (a.save / "imitation.json").write_text(json.dumps(imit, indent=1, sort_keys=True) + "\n")
        (a.save / "firmware.json").write_text(json.dumps(fw, indent=1, sort_keys=True) + "\n")
    path = diff.ACCEPTED_DIR / f"{a.personality}.yaml"
    accepted = diff.load_accepted(path) if path.exists() else {}
    problems = diff.check(imit, fw, accepted)
    for line in problems:
        print(line)
    print(f"{len(diff.differences(imit, fw))} differences, {len(accepted)} accepted, {len(problems)} problems")
    if a.update:
        keep = {k: e["reason"] for k, e in accepted.items()
                if (e.get("imitation"), e.get("firmware")) == diff.differences(imit, fw).get(k)}
        path.write_text(diff.dump_accepted(diff.accepted_entries(imit, fw, keep), HEADER[a.personality]))
        print(f"wrote {path}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
