"""Fly the paper's profile N times on real PX4 SIH (a fresh instance per flight) and print the figures of the
targets, one row per flight (docs/real-drone.md, "Real PX4"):

    FLIGHTCTL_FIRMWARE_DIR=/path/to/firmware python -m tests.firmware.px4_series --output rates --flights 5

Each flight: start PX4 (tests/firmware/harness.py), wait ``--settle`` s for its EKF2, run ``python -m flightctl
--connect ... --output OUTPUT`` with the PX4 SIH vehicle files, read its --json summary, stop PX4. Real time:
run it alone on the machine, not niced.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.firmware import harness
from tests.firmware.test_px4_sih import VEHICLE


def _fmt(v, spec=".2f"):
    return "n.s." if v is None else format(v, spec)


def fly_once(build, output: str, settle_s: float, out_dir: Path, extra=()) -> dict:
    fw = harness.start_px4(build, out_dir / "px4")
    try:
        time.sleep(settle_s)
        proc = subprocess.run([sys.executable, "-m", "flightctl", "--connect", fw.url, "--output", output,
                               "--record", str(out_dir / "flight"), "--json", str(out_dir / "s.json"),
                               *VEHICLE, *extra], capture_output=True, text=True, timeout=180, cwd=harness.REPO)
    finally:
        fw.stop()
    (out_dir / "output.txt").write_text(proc.stdout + proc.stderr)
    s = json.loads((out_dir / "s.json").read_text()) if (out_dir / "s.json").exists() else {}
    s["returncode"] = proc.returncode
    return s


def row(i: int, s: dict) -> str:
    st, ov = s.get("settle_5pct_s") or {}, s.get("overshoot_pct") or {}
    return (f"| {i} | {s.get('completed')} | {s.get('failsafe') or '-'} | "
            + " / ".join(_fmt(st.get(a)) for a in ("north", "east", "alt")) + " | "
            + " / ".join(_fmt(ov.get(a), ".1f") for a in ("north", "east", "alt")) + " | "
            + f"{_fmt(s.get('peak_tilt_deg'), '.1f')} | {s.get('link', {}).get('rx_garbage_bytes')} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output", default="rates", choices=("rates", "attitude"))
    ap.add_argument("--flights", type=int, default=5)
    ap.add_argument("--settle", type=float, default=8.0, help="wait after 'Ready for takeoff' [s]")
    ap.add_argument("--keep", type=Path, default=None, help="keep each flight's records under this directory")
    a = ap.parse_args(argv)
    build = harness.find_px4()
    if build is None:
        print(harness.missing_reason("px4"), file=sys.stderr)
        return 2
    base = a.keep or Path(tempfile.mkdtemp(prefix="px4-series-"))
    print(f"| flight ({a.output}) | completed | failsafe | 5 % settle N / E / alt [s] | overshoot N / E / alt [%] "
          "| peak tilt [deg] | garbage bytes |\n|---|---|---|---|---|---|---|", flush=True)
    for i in range(1, a.flights + 1):
        d = base / f"{a.output}-{i}"
        d.mkdir(parents=True, exist_ok=True)
        print(row(i, fly_once(build, a.output, a.settle, d)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
