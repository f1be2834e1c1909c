"""Helpers for flights against real ArduCopter SITL: wait until it is armable, fly flightctl's CLI against it.

Also a script: ``python -m tests.firmware.arducopter --flights 5`` starts one ArduCopter instance (found as
tests/firmware/harness.py says), flies the paper profile N times per output mode over its own TCP link, and
prints each flight's figures, flightctl's and the autopilot's own (:func:`autopilot_figures`), the load
average, and whether it met the targets (docs/real-drone.md, ArduPilot section). ``--starve 0.1,5,40`` stops
the companion for 5-40 ms after random gaps of mean 0.1 s all through each flight, as a loaded machine does.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from tests.firmware import harness

REPO = harness.REPO
#: this vehicle's model: the identified vehicle file, and the controller and estimator tuned on it
VEHICLE_ARGS = ("--params-file", f"vehicle={REPO}/params/vehicles/arducopter-sitl.yaml",
                "--params-file", f"controller={REPO}/params/vehicles/arducopter-sitl-controller.yaml",
                "--params-file", f"estimator={REPO}/params/vehicles/arducopter-sitl-estimator.yaml")
#: the targets of a flight: settle within 5 % by this [s], overshoot at most [%], peak tilt at most [deg]
SETTLE_S, OVERSHOOT_PCT, TILT_DEG = 3.0, 5.0, 20.0


def wait_armable(url: str, timeout_s: float = 120.0) -> float:
    """Wait until ArduCopter at ``url`` (a second client's link, e.g. serial1) reports its local position
    and passing pre-arm checks (SYS_STATUS); return the seconds waited. Raises TimeoutError."""
    from pymavlink import mavutil

    start = time.monotonic()
    deadline = start + timeout_s
    m = None
    while m is None:
        try:
            m = mavutil.mavlink_connection(url, source_system=250, source_component=190, autoreconnect=False)
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"cannot connect to {url}") from None
            time.sleep(0.5)
    try:
        if m.wait_heartbeat(timeout=max(1.0, deadline - time.monotonic())) is None:
            raise TimeoutError(f"no heartbeat on {url}")
        for mid in (32, 1):
            m.mav.command_long_send(m.target_system, m.target_component, 511, 0, mid, 200_000, 0, 0, 0, 0, 0)
        have_pos = prearm = False
        while time.monotonic() < deadline:
            msg = m.recv_match(type=["LOCAL_POSITION_NED", "SYS_STATUS"], blocking=True, timeout=1.0)
            if msg is None:
                continue
            if msg.get_type() == "LOCAL_POSITION_NED":
                have_pos = True
            else:
                bit = 0x10000000
                prearm = bool(msg.onboard_control_sensors_health & bit) or not (msg.onboard_control_sensors_present & bit)
            if have_pos and prearm:
                return time.monotonic() - start
        raise TimeoutError(f"ArduCopter not armable within {timeout_s:.0f} s (local position {have_pos}, "
                           f"pre-arm {prearm})")
    finally:
        m.close()


def fly(url: str, output: str, out_dir: Path, extra=(), timeout_s: float = 240.0, stall=None) -> tuple:
    """One flight of flightctl's CLI (this checkout) against ``url``; returns (exit code, summary dict or None,
    console text).

    ``stall`` (mean gap [s], shortest, longest [ms], seed): starve the companion of CPU as a loaded machine
    does, reproducibly: it is stopped (SIGSTOP) for random stretches after random gaps, all through the
    flight (:func:`_starve`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / "summary.json"
    cmd = [sys.executable, "-m", "flightctl", "--connect", url, "--output", output, *VEHICLE_ARGS,
           "--record", str(out_dir / "rec"), "--json", str(js), *extra]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    log = out_dir / "console.txt"
    with open(log, "w") as f:
        p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT, text=True)
        stop = threading.Event()
        th = threading.Thread(target=_starve, args=(p.pid, stop, *stall), daemon=True) if stall else None
        try:
            if th is not None:
                th.start()
            p.wait(timeout_s)
        finally:
            stop.set()
            if th is not None:
                th.join()
            if p.poll() is None:
                p.kill()
                p.wait(5)
    summary = json.loads(js.read_text()) if js.exists() else None
    return p.returncode, summary, log.read_text(errors="replace")


