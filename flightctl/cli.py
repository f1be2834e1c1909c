"""Command-line entry point: ``flightctl <command>``.

Commands: ``flightctl`` alone flies the mission (against the bundled SITL, or ``--connect URL``);
``study`` (the paper's SMC vs SMC-KF study, in-process); ``replay`` (a recorded flight through the
same core); ``plot`` (figures of a flight table); ``sitl`` (the bundled simulator). Global params options, on every
command: ``--params DIR`` (a params directory), ``--params-file SECTION=PATH`` (replace one file),
``--set KEY=VALUE`` (override one key, e.g. ``--set controller.axes.roll.k=12``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightctl.config import ConfigError, add_params_arguments, load_config, parse_file_override


def _add_params_options(p: argparse.ArgumentParser) -> None:
    add_params_arguments(p)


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
    st.add_argument("--link", choices=("typed", "mavlink"), default="typed",
                    help="typed: the core gets the sensor models' samples directly (default); mavlink: the inputs of "
                         "a lockstep companion flight (in-process SITL telemetry, pre-flight, PX4 actuator "
                         "setpoints; docs/architecture.md)")
    st.add_argument("--out", type=Path, default=None, help="directory for the PNG figures (Figures 2-12)")
    st.add_argument("--json", type=Path, default=None, help="write the metrics as JSON here")
    _add_params_options(st)
    pl = sub.add_parser("plot", help="figures of a recorded flight table (position, U1-U4, attitude, body-rate setpoints vs "
                                      "estimated rates, thrust; mission phase and failsafe bands)")
    pl.add_argument("flight", type=Path, help="a flight table (CSV) written by flightctl")
    pl.add_argument("--out", type=Path, default=None, help="output directory (default: next to the table)")
    rp = sub.add_parser("replay", help="replay a recorded flight (.tlog, PX4 .ulg, ArduPilot .bin) through the "
                                       "estimator and controller, with time from the log")
    rp.add_argument("file", type=Path, help="the log (format detected from its content)")
    rp.add_argument("--estimator", choices=("kf", "raw"), default=None,
                    help="kf: the paper's Kalman filters on the autopilot's attitude and position; raw: an EKF on "
                         "raw gyro/accelerometer/magnetometer plus barometer (default: the recording's, else kf)")
    rp.add_argument("--output", choices=("rates", "attitude", "actuator"), default=None,
                    help="setpoint mapping (default: the recording's, else rates)")
    rp.add_argument("--rate", type=float, default=None, help="control rate [Hz] (default: the recording's, else 200)")
    rp.add_argument("--profile", default=None, help="mission profile (default: the recording's, else mission.default)")
    rp.add_argument("--start", type=float, default=None, metavar="S", help="ULog/DataFlash: start at log time S [s]")
    rp.add_argument("--end", type=float, default=None, metavar="S", help="ULog/DataFlash: stop at log time S [s]")
    rp.add_argument("--out", type=Path, default=None,
                    help="directory for the per-tick table replay.csv (default: <file stem>-replay/ here)")
    rp.add_argument("--json", type=Path, default=None, help="write the replay summary as JSON here")
    rp.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write the figures here")
    rp.add_argument("--compare", action="store_true",
                    help="print (and with --plot, draw) the estimate against the autopilot's own estimate in the log")
    rp.add_argument("--quiet", action="store_true", help="do not print the companion's messages")
    _add_params_options(rp)
    from sitl.cli import configure_parser as _sitl_options  # the SITL owns its options (sitl/cli.py)

    _sitl_options(sub.add_parser("sitl", help="the bundled SITL: the simulated quadcopter over MAVLink "
                                              "(same as python -m sitl)"))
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
    if args.link == "mavlink" and args.mass_scale != 1.0:
        raise SystemExit("flightctl study: --link mavlink flies the SITL's vehicle, which has no --mass-scale")

    def scenario(seed):
        return Scenario(seed=seed, wind=args.wind, noise_scale=args.noise_scale,
                        mass_scale=args.mass_scale, duration_s=args.duration, link=args.link)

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
    from flightctl.plots import plot_flight_table

    try:
        paths = plot_flight_table(args.flight, args.out or args.flight.parent)
    except (OSError, ValueError) as exc:
        print(f"flightctl plot: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0


def _cmd_replay(args) -> int:
    from flightctl.replay.compare import format_compare
    from flightctl.replay.run import ReplayError, ReplayOptions, compare_result, replay_file, result_dict
    from flightctl.study import write_json

    files = dict(parse_file_override(s) for s in args.params_file)

    def cfg_loader(recorded_overrides):
        return load_config(args.params, files=files, overrides=list(recorded_overrides) + list(args.overrides))

    out = args.out if args.out is not None else Path(f"{args.file.stem}-replay")
    opts = ReplayOptions(estimator=args.estimator, output=args.output, rate_hz=args.rate, profile=args.profile,
                         out_dir=out, t_start_s=args.start, t_end_s=args.end)
    log = (lambda line: None) if args.quiet else (lambda line: print(f"  | {line}"))
    try:
        res = replay_file(args.file, cfg_loader, opts, log=log)
    except ReplayError as exc:
        print(f"flightctl replay: {exc}", file=sys.stderr)
        return 2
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
    cmp = compare_result(res) if (args.compare or args.json) else None
    if args.compare:
        print(format_compare(cmp))
    if res.table is not None and res.table.exists():
        print(f"table: {res.table}")
    if args.plot is not None and res.table is not None and res.table.exists() and len(res.ticks["t_us"]) > 1:
        from flightctl.io.flightlog import read_flight_table
        from flightctl.plots import plot_flight

        try:
            for p in plot_flight(read_flight_table(res.table), args.plot, prefix="replay"):
                print(p)
        except ValueError as exc:
            print(f"warning: no flight figures: {exc}", file=sys.stderr)
    if args.compare and cmp.get("samples"):       # the plot of both estimates: --plot DIR, else --out
        from flightctl.plots import plot_compare

        print(plot_compare(cmp["series"], args.plot if args.plot is not None else out, faults=cmp["faults"]))
    if args.json:
        write_json(args.json, result_dict(res, cmp))
    if sp.get("compared") == "bytes" and (sp.get("mismatched") or sp.get("missed") or sp.get("extra")):
        if res.warnings:
            print("warning: the replay departs from the recorded setpoints (expected after the warnings above)",
                  file=sys.stderr)
        else:
            print("the replay does not reproduce the recorded setpoints", file=sys.stderr)
            return 1
    return 0


def build_fly_parser() -> argparse.ArgumentParser:
    """Parser of ``flightctl [--connect URL] ...``: fly the mission (the main job)."""
    from flightctl.companion import OUTPUTS

    p = argparse.ArgumentParser(
        prog="flightctl",
        description="Fly the mission with the sliding-mode controller over MAVLink. Without --connect, against "
                    "the bundled SITL (lockstep). Other commands: flightctl study | plot | sitl (see --help of each).")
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
    p.add_argument("--rate", type=float, default=200.0, help="control loop rate [Hz] (default 200)")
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
    p.add_argument("--estimator", choices=("kf", "raw"), default="kf",
                   help="kf: the paper's Kalman filters on the autopilot's attitude and position (default); raw: "
                        "an EKF on raw gyro/accelerometer/magnetometer (HIGHRES_IMU) plus barometer")
    p.add_argument("--target-system", type=int, default=0, metavar="ID",
                   help="MAVLink system id of the autopilot to fly (default: the first autopilot heard; two heard "
                        "before arming stops the flight)")
    p.add_argument("--target-component", type=int, default=0, metavar="ID",
                   help="its component id (default: any with --target-system, else 1)")
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing: a file holding the 32-byte key as 64 hex digits (the bundled SITL "
                        "then signs with it too)")
    p.add_argument("--signing-link-id", type=int, default=0, metavar="N", help="our signing link id, 0-255")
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


def _cmd_fly(argv) -> int:
    import signal
    import threading

    from flightctl.companion import Companion, CompanionOptions, summary_dict
    from flightctl.io.link import Link, LinkError
    from flightctl.study import write_json

    args = build_fly_parser().parse_args(argv)
    if args.dry_run and args.connect is None and not args.realtime:
        print("flightctl: --dry-run sends nothing, and a lockstep SITL only advances on setpoints: "
              "use --realtime (or --connect)", file=sys.stderr)
        return 2
    from flightctl.companion import ATTITUDE_OUTPUT_GAINS

    overrides = list(args.overrides)
    if args.output == "attitude":
        explicit = {o.split("=", 1)[0] for o in overrides}
        overrides = [o for o in ATTITUDE_OUTPUT_GAINS if o.split("=", 1)[0] not in explicit] + overrides
    if args.connect is None:
        overrides.append(f"sitl.autopilot={args.autopilot}")
    files = dict(parse_file_override(s) for s in args.params_file)
    cfg = load_config(args.params, files=files, overrides=overrides)
    from flightctl.safety.failsafe import FailsafeConfig

    fence = {}
    if args.geofence_alt is not None:
        fence["geofence_max_alt_m"] = args.geofence_alt
    if args.geofence_radius is not None:
        fence["geofence_max_radius_m"] = args.geofence_radius
    try:
        failsafe = FailsafeConfig(**fence)
    except ValueError as exc:
        print(f"flightctl: {exc}", file=sys.stderr)
        return 2
    signing_key = None
    try:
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
        print(f"flightctl: {exc}", file=sys.stderr)
        return 2
    if args.no_record and args.record is not None:
        print("flightctl: --record and --no-record exclude each other", file=sys.stderr)
        return 2
    record_dir = None if args.no_record else (args.record or new_flight_dir())
    if record_dir is not None:
        print(f"recording to {record_dir}")
    if args.in_process and (args.connect is not None or args.realtime):
        print("flightctl: --in-process runs the bundled SITL in lockstep: it excludes --connect and --realtime",
              file=sys.stderr)
        return 2
    server = thread = link = forwarder = None
    tick_source = "wall"
    try:
        if args.forward:
            from flightctl.io.forward import Forwarder

            forwarder = Forwarder(args.forward)
        if args.in_process:
            from sitl.inprocess import start_in_process

            link = start_in_process(cfg, seed=args.seed)
            tick_source = "telemetry"
            print(f"bundled SITL ({args.autopilot}, lockstep) in this process")
        elif args.connect is None:
            from sitl.server import SitlServer, UdpLinkSpec

            # listen before the SITL sends its first telemetry, on a port the OS picks as it binds
            link = Link("udpin:127.0.0.1:0")
            url = link.spec.device
            server = SitlServer(cfg, lockstep=not args.realtime, speed=1.0 if args.realtime else 0.0,
                                udp_links=[UdpLinkSpec("offboard", "127.0.0.1", link.local_port, 0, "onboard")],
                                tcp_port=0, seed=args.seed, stats_interval_s=0.0, signing_key=signing_key)
            server.open()
            thread = threading.Thread(target=server.run, name="sitl", daemon=True)
            thread.start()
            tick_source = "wall" if args.realtime else "telemetry"
            print(f"bundled SITL ({args.autopilot}, {'real time' if args.realtime else 'lockstep'}) on {url}")
        else:
            link = Link(args.connect)
    except (LinkError, OSError, RuntimeError) as exc:      # (ForwardError is a RuntimeError)
        print(f"flightctl: {exc}", file=sys.stderr)
        if server is not None:
            server.request_stop()
        if link is not None:
            link.close()
        if forwarder is not None:
            forwarder.close()
        return 2
    tau = args.rate_tau
    if tau is None and cfg.vehicle.rate_time_constant_s > 0.0:
        # an identified vehicle: the rate mapping's lead is its rate loop's time constant plus dead time
        tau = cfg.vehicle.rate_time_constant_s + cfg.vehicle.rate_delay_s
    if tau is None:
        tau = cfg.sitl.inner_loops.rate_time_constant_s if hasattr(cfg, "sitl") else 0.05
    opts = CompanionOptions(failsafe=failsafe, output=args.output, rate_hz=args.rate, tau_rate_s=tau, tick_source=tick_source,
                            dry_run=args.dry_run, dry_run_duration_s=args.dry_run_duration, record_dir=record_dir,
                            clock=args.clock,
                            profile=args.profile, status_line=sys.stderr.isatty(), estimator=args.estimator,
                            param_overrides=tuple(overrides), target_system=args.target_system,
                            target_component=args.target_component, signing_key=signing_key,
                            signing_link_id=args.signing_link_id)
    comp = Companion(cfg, link, opts, forwarder=forwarder)
    if forwarder is not None:
        print(f"forwarding to {', '.join(forwarder.stats()['outputs'])}")

    def on_signal(signum, frame):
        comp.stop_requests += 1
        if comp.stop_requests >= 2:
            comp._command_land()          # a second Ctrl-C exits at once, but lands first
            raise KeyboardInterrupt

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = comp.run()
    except KeyboardInterrupt:
        summary = comp.summary
        summary.message = "operator stop twice: land commanded, exited at once"
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        link.close()
        if forwarder is not None:
            forwarder.close()
        if server is not None:
            server.request_stop()
            thread.join(timeout=5.0)
    d = summary_dict(summary)
    print(summary.message if summary.completed else f"NOT completed: {summary.message}")
    if d.get("settle_5pct_s") and not args.dry_run:
        f = lambda v: "n.s." if v is None else f"{v:.2f}"
        print("settle 5% N/E/alt [s]: " + "/".join(f(d["settle_5pct_s"][a]) for a in ("north", "east", "alt"))
              + f"; failsafe: {summary.failsafe}; loop {summary.loop_rate_hz:.0f} Hz; "
              f"setpoints sent {summary.setpoints_sent}; link dropped {summary.link.get('rx_dropped', 0)}")
    if args.json:
        write_json(args.json, d)
    return 0 if summary.completed else (2 if summary.input_error else (3 if summary.failsafe else 1))


FLIGHTS_DIR_ENV = "FLIGHTCTL_FLIGHTS_DIR"


def flight_dir_name(now_utc) -> str:
    """Directory name of a flight's records started at ``now_utc`` (a UTC datetime): YYYYmmdd-HHMMSS."""
    return now_utc.strftime("%Y%m%d-%H%M%S")


def new_flight_dir() -> Path:
    """A new directory path for this flight's records: flights/<UTC date-time> under $FLIGHTCTL_FLIGHTS_DIR
    (default: the working directory), with -2, -3, ... appended if that name is taken. Not created here."""
    import datetime
    import os

    base = Path(os.environ.get(FLIGHTS_DIR_ENV) or ".") / "flights"
    name = flight_dir_name(datetime.datetime.now(datetime.timezone.utc))
    path, k = base / name, 2
    while path.exists():
        path, k = base / f"{name}-{k}", k + 1
    return path


def main(argv=None) -> int:
    """Entry point of the ``flightctl`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in ("study", "plot", "sitl", "replay"):
        try:
            return _cmd_fly(argv)
        except ConfigError as exc:
            print(f"flightctl: parameter error: {exc}", file=sys.stderr)
            return 2
    args = build_parser().parse_args(argv)
    try:
        if args.command == "study":
            return _cmd_study(args)
        if args.command == "plot":
            return _cmd_plot(args)
        if args.command == "replay":
            return _cmd_replay(args)
        if args.command == "sitl":
            from sitl.cli import run as _sitl_run

            return _sitl_run(args)
    except ConfigError as exc:
        print(f"flightctl: parameter error: {exc}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
