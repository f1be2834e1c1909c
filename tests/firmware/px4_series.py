"""Fly the paper's profile N times on real PX4 SIH (a fresh instance per flight) and print the figures of the
targets, one row per flight (docs/real-drone.md, "Real PX4"):

    FLIGHTCTL_FIRMWARE_DIR=/path/to/firmware python -m tests.firmware.px4_series --output rates --flights 5

Each flight: start PX4 (tests/firmware/harness.py), wait ``--settle`` s for its EKF2, run ``python -m flightctl
--connect ... --output OUTPUT`` with the PX4 SIH vehicle files, read its --json summary, stop PX4. Real time:
run it alone on the machine, not niced.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.firmware import harness
import numpy as np

from tests.firmware.px4_truth import (MOCAP_PX4_PARAMS, MocapTruthRecorder, TruthRecorder, attitude_response,
                                     best_hold, estimate_error, hover_wander, truth_metrics)
from tests.firmware.test_px4_sih import VEHICLE


def _fmt(v, spec=".2f"):
    return "n.s." if v is None else format(v, spec)


def fly_once(build, output: str, settle_s: float, out_dir: Path, extra=(), truth: bool = False,
             mocap: bool = False, vehicle=VEHICLE) -> dict:
    saved = {k: os.environ.get(k) for k in (f"PX4_PARAM_{p}" for p in MOCAP_PX4_PARAMS)}
    if mocap:           # PX4 reads PX4_PARAM_* at boot (its rcS); the harness passes the environment on
        os.environ.update({f"PX4_PARAM_{k}": v for k, v in MOCAP_PX4_PARAMS.items()})
    try:
        fw = harness.start_px4(build, out_dir / "px4")
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    truth = truth or mocap
    rec = (MocapTruthRecorder if mocap else TruthRecorder)(fw.instance) if truth else contextlib.nullcontext()
    load = os.getloadavg()[0]
    try:
        with rec:
            time.sleep(settle_s)
            proc = subprocess.run([sys.executable, "-m", "flightctl", "--connect", fw.url, "--output", output,
                                   "--record", str(out_dir / "flight"), "--json", str(out_dir / "s.json"),
                                   *vehicle, *extra], capture_output=True, text=True, timeout=180, cwd=harness.REPO)
    finally:
        fw.stop()
    (out_dir / "output.txt").write_text(proc.stdout + proc.stderr)
    s = json.loads((out_dir / "s.json").read_text()) if (out_dir / "s.json").exists() else {}
    s["returncode"] = proc.returncode
    s["load_1min"] = max(load, os.getloadavg()[0])
    if truth:
        s["truth"] = _truth_figures(rec, out_dir / "flight" / "flight.csv")
    if mocap:
        s["mocap_params"] = dict(rec.params)     # PX4's answers: the scenario's settings took
        print(f"external-position scenario: PX4 answered {rec.params}", flush=True)
    return s


def _truth_figures(rec: TruthRecorder, csv_path: Path) -> dict:
    """PX4's estimate against SIH's truth: on the pad before the mission, and in the hover (mission 5-10 s)."""
    import csv

    try:
        rows = [r for r in csv.DictReader(open(csv_path)) if r["t_autopilot_us"]]
    except OSError:
        return {}
    t_ap = [(float(r["t_s"]), int(r["t_autopilot_us"]) * 1e-6) for r in rows]
    t0 = next((b for t, b in t_ap if t >= 0.0), None)
    hover = [b for t, b in t_ap if 5.0 <= t <= 10.0]
    if t0 is None or not hover or not rec.lpos:
        return {}
    out = {"pad": estimate_error(rec.truth, rec.lpos, rec.lpos[0][1], t0 - 0.5),
           "hover": estimate_error(rec.truth, rec.lpos, hover[0], hover[-1]),
           "step": estimate_error(rec.truth, rec.lpos, t0, hover[0])}
    out["on_truth"] = truth_metrics(rec.truth, rec.lpos, rows)
    np.savez_compressed(csv_path.parent.parent / "truth.npz", truth=np.asarray(rec.truth, float),
                        lpos=np.asarray(rec.lpos, float))
    # the best any robust position loop could do against this flight's wander, on this flight's own
    # attitude response (desired tilt -> tilt, fitted over the mission's first 10 s)
    att = attitude_response(rows)
    errs = hover_wander(rec.truth, rec.lpos, hover[0], hover[-1])
    if att is not None and errs is not None:
        out["attitude_response"] = att
        out["best_hold"] = {axis: best_hold(errs[0], errs[1 + k], att["gain"], att["tau_s"], att["delay_s"], 1.0)
                            for k, axis in enumerate(("north", "east"))}
    return out


def truth_row(i: int, s: dict) -> str:
    f = s.get("truth") or {}
    cells = []
    for where in ("pad", "hover"):
        e = f.get(where)
        cells.append("n/a" if not e else " / ".join(f"{e[a]['error_p2p_m']:.2f}" for a in ("north", "east", "up"))
                     + " (rate " + " / ".join(f"{e[a]['error_rate_max_m_s']:.2f}" for a in ("north", "east", "up"))
                     + ") noise " + " / ".join(f"{e[a]['noise_std_m'] * 100:.1f}" for a in ("north", "east", "up")))
    e = f.get("step")
    cells.append("n/a" if not e or "velocity_error_rms_m_s" not in e["north"] else
                 " / ".join(f"{e[a]['velocity_error_rms_m_s']:.2f} of {e[a]['velocity_truth_rms_m_s']:.2f}"
                            for a in ("north", "east", "up")))
    att, bh = f.get("attitude_response"), f.get("best_hold") or {}
    cells.append("n/a" if not att else f"{att['tau_s'] * 1e3:.0f} + {att['delay_s'] * 1e3:.0f} ms, gain {att['gain']:.2f}")
    cells.append(" / ".join(f"{bh[a]['peak_m'] * 100:.1f}" if bh.get(a) and math.isfinite(bh[a]["peak_m"]) else "n/a"
                            for a in ("north", "east")))
    tm = f.get("on_truth")
    cells.append("n/a" if not tm else " / ".join(_fmt(tm[a]["settle_5pct_s"]) for a in ("north", "east", "alt"))
                 + "; " + " / ".join(f"{tm[a]['overshoot_pct']:.1f}" for a in ("north", "east", "alt")))
    return f"| {i} | " + " | ".join(cells) + " |"


def row(i: int, s: dict) -> str:
    st, ov = s.get("settle_5pct_s") or {}, s.get("overshoot_pct") or {}
    return (f"| {i} | {s.get('completed')} | {s.get('failsafe') or '-'} | "
            + " / ".join(_fmt(st.get(a)) for a in ("north", "east", "alt")) + " | "
            + " / ".join(_fmt(ov.get(a), ".1f") for a in ("north", "east", "alt")) + " | "
            + f"{_fmt(s.get('peak_tilt_deg'), '.1f')} | {s.get('link', {}).get('rx_garbage_bytes')} | "
            + f"{s.get('load_1min', float('nan')):.1f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output", default="rates", choices=("rates", "attitude"))
    ap.add_argument("--flights", type=int, default=5)
    ap.add_argument("--settle", type=float, default=8.0, help="wait after 'Ready for takeoff' [s]")
    ap.add_argument("--keep", type=Path, default=None, help="keep each flight's records under this directory")
    ap.add_argument("--truth", action="store_true",
                    help="also record SIH's true position on PX4's GCS link and compare PX4's estimate with it")
    ap.add_argument("--mocap", action="store_true",
                    help="a labelled scenario, not SIH's default: PX4's EKF2 takes SIH's truth as an external "
                         "(motion-capture) position instead of SIH's GPS (implies --truth)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to flightctl")
    ap.add_argument("--defaults", action="store_true",
                    help="fly flightctl's defaults: none of the PX4 SIH vehicle, controller and estimator files")
    a = ap.parse_args(argv)
    build = harness.find_px4()
    if build is None:
        print(harness.missing_reason("px4"), file=sys.stderr)
        return 2
    base = a.keep or Path(tempfile.mkdtemp(prefix="px4-series-"))
    print(f"| flight ({a.output}) | completed | failsafe | 5 % settle N / E / alt [s] | overshoot N / E / alt [%] "
          "| peak tilt [deg] | garbage bytes | load (1 min) |\n|---|---|---|---|---|---|---|---|", flush=True)
    extra = [x for kv in a.set for x in ("--set", kv)]
    results = []
    for i in range(1, a.flights + 1):
        d = base / f"{a.output}-{i}"
        d.mkdir(parents=True, exist_ok=True)
        results.append(fly_once(build, a.output, a.settle, d, extra, truth=a.truth, mocap=a.mocap,
                                vehicle=() if a.defaults else VEHICLE))
        print(row(i, results[-1]), flush=True)
    if a.truth or a.mocap:
        print("\nPX4's LOCAL_POSITION_NED minus SIH's truth, N / E / up: peak to peak [m] (largest change [m/s]) "
              "and the estimate's own noise [cm]; the flight's attitude response (desired -> actual tilt, tau + "
              "delay); the smallest peak deviation of the estimate in the hover that any PD position loop with "
              "6 dB / 45 deg margins on that response leaves against that wander, N / E [cm]\n"
              "| flight | on the pad, before the mission | hover, mission 5-10 s | PX4's velocity error, RMS, of the "
              "true velocity's RMS, mission 0-5 s, N / E / up [m/s] | attitude response | best loop's peak | "
              "on SIH's truth: 5 % settle N / E / alt [s]; overshoot [%] |\n|---|---|---|---|---|---|---|")
        for i, s in enumerate(results, 1):
            print(truth_row(i, s), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
