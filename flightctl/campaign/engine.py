"""Running a campaign's runs: on Dask (an embedded LocalCluster, or an existing cluster), or serially.

* **Cluster.** By default an embedded :class:`distributed.LocalCluster` with one single-threaded worker
  process per core (the runs are CPU-bound Python; threads would share one GIL); ``scheduler`` connects to an
  existing dask-distributed scheduler (``tcp://HOST:8786``) instead. ``workers=0`` runs in this process, no
  Dask (the same :func:`flightctl.campaign.runner.run_batch`).
* **Tasks.** The runs are batched into tasks (:func:`batch_size`) so that Dask's per-task cost (a few ms)
  stays small against the runs' (about 0.2 s each for a study). Each task is retried twice if it raises;
  a worker that dies loses only its task, which the scheduler gives to another worker.
* **Warm-up.** Every worker compiles (or loads from numba's cache) the kernels once before its first
  run (:func:`flightctl.campaign.runner.warm`), and reports its code version, which must be ours.
* **Real time** (kind ``firmware``): before the first flight, each worker's heap is frozen
  (:class:`RealTimeHeap`), so that the collector's full passes stop walking it while a 200 Hz loop flies.
* **Results.** As each task finishes, its rows go into the results table (:mod:`flightctl.campaign.table`);
  runs already in the table (same key: spec, params and code version) are skipped.
"""

from __future__ import annotations

import gc
import math
import os
from dataclasses import dataclass, field
from typing import Callable

from distributed.diagnostics.plugin import WorkerPlugin

from flightctl.campaign import runner
from flightctl.campaign.spec import Campaign, expand, run_key
from flightctl.io import clock, heap

__all__ = ["CampaignRun", "batch_size", "plan", "run_campaign", "start_client", "EngineError", "freeze_heap",
           "RealTimeHeap"]


class EngineError(RuntimeError):
    """The cluster cannot be used (not reachable, a worker with other code): one line for the user."""


@dataclass
class CampaignRun:
    """What :func:`run_campaign` did: runs in the campaign, skipped (already in the table), run now, failed,
    tasks lost (after retries), the wall time [s], whether it was interrupted, and the dashboard's address (None: no Dask)."""

    total: int = 0
    skipped: int = 0
    done: int = 0
    errors: int = 0
    lost: int = 0
    wall_s: float = 0.0
    interrupted: bool = False
    dashboard: str | None = None
    workers: int = 0
    notes: list = field(default_factory=list)


def batch_size(n_runs: int, n_workers: int, requested: int | None = None) -> int:
    """Runs per task: ``requested``, else enough tasks for about 8 per worker (so a slow or lost task costs
    little and the last ones balance), at most 16 runs each (a lost task redoes at most 16 runs)."""
    if requested:
        return int(requested)
    return max(1, min(16, math.ceil(n_runs / max(1, 8 * max(1, n_workers)))))


def plan(campaign: Campaign, cfg, done_keys=frozenset()) -> tuple[list[tuple[str, dict]], int]:
    """The ``(key, spec)`` runs still to do, and how many were skipped because their key is in ``done_keys``."""
    digest, code = runner.params_digest(cfg), runner.code_version()
    items = [(run_key(s, digest, code), s) for s in expand(campaign)]
    todo = [(k, s) for k, s in items if k not in done_keys]
    return todo, len(items) - len(todo)


