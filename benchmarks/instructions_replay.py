"""Instructions executed by one replay (by default bench_replay.py's section 1, the .tlog), counted by valgrind.

Timings on a shared machine move by +-10 % from one run to the next; an instruction count does not (the same
code, inputs and interpreter give the same count to within about 0.1 %, whatever else the machine is
doing). So this script is the way to tell whether a change made the replay cheaper by a few per cent: it
runs ``replay_file`` of tests/data/golden/nominal/flight.tlog once uninstrumented (imports, numba's kernels
loaded from their cache), then once more with valgrind's callgrind counting, and prints the count, per
record and per control tick. Instructions are not time (a BLAS kernel does more per cycle than the
interpreter), so it complements bench_replay.py, it does not replace it.

Needs valgrind (``callgrind_control`` included). The first run after an install or a kernel edit takes
about 20 minutes: valgrind reports another CPU than the real one, so numba compiles its kernels again for
it (and caches them; later runs take about a minute).

Run:  python benchmarks/instructions_replay.py [--out FILE]     (FILE: keep the callgrind profile)
      python benchmarks/instructions_replay.py --file tests/data/logs/px4_auavx21_handheld_pyulog_sample.ulg \
          --estimator sensor_ekf                                     (section 2's replay)
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TLOG = ROOT / "tests" / "data" / "golden" / "nominal" / "flight.tlog"

# the replayed process: a warm-up replay, then one replay between the flag files 'go' and 'done' (the
# parent switches callgrind's instrumentation on before 'go' and off after 'done')
_CHILD = r"""
import os, sys, time
from pathlib import Path
from flightctl.config import load_config
from flightctl.replay.run import ReplayOptions, replay_file
tlog, flags, est = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3] or None
loader = lambda extra: load_config(None, overrides=list(extra))
replay_file(tlog, loader, ReplayOptions(estimator=est))
(flags / "ready").touch()
while not (flags / "go").exists():
    time.sleep(0.02)
res = replay_file(tlog, loader, ReplayOptions(estimator=est))
print("ticks", len(res.ticks["t_us"]), "records", res.messages, flush=True)
del res
(flags / "done").touch()
while not (flags / "quit").exists():
    time.sleep(0.02)
"""


def _wait_for(path: Path, proc: subprocess.Popen, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while not path.exists():
        if proc.poll() is not None:
            raise SystemExit(f"the replayed process ended early (rc {proc.returncode}); see its output above")
        if time.monotonic() > end:
            proc.kill()
            raise SystemExit(f"timed out after {timeout_s:.0f} s waiting for {path.name}")
        time.sleep(0.2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="keep the callgrind profile here (callgrind_annotate)")
    ap.add_argument("--file", type=Path, default=TLOG, help="the log to replay (default: the golden nominal .tlog)")
    ap.add_argument("--estimator", default="", help="'kf' or 'sensor_ekf' (default: the recording's, else kf)")
    args = ap.parse_args()
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        raise SystemExit("needs valgrind and callgrind_control (Debian: apt install valgrind)")
    with tempfile.TemporaryDirectory() as tmp:
        flags = Path(tmp)
        out = args.out or flags / "callgrind.out"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
        # sys.executable itself, not a wrapper script (valgrind would count the wrapper and stop at its exec)
        cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
               sys.executable, "-c", _CHILD, str(args.file.resolve()), str(flags), args.estimator]
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            _wait_for(flags / "ready", proc, 3600.0)
            subprocess.run(["callgrind_control", "-i", "on", str(proc.pid)], check=True, capture_output=True)
            (flags / "go").touch()
            _wait_for(flags / "done", proc, 1800.0)
            subprocess.run(["callgrind_control", "-i", "off", str(proc.pid)], check=True, capture_output=True)
            (flags / "quit").touch()
            text, _ = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    refs = re.search(r"I\s+refs:\s+([\d,]+)", text)
    counts = re.search(r"ticks (\d+) records (\d+)", text)
    if refs is None or counts is None:
        raise SystemExit(f"no count in valgrind's output:\n{text[-2000:]}")
    n = int(refs.group(1).replace(",", ""))
    ticks, records = int(counts.group(1)), int(counts.group(2))
    print(f"replay of {args.file.name} ({records} records or items, {ticks} control ticks): {n:,} instructions, "
          f"{n / records:,.0f} per record or item, {n / ticks:,.0f} per control tick")
    if args.out:
        print(f"profile: {args.out} (callgrind_annotate {args.out})")


if __name__ == "__main__":
    main()
