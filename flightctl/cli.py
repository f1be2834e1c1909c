"""Command-line entry point: ``flightctl [command]``.

``flightctl`` alone flies the mission (against the bundled SITL, or ``--connect URL``; through
:mod:`flightctl.api`). Commands: ``study`` (the paper's SMC vs SMC-KF study, in-process), ``replay`` (a
recorded flight through the same core), ``plot`` (figures of a flight table), ``sitl`` (the bundled
simulator), ``params`` (the effective parameters with their units and ranges). Params options, on every
command: ``--params DIR`` (a params directory; default ``$FLIGHTCTL_PARAMS``, else the params installed with
flightctl), ``--params-file SECTION=PATH`` (replace one file), ``--set KEY=VALUE`` (override one key, e.g.
``--set controller.axes.roll.k=12``).

Exit codes (the README's table): 0 success; 1 failure (a flight that did not complete, a replay that does
not reproduce its recording); 2 bad usage or input (options, params, files, output paths: one line, checked
before any work starts); 3 a flight ended by a failsafe (including the landing an operator stop commands);
130 interrupted by Ctrl-C (what was complete is kept, what was partial is marked so).
"""

from __future__ import annotations

import argparse
import difflib
import os
import sys
from pathlib import Path

from flightctl import __version__
from flightctl.config import ConfigError, add_params_arguments, load_config, parse_file_override

#: the commands besides flying, with their one-line help (the top-level help lists them all)
COMMANDS = {
    "study": "the paper's SMC vs SMC-KF study, in-process (no MAVLink)",
    "replay": "replay a recorded flight (.tlog, PX4 .ulg, ArduPilot .bin) through the estimator and controller, "
              "with time from the log",
    "plot": "figures of a recorded flight table (position, U1-U4, attitude, body-rate setpoints vs estimated rates, "
            "thrust; mission phase and failsafe bands)",
    "sitl": "the bundled SITL: the simulated quadcopter over MAVLink (same as python -m sitl)",
    "params": "print the effective parameters with their units, ranges and source files",
    "campaign": "a Monte Carlo campaign of studies or lockstep flights on Dask: results table, pass rates with "
                "intervals, percentiles, the estimator against its Cramer-Rao floor, figures",
    "tune": "tune the controller gains and the filter's Q with optuna over campaigns on Dask (training and "
            "validation seeds apart); writes a params override file and a report",
    "identify": "a short, bounded flight that measures the vehicle (hover thrust, thrust curve, rate response, "
                "telemetry) and writes a vehicle params file",
}

EXIT_CODES = "exit codes: 0 ok, 1 failure, 2 usage or input error, 3 flight ended by a failsafe, 130 interrupted"

PARAMS_HELP = ("parameters: the YAML files of --params DIR, else $FLIGHTCTL_PARAMS, else the defaults installed with "
               "flightctl; --params-file SECTION=PATH replaces one file, --set KEY=VALUE one key (applied in order, "
               "after the files). 'flightctl params' prints the result.")


class UsageError(Exception):
    """A bad option or path, found before any work starts: one line, exit code 2."""


def _estimator_arg(*names: str):
    """The argparse type of an ``--estimator`` option offering names: an old name of one of them
    (flightctl.estimation.names) is taken, with one warning line on stderr."""
    from flightctl.estimation.names import DEPRECATED, deprecation_message

    def parse(value: str) -> str:
        if DEPRECATED.get(value) in names:
            print(f"flightctl: warning: --estimator {value}: {deprecation_message(value)}", file=sys.stderr)
            return DEPRECATED[value]
        if value not in names:
            raise argparse.ArgumentTypeError(f"invalid choice: {value!r} (choose from {', '.join(names)})")
        return value
    return parse


def _add_params_options(p: argparse.ArgumentParser) -> None:
    add_params_arguments(p)


def _files(args) -> dict:
    return dict(parse_file_override(s) for s in args.params_file)


def _load(args):
    return load_config(args.params, files=_files(args), overrides=args.overrides)


# ------------------------------------------------------------------------------------------- output paths
def _writable_parent(path: Path, what: str) -> None:
    """The nearest existing ancestor of ``path`` must be a writable directory (``path``'s parents are created)."""
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{what} {path}: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{what} {path}: cannot write in {parent}")


