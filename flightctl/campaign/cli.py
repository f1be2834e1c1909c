"""``flightctl campaign``: a Monte Carlo campaign of studies or lockstep flights on Dask (docs/campaigns.md).

``flightctl campaign params/campaigns/nominal.yaml`` or the one-line form
``flightctl campaign --seeds 1-1000 --wind gust:4 --mass-scale 0.8,1.0,1.2``. Writes, under ``--out DIR``
(default ``campaigns/<name>``): ``runs.parquet`` (one row per run), ``summary.json`` and ``summary.txt``,
and the figures (``figures/``). Exit codes: 0 every run done, 1 a run or task failed, 2 bad input, 130
interrupted (the finished runs are in the table; rerun the same command to finish).
"""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["configure_parser", "run"]


def configure_parser(p) -> None:
    """Add the options of ``flightctl campaign`` to an argparse parser."""
    from flightctl.config import add_params_arguments

    p.add_argument("file", nargs="?", type=Path, default=None,
                   help="campaign file (YAML), or the name of an example installed with flightctl (smoke, nominal, link_faults, "
                        "robustness, flights); or give the matrix with the options below")
    g = p.add_argument_group("one-line campaign (instead of a file)")
    g.add_argument("--kind", choices=("study", "flight", "firmware"), default=None,
                   help="study: the in-process closed loop (default); flight: a companion flight against the bundled "
                        "SITL (lockstep, or on a virtual clock with --link faults); firmware: a real-time flight "
                        "against real PX4 SIH (FLIGHTCTL_FIRMWARE_DIR), one instance per worker")
    g.add_argument("--seeds", default=None, metavar="A-B",
                   help="seeds, e.g. 1-1000 or 1,3,5 (with a file: replaces the file's seeds)")
    g.add_argument("--configs", default=None, help="configurations, comma-separated (default kf_sat)")
    g.add_argument("--wind", default=None, metavar="LIST",
                   help="wind entries, comma-separated: none, constant[:SPEED], gust[:SPEED], turbulence[:INTENSITY] "
                        "(m/s)")
    g.add_argument("--mass-scale", default=None, metavar="LIST", help="true mass / nominal, e.g. 0.8,1.0,1.2")
    g.add_argument("--noise-scale", default=None, metavar="LIST", help="factor on every sensor sigma, e.g. 1,2")
    g.add_argument("--link", default=None, metavar="LIST",
                   help="flights: link entries separated by ';': none (lockstep), virtual (the paced SITL on a virtual "
                        "clock), or faults 'latency_s=0.02,jitter_s=0.01,loss=0.1,outage=8:1.5' (docs/campaigns.md)")
    g.add_argument("--duration", type=float, default=None, help="mission time flown [s] (study; default: the profile's)")
    g.add_argument("--profile", default=None, help="mission profile (default: mission.default)")
    g.add_argument("--name", default="campaign", help="campaign name (the default output directory's)")
    e = p.add_argument_group("engine")
    e.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://HOST:8786 (default: an embedded LocalCluster)")
    e.add_argument("--workers", type=int, default=None,
                   help="embedded cluster: worker processes (default: one per core); 0 runs serially in this process")
    e.add_argument("--batch", type=int, default=None, help="runs per Dask task (default: chosen from the size)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: campaigns/<name>)")
    p.add_argument("--no-figures", action="store_true", help="write the table and the summary only")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar; the summary only")
    add_params_arguments(p)


def _campaign(args):
    from flightctl.campaign.spec import campaign_from_options, load_campaign

    line = [o for o, v in (("--kind", args.kind), ("--configs", args.configs),
                           ("--wind", args.wind), ("--mass-scale", args.mass_scale),
                           ("--noise-scale", args.noise_scale), ("--link", args.link),
                           ("--duration", args.duration),
                           ("--profile", args.profile)) if v is not None]
    if args.file is not None:
        if line:
            raise ValueError(f"give a campaign file or the one-line options, not both ({', '.join(line)} with "
                             f"{args.file}; only --seeds may replace a file's seeds)")
        campaign = load_campaign(resolve_campaign_file(args.file))
        if args.seeds is not None:         # the same matrix on other seeds (a smaller sample, or fresh seeds)
            from dataclasses import replace

            from flightctl.campaign.spec import validate

            seeds = validate({"kind": campaign.kind, "seeds": args.seeds}, "command line").seeds
            campaign = replace(campaign, seeds=seeds)
        return campaign
    if args.seeds is None:
        raise ValueError("give a campaign file, or at least --seeds (e.g. flightctl campaign --seeds 1-100)")
    return campaign_from_options(args.kind or "study", args.seeds, args.configs, args.wind, args.mass_scale,
                                 args.noise_scale, args.duration, args.profile, batch=args.batch, name=args.name,
                                 link=args.link)


def resolve_campaign_file(path: Path) -> Path:
    """``path`` if it exists; else, for a bare name such as ``smoke`` or ``nominal.yaml``, the example of that
    name installed with flightctl (params/campaigns/), if there is one; else ``path`` (whose error says it is
    missing)."""
    if path.exists() or path.parent != Path("."):
        return path
    from flightctl.config import default_params_dir

    bundled = default_params_dir() / "campaigns" / (path.name if path.suffix else f"{path.name}.yaml")
    return bundled if bundled.is_file() else path


