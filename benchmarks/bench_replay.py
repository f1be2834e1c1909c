"""Benchmark of ``flightctl replay`` (figures only, no asserts).

1. Replay throughput of a .tlog with the estimator and the controller running (the golden lockstep SITL
   flight tests/data/golden/nominal/flight.tlog): records per second, against pymavlink alone parsing
   the same file (``mavutil.mavlink_connection(...).recv_msg()`` until the end), as a ratio measured in
   the same run. Target >= 50,000 msg/s.
2. Replay speed of the PX4 log tests/data/logs/px4_auavx21_handheld_pyulog_sample.ulg with
   ``--estimator raw``: log duration / wall time (x real time), at the default 200 Hz control rate and at
   50 Hz. Target >= 100x.
3. The same for the ArduPilot log (log171.bin) and the time spent reading each log alone.

Each figure is the best of ``--repeat`` runs (the machines are shared; the best run is the least
disturbed). Run:  python benchmarks/bench_replay.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TLOG = ROOT / "tests" / "data" / "golden" / "nominal" / "flight.tlog"
ULG = ROOT / "tests" / "data" / "logs" / "px4_auavx21_handheld_pyulog_sample.ulg"
BIN = ROOT / "tests" / "data" / "logs" / "ardupilot_copter33_pixhawk_dkla_log171.bin"


def _best(fn, repeat: int) -> tuple:
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _pymavlink_parse(path: Path) -> int:
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    n = 0
    while m.recv_msg() is not None:
        n += 1
    m.close()
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    from flightctl.config import load_config
    from flightctl.io.tlog import scan_tlog
    from flightctl.logs import read_log
    from flightctl.replay.run import ReplayOptions, replay_file

    cfg = load_config(None)
    loader = lambda extra: load_config(None, overrides=list(extra))  # noqa: E731

    n_records = len(scan_tlog(TLOG.read_bytes()).records)
    t_pm, n_pm = _best(lambda: _pymavlink_parse(TLOG), args.repeat)
    t_rp, res = _best(lambda: replay_file(TLOG, loader, ReplayOptions()), args.repeat)
    print(f"1. tlog replay ({TLOG.name}, {TLOG.stat().st_size / 1e6:.2f} MB, {n_records} records, "
          f"{len(res.ticks['t_us'])} control ticks):")
    print(f"   pymavlink alone: {n_pm / t_pm:9.0f} msg/s ({t_pm:.3f} s)")
    print(f"   flightctl replay: {n_records / t_rp:8.0f} msg/s ({t_rp:.3f} s) with estimator + controller; "
          f"{n_records / t_rp / (n_pm / t_pm):.2f} x pymavlink's parse rate; "
          f"{t_rp / len(res.ticks['t_us']) * 1e6:.0f} us per control tick; target >= 50000 msg/s")

    for path, label in ((ULG, "2. PX4 sample.ulg"), (BIN, "3. ArduPilot log171.bin")):
        t_read, data = _best(lambda: read_log(path), args.repeat)
        span = data.duration_s
        print(f"{label} ({span:.1f} s of log, {data.counts.get('ImuSample', 0)} IMU samples at "
              f"{data.imu_rate_hz:.0f} Hz): read {t_read:.3f} s")
        for rate in (200.0, 50.0):
            t, r = _best(lambda: replay_file(path, loader, ReplayOptions(estimator="raw", rate_hz=rate)),
                         args.repeat)
            print(f"   --estimator raw --rate {rate:.0f}: {t:.3f} s = {span / t:6.1f} x real time "
                  f"({len(r.ticks['t_us'])} ticks){'; target >= 100x' if path == ULG else ''}")
    del cfg


if __name__ == "__main__":
    main()