def check_output_file(path: Path | None, what: str) -> None:
    """Raise :class:`UsageError` if ``path`` (None: nothing to check) cannot be written as a file: it is a
    directory, or a parent is a file, or the directory is not writable."""
    if path is None:
        return
    if path.is_dir():
        raise UsageError(f"{what} {path}: is a directory; expected a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"{what} {path}: the file is not writable")
    _writable_parent(path, what)


def check_output_dir(path: Path | None, what: str) -> None:
    """Raise :class:`UsageError` if ``path`` (None: nothing to check) cannot be used as an output directory:
    it is an existing file, or it cannot be created or written."""
    if path is None:
        return
    if path.exists():
        if not path.is_dir():
            raise UsageError(f"{what} {path}: is a file; expected a directory")
        if not os.access(path, os.W_OK | os.X_OK):
            raise UsageError(f"{what} {path}: the directory is not writable")
        return
    _writable_parent(path, what)


def _partial_path(path: Path) -> Path:
    """Where the partial version of an output file goes: ``name.partial.ext`` beside it."""
    return path.with_name(f"{path.stem}.partial{path.suffix}")


# ------------------------------------------------------------------------------------------- parsers
def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``flightctl COMMAND`` (the commands besides flying; see :func:`build_fly_parser`)."""
    from flightctl.simulate import CONFIGS

    parser = argparse.ArgumentParser(prog="flightctl", description=__doc__.splitlines()[0], epilog=EXIT_CODES)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    st = sub.add_parser("study", help=COMMANDS["study"], description=COMMANDS["study"],
                        epilog=f"{EXIT_CODES}. {PARAMS_HELP}")
    st.add_argument("--configs", default=",".join(CONFIGS),
                    help=f"comma-separated configurations (default: all of {', '.join(CONFIGS)})")
    st.add_argument("--seed", type=int, default=None, help="noise seed, >= 0 (default: sim.seed in params)")
    st.add_argument("--seeds", default=None, metavar="A-B",
                    help="run over several seeds (e.g. 1-8, or 1,3,5) and report how many meet each target")
    st.add_argument("--wind", choices=("none", "constant", "gust", "turbulence"), default=None,
                    help="wind model (default: sim.wind.kind in params)")
    st.add_argument("--noise-scale", type=float, default=1.0, help="factor on every sensor noise sigma")
    st.add_argument("--mass-scale", type=float, default=1.0,
                    help="true mass / the mass the controller believes (model mismatch)")
    st.add_argument("--duration", type=float, default=None, help="flight duration [s] (default: the mission's)")
    st.add_argument("--link", choices=("typed", "mavlink"), default="typed",
                    help="typed: the core gets the sensor models' samples directly (default); mavlink: the inputs of "
                         "a lockstep companion flight (in-process SITL telemetry, pre-flight, PX4 actuator "
                         "setpoints; docs/architecture.md)")
    st.add_argument("--out", type=Path, default=None, help="directory for the PNG figures (Figures 2-12)")
    st.add_argument("--json", type=Path, default=None, help="write the metrics as JSON here")
    st.add_argument("-q", "--quiet", action="store_true", help="no progress lines or bars")
    _add_params_options(st)
    pl = sub.add_parser("plot", help=COMMANDS["plot"], description=COMMANDS["plot"], epilog=EXIT_CODES)
    pl.add_argument("flight", type=Path, help="a flight table (CSV) written by flightctl")
    pl.add_argument("--out", type=Path, default=None, help="output directory (default: next to the table)")
    rp = sub.add_parser("replay", help=COMMANDS["replay"], description=COMMANDS["replay"],
                        epilog=f"{EXIT_CODES}. {PARAMS_HELP}")
    rp.add_argument("file", type=Path, help="the log (format detected from its content)")
    rp.add_argument("--estimator", type=_estimator_arg("kf", "sensor_ekf"), default=None, metavar="{kf,sensor_ekf}",
                    help="kf: the paper's Kalman filters on the autopilot's attitude and position; sensor_ekf "
                         "(formerly raw): an EKF on raw gyro/accelerometer/magnetometer plus barometer (default: the "
                         "recording's, else kf)")
    rp.add_argument("--output", choices=("rates", "attitude", "actuator"), default=None,
                    help="setpoint mapping (default: the recording's, else rates)")
    rp.add_argument("--rate", type=float, default=None,
                    help="control rate [Hz]: the tick and the controller's time step (sim.control_rate_hz; default: "
                         "the recording's, else the params')")
    rp.add_argument("--profile", default=None, help="mission profile (default: the recording's, else mission.default)")
    rp.add_argument("--start", type=float, default=None, metavar="S", help="ULog/DataFlash: start at log time S [s]")
    rp.add_argument("--end", type=float, default=None, metavar="S", help="ULog/DataFlash: stop at log time S [s]")
    rp.add_argument("--out", type=Path, default=None,
                    help="directory for the per-tick table replay.csv (default: <file stem>-replay/ here)")
    rp.add_argument("--json", type=Path, default=None, help="write the replay summary as JSON here")
    rp.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write the figures here")
    rp.add_argument("--compare", action="store_true",
                    help="print (and with --plot, draw) the estimate against the autopilot's own estimate in the log")
    rp.add_argument("-q", "--quiet", action="store_true", help="do not print the companion's messages or progress")
    _add_params_options(rp)
    pa = sub.add_parser("params", help=COMMANDS["params"], description=COMMANDS["params"],
                        epilog=f"{EXIT_CODES}. {PARAMS_HELP}")
    pa.add_argument("prefix", nargs="?", default="",
                    help="only the keys that start with this, e.g. vehicle or controller.axes.roll (default: all)")
    _add_params_options(pa)
    from sitl.cli import configure_parser as _sitl_options  # the SITL owns its options (sitl/cli.py)

    _sitl_options(sub.add_parser("sitl", help=COMMANDS["sitl"], epilog=EXIT_CODES))
    from flightctl.identify.cli import configure_parser as _identify_options  # (flightctl/identify/cli.py)

    from flightctl.campaign.cli import configure_parser as _campaign_options  # (flightctl/campaign/cli.py)

    _campaign_options(sub.add_parser("campaign", help=COMMANDS["campaign"], description=COMMANDS["campaign"],
                                     epilog=f"{EXIT_CODES}. {PARAMS_HELP}"))
    from flightctl.campaign.cli import configure_tune_parser as _tune_options

    _tune_options(sub.add_parser("tune", help=COMMANDS["tune"], description=COMMANDS["tune"],
                                 epilog=f"{EXIT_CODES}. {PARAMS_HELP}"))
    _identify_options(sub.add_parser("identify", help=COMMANDS["identify"], description=COMMANDS["identify"],
                                     epilog=EXIT_CODES))
    return parser


def build_fly_parser() -> argparse.ArgumentParser:
    """Parser of ``flightctl [--connect URL] ...``: fly the mission (the main job)."""
    from flightctl.companion import OUTPUTS

    commands = "\n".join(f"  flightctl {name:8s} {text}" for name, text in COMMANDS.items())
    p = argparse.ArgumentParser(
        prog="flightctl", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Fly the mission with the sliding-mode controller over MAVLink. Without --connect, against "
                    "the bundled SITL (lockstep).",
        epilog=f"other commands (see flightctl COMMAND --help):\n{commands}\n\n{EXIT_CODES}.\n{PARAMS_HELP}")
    p.add_argument("--version", action="version", version=f"flightctl {__version__}")
    p.add_argument("--connect", metavar="URL", default=None,
                   help="autopilot link: udpin:0.0.0.0:14540, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyACM0,921600, "
                        "udpin://... (default: start the bundled SITL)")
    p.add_argument("--output", choices=OUTPUTS, default="rates",
                   help="setpoints: body rates + thrust (default), attitude + thrust, or actuator controls (U1-U4)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="personality of the bundled SITL (ignored with --connect)")
    p.add_argument("--realtime", action="store_true", help="bundled SITL at real-time pacing instead of lockstep")
    p.add_argument("--in-process", action="store_true",
                   help="bundled SITL in this process, lockstep, without sockets (the same bytes as over UDP)")
    p.add_argument("--rate", type=float, default=None,
                   help="control rate [Hz]: the companion's tick and the controller's time step, one value "
                        "(sets sim.control_rate_hz, default 200); it must divide sim.physics_rate_hz (1000) a "
                        "whole number of times")
    p.add_argument("--rate-tau", type=float, default=None,
                   help="autopilot rate-loop time constant [s] for the rate mapping (default: sitl params)")
    p.add_argument("--profile", default=None, help="mission profile (default: mission.default in params)")
    p.add_argument("--dry-run", action="store_true", help="listen, estimate, compute and print; send nothing")
    p.add_argument("--dry-run-duration", type=float, default=None, help="stop a dry run after this many seconds")
    p.add_argument("--record", type=Path, default=None,
                   help="directory for flight.tlog and flight.csv (default: a new flights/<UTC date-time> under "
                        "$FLIGHTCTL_FLIGHTS_DIR, else the working directory)")
    p.add_argument("--no-record", action="store_true", help="record nothing (no .tlog, no flight table)")
    p.add_argument("--clock", choices=("timesync", "telemetry"), default="timesync",
                   help="live link: the autopilot's clock from TIMESYNC round trips (default; the telemetry clock "
                        "until the first reply) or from the telemetry timestamps alone, which run behind by the "
                        "downlink's delay (docs/real-drone.md §6)")
    p.add_argument("--json", type=Path, default=None, help="write the flight summary as JSON here")
    p.add_argument("--seed", type=int, default=None, help="bundled SITL noise seed")
    p.add_argument("--geofence-alt", type=float, default=None, metavar="M",
                   help="maximum altitude above home [m] before the failsafe lands (default 10)")
    p.add_argument("--geofence-radius", type=float, default=None, metavar="M",
                   help="maximum horizontal distance from home [m] before the failsafe lands (default 20)")
    p.add_argument("--forward", action="append", default=[], metavar="URL",
                   help="also forward MAVLink to a ground station while flying (repeatable; like MAVProxy's --out): "
                        "udpout:HOST:PORT (QGroundControl: udpout:127.0.0.1:14550) or udpin:HOST:PORT; what it sends "
                        "back is filtered (docs/real-drone.md)")
    p.add_argument("--estimator", type=_estimator_arg("kf", "sensor_ekf"), default="kf", metavar="{kf,sensor_ekf}",
                   help="kf: the paper's Kalman filters on the autopilot's attitude and position (default); "
                        "sensor_ekf (formerly raw): an EKF on raw gyro/accelerometer/magnetometer (HIGHRES_IMU) plus "
                        "barometer")
    p.add_argument("--target-system", type=int, default=0, metavar="ID",
                   help="MAVLink system id of the autopilot to fly (default: the first autopilot heard; two heard "
                        "before arming stops the flight)")
    p.add_argument("--target-component", type=int, default=0, metavar="ID",
                   help="its component id (default: any with --target-system, else 1)")
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing: a file holding the 32-byte key as 64 hex digits (the bundled SITL "
                        "then signs with it too)")
    p.add_argument("--signing-link-id", type=int, default=0, metavar="N", help="our signing link id, 0-255")
    v = p.add_mutually_exclusive_group()
    v.add_argument("-v", "--verbose", action="store_true",
                   help="also print the params' sources and overrides, and the link and loop figures at the end")
    v.add_argument("-q", "--quiet", action="store_true",
                   help="print only the result (the summary lines) and errors")
    _add_params_options(p)
    return p


def _read_signing_key(path: Path) -> bytes:
    """The 32-byte key of a key file (64 hex digits); ValueError with the reason."""
    try:
        key = bytes.fromhex(path.read_text(encoding="ascii").strip())
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the signing key: {exc}") from None
    except ValueError:
        key = b""
    if len(key) != 32:
        raise ValueError(f"{path}: expected 64 hex digits (a 32-byte key)")
    return key


# ------------------------------------------------------------------------------------------- study
def _cmd_study(args) -> int:
    from flightctl.metrics import format_table
    from flightctl.io.progress import Progress, compile_notice
    from flightctl.simulate import Scenario
    from flightctl.study import (best_kf, chattering_ratio, check_configs, format_floor_table, iter_study,
                                 parse_seeds, seeds_report, write_json)

    try:
        configs = check_configs(c.strip() for c in args.configs.split(",") if c.strip())
        seeds = parse_seeds(args.seeds) if args.seeds else [args.seed]
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed {args.seed}: expected an integer >= 0")
    if args.seeds and args.seed is not None:
        raise UsageError("--seed and --seeds exclude each other")
    if not args.noise_scale >= 0 or not args.mass_scale > 0:
        raise UsageError("--noise-scale must be >= 0 and --mass-scale > 0")
    if args.duration is not None and not args.duration > 0:
        raise UsageError("--duration must be > 0")
    if args.link == "mavlink" and args.mass_scale != 1.0:
        raise UsageError("--link mavlink flies the SITL's vehicle, which has no --mass-scale")
    check_output_dir(args.out, "--out")
    check_output_file(args.json, "--json")
    if args.seeds and args.out is not None:
        raise UsageError("--out draws one study's figures: give --seed, not --seeds")
    cfg = _load(args)

    def scenario(seed):
        return Scenario(seed=seed, wind=args.wind, noise_scale=args.noise_scale,
                        mass_scale=args.mass_scale, duration_s=args.duration, link=args.link)

    say = (lambda line: None) if args.quiet else (lambda line: print(line, flush=True))
    per_seed: dict = {}
    records: dict = {}
    runs = [(seed, name) for seed in seeds for name in configs]
    try:
        with compile_notice(say), Progress(len(runs), "study", "runs", quiet=args.quiet) as bar:
            for seed in seeds:
                metrics = per_seed.setdefault(seed, {})
                for name, m, rec in iter_study(cfg, configs, scenario(seed)):
                    metrics[name] = m
                    records[name] = rec
                    bar.update(1, f"{name}" + (f" seed {seed}" if args.seeds else ""))
    except KeyboardInterrupt:
        done = {s: m for s, m in per_seed.items() if len(m) == len(configs)}
        partial = {s: m for s, m in per_seed.items() if 0 < len(m) < len(configs)}
        print(f"\nflightctl study: interrupted after {sum(map(len, per_seed.values()))} of {len(runs)} runs",
              file=sys.stderr)
        for seed, metrics in list(done.items()) + list(partial.items()):
            if args.seeds:
                print(f"--- seed {seed}" + (" (partial)" if seed in partial else ""))
            print(format_table(metrics))
        kept = {s: m for s, m in per_seed.items() if m}
        if args.json and kept:
            path = _partial_path(args.json)
            write_json(path, {"partial": True, "configs_requested": configs,
                              "results": {str(k): v for k, v in kept.items()} if args.seeds else kept[seeds[0]]})
            print(f"the complete runs are in {path} (marked partial); {args.json} not written", file=sys.stderr)
        if args.out:
            print(f"no figures written to {args.out}", file=sys.stderr)
        return 130
    if args.seeds:
        for seed, metrics in per_seed.items():
            print(f"--- seed {seed}")
            print(format_table(metrics))
        print()
        print(seeds_report(per_seed))
        if args.json:
            write_json(args.json, {str(k): v for k, v in per_seed.items()})
            print(f"metrics written to {args.json}")
        return 0
    metrics = per_seed[seeds[0]]
    print(format_table(metrics))
    print(format_floor_table(metrics))        # the altitude beside its estimation floor
    best = best_kf(metrics)
    if best:
        ratio = chattering_ratio(metrics, best)
        if ratio is not None:
            print(f"\nU1 chattering (TV rate) raw_sign / {best}: {ratio:.0f}x")
    if args.json:
        write_json(args.json, metrics)
        print(f"metrics written to {args.json}")
    if args.out:
        return _study_figures(records, args.out, args.quiet)
    return 0


def _study_figures(records, out: Path, quiet: bool) -> int:
    """Write the study's figures with progress; on Ctrl-C keep the complete ones, remove the one being
    written, and say so (exit 130)."""
    from flightctl.plots import STUDY_FIGURES, plot_study
    from flightctl.io.progress import Progress

    done: list[Path] = []
    bar = Progress(len(STUDY_FIGURES), "figures", "figures", quiet=quiet)

    def on_figure(path: Path) -> None:
        done.append(path)
        bar.update(1, path.name)

    try:
        files = plot_study(records, out, on_figure=on_figure)
    except KeyboardInterrupt:
        bar.close()
        nxt = [out / n for n in STUDY_FIGURES if out / n not in done]
        if nxt and nxt[0].exists():
            nxt[0].unlink()           # the figure that was being written may be truncated
        print(f"\nflightctl study: interrupted: {len(done)} of {len(STUDY_FIGURES)} figures written to {out} "
              f"(complete); the rest not written", file=sys.stderr)
        return 130
    bar.close()
    print(f"{len(files)} figures written to {out}")
    return 0


# ------------------------------------------------------------------------------------------- plot, params
def _cmd_plot(args) -> int:
    from flightctl.plots import plot_flight_table

    check_output_dir(args.out, "--out")
    try:
        paths = plot_flight_table(args.flight, args.out or args.flight.parent)
    except (OSError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    for path in paths:
        print(path)
    return 0


def _fmt_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, tuple):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _cmd_params(args) -> int:
    from flightctl.config import describe_params

    cfg = _load(args)
    rows = describe_params(cfg, args.prefix)
    if not rows:
        raise UsageError(f"no parameter key starts with {args.prefix!r} (sections: vehicle, controller, estimator, "
                         "sensors, sim, mission, sitl)")
    source = None
    wk = max(len(r.key) for r in rows)
    wv = min(32, max(len(_fmt_value(r.value)) for r in rows))
    for r in rows:
        if r.source != source:
            source = r.source
            print(f"# {source}")
        unit = "" if r.unit in (None, "-") else r.unit
        print(f"{r.key:{wk}s}  {_fmt_value(r.value):>{wv}s}  {unit:14s}  {r.range:24s}  {r.doc}".rstrip())
    if args.overrides:
        print("# with the overrides " + ", ".join(args.overrides))
    return 0


# ------------------------------------------------------------------------------------------- replay
#: a replay shows progress only when it lasts longer than this [s]; plain lines at most this often [s]
REPLAY_PROGRESS_DELAY_S = 2.0
REPLAY_PROGRESS_INTERVAL_S = 10.0


def _cmd_replay(args) -> int:
    from flightctl.api import UsageError as ApiUsageError, check_profile, check_rate
    from flightctl.io.progress import Poller, Progress, compile_notice
    from flightctl.replay.compare import format_compare
    from flightctl.replay.run import ReplayError, ReplayOptions, compare_result, replay_file, result_dict
    from flightctl.study import write_json

    files = _files(args)
    out = args.out if args.out is not None else Path(f"{args.file.stem}-replay")
    check_output_dir(out, "--out")
    check_output_file(args.json, "--json")
    check_output_dir(args.plot, "--plot")
    if not args.file.is_file():
        raise UsageError(f"{args.file}: no such file" if not args.file.exists() else f"{args.file}: not a file")
    base = load_config(args.params, files=files, overrides=args.overrides)      # the user's params, checked now
    try:
        if args.rate is not None:
            check_rate(args.rate, base.sim.physics_rate_hz)
    except ApiUsageError as exc:
        raise UsageError(f"--rate {args.rate:g}: {exc}") from None
    try:
        check_profile(base, args.profile)
    except ApiUsageError as exc:
        raise UsageError(f"--profile: {exc}") from None
    rate = [] if args.rate is None else [f"sim.control_rate_hz={float(args.rate)!r}"]

    def cfg_loader(recorded_overrides):
        cfg = load_config(args.params, files=files, overrides=list(recorded_overrides) + list(args.overrides) + rate)
        try:
            check_profile(cfg, args.profile)
        except ApiUsageError as exc:
            raise ReplayError(f"--profile: {exc}") from None
        return cfg

    say = (lambda line: None) if args.quiet else (lambda line: print(line, flush=True))
    bar = poller = where = None

    def watch(position):            # called by the replay once it knows how many items the log holds
        nonlocal bar, poller, where
        where = position
        bar = Progress(position()[1], "replay", "items", delay_s=REPLAY_PROGRESS_DELAY_S,
                       min_interval_s=REPLAY_PROGRESS_INTERVAL_S, quiet=args.quiet)
        poller = Poller(lambda: bar.set(position()[0]), 0.5)

    opts = ReplayOptions(estimator=args.estimator, output=args.output, rate_hz=args.rate, profile=args.profile,
                         out_dir=out, t_start_s=args.start, t_end_s=args.end, watch=watch)
    log = (lambda line: None) if args.quiet else (lambda line: print(f"  | {line}"))
    try:
        with compile_notice(say):
            res = replay_file(args.file, cfg_loader, opts, log=log)
    except ReplayError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        table = out / "replay.csv"
        if table.exists():
            part = _partial_path(table)
            table.replace(part)
            rows = max(0, sum(1 for _ in part.open()) - 1)
            print(f"\nflightctl replay: interrupted: the per-tick table so far ({rows} ticks) is in {part} "
                  f"(partial: the replay did not finish); no summary, figures or JSON written", file=sys.stderr)
        else:
            print("\nflightctl replay: interrupted before any tick: nothing written", file=sys.stderr)
        return 130
    else:
        if poller is not None:
            poller.stop()
            bar.set(where()[0])          # the last line: how far the replay went
    finally:
        if poller is not None:
            poller.stop()
            bar.close()
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    s = res.summary
    print(f"{args.file}: {res.fmt}, replayed as {res.mode} ({res.messages} items; estimator {res.info['estimator']}, "
          f"output {res.info['output']})")
    print(f"ticks {len(res.ticks['t_us'])}; setpoints {s.setpoints_sent}; failsafe: {s.failsafe}; {s.message}")
    sp = res.setpoints
    if sp.get("compared") == "bytes":
        print(f"setpoints vs the recording: {sp['matched']}/{sp['recorded']} identical, {sp['close']} equal within "
              f"float tolerance, {sp['mismatched']} different, "
              f"{sp['missed']} missing, {sp['extra']} extra" + (f"; first: {sp['first_difference']}"
                                                                 if sp["first_difference"] else ""))
        if sp.get("after_end"):
            print(f"warning: the recording ends before the flight does (cut short?): {sp['after_end']} packet(s) "
                  "the replay sent after its last record were not compared", file=sys.stderr)
    cmp = compare_result(res)        # always: a diverging or unconverged estimate is reported (docs/replay.md)
    if args.compare:
        print(format_compare(cmp))
    else:
        for f in cmp.get("faults", []):
            if f.get("ours"):
                print(f"FAULT: {f['text']}")
    if res.table is not None and res.table.exists():
        print(f"table: {res.table}")
    if args.plot is not None and res.info.get("dry_run") and len(res.ticks["t_us"]) > 1:
        from flightctl.replay.figures import plot_dry_run      # no mission flown: no mission in the figures

        for p in plot_dry_run(res.ticks, res.reference, args.plot, faults=cmp.get("faults", [])):
            print(p)
    elif args.plot is not None and res.table is not None and res.table.exists() and len(res.ticks["t_us"]) > 1:
        from flightctl.io.flightlog import read_flight_table
        from flightctl.plots import plot_flight

        try:
            for p in plot_flight(read_flight_table(res.table), args.plot, prefix="replay"):
                print(p)
        except ValueError as exc:
            print(f"warning: no flight figures: {exc}", file=sys.stderr)
    if args.compare and cmp.get("samples"):       # the plot of both estimates: --plot DIR, else --out
        from flightctl.replay.figures import plot_compare     # log time, roll unwrapped

        print(plot_compare(cmp["series"], args.plot if args.plot is not None else out, faults=cmp["faults"]))
    if args.json:
        write_json(args.json, result_dict(res, cmp))
    if cmp.get("estimator_faults"):
        if res.info.get("damaged"):
            print("warning: the estimate failed on this log (FAULT above), which is damaged (warnings above)",
                  file=sys.stderr)
        else:
            print("the estimate failed on this log (FAULT above)", file=sys.stderr)
            return 1
    if sp.get("compared") == "bytes" and (sp.get("mismatched") or sp.get("missed") or sp.get("extra")):
        if res.warnings:
            print("warning: the replay departs from the recorded setpoints (expected after the warnings above)",
                  file=sys.stderr)
        else:
            print("the replay does not reproduce the recorded setpoints", file=sys.stderr)
            return 1
    return 0


# ------------------------------------------------------------------------------------------- fly
def _cmd_fly(argv) -> int:
    """``flightctl [options]``: check everything asked, then fly through :mod:`flightctl.api`."""
    from flightctl import api
    from flightctl.companion import summary_dict
    from flightctl.io.link import LinkError
    from flightctl.io.progress import compile_notice
    from flightctl.study import write_json

    args = build_fly_parser().parse_args(argv)
    say = (lambda line: None) if args.quiet else print
    if args.dry_run and args.connect is None and not args.realtime:
        raise UsageError("--dry-run sends nothing, and a lockstep SITL only advances on setpoints: "
                         "use --realtime (or --connect)")
    if args.in_process and (args.connect is not None or args.realtime):
        raise UsageError("--in-process runs the bundled SITL in lockstep: it excludes --connect and --realtime")
    if args.no_record and args.record is not None:
        raise UsageError("--record and --no-record exclude each other")
    check_output_file(args.json, "--json")
    check_output_dir(args.record, "--record")
    try:
        params = api.load_params(args.params, _files(args), args.overrides, rate_hz=args.rate)
    except api.UsageError as exc:
        raise UsageError(f"--rate {args.rate:g}: {exc}") from None
    try:
        api.check_profile(params.cfg, args.profile)
    except api.UsageError as exc:
        raise UsageError(f"--profile: {exc}") from None
    from flightctl.safety.failsafe import FailsafeConfig

    signing_key = None
    try:
        FailsafeConfig(**{k: v for k, v in (("geofence_max_alt_m", args.geofence_alt),
                                             ("geofence_max_radius_m", args.geofence_radius)) if v is not None})
        if args.signing_key is not None:
            signing_key = _read_signing_key(args.signing_key)
        if not 0 <= args.signing_link_id <= 255:
            raise ValueError(f"--signing-link-id must be 0-255, got {args.signing_link_id}")
        for name in ("target_system", "target_component"):
            if not 0 <= getattr(args, name) <= 255:
                raise ValueError(f"--{name.replace('_', '-')} must be 1-255, got {getattr(args, name)}")
        if signing_key is not None and args.in_process:
            raise ValueError("--signing-key signs a link: use the bundled SITL over UDP (no --in-process) or --connect")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    record_dir = None if args.no_record else (args.record or new_flight_dir())
    if record_dir is not None:
        say(f"recording to {record_dir}")
    sitl = None if args.connect is not None else ("in-process" if args.in_process else
                                                  "realtime" if args.realtime else "lockstep")
    with compile_notice(say):
        try:
            vehicle = api.connect(params, args.connect, sitl=sitl, autopilot=args.autopilot, seed=args.seed,
                                  signing_key=signing_key, forward=args.forward)
        except (LinkError, OSError, RuntimeError) as exc:      # (ForwardError is a RuntimeError)
            print(f"flightctl: {exc}", file=sys.stderr)
            return 2
        with vehicle:
            say(vehicle.description)
            if args.connect is not None and vehicle.cfg.vehicle.identification is None:
                # (flightctl identify writes the block; flightctl.identify.runner)
                print(f"flightctl: vehicle model not identified ({vehicle.cfg.sources['vehicle'].name}: "
                      f"{vehicle.cfg.vehicle.mass_kg:g} kg, the autopilot's hover-thrust parameter): run flightctl "
                      "identify --connect URL and fly with --params-file vehicle=FILE")
            if args.verbose:
                for section, path in vehicle.cfg.sources.items():
                    print(f"params {section}: {path}")
                if vehicle.params.overrides:
                    print("overrides: " + " ".join(vehicle.params.overrides))
            flight = vehicle.flight(args.profile, output=args.output, estimator=args.estimator,
                                    rate_tau_s=args.rate_tau, dry_run=args.dry_run,
                                    dry_run_duration_s=args.dry_run_duration, record_dir=record_dir, clock=args.clock,
                                    geofence_alt_m=args.geofence_alt, geofence_radius_m=args.geofence_radius, log=say,
                                    status_line=sys.stderr.isatty() and not args.quiet,
                                    target_system=args.target_system, target_component=args.target_component,
                                    signing_link_id=args.signing_link_id)
            if vehicle.forwarder is not None:
                say(f"forwarding to {', '.join(vehicle.forwarder.stats()['outputs'])}")
            summary = flight.run()
    d = summary_dict(summary)
    print(summary.message if summary.completed else f"NOT completed: {summary.message}")
    if d.get("settle_5pct_s") and not args.dry_run:
        f = lambda v: "n.s." if v is None else f"{v:.2f}"  # noqa: E731
        print("settle 5% N/E/alt [s]: " + "/".join(f(d["settle_5pct_s"][a]) for a in ("north", "east", "alt"))
              + f"; failsafe: {summary.failsafe}; loop {summary.loop_rate_hz:.0f} Hz; "
              f"setpoints sent {summary.setpoints_sent}; link dropped {summary.link.get('rx_dropped', 0)}")
    if args.verbose:
        print(f"loop {summary.loop_rate_hz:.1f} Hz (control rate {vehicle.cfg.sim.control_rate_hz:g} Hz), tick jitter "
              f"[ms] {summary.tick_jitter_ms}; link {summary.link}; clamps {summary.clamps_fired}; "
              f"estimator rejected {summary.estimator_rejected}")
    if args.json:
        write_json(args.json, d)
    return api.exit_code(summary, interrupted=flight.companion.stop_requests > 0)


FLIGHTS_DIR_ENV = "FLIGHTCTL_FLIGHTS_DIR"


def flight_dir_name(now_utc) -> str:
    """Directory name of a flight's records started at ``now_utc`` (a UTC datetime): YYYYmmdd-HHMMSS."""
    return now_utc.strftime("%Y%m%d-%H%M%S")


def new_flight_dir() -> Path:
    """A new directory path for this flight's records: flights/<UTC date-time> under $FLIGHTCTL_FLIGHTS_DIR
    (default: the working directory), with -2, -3, ... appended if that name is taken. Not created here."""
    from flightctl.io.clock import utc_now

    base = Path(os.environ.get(FLIGHTS_DIR_ENV) or ".") / "flights"
    name = flight_dir_name(utc_now())
    path, k = base / name, 2
    while path.exists():
        path, k = base / f"{name}-{k}", k + 1
    return path


def _unknown_command(word: str) -> int:
    """``flightctl WORD`` where WORD is no command: say so, as argparse does, with the nearest command."""
    close = difflib.get_close_matches(word, list(COMMANDS), n=1)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    print("usage: flightctl [options] | flightctl {" + ",".join(COMMANDS) + "} ...\n"
          f"flightctl: error: argument COMMAND: invalid choice: {word!r} (choose from "
          f"{', '.join(map(repr, COMMANDS))}){hint}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    """Entry point of the ``flightctl`` console script; returns the exit code (module docstring)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if not argv or argv[0] not in COMMANDS:
            if argv and not argv[0].startswith("-"):
                return _unknown_command(argv[0])
            return _cmd_fly(argv)
        args = build_parser().parse_args(argv)
        if args.command == "study":
            return _cmd_study(args)
        if args.command == "plot":
            return _cmd_plot(args)
        if args.command == "replay":
            return _cmd_replay(args)
        if args.command == "params":
            return _cmd_params(args)
        if args.command == "campaign":
            from flightctl.campaign.cli import run as _campaign_run

            return _campaign_run(args)
        if args.command == "tune":
            from flightctl.campaign.cli import run_tune as _tune_run

            return _tune_run(args)
        if args.command == "identify":
            from flightctl.identify.cli import run as _identify_run

            return _identify_run(args)
        if args.command == "sitl":
            from sitl.cli import run as _sitl_run

            return _sitl_run(args)
    except ConfigError as exc:
        print(f"flightctl: parameter error: {exc}", file=sys.stderr)
        return 2
    except UsageError as exc:
        cmd = f" {argv[0]}" if argv and argv[0] in COMMANDS else ""
        print(f"flightctl{cmd}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nflightctl: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
