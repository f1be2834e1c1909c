"""Benchmark of ``flightctl replay`` (figures only, no asserts).

1. Replay throughput of a .tlog with the estimator and the controller running (the golden lockstep SITL
   flight tests/data/golden/nominal/flight.tlog): records per second, against pymavlink alone parsing
   the same file (``mavutil.mavlink_connection(...).recv_msg()`` until the end), as a ratio measured in
   the same run. Target >= 50,000 msg/s.
2. Replay speed of the PX4 log tests/data/logs/px4_auavx21_handheld_pyulog_sample.ulg with
   ``--estimator sensor_ekf``: log duration / wall time (x real time), at the default 200 Hz control rate and at
   50 Hz. Target >= 100x.
3. The same for the ArduPilot log (log171.bin) and the time spent reading each log alone.

Each figure is the best of ``--repeat`` runs (the machines are shared; the best run is the least
disturbed); the replays' medians are printed beside them. The first replay of a process also loads numba's
compiled kernels from its disk cache (about 0.3-0.4 s, once per process); the best-of figures leave that out.

``--stages`` adds, for each replay, an instrumented run that splits its time into stages (exclusive CPU
time per function: reader, replay driver, estimator, codec, guidance, controller, mapping, failsafe, the
companion's own loop), per call, per control tick and per input item; the instrumentation itself costs
about 0.3 us per wrapped call, so the instrumented total is 10-20 % above the plain one.

Run:  python benchmarks/bench_replay.py [--repeat 3] [--stages]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TLOG = ROOT / "tests" / "data" / "golden" / "nominal" / "flight.tlog"
ULG = ROOT / "tests" / "data" / "logs" / "px4_auavx21_handheld_pyulog_sample.ulg"
BIN = ROOT / "tests" / "data" / "logs" / "ardupilot_copter33_pixhawk_dkla_log171.bin"


def _best(fn, repeat: int) -> tuple:
    """(best wall time [s], the last result, median wall time [s]) of ``repeat`` calls of ``fn()``."""
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out, statistics.median(times)


def _pymavlink_parse(path: Path) -> int:
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    n = 0
    while m.recv_msg() is not None:
        n += 1
    m.close()
    return n


#: (object, attribute, stage label) of the functions the --stages split times
def _stage_targets() -> list:
    from flightctl import companion as C
    from flightctl import driver as FD
    from flightctl import logs
    from flightctl.control import controller, mapping
    from flightctl.core import FlightCore
    from flightctl.estimation import kalman as K
    from flightctl.estimation import sensor_ekf as S
    from flightctl.guidance.mission import MissionReference
    from flightctl.mavlink.codec import Codec
    from flightctl.replay import driver as D
    from flightctl.replay import run as R
    from flightctl.safety import failsafe as FS
    from flightctl.session.flight import FlightSession as F

    t = [(R, "scan_tlog", "reader: scan_tlog"), (logs, "read_log", "reader: read_log"),
         (R, "load_replay_config", "params: load_config"),
         (Codec, "feed_packet", "codec: feed_packet (CRC, decode)"), (Codec, "encode_setpoint", "codec: encode_setpoint"),
         (MissionReference, "reference", "guidance: MissionReference.reference"),
         (controller.SmcController, "update", "control: SmcController.update"),
         (FlightCore, "step", "core: FlightCore.step (own)"), (FlightCore, "on_samples", "core: on_samples (own)"),
         (FlightCore, "on_actuators", "core: on_actuators (own)"),
         (mapping, "clamp_setpoint", "mapping: clamp_setpoint"), (mapping, "body_rate_setpoint", "mapping: body_rate_setpoint"),
         (mapping, "rates_setpoint", "mapping: rates_setpoint"), (FS.Failsafe, "update", "failsafe: Failsafe.update"),
         (F, "_failsafe_step", "session: _failsafe_step (own)"),
         (F, "_setpoint", "session: _setpoint (own)"), (F, "_record", "session: _record"),
         (F, "_release_samples", "session: _release_samples"), (F, "on_event", "session: on_event"),
         (F, "_converged", "session: _converged (own)"), (F, "_tick_body", "session: _tick_body (own)"),
         (F, "tick", "session: tick (own)"),
         (FD.FlightDriver, "_tick", "driver: _tick (own)"), (C.Companion, "_pump", "companion: _pump (own)"),
         (FD.FlightDriver, "_run_for", "driver: _run_for (own)"),
         (FD.FlightDriver, "_wait_lockstep", "driver: _wait_lockstep loop (own)"),
         (F, "_take_sample", "session: _take_sample")]
    for name in ("process", "predict_to", "estimate", "estimate_at", "converged", "set_actuators"):
        t.append((K.KalmanEstimator, name, f"kf estimator: {name}"))
        t.append((S.SensorEstimator, name, f"raw estimator: {name}"))
    for cls in (D._ReplayDriver, D.LockstepReplay, D.RecordedReplay, D.TimedReplay):
        for name in ("_wait", "_recv", "_pump", "_pump_times", "_sent", "_wait_wall", "_wait_lockstep"):
            if name in cls.__dict__:
                t.append((cls, name, f"replay driver: {cls.__name__}.{name}"))
    return t


def _stages(run) -> tuple:
    """Run ``run()`` once with every stage function wrapped; (result, total [s], {label: (exclusive s, calls)})."""
    excl, calls, stack = {}, {}, []
    saved = []

    def wrap(owner, name, label):
        f = owner.__dict__[name] if isinstance(owner, type) else getattr(owner, name)

        def w(*a, **k):
            t0 = time.perf_counter()
            stack.append(0.0)
            try:
                return f(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                child = stack.pop()
                excl[label] = excl.get(label, 0.0) + dt - child
                calls[label] = calls.get(label, 0) + 1
                if stack:
                    stack[-1] += dt
        saved.append((owner, name, f))
        setattr(owner, name, w)

    for owner, name, label in _stage_targets():
        if isinstance(owner, type):         # the class of the MRO that defines it (a mixin's method)
            owner = next((c for c in owner.__mro__ if name in c.__dict__), owner)
        if (name in owner.__dict__) if isinstance(owner, type) else hasattr(owner, name):
            wrap(owner, name, label)
    try:
        t = time.perf_counter()
        out = run()
        total = time.perf_counter() - t
    finally:
        for owner, name, f in reversed(saved):
            setattr(owner, name, f)
    return out, total, {k: (excl[k], calls[k]) for k in excl}


def _print_stages(label: str, run) -> None:
    res, total, st = _stages(run)
    nt, ni = len(res.ticks["t_us"]), res.messages
    print(f"   stages of {label} (one instrumented run, {total:.3f} s; exclusive time):")
    print(f"     {'stage':46s} {'s':>7s} {'calls':>7s} {'us/call':>8s} {'us/tick':>8s} {'us/item':>8s}")
    for k, (s, n) in sorted(st.items(), key=lambda kv: -kv[1][0]):
        print(f"     {k:46s} {s:7.3f} {n:7d} {s / n * 1e6:8.2f} {s / nt * 1e6:8.2f} {s / ni * 1e6:8.2f}")
    rest = total - sum(s for s, _ in st.values())
    print(f"     {'(everything else)':46s} {rest:7.3f}")
    groups: dict = {}
    for k, (s, _) in st.items():
        g = k.split(":")[0]
        groups[g] = groups.get(g, 0.0) + s
    print("     per owner: " + "; ".join(f"{g} {s / nt * 1e6:.1f}" for g, s in sorted(groups.items(), key=lambda kv: -kv[1]))
          + " us per tick")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--stages", action="store_true", help="also print an instrumented per-stage split of each replay")
    args = ap.parse_args()

    from flightctl.config import load_config
    from flightctl.io.tlog import scan_tlog
    from flightctl.logs import read_log
    from flightctl.replay.run import ReplayOptions, replay_file

    cfg = load_config(None)
    loader = lambda extra: load_config(None, overrides=list(extra))  # noqa: E731

    n_records = len(scan_tlog(TLOG.read_bytes()).records)
    t_pm, n_pm, _ = _best(lambda: _pymavlink_parse(TLOG), args.repeat)
    t_rp, res, med_rp = _best(lambda: replay_file(TLOG, loader, ReplayOptions()), args.repeat)
    print(f"1. tlog replay ({TLOG.name}, {TLOG.stat().st_size / 1e6:.2f} MB, {n_records} records, "
          f"{len(res.ticks['t_us'])} control ticks):")
    print(f"   pymavlink alone: {n_pm / t_pm:9.0f} msg/s ({t_pm:.3f} s)")
    print(f"   flightctl replay: {n_records / t_rp:8.0f} msg/s ({t_rp:.3f} s) with estimator + controller; "
          f"{n_records / t_rp / (n_pm / t_pm):.2f} x pymavlink's parse rate; "
          f"{t_rp / len(res.ticks['t_us']) * 1e6:.0f} us per control tick; target >= 50000 msg/s")
    print(f"   (median of the {args.repeat} flightctl replays: {n_records / med_rp:.0f} msg/s)")
    if args.stages:
        _print_stages(TLOG.name, lambda: replay_file(TLOG, loader, ReplayOptions()))

    for path, label in ((ULG, "2. PX4 sample.ulg"), (BIN, "3. ArduPilot log171.bin")):
        t_read, data, _ = _best(lambda: read_log(path), args.repeat)
        span = data.duration_s
        print(f"{label} ({span:.1f} s of log, {data.counts.get('ImuSample', 0)} IMU samples at "
              f"{data.imu_rate_hz:.0f} Hz): read {t_read:.3f} s")
        for rate in (200.0, 50.0):
            t, r, med = _best(lambda: replay_file(path, loader, ReplayOptions(estimator="sensor_ekf", rate_hz=rate)),
                              args.repeat)
            print(f"   --estimator sensor_ekf --rate {rate:.0f}: {t:.3f} s = {span / t:6.1f} x real time "
                  f"({len(r.ticks['t_us'])} ticks; median {span / med:.1f} x)"
                  f"{'; target >= 100x' if path == ULG else ''}")
            if args.stages:
                _print_stages(f"{path.name} --rate {rate:.0f}",
                              lambda: replay_file(path, loader, ReplayOptions(estimator="sensor_ekf", rate_hz=rate)))
    del cfg


if __name__ == "__main__":
    main()
