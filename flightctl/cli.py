"""Command-line entry point: ``flightctl <command>``.

Commands: ``study`` (the paper's SMC vs SMC-KF study, in-process). Global params options, on every
command: ``--params DIR`` (a params directory), ``--params-file SECTION=PATH`` (replace one file),
``--set KEY=VALUE`` (override one key, e.g. ``--set controller.axes.roll.k=12``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightctl.config import ConfigError, load_config, parse_file_override


def _add_params_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("parameters")
    g.add_argument("--params", metavar="DIR", help="params directory (default: the project's params/)")
    g.add_argument("--params-file", metavar="SECTION=PATH", action="append", default=[],
                   help="replace one params file, e.g. vehicle=heavy.yaml (repeatable)")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override one key, e.g. controller.axes.roll.k=12 (repeatable)")


def _load(args):
    files = dict(parse_file_override(s) for s in args.params_file)
    return load_config(args.params, files=files, overrides=args.overrides)


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``flightctl``."""
    from flightctl.simulate import CONFIGS

    parser = argparse.ArgumentParser(prog="flightctl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    st = sub.add_parser("study", help="the paper's SMC vs SMC-KF study, in-process (no MAVLink)")
    st.add_argument("--configs", default=",".join(CONFIGS),
                    help=f"comma-separated configurations (default: all of {', '.join(CONFIGS)})")
    st.add_argument("--seed", type=int, default=None, help="noise seed (default: sim.seed in params)")
    st.add_argument("--seeds", default=None, metavar="A-B",
                    help="run over several seeds (e.g. 1-8) and report how many meet each target")
    st.add_argument("--wind", choices=("none", "constant", "gust", "turbulence"), default=None,
                    help="wind model (default: sim.wind.kind in params)")
    st.add_argument("--noise-scale", type=float, default=1.0, help="factor on every sensor noise sigma")
    st.add_argument("--mass-scale", type=float, default=1.0,
                    help="true mass / the mass the controller believes (model mismatch)")
    st.add_argument("--duration", type=float, default=None, help="flight duration [s] (default: the mission's)")
    st.add_argument("--out", type=Path, default=None, help="directory for the PNG figures (Figures 2-12)")
    st.add_argument("--json", type=Path, default=None, help="write the metrics as JSON here")
    _add_params_options(st)
    pl = sub.add_parser("plot", help="figures of a recorded flight table (position, U1-U4, attitude)")
    pl.add_argument("flight", type=Path, help="a flight table (CSV) written by flightctl")
    pl.add_argument("--out", type=Path, default=None, help="output directory (default: next to the table)")
    return parser


def _cmd_study(args) -> int:
    from flightctl.simulate import Scenario
    from flightctl.study import best_kf, chattering_ratio, parse_seeds, run_study, seeds_report, write_json
    from flightctl.metrics import format_table

    cfg = _load(args)
    configs = [c.strip() for c in args.configs.split(",") if c.strip()]
    if args.noise_scale < 0 or args.mass_scale <= 0:
        raise SystemExit("flightctl study: --noise-scale must be >= 0 and --mass-scale > 0")
    if args.duration is not None and args.duration <= 0:
        raise SystemExit("flightctl study: --duration must be > 0")

    def scenario(seed):
        return Scenario(seed=seed, wind=args.wind, noise_scale=args.noise_scale,
                        mass_scale=args.mass_scale, duration_s=args.duration)

    if args.seeds:
        per_seed = {}
        for seed in parse_seeds(args.seeds):
            metrics, _ = run_study(cfg, configs, scenario(seed))
            per_seed[seed] = metrics
            print(f"--- seed {seed}")
            print(format_table(metrics))
        print()
        print(seeds_report(per_seed))
        if args.json:
            write_json(args.json, {str(k): v for k, v in per_seed.items()})
        return 0

    metrics, records = run_study(cfg, configs, scenario(args.seed))
    print(format_table(metrics))
    best = best_kf(metrics)
    if best:
        ratio = chattering_ratio(metrics, best)
        if ratio is not None:
            print(f"\nU1 chattering (TV rate) raw_sign / {best}: {ratio:.0f}x")
    if args.json:
        write_json(args.json, metrics)
        print(f"metrics written to {args.json}")
    if args.out:
        from flightctl.plots import plot_study
        files = plot_study(records, args.out)
        print(f"{len(files)} figures written to {args.out}")
    return 0


def _cmd_plot(args) -> int:
    from flightctl.io.flightlog import read_flight_table
    from flightctl.plots import plot_flight

    try:
        rec = read_flight_table(args.flight)
    except (OSError, ValueError) as exc:
        print(f"flightctl plot: {exc}", file=sys.stderr)
        return 2
    out = args.out or args.flight.parent
    for path in plot_flight(rec, out, prefix=args.flight.stem):
        print(path)
    return 0


def main(argv=None) -> int:
    """Entry point of the ``flightctl`` console script."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "study":
            return _cmd_study(args)
        if args.command == "plot":
            return _cmd_plot(args)
    except ConfigError as exc:
        print(f"flightctl: parameter error: {exc}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
