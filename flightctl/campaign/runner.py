"""One campaign run, and a batch of them: what a Dask worker executes (and the serial path, the same code).

A run is a spec (:func:`flightctl.campaign.spec.expand`): kind ``study`` runs the study's closed loop
(:func:`flightctl.study.iter_study`, the same function as ``flightctl study``); kind ``flight`` flies the
companion against the bundled SITL in this process, lockstep, through :mod:`flightctl.api` (the same path as
``flightctl --in-process``), or, with link faults (``spec["link"]``), on the paced SITL's virtual clock
(``api.connect(sitl="virtual-time")``, :mod:`sitl.virtual_time`: a real-time flight that carries latency,
jitter, loss and outages, seeded and deterministic); kind ``firmware`` flies the companion in real time against
a fresh real PX4 SIH instance (:mod:`flightctl.campaign.firmware`), one at a time per worker, each on its own
instance number (not deterministic: PX4 runs on the host's clock; the seed numbers the replicate). Its row holds the spec (``spec.*`` columns), the key, the code version and every
metric, flattened (``settle_2pct_s.north``, ...). A run that raises is a row with its ``error``; the other runs
of the batch go on.

Workers warm the compiled kernels once each (:func:`warm`) before their first run.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from pathlib import Path

from flightctl.io import clock

__all__ = ["code_version", "params_digest", "run_one", "run_batch", "warm", "flatten", "metric_columns"]

_CFG_CACHE: dict = {}
_WARM: dict = {}


#: campaign modules that do not change what a run computes (the summary, the tuner, the engine and table
#: around the runs): left out of the code version, so that editing them does not redo a campaign's runs
_NOT_RUN_CODE = ("campaign/summary.py", "campaign/tune.py", "campaign/engine.py", "campaign/table.py",
                 "campaign/cli.py")


@functools.cache
def code_version() -> str:
    """``flightctl.__version__`` plus a digest of the source of flightctl and the bundled SITL (every .py file
    but :data:`_NOT_RUN_CODE`), so that a run recorded by other code is not taken for this code's."""
    import importlib.util

    import flightctl

    h = hashlib.sha256()
    # The SITL's source is found, not imported: flightctl imports sitl only in its runners (tests/unit/test_layers.py).
    for origin in (flightctl.__file__, importlib.util.find_spec("sitl").origin):
        root = Path(origin).parent
        for p in sorted(root.rglob("*.py")):
            if p.relative_to(root).as_posix() in _NOT_RUN_CODE and root.name == "flightctl":
                continue
            h.update(str(p.relative_to(root.parent)).encode())
            h.update(p.read_bytes())
    return f"{flightctl.__version__}+{h.hexdigest()[:12]}"


def params_digest(cfg) -> str:
    """A digest of the effective params (every value of every section; not where they came from)."""
    from flightctl.config import to_dict

    return hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode()).hexdigest()[:16]


def run_config(cfg, digest: str, overrides: tuple[str, ...]):
    """``cfg`` with the run's overrides (validated), cached per process by (params digest, overrides)."""
    from flightctl.config import with_overrides

    key = (digest, overrides)
    if key not in _CFG_CACHE:
        if len(_CFG_CACHE) > 64:
            _CFG_CACHE.clear()
        _CFG_CACHE[key] = with_overrides(cfg, list(overrides)) if overrides else cfg
    return _CFG_CACHE[key]


def _overrides(spec: dict) -> tuple[str, ...]:
    from flightctl.campaign.spec import link_overrides, wind_overrides

    out = wind_overrides(spec["wind"])
    if spec["kind"] == "firmware":
        from flightctl.simulate import CONFIGS

        out.append(f"controller.switching={CONFIGS[spec['config']][1]}")
    if spec["kind"] == "flight":
        from flightctl.simulate import CONFIGS

        out.append(f"controller.switching={CONFIGS[spec['config']][1]}")
        out.append(f"sitl.faults.sensor_noise_scale={spec['noise_scale']!r}")
        out += link_overrides(spec.get("link") or "none")
    return tuple(out) + tuple(spec.get("set") or ())


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested metrics as flat columns: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; a list of numbers stays a list,
    any other list (or a dict of counters such as ``estimator_rejected``) becomes its JSON text."""
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if k in ("estimator_rejected", "clamps_fired", "rejected"):
            out[name] = json.dumps(v, sort_keys=True)
        elif isinstance(v, dict):
            out.update(flatten(v, name + "."))
        elif isinstance(v, (list, tuple)):
            if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                out[name] = [float(x) for x in v]
            else:
                out[name] = json.dumps(v)
        elif isinstance(v, float) and not math.isfinite(v):
            out[name] = None
        else:
            out[name] = v
    return out


def run_one(spec: dict, cfg, digest: str) -> dict:
    """Run one spec and return its metrics, flattened (no spec columns). Raises what the run raises."""
    rcfg = run_config(cfg, digest, _overrides(spec))
    if spec["kind"] == "study":
        from flightctl.simulate import Scenario
        from flightctl.study import iter_study

        sc = Scenario(seed=spec["seed"], wind=None, noise_scale=spec["noise_scale"], mass_scale=spec["mass_scale"],
                      duration_s=spec["duration_s"], profile=spec["profile"])
        (_, m, rec), = iter_study(rcfg, [spec["config"]], sc)
        for k in ("config", "seed", "wind", "noise_scale", "mass_scale"):   # in the spec columns
            m.pop(k, None)
        if rcfg.sim.wind.kind == "gust":   # rejection apart from settling (flightctl.campaign.gust)
            from flightctl.campaign.gust import gust_metrics

            g = gust_metrics(rec.t_s, rec.pos_ned_m, rec.start_ned_m, rec.target_ned_m, m["window_s"],
                             rcfg.sim.wind.gust_start_s, rcfg.sim.wind.gust_duration_s)
            if g:
                m["gust"] = g
        return flatten(m)
    if spec["kind"] == "flight":
        from flightctl import api

        params = api.Params(rcfg, _overrides(spec))
        mode = "in-process" if (spec.get("link") or "none") == "none" else "virtual-time"
        with api.connect(params, sitl=mode, seed=spec["seed"]) as vehicle:
            summary = _simulated_flight(vehicle.flight(spec["profile"], log=lambda line: None))
            # what the link's faults did (datagrams lost each way, in the outage): the fault shows in the row
            faults = vehicle.link.fault_counts() if mode == "virtual-time" else {}
        d = api.summary_dict(summary)
        for k in ("config", "seed"):
            d.pop(k, None)
        if faults:
            d["link_faults"] = faults
        return flatten(d)
    if spec["kind"] == "firmware":
        return _firmware_run(spec, rcfg)
    raise ValueError(f"unknown run kind {spec['kind']!r}")


def _simulated_flight(flight):
    """Fly a campaign's simulated flight (the bundled SITL, no aircraft) and return its summary; an operator stop
    (SIGINT, SIGTERM) during it raises KeyboardInterrupt once the flight has unwound.

    Why: a flight run alone treats Ctrl-C as an operator stop and lands (:meth:`flightctl.api.Flight.run`). In a
    campaign that landing would come back as a finished run (not completed, failsafe "operator stop") and go into
    the table as a result, and the campaign would fly on to the next run. An interrupted simulated flight is no
    result: the campaign stops there and keeps only the runs that finished (the stop still lands the simulated
    vehicle first, so the SITL is left as after any flight). Only in the main thread (a serial campaign): a Dask
    worker's runs are stopped by their cluster."""
    import signal
    import threading

    stops = []

    def on_signal(signum, frame):
        stops.append(signum)
        flight.stop()

    old = {}
    if threading.current_thread() is threading.main_thread():
        # (a signal the process ignores, as a shell's background job ignores SIGINT, stays ignored)
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)
               if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        summary = flight.run(handle_signals=False)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if stops:
        raise KeyboardInterrupt(f"signal {stops[0]} during a campaign flight")
    return summary


