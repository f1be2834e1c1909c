"""Damaged-log campaign: replay many damaged copies of real flight logs and measure that every one ends
as documented (docs/replay.md: exit 0 with warnings, or 2 when nothing is usable; never a traceback),
within a CPU budget and a memory budget relative to the undamaged replay.

The damage (:func:`damage`) is seeded and reproducible: truncation, bit flips, splices (a block
moved elsewhere, or the file cut and joined at another place), zeroed blocks and duplicated blocks.
Each copy is replayed in a forked child of a process that has imported (and compiled) everything once,
so a run costs only its own work; the child's CPU time and peak resident memory come from ``wait4``.

Run (niced; figures in docs/reliability.md)::

    nice -n 15 python -m tests.campaign.damaged_logs --copies 1000 --jobs 2 --json damaged.json

``--copies`` per log; ``--logs`` to choose the files (default: every log in tests/data/logs, and the
golden .tlog flights for the .tlog format). ``--resume`` with ``--json FILE`` continues a run that stopped: the
copies already in FILE are drawn again (the damage is seeded, so they are the same copies) but not replayed.
It refuses a FILE made by other code: the digest of the code a replay runs (flightctl's source and the bundled
params, :func:`code_digest`) must be the same, as must the seed and the logs.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import random
import resource
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LOGS = ROOT / "tests" / "data" / "logs"
GOLDEN = ROOT / "tests" / "data" / "golden"
KINDS = ("truncate", "bitflip", "splice", "zero", "duplicate")
#: exit codes a damaged log may end with (docs/replay.md): 0 replayed with warnings, 2 nothing usable
ALLOWED_RC = (0, 2)
CPU_LIMIT_S = 60.0


def default_logs() -> list:
    """The real logs (tests/data/logs: .ulg, .bin, .tlog) and one golden flightctl .tlog."""
    logs = sorted(p for p in LOGS.iterdir() if p.suffix in (".ulg", ".bin", ".tlog"))
    g = GOLDEN / "nominal" / "flight.tlog"
    return logs + ([g] if g.exists() else [])


def damage(data: bytes, rng: random.Random, kind: str | None = None) -> tuple:
    """One damaged copy of ``data``: (bytes, description). ``kind`` is one of :data:`KINDS` (None: drawn).

    Offsets are drawn uniformly over the file; blocks are 1 byte to 64 KiB (log-uniform), bit flips 1-8."""
    n = len(data)
    kind = kind or rng.choice(KINDS)
    b = bytearray(data)

    def block() -> int:
        return max(1, min(n // 2, int(2 ** rng.uniform(0, 16))))

    if kind == "truncate":
        at = rng.randrange(0, n)
        return bytes(b[:at]), f"truncate at {at}"
    if kind == "bitflip":
        flips = []
        for _ in range(rng.randint(1, 8)):
            at, bit = rng.randrange(n), rng.randrange(8)
            b[at] ^= 1 << bit
            flips.append(f"{at}:{bit}")
        return bytes(b), "bitflip " + ",".join(flips)
    if kind == "splice":
        k = block()
        src, dst = rng.randrange(0, n - k), rng.randrange(0, n)
        if rng.random() < 0.5:                                  # a block moved elsewhere
            chunk = b[src:src + k]
            del b[src:src + k]
            dst = min(dst, len(b))
            b[dst:dst] = chunk
            return bytes(b), f"splice move {src}+{k} -> {dst}"
        a, c = sorted((src, dst))                               # cut and join: bytes a..c lost
        return bytes(b[:a] + b[c:]), f"splice cut {a}..{c}"
    if kind == "zero":
        k = block()
        at = rng.randrange(0, n - k)
        b[at:at + k] = bytes(k)
        return bytes(b), f"zero {at}+{k}"
    if kind == "duplicate":
        k = block()
        at = rng.randrange(0, n - k)
        b[at + k:at + k] = b[at:at + k]
        return bytes(b), f"duplicate {at}+{k}"
    raise ValueError(f"unknown damage kind {kind!r}")


@dataclass
class Run:
    log: str
    copy: int
    damage: str
    rc: int
    cpu_s: float
    maxrss_kb: int
    traceback: bool
    wall_s: float
    last_line: str


def _child(path: Path, out_dir: Path, cpu_limit_s: float, mem_limit_bytes: int) -> None:
    """In the forked child: the replay CLI on ``path``, stdout/stderr to files; never returns."""
    try:
        resource.setrlimit(resource.RLIMIT_CPU, (int(cpu_limit_s) + 1, int(cpu_limit_s) + 2))
        if mem_limit_bytes:
            resource.setrlimit(resource.RLIMIT_AS, (mem_limit_bytes, mem_limit_bytes))
        fd = os.open(out_dir / "output.txt", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        sys.stdout = io.TextIOWrapper(os.fdopen(1, "wb", buffering=0), write_through=True)
        sys.stderr = sys.stdout
        from flightctl.cli import main

        try:
            est = [] if path.suffix == ".tlog" else ["--estimator", "sensor_ekf"]     # a recording: its own options
            rc = main(["replay", str(path), "--quiet", *est, "--compare",
                       "--out", str(out_dir / "out"), "--json", str(out_dir / "summary.json")])
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 1
        except BaseException:          # noqa: BLE001  (what the campaign looks for)
            import traceback

            traceback.print_exc()
            rc = 99
        sys.stdout.flush()
        os._exit(int(rc) if rc is not None else 0)
    except BaseException:              # noqa: BLE001
        os._exit(98)


def _start(path: Path, work: Path, cpu_limit_s: float, mem_limit_bytes: int) -> tuple:
    """Fork a child that replays ``path`` (outputs under ``work``): (pid, start time)."""
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    pid = os.fork()
    if pid == 0:
        _child(path, work, cpu_limit_s, mem_limit_bytes)
    return pid, t0


def _finish(work: Path, status: int, ru, t0: float) -> tuple:
    """(rc, cpu_s, maxrss_kb, output text, wall_s) of a child reaped by ``wait4``."""
    text = (work / "output.txt").read_text(errors="replace") if (work / "output.txt").exists() else ""
    return (os.waitstatus_to_exitcode(status), ru.ru_utime + ru.ru_stime, int(ru.ru_maxrss), text,
            time.monotonic() - t0)


def replay_measured(path: Path, work: Path, cpu_limit_s: float = CPU_LIMIT_S * 1.5,
                    mem_limit_bytes: int = 4 << 30) -> tuple:
    """Replay ``path`` in a forked child: (rc, cpu_s, maxrss_kb, output text, wall_s). A child killed by
    its CPU limit has rc -signal."""
    pid, t0 = _start(path, work, cpu_limit_s, mem_limit_bytes)
    _, status, ru = os.wait4(pid, 0)
    return _finish(work, status, ru, t0)


def warm_up(logs: list) -> None:
    """Import and compile everything once in the parent (a short window of each log), so that each
    forked child only does its own work."""
    from flightctl.config import load_config
    from flightctl.replay.run import ReplayOptions, replay_file

    # the comparison figure's matplotlib import is 0.8 s of CPU; a child should not pay it for each copy
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    from matplotlib.figure import Figure

    fig = Figure()
    fig.subplots(1, 1).plot([0.0, 1.0])
    fig.savefig(io.BytesIO(), format="png")
    with tempfile.TemporaryDirectory() as d:
        for log in logs:
            try:
                replay_file(log, lambda extra: load_config(None, overrides=list(extra)),
                            ReplayOptions(estimator=None if log.suffix == ".tlog" else "sensor_ekf",
                                          t_end_s=None if log.suffix == ".tlog" else 100.0,
                                          out_dir=Path(d) / "o"))
            except Exception:             # noqa: BLE001  (a window with no sample: fine for a warm-up)
                pass


def write_checkpoint(path: Path, payload: dict) -> None:
    """Write the run's JSON to ``path``: beside it first, then renamed over it, so that a run stopped in the
    middle of a write (a machine shut down) keeps its last whole checkpoint for ``--resume``."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)


