"""Benchmark of the codec's receive path on the one framer (figures only, no asserts).

1. ``Codec.feed_packet`` over every record of the golden .tlog (tests/data/golden/nominal/flight.tlog), as a
   replay calls it (``packets_crc_checked``): CPU time per record.
2. ``Codec.feed`` on one datagram of 15 sensor frames (the messages the companion reads, a text message, a
   message without handler), and on the same bytes as a stream in 64-byte chunks (a serial or TCP link):
   CPU time per frame.
3. The same .tlog replay as bench_replay.py's section 1, pymavlink's own parse and the replay taking turns
   (``--pairs`` times), best of each in wall time and in CPU time; the ratio of the two rates is the target's
   figure (>= 0.75 x pymavlink's parse rate). Taking turns, and CPU time, make the ratio less sensitive to
   what else the machine is doing than one run of each.

Each figure is the best of ``--repeat`` runs. CPU time (``time.process_time``) is used because the machines
are shared: it is moved much less than wall time by other processes.

Run:  PYTHONPATH=. python benchmarks/bench_framer.py [--repeat 7] [--pairs 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def _feed_packet(repeat: int) -> None:
    from flightctl.io.tlog import scan_tlog
    from flightctl.mavlink.codec import Codec

    import bench_replay as B

    packets = [r.packet for r in scan_tlog(B.TLOG.read_bytes()).records]
    best = 1e9
    for _ in range(repeat):
        c = Codec(source_system=250, body_rates=False, mag=False)
        c.packets_crc_checked = True
        t = time.process_time()
        for p in packets:
            c.feed_packet(p)
        best = min(best, time.process_time() - t)
    print(f"1. feed_packet: {best * 1e6 / len(packets):.2f} us CPU per record ({len(packets)} records, "
          f"{c.stats.rx_messages} messages)")


def _feed(repeat: int, n: int = 300) -> None:
    from flightctl.mavlink.codec import Codec
    from tests.unit.test_codec import Peer, _sensor_frames

    data = _sensor_frames(Peer(), 123456, [0.1 * k for k in range(9)], False)
    for mode in ("datagram", "stream of 64-byte chunks"):
        best = 1e9
        for _ in range(repeat):
            c = Codec(target_system=1, target_component=1)
            t = time.process_time()
            for _ in range(n):
                if mode == "datagram":
                    c.feed(data, datagram=True)
                else:
                    for i in range(0, len(data), 64):
                        c.feed(data[i:i + 64])
            best = min(best, time.process_time() - t)
        print(f"2. feed, {mode}: {best * 1e6 / (n * 15):.2f} us CPU per frame")


def _pairs(pairs: int) -> None:
    from flightctl.config import load_config
    from flightctl.io.tlog import scan_tlog
    from flightctl.replay.run import ReplayOptions, replay_file

    import bench_replay as B

    loader = lambda extra: load_config(None, overrides=list(extra))  # noqa: E731
    n_records = len(scan_tlog(B.TLOG.read_bytes()).records)
    replay_file(B.TLOG, loader, ReplayOptions())            # numba's kernels from their cache
    best = {"pymavlink": [1e9, 1e9], "replay": [1e9, 1e9]}
    n_pm = 0
    for _ in range(pairs):
        for key in best:
            w, c = time.perf_counter(), time.process_time()
            if key == "pymavlink":
                n_pm = B._pymavlink_parse(B.TLOG)
            else:
                replay_file(B.TLOG, loader, ReplayOptions())
            best[key][0] = min(best[key][0], time.perf_counter() - w)
            best[key][1] = min(best[key][1], time.process_time() - c)
    for i, what in enumerate(("wall", "CPU")):
        pm, rp = n_pm / best["pymavlink"][i], n_records / best["replay"][i]
        print(f"3. .tlog replay, {what} time: pymavlink {pm:.0f} msg/s, replay {rp:.0f} msg/s: {rp / pm:.3f} x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--pairs", type=int, default=5)
    args = ap.parse_args()
    _feed_packet(args.repeat)
    _feed(args.repeat)
    _pairs(args.pairs)


if __name__ == "__main__":
    main()