def run(args) -> int:
    """Run ``flightctl campaign`` (options of :func:`configure_parser`); returns the exit code."""
    from flightctl.campaign.spec import CampaignError
    from flightctl.cli import UsageError, check_output_dir
    from flightctl.config import load_config, parse_file_override

    try:
        campaign = _campaign(args)
    except (CampaignError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers}: expected 0 (serial) or more")
    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers sizes the embedded cluster: it excludes --scheduler")
    if args.batch is not None and args.batch < 1:
        raise UsageError(f"--batch {args.batch}: expected an integer >= 1")
    files = dict(parse_file_override(s) for s in args.params_file)
    if campaign.kind == "firmware":
        from flightctl.campaign.firmware import find_px4, missing_px4

        if find_px4() is None:
            raise UsageError(missing_px4())
        files = {**firmware_params_files(), **files}
    out = args.out if args.out is not None else Path("campaigns") / campaign.name
    check_output_dir(out, "--out")
    cfg = load_config(args.params, files=files, overrides=args.overrides)
    try:                      # every scenario's overrides are valid params (checked before any work)
        from flightctl.campaign.runner import _overrides
        from flightctl.campaign.spec import expand
        from flightctl.config import ConfigError, with_overrides

        for spec in {json_key(s): s for s in expand(campaign)}.values():
            with_overrides(cfg, list(_overrides(spec)))
        if campaign.profile is not None and campaign.profile not in cfg.mission.profiles:
            raise UsageError(f"{campaign.source}: key 'campaign.profile': unknown mission profile "
                             f"{campaign.profile!r}; the params define {', '.join(cfg.mission.profiles)}")
    except ConfigError as exc:
        raise UsageError(f"{campaign.source}: {exc}") from None
    return execute(campaign, cfg, out, scheduler=args.scheduler, workers=args.workers, batch=args.batch,
                   figures=not args.no_figures, quiet=args.quiet)


def firmware_params_files() -> dict:
    """The params sections a firmware run flies with unless ``--params-file`` replaces them: PX4 SIH's identified
    vehicle, controller and estimator (params/vehicles/px4-sih-quadx*.yaml, installed with flightctl)."""
    from flightctl.config import default_params_dir

    d = default_params_dir() / "vehicles"
    return {"vehicle": d / "px4-sih-quadx.yaml", "controller": d / "px4-sih-quadx-controller.yaml",
            "estimator": d / "px4-sih-quadx-estimator.yaml"}


def json_key(spec: dict) -> str:
    """A scenario's identity (its spec without the seed) as text."""
    import json

    return json.dumps({k: v for k, v in spec.items() if k != "seed"}, sort_keys=True)


def execute(campaign, cfg, out: Path, *, scheduler=None, workers=None, batch=None, figures=True,
            quiet=False) -> int:
    """Run the campaign into ``out`` and write its summary and figures; the exit code."""
    from dataclasses import replace

    from flightctl.campaign import engine, summary
    from flightctl.campaign.table import ResultsTable
    from flightctl.io.progress import Progress
    from flightctl.study import write_json

    if batch is not None:
        campaign = replace(campaign, batch=batch)
    say = (lambda line: None) if quiet else (lambda line: print(line, flush=True))
    try:
        table = ResultsTable(out / "runs.parquet")
    except Exception as exc:      # not a Parquet file, or not a results table (pyarrow's and pandas' own errors)
        print(f"flightctl campaign: {out / 'runs.parquet'}: cannot read the results table to resume it "
              f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); give another --out",
              file=sys.stderr)
        return 2
    todo, skipped = engine.plan(campaign, cfg, table.keys())
    say(f"campaign {campaign.name} ({campaign.kind}): {campaign.n_runs} runs, {skipped} already in "
        f"{table.path}, {len(todo)} to run")
    bar = Progress(len(todo), "campaign", "runs", quiet=quiet, min_interval_s=5.0)
    try:
        res = engine.run_campaign(campaign, cfg, table, scheduler=scheduler, workers=workers,
                                  on_rows=lambda rows: bar.update(len(rows)), say=say)
    except engine.EngineError as exc:
        bar.close()
        print(f"flightctl campaign: {exc}", file=sys.stderr)
        return 2
    bar.close()
    for note in res.notes:
        print(f"warning: {note}", file=sys.stderr)
    if res.interrupted:
        print(f"\nflightctl campaign: interrupted: {res.done} runs finished and kept in {table.path}; rerun the same "
              "command to run the rest", file=sys.stderr)
        return 130
    if res.done:
        say(f"{res.done} runs in {res.wall_s:.1f} s ({res.done / res.wall_s:.2f} runs/s on {res.workers or 1} "
            f"worker{'s' if res.workers != 1 else ''}); table: {table.path}")
    # the summary covers this campaign's runs only (the table may hold other campaigns' runs too)
    keys = {k for k, _ in engine.plan(campaign, cfg)[0]}
    df = table.frame()
    df = df[df["key"].isin(keys)] if "key" in df.columns else df
    if df.empty:
        say("no runs to summarise")
        return 1 if res.lost else 0
    s = summary.summarise(df)
    text = summary.format_summary(s)
    print(text, end="")
    (out / "summary.txt").write_text(text)
    write_json(out / "summary.json", {"campaign": campaign.name, "kind": campaign.kind, "scenarios": s})
    if figures:
        for path in summary.plot_summary(df, s, out / "figures"):
            say(f"figure: {path}")
    failed = int(df["error"].notna().sum()) if "error" in df.columns else 0
    if failed or res.lost:
        print(f"flightctl campaign: {failed} runs failed (their error is in the table's 'error' column)"
              + (f", {res.lost} tasks lost" if res.lost else ""), file=sys.stderr)
        return 1
    return 0