def _starve(pid: int, stop: threading.Event, mean_gap_s: float, min_ms: float, max_ms: float, seed: int) -> None:
    """Stop process ``pid`` for a uniform ``min_ms``-``max_ms`` [ms] after exponential gaps of mean
    ``mean_gap_s`` [s] until ``stop`` is set (then it is left running)."""
    import random
    import signal

    rng = random.Random(seed)
    while not stop.wait(rng.expovariate(1.0 / mean_gap_s)):
        try:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(rng.uniform(min_ms, max_ms) * 1e-3)
        except ProcessLookupError:
            return
        finally:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                return


def target_failures(s: dict | None) -> list:
    """What a flight summary misses of the targets (empty: all met)."""
    if s is None:
        return ["no summary"]
    bad = []
    if not s.get("completed"):
        bad.append(f"not completed: {s.get('message')}")
    if s.get("failsafe"):
        bad.append(f"failsafe {s['failsafe']}")
    if s.get("crashed"):
        bad.append("crashed")
    for ax in ("north", "east", "alt"):
        t = (s.get("settle_5pct_s") or {}).get(ax)
        if t is None or t > SETTLE_S:
            bad.append(f"{ax} 5 % settle {t}")
        o = (s.get("overshoot_pct") or {}).get(ax)
        if o is None or o > OVERSHOOT_PCT:
            bad.append(f"{ax} overshoot {o}")
    tilt = s.get("peak_tilt_deg")
    if tilt is None or tilt > TILT_DEG:
        bad.append(f"peak tilt {tilt}")
    if "disarmed" not in (s.get("message") or ""):
        bad.append("not landed and disarmed")
    return bad