def start_client(scheduler: str | None = None, workers: int | None = None, dashboard: bool = True,
                 timeout_s: float = 60.0):
    """A dask.distributed Client: to ``scheduler`` (an address, e.g. tcp://HOST:8786), or to a new embedded
    LocalCluster of ``workers`` single-threaded processes (None: one per core). Returns (client, cluster or
    None). EngineError if the scheduler cannot be reached in ``timeout_s``."""
    import logging

    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout=timeout_s), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise EngineError(f"--scheduler {scheduler}: cannot reach the Dask scheduler: {exc}") from None
    import dask

    n = workers if workers else (os.cpu_count() or 1)
    # the workers' statistical profiler walks the running thread's stack every 10 ms holding the interpreter
    # lock: a real-time firmware flight's 200 Hz loop then ran at 12-14 Hz (174 Hz without it, the same machine).
    # No heartbeat deadline: on a loaded machine, workers at nice 19 went minutes without a heartbeat while
    # compiling their kernels and the scheduler restarted them, losing the campaign (a dead worker's
    # connection closes at once, which is how its loss is seen).
    with dask.config.set({"distributed.worker.profile.enabled": False, "distributed.scheduler.worker-ttl": None}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0" if dashboard else None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def freeze_heap() -> int:
    """Prepare this process for a real-time flight: import what a firmware flight uses, collect, and move every
    object left into the collector's permanent generation (:func:`gc.freeze`). Returns how many were frozen.

    Why: a warmed Dask worker holds about 150,000 objects the collector tracks (Dask, numba, the flight's
    modules), and a full pass over them costs 70-100 ms of CPU, in whichever thread allocates (mostly the
    worker's event loop), holding the interpreter lock all the while: the flight's loop cannot tick. Beside
    other work on a 2-core machine that pass took 290-480 ms of wall time, longer than the 0.3 s PX4 waits
    for a setpoint (COM_OF_LOSS_T) before its offboard-loss failsafe; frozen, a full pass walks only what was
    allocated since (about 12,000 objects after a flight, 5 ms). Objects frozen are never collected: undo
    it with :func:`gc.unfreeze` when the flights are done (a worker that exits need not)."""
    _import_flight_modules()
    return heap.freeze_heap()


def _import_flight_modules() -> None:
    """Import the modules a firmware flight uses, so that they are frozen with the heap, not loaded during the
    first flight."""
    from flightctl import api  # noqa: F401
    from flightctl.campaign import firmware  # noqa: F401
    from flightctl.io import link  # noqa: F401


class RealTimeHeap(WorkerPlugin):
    """A worker plugin for firmware campaigns: :func:`freeze_heap` on each worker when registered (after the
    warm-up, so the compiled kernels are frozen too) and on each worker that joins later (a restarted one
    before its warm-up); :func:`gc.unfreeze` when unregistered."""

    name = "flightctl-real-time-heap"

    def setup(self, worker) -> None:
        freeze_heap()

    def teardown(self, worker) -> None:
        gc.unfreeze()


def _warm_workers(client, cfg, code: str) -> dict:
    """Warm every worker now (in parallel); check that each runs our code version."""
    try:
        versions = client.run(runner.warm, cfg)
    except (OSError, TimeoutError) as exc:     # (distributed's CommClosedError is an OSError)
        raise EngineError(f"a worker was lost while it warmed up ({type(exc).__name__}: {exc}); rerun the "
                          "command (runs already in the table are kept)") from None
    other = {w: v for w, v in versions.items() if v != code}
    if other:
        w, v = next(iter(other.items()))
        raise EngineError(f"worker {w} runs flightctl {v}, this client {code}: install the same code on every "
                          "worker")
    return versions


def run_campaign(campaign: Campaign, cfg, table, *, scheduler: str | None = None, workers: int | None = None,
                 on_rows: Callable[[list[dict]], None] = lambda rows: None, say: Callable[[str], None] = print,
                 dashboard: bool = True, client=None) -> CampaignRun:
    """Run the campaign's runs not yet in ``table`` (a :class:`~flightctl.campaign.table.ResultsTable`), adding
    each task's rows to it as it finishes; ``on_rows`` is called with them (the progress bar).

    ``workers=0``: serially in this process. Otherwise on Dask (module docstring); ``client``: an existing
    :class:`distributed.Client` to use (left open). Ctrl-C: the finished rows are flushed to the table, the
    rest cancelled, ``interrupted`` set (KeyboardInterrupt is not re-raised).
    """
    t0 = clock.perf_counter()
    todo, skipped = plan(campaign, cfg, table.keys())
    res = CampaignRun(total=len(todo) + skipped, skipped=skipped)
    digest, code = runner.params_digest(cfg), runner.code_version()
    if not todo:
        return res

    def take(rows):
        table.add(rows)
        res.done += len(rows)
        res.errors += sum(r["error"] is not None for r in rows)
        on_rows(rows)

    real_time = campaign.kind == "firmware"
    if workers == 0:
        res.workers = 0
        real_time = real_time and bool(todo)
        try:
            if real_time:                       # warmed first, so that the kernels are frozen too (as on Dask)
                runner.warm(cfg)
                _import_flight_modules()
            # thawed after, as this process goes on (a test, a notebook); one that froze its heap itself keeps it
            with heap.frozen_heap(real_time):
                for item in todo:
                    take(runner.run_batch([item], cfg, digest, code))
        except KeyboardInterrupt:
            res.interrupted = True
        finally:
            table.flush()
            res.wall_s = clock.perf_counter() - t0
        return res

    from dask.distributed import as_completed

    own = client is None
    cluster = None
    futures = []
    plugin = None
    try:
        if own:
            client, cluster = start_client(scheduler, workers, dashboard)
        res.dashboard = client.dashboard_link if dashboard else None
        if res.dashboard:
            say(f"Dask dashboard: {res.dashboard}")
        info = client.scheduler_info()
        res.workers = len(info.get("workers", {}))
        if res.workers == 0:
            client.wait_for_workers(1, timeout=60)
            res.workers = len(client.scheduler_info().get("workers", {}))
        _warm_workers(client, cfg, code)
        if real_time:
            try:
                client.register_plugin(RealTimeHeap())
                plugin = RealTimeHeap.name
            except Exception as exc:    # e.g. a worker's older flightctl (engine.py is not in the code version)
                res.notes.append(f"the workers' heaps are not frozen ({type(exc).__name__}: {exc}): a flight may "
                                 "stall for a full garbage collection (docs/campaigns.md §1.2)")
        # a firmware run is half a minute of real time: one per task, so the workers share them evenly
        size = batch_size(len(todo), res.workers, campaign.batch or (1 if campaign.kind == "firmware" else None))
        batches = [todo[i:i + size] for i in range(0, len(todo), size)]
        cfg_f = client.scatter(cfg, broadcast=True)
        futures = [client.submit(runner.run_batch, b, cfg_f, digest, code, retries=2, pure=False,
                                 key=f"flightctl-runs-{b[0][0]}-{len(b)}") for b in batches]
        for fut in as_completed(futures):
            try:
                rows = fut.result()
            except Exception as exc:    # a task lost beyond its retries: its runs stay to do (a rerun does them)
                res.lost += 1
                res.notes.append(f"a task failed ({type(exc).__name__}: {exc}); its runs are not in the table")
                continue
            take(rows)
    except KeyboardInterrupt:
        res.interrupted = True
    finally:
        table.flush()
        if futures and res.interrupted:
            try:
                client.cancel(futures)
            except Exception:           # the cluster is being torn down anyway
                pass
        if plugin is not None and not own:     # someone else's workers go on: collect their heaps again
            try:
                client.unregister_worker_plugin(plugin)
            except Exception:           # a worker lost meanwhile: nothing of ours is left to undo there
                pass
        if own and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        res.wall_s = clock.perf_counter() - t0
    return res