#: after PX4 SIH says 'Ready for takeoff', EKF2's height still settles for about 10 s (on the pad its z moves
#: 0.1-0.2 m): a flight waits this long before it starts [s]
FIRMWARE_SETTLE_S = 8.0


def _firmware_run(spec: dict, rcfg) -> dict:
    """One real-time flight against a fresh PX4 SIH instance (started, flown, stopped); the instance number
    and PX4's boot time in the row."""
    import tempfile

    from flightctl import api
    from flightctl.campaign.firmware import find_px4, missing_px4, start_px4

    build = find_px4()
    if build is None:
        raise RuntimeError(missing_px4())
    with tempfile.TemporaryDirectory(prefix="flightctl-campaign-px4-") as tmp:
        t0 = clock.monotonic()
        fw = start_px4(build, Path(tmp) / "px4")
        try:
            boot_s = clock.monotonic() - t0
            clock.sleep(FIRMWARE_SETTLE_S)
            lines: list[str] = []
            t_fly = clock.wall_us() * 1e-6
            with api.connect(api.Params(rcfg, _overrides(spec)), fw.url) as vehicle:
                summary = vehicle.fly(spec["profile"], log=lines.append)
            t_end = clock.wall_us() * 1e-6
        finally:
            fw.stop()
    d = api.summary_dict(summary)
    for k in ("config", "seed"):
        d.pop(k, None)
    # a real-time flight is not replayable from its spec: keep what the companion said, to tell why it failed
    d["firmware"] = {"instance": fw.instance, "boot_s": boot_s, "log": "\n".join(lines[-40:]),
                     "flight_unix_s": [t_fly, t_end]}
    return flatten(d)


def warm(cfg) -> str:
    """Compile (or load from numba's cache) the kernels in this process once: a short study of each kind of
    switching law. Returns :func:`code_version` (the client checks that every worker runs its code)."""
    if not _WARM:
        from flightctl.simulate import Scenario
        from flightctl.study import iter_study

        t0 = clock.perf_counter()
        for _ in iter_study(cfg, ["kf_sat", "kf_sta", "raw_sign"], Scenario(seed=0, duration_s=0.05)):
            pass
        _WARM["s"] = clock.perf_counter() - t0
    return code_version()


def run_batch(items: list[tuple[str, dict]], cfg, digest: str, code: str) -> list[dict]:
    """Run ``(key, spec)`` items in turn; one row each (spec columns, ``key``, ``code_version``, ``run_s`` the
    run's wall time [s], the metrics, or ``error``)."""
    warm(cfg)
    rows = []
    for key, spec in items:
        t0 = clock.perf_counter()
        row = {f"spec.{k}": (json.dumps(v) if k == "set" else v) for k, v in spec.items()}
        row.update(key=key, code_version=code, error=None)
        try:
            row.update(run_one(spec, cfg, digest))
        except Exception as exc:   # one failed run is a row with its error; the others of the batch go on
            row["error"] = f"{type(exc).__name__}: {exc}"
        row["run_s"] = clock.perf_counter() - t0
        rows.append(row)
    return rows


#: row columns that are not metrics (and not deterministic, or bookkeeping)
NON_METRIC = ("key", "code_version", "run_s", "error")


def metric_columns(columns) -> list[str]:
    """The metric columns of a results table (not the spec, the key, the version or the run time)."""
    return [c for c in columns if not c.startswith("spec.") and c not in NON_METRIC]