def code_digest() -> str:
    """A digest of the code a replay runs: every .py file of flightctl and every file of params/ (the bundled
    defaults), by path and content; the tests and docs are not in it."""
    import hashlib

    h = hashlib.sha256()
    for top, pattern in (("flightctl", "*.py"), ("params", "*")):
        for f in sorted((ROOT / top).rglob(pattern)):
            if f.is_file() and "__pycache__" not in f.parts:
                h.update(f.relative_to(ROOT).as_posix().encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


class ResumeError(ValueError):
    """A --resume file that this run cannot continue (the message says why)."""


def previous_results(path: Path, seed: int, logs: list, code: str) -> dict:
    """The results of the run in ``path`` (a --json file) to continue, checked against this run: the same
    seed, the same logs and the same :func:`code_digest`; raises ResumeError naming what differs."""
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ResumeError(f"--resume {path}: cannot read it ({e})") from None
    if old.get("seed") != seed:
        raise ResumeError(f"--resume {path}: made with seed {old.get('seed')}, not {seed}")
    if old.get("code") != code:
        raise ResumeError(f"--resume {path}: made by other code (digest {old.get('code')}, this code {code}); "
                          "start a new file")
    res = old.get("results", {})
    if sorted(res) != sorted(p.name for p in logs):
        raise ResumeError(f"--resume {path}: made on the logs {sorted(res)}, not {sorted(p.name for p in logs)}")
    return res


def campaign(logs: list, copies: int, seed: int, work: Path, progress=print, kinds=KINDS, checkpoint=None,
             cycle: bool = False, jobs: int = 1, previous: dict | None = None) -> dict:
    """Replay ``copies`` damaged copies of each log (seeded; one copy of each log in turn, so that a run
    stopped early has as many copies of every log), plus each log undamaged as the baseline.
    ``checkpoint(results)`` is called every 10 rounds. ``cycle``: copy i gets damage kind i mod len(kinds)
    (every kind on every log), else a kind drawn at random. ``jobs`` children replay at once; the damage
    drawn does not depend on it, and each child's CPU time and peak memory are its own. ``previous``: the
    results of an earlier run of the same campaign (:func:`previous_results`), whose baselines and copies are
    kept and not replayed again (their damage is still drawn, so every later copy is the one a whole run
    makes)."""
    results: dict = {}
    data, rngs = {}, {}
    done: set = set()
    for log in logs:
        data[log.name] = log.read_bytes()
        rngs[log.name] = random.Random(f"{seed}:{log.name}")
        if previous is not None:
            results[log.name] = {"baseline": previous[log.name]["baseline"],
                                 "runs": list(previous[log.name]["runs"])}
            done.update((log.name, r["copy"]) for r in previous[log.name]["runs"])
            continue
        rc, cpu, rss, text, wall = replay_measured(log, work / "base")
        base = {"rc": rc, "cpu_s": cpu, "maxrss_kb": rss, "wall_s": wall, "traceback": "Traceback" in text}
        results[log.name] = {"baseline": base, "runs": []}
    running: dict = {}                      # pid -> (log name, copy, damage, slot dir, start time)
    free = [work / f"job{j}" for j in range(max(1, jobs))]

    def reap() -> None:
        pid, status, ru = os.wait4(-1, 0)
        name, i, what, slot, t0 = running.pop(pid)
        rc, cpu, rss, text, wall = _finish(slot / "run", status, ru, t0)
        lines = [ln for ln in text.splitlines() if ln.strip()]
        results[name]["runs"].append(asdict(Run(name, i, what, rc, cpu, rss, "Traceback" in text, wall,
                                                lines[-1] if lines else "")))
        free.append(slot)

    for i in range(copies):
        for log in logs:
            rng = rngs[log.name]
            bad, what = damage(data[log.name], rng, kinds[i % len(kinds)] if cycle else rng.choice(kinds))
            if (log.name, i) in done:
                continue
            while not free:
                reap()
            slot = free.pop()
            slot.mkdir(parents=True, exist_ok=True)
            f = slot / log.name
            f.write_bytes(bad)
            meta = log.with_name("flight.meta.json")
            if meta.exists():            # a flightctl recording's options go with it (docs/replay.md)
                (slot / meta.name).write_bytes(meta.read_bytes())
            pid, t0 = _start(f, slot / "run", CPU_LIMIT_S * 1.5, 4 << 30)
            running[pid] = (log.name, i, what, slot, t0)
        if progress and (i + 1) % max(1, copies // 20) == 0:
            progress(f"{i + 1}/{copies} copies of each log")
        if checkpoint is not None and (i + 1) % 10 == 0:
            checkpoint(results)
    while running:
        reap()
    for r in results.values():
        r["runs"].sort(key=lambda x: x["copy"])
    return results


def summarise(results: dict, cpu_limit_s: float = CPU_LIMIT_S) -> dict:
    """Per log: copies, tracebacks, exit codes, runs over the CPU limit, CPU max, peak memory ratio."""
    out = {}
    for name, r in results.items():
        runs, base = r["runs"], r["baseline"]
        rcs: dict = {}
        for x in runs:
            rcs[str(x["rc"])] = rcs.get(str(x["rc"]), 0) + 1
        out[name] = {
            "copies": len(runs), "tracebacks": sum(x["traceback"] for x in runs),
            "exit_codes": dict(sorted(rcs.items())),
            "undocumented_exit": sum(x["rc"] not in ALLOWED_RC for x in runs),
            "over_cpu_limit": sum(x["cpu_s"] > cpu_limit_s for x in runs),
            "cpu_s_max": max((x["cpu_s"] for x in runs), default=0.0),
            "cpu_s_baseline": base["cpu_s"], "maxrss_mb_baseline": base["maxrss_kb"] / 1024,
            "maxrss_mb_max": max((x["maxrss_kb"] for x in runs), default=0) / 1024,
            "memory_ratio_max": max((x["maxrss_kb"] for x in runs), default=0) / max(1, base["maxrss_kb"]),
            "baseline_rc": base["rc"],
        }
    return out


def _commit() -> str:
    """The checkout's commit (and "+dirty" when it has local changes), so a result names its code."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head or "unknown") + ("+dirty" if dirty else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.campaign.damaged_logs", description=__doc__.split("\n")[0])
    ap.add_argument("--copies", type=int, default=1000, help="damaged copies per log (default 1000)")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--logs", type=Path, nargs="*", default=None, help="logs to damage (default: tests/data/logs)")
    ap.add_argument("--json", type=Path, default=None, help="write every run and the summary here")
    ap.add_argument("--jobs", type=int, default=1, help="replays at once (default 1)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the run in --json FILE (same seed, logs and code), replaying only the copies "
                         "it does not hold")
    args = ap.parse_args(argv)
    if args.copies < 1:
        ap.error("--copies must be at least 1")
    if args.jobs < 1:
        ap.error("--jobs must be at least 1")
    logs = args.logs or default_logs()
    for p in logs:
        if not p.is_file():
            ap.error(f"{p}: no such file")
    if args.json is not None and args.json.is_dir():
        ap.error(f"--json {args.json}: is a directory")
    code = code_digest()
    previous = None
    if args.resume:
        if args.json is None or not args.json.is_file():
            ap.error("--resume needs --json FILE of the run to continue")
        try:
            previous = previous_results(args.json, args.seed, logs, code)
        except ResumeError as e:
            print(f"damaged_logs: {e}", file=sys.stderr)
            return 2
    warm_up(logs)
    t0 = time.monotonic()
    def save(res: dict) -> None:
        if args.json is not None:
            write_checkpoint(args.json, {"summary": summarise(res), "results": res, "seed": args.seed,
                                         "copies_asked": args.copies, "commit": _commit(), "code": code})

    with tempfile.TemporaryDirectory(prefix="damaged-logs-") as d:
        res = campaign(logs, args.copies, args.seed, Path(d), jobs=args.jobs,
                       progress=lambda s: print(s, file=sys.stderr, flush=True), checkpoint=save, previous=previous)
    summ = summarise(res)
    for name, s in summ.items():
        print(f"{name}: {s['copies']} copies, {s['tracebacks']} tracebacks, exit codes {s['exit_codes']}, "
              f"{s['over_cpu_limit']} over {CPU_LIMIT_S:.0f} s CPU (max {s['cpu_s_max']:.1f} s, undamaged "
              f"{s['cpu_s_baseline']:.1f} s), peak memory max {s['maxrss_mb_max']:.0f} MB = "
              f"{s['memory_ratio_max']:.2f}x the undamaged {s['maxrss_mb_baseline']:.0f} MB")
    print(f"wall time {time.monotonic() - t0:.0f} s")
    save(res)
    bad = any(s["tracebacks"] or s["undocumented_exit"] or s["over_cpu_limit"] or s["memory_ratio_max"] > 2.0
              for s in summ.values())
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