# ------------------------------------------------------------------------------------------- tune
def configure_tune_parser(p) -> None:
    """Add the options of ``flightctl tune`` to an argparse parser."""
    from flightctl.config import add_params_arguments

    p.add_argument("--config", choices=("kf_sat", "kf_sign", "kf_sta"), default="kf_sat",
                   help="the configuration tuned (default kf_sat)")
    p.add_argument("--trials", type=int, default=40, help="complete trials the study should hold (default 40)")
    p.add_argument("--train-seeds", default="1-20", metavar="A-B", help="the only seeds the tuner sees (default 1-20)")
    p.add_argument("--val-seeds", default="201-260", metavar="A-B",
                   help="validation seeds, disjoint from the training ones (default 201-260)")
    p.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe", help="optuna sampler (default tpe)")
    p.add_argument("--no-estimator", action="store_true", help="tune the controller gains only, not the filter's Q")
    p.add_argument("--no-robust", action="store_true", help="leave the robustness set out of the objective")
    p.add_argument("--duration", type=float, default=None,
                   help="mission time flown per run [s] (default: the end of the metrics window)")
    p.add_argument("--parallel", type=int, default=None,
                   help="trials evaluated at once (default: the number of workers, at least 1)")
    p.add_argument("--study-name", default=None, help="optuna study name (default tune-<config>)")
    p.add_argument("--out", type=Path, default=Path("tune"),
                   help="output directory: controller.yaml, estimator.yaml, report.txt, and the study database "
                        "tune.db (default ./tune)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="an existing Dask scheduler (tcp://HOST:8786)")
    p.add_argument("--workers", type=int, default=None,
                   help="embedded cluster: worker processes (default: one per core); 0 runs serially here")
    p.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    p.add_argument("-q", "--quiet", action="store_true", help="print the report only")
    add_params_arguments(p)


def run_tune(args) -> int:
    """Run ``flightctl tune``; returns the exit code (0 done, 2 bad input, 130 interrupted: the study keeps the
    trials finished; rerun to go on)."""
    from flightctl.campaign import engine
    from flightctl.campaign.tune import tune
    from flightctl.cli import UsageError, check_output_dir
    from flightctl.config import load_config, parse_file_override
    from flightctl.study import parse_seeds

    try:
        train, val = parse_seeds(args.train_seeds), parse_seeds(args.val_seeds)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if set(train) & set(val):
        raise UsageError(f"--train-seeds {args.train_seeds} and --val-seeds {args.val_seeds} overlap: the tuner must "
                         "never see a validation seed")
    for name in ("trials", "parallel"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise UsageError(f"--{name} {v}: expected an integer >= 1")
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers}: expected 0 (serial) or more")
    if args.duration is not None and not args.duration > 0:
        raise UsageError("--duration must be > 0")
    check_output_dir(args.out, "--out")
    cfg = load_config(args.params, files=dict(parse_file_override(s) for s in args.params_file),
                      overrides=args.overrides)
    say = (lambda line: None) if args.quiet else (lambda line: print(line, flush=True))
    client = cluster = None
    try:
        if args.workers != 0:
            try:
                client, cluster = engine.start_client(args.scheduler, args.workers)
            except engine.EngineError as exc:
                print(f"flightctl tune: {exc}", file=sys.stderr)
                return 2
            say(f"Dask dashboard: {client.dashboard_link}")
        n_workers = len(client.scheduler_info()["workers"]) if client is not None else 1
        parallel = args.parallel or max(1, n_workers)
        study_name = args.study_name or f"tune-{args.config}"
        say(f"tuning {args.config}: {args.trials} trials, {parallel} at a time, study {study_name!r} in "
            f"{args.out / 'tune.db'}")
        res = tune(cfg, args.config, train, val, args.trials, args.out / "tune.db", args.out, study_name=study_name,
                   parallel=parallel, sampler=args.sampler, estimator=not args.no_estimator,
                   robust=not args.no_robust, duration_s=args.duration, client=client, seed=args.seed,
                   on_trial=lambda n, cost: say(f"trial {n}: cost {cost:.4f}"))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except engine.EngineError as exc:
        print(f"flightctl tune: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nflightctl tune: interrupted: the finished trials are in the study; rerun the same command to go on",
              file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    print(res.report, end="")
    for f in res.files:
        say(f"wrote {f}")
    return 0