def autopilot_figures(rec_dir: Path) -> dict | None:
    """The flight judged by the autopilot itself: its own position (LOCAL_POSITION_NED) and attitude
    (ATTITUDE) from the flight's .tlog, on its own timestamps (time_boot_ms), over the mission's metrics window
    (mission time 0 and the reference from the companion's flight table, put on the autopilot's clock). The
    companion's scheduling on a loaded machine (late ticks, extrapolated estimates) does not enter these.

    Returns {"settle_5pct_s": {north, east, alt}, "overshoot_pct": {...}, "peak_tilt_deg": float}, with
    None for an axis that did not settle in the window; None in all when the flight table has no rows (a flight
    refused before its mission)."""
    import csv
    import math

    import numpy as np
    from pymavlink import mavutil

    from flightctl.metrics import overshoot_pct, settling_time_s

    with open(rec_dir / "flight.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None                  # a flight that never started its mission (e.g. refused before arming)
    t0_us = int(rows[0]["t_autopilot_us"]) - float(rows[0]["t_s"]) * 1e6
    ref = np.array([[float(r[k]) for k in ("ref_north_m", "ref_east_m", "ref_down_m")] for r in rows])
    t_rows = np.array([float(r["t_s"]) for r in rows])
    start, target = ref[0], ref[np.searchsorted(t_rows, 10.0) - 1]
    m = mavutil.mavlink_connection(str(rec_dir / "flight.tlog"))
    pos, tilt = [], []
    try:
        while (msg := m.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE"])) is not None:
            if msg.get_srcSystem() == 245:
                continue
            t_s = (msg.time_boot_ms * 1000 - t0_us) * 1e-6
            if not 0.0 <= t_s <= 10.0:
                continue
            if msg.get_type() == "LOCAL_POSITION_NED":
                pos.append((t_s, msg.x, msg.y, msg.z))
            else:
                tilt.append(math.degrees(math.acos(min(1.0, math.cos(msg.roll) * math.cos(msg.pitch)))))
    finally:
        m.close()
    p = np.array(sorted(pos))
    out = {"settle_5pct_s": {}, "overshoot_pct": {}, "peak_tilt_deg": max(tilt) if tilt else None}
    for i, ax in enumerate(("north", "east", "alt")):
        sign = -1.0 if ax == "alt" else 1.0
        y, y0, y1 = p[:, 1 + i] * sign, start[i] * sign, target[i] * sign
        out["settle_5pct_s"][ax] = settling_time_s(p[:, 0], y, y1, 0.05 * abs(y1 - y0), t_step_s=0.0)
        out["overshoot_pct"][ax] = overshoot_pct(y, y0, y1)
    return out


def figure_failures(f: dict) -> list:
    """What figures (settle_5pct_s, overshoot_pct, peak_tilt_deg, as :func:`autopilot_figures` gives them) miss
    of the targets (empty: all met)."""
    bad = []
    for ax in ("north", "east", "alt"):
        t = f["settle_5pct_s"].get(ax)
        if t is None or t > SETTLE_S:
            bad.append(f"{ax} 5 % settle {t}")
        o = f["overshoot_pct"].get(ax)
        if o is None or o > OVERSHOOT_PCT:
            bad.append(f"{ax} overshoot {o}")
    if f["peak_tilt_deg"] is None or f["peak_tilt_deg"] > TILT_DEG:
        bad.append(f"peak tilt {f['peak_tilt_deg']}")
    return bad


def line(s: dict) -> str:
    """One line of a flight's figures (a summary, or :func:`autopilot_figures`)."""
    f = lambda d: "/".join("n.s." if d.get(a) is None else f"{d[a]:.2f}" for a in ("north", "east", "alt"))  # noqa: E731
    text = (f"settle 5% {f(s['settle_5pct_s'])} s, overshoot {f(s['overshoot_pct'])} %, "
            f"peak tilt {s['peak_tilt_deg']:.1f} deg")
    if "loop_rate_hz" in s:
        text += (f"; loop {s['loop_rate_hz']:.0f} Hz, tick jitter p99 "
                 f"{(s.get('tick_jitter_ms') or {}).get('p99', float('nan')):.1f} ms")
    return text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.firmware.arducopter")
    p.add_argument("--flights", type=int, default=5, help="flights per output mode (default 5)")
    p.add_argument("--outputs", default="rates,attitude")
    p.add_argument("--out", type=Path, default=Path("arducopter-series"))
    p.add_argument("--starve", metavar="GAP_S,MIN_MS,MAX_MS", default=None,
                   help="starve the companion of CPU as a loaded machine does: stop it for MIN_MS-MAX_MS after "
                        "random gaps of mean GAP_S, all through each flight (e.g. 0.1,5,40)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a flightctl --set override for every flight (repeatable), e.g. "
                        "estimator.translational.thrust_scale=true")
    args = p.parse_args(argv)
    extra = tuple(a for kv in args.overrides for a in ("--set", kv))
    starve = None
    if args.starve:
        try:
            gap, lo, hi = (float(x) for x in args.starve.split(","))
        except ValueError:
            p.error(f"--starve takes GAP_S,MIN_MS,MAX_MS, got {args.starve!r}")
        starve = (gap, lo, hi)
    build = harness.find_arducopter()
    if build is None:
        print(harness.missing_reason("arducopter"))
        return 2
    fw = harness.start_arducopter(build)
    ok_all = True
    try:
        print(f"ArduCopter instance {fw.instance} on {fw.url}; armable after {wait_armable(fw.extra['serial1_url']):.0f} s")
        for output in args.outputs.split(","):
            for i in range(args.flights):
                rc, s, text = fly(fw.url, output, args.out / f"{output}-{i + 1}", extra=extra,
                                  stall=None if starve is None else (*starve, i))
                bad = target_failures(s)
                ap = None
                if s is not None and (args.out / f"{output}-{i + 1}" / "rec" / "flight.csv").exists():
                    ap = autopilot_figures(args.out / f"{output}-{i + 1}" / "rec")
                    bad += [f"autopilot's own: {b}" for b in figure_failures(ap)]
                ok_all &= not bad
                load = "/".join(f"{x:.1f}" for x in os.getloadavg())
                print(f"{output} {i + 1}: load {load}; exit {rc}; " + (line(s) if s and s.get("settle_5pct_s") else "")
                      + (f"; autopilot's own: {line(ap)}" if ap else "")
                      + ("; targets met" if not bad else f"; MISSED: {', '.join(bad)}"), flush=True)
                if s is None:
                    print(text[-2000:])
    finally:
        fw.stop()
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
