"""``flightctl identify``: fly the identification flight and write a vehicle params file.

Exit codes: 0 identified and written; 1 the flight or a fit failed; 2 bad input; 3 a limit or the
failsafe ended the flight early (nothing written); 130 interrupted.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import yaml

DEFAULT_OUT = "vehicle-identified.yaml"


def configure_parser(p) -> None:
    """Add the options of ``flightctl identify`` to an argparse parser."""
    from flightctl.config import add_params_arguments

    p.add_argument("--connect", metavar="URL", default=None,
                   help="autopilot link (as for a flight); default: the bundled SITL in lockstep")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="personality of the bundled SITL (ignored with --connect)")
    p.add_argument("--out", type=Path, default=Path(DEFAULT_OUT),
                   help=f"vehicle params file to write (default {DEFAULT_OUT}); fly with --params-file vehicle=FILE")
    p.add_argument("--json", type=Path, default=None, help="write the measurements as JSON here")
    p.add_argument("--record", type=Path, default=None,
                   help="directory for flight.tlog and flight.csv (default: a new flights/<UTC date-time>)")
    p.add_argument("--rate", type=float, default=100.0, help="control loop rate [Hz] (default 100)")
    p.add_argument("--hover-alt", type=float, default=None, metavar="M", help="hover altitude [m] (default 1.5)")
    p.add_argument("--max-tilt", type=float, default=None, metavar="DEG",
                   help="tilt at which the flight aborts to land [deg] (default 10)")
    p.add_argument("--hover-prior", type=float, default=None,
                   help="thrust the hold starts from (default: the autopilot's hover-thrust parameter)")
    p.add_argument("--seed", type=int, default=None, help="bundled SITL noise seed")
    add_params_arguments(p)


def _check_out(path: Path) -> str | None:
    if path.exists() and path.is_dir():
        return f"--out {path} is a directory"
    parent = path.expanduser().absolute().parent
    if not parent.is_dir():
        return f"--out {path}: directory {parent} does not exist"
    import os

    if not os.access(parent, os.W_OK):
        return f"--out {path}: directory {parent} is not writable"
    return None


def run(args) -> int:
    """Run ``flightctl identify`` (parsed ``args``); returns the exit code."""
    from flightctl.cli import new_flight_dir
    from flightctl.companion import Companion, CompanionOptions
    from flightctl.config import ConfigError, load_config, parse_file_override, to_dict
    from flightctl.identify import plan as plan_mod
    from flightctl.identify.runner import IdentifySource, analyse, firmware_from_tlog, identified_block, save_records
    from flightctl import api
    from flightctl.io.link import LinkError

    bad = _check_out(args.out)
    if args.json is not None and bad is None:
        bad = _check_out(args.json)
    if bad:
        print(f"flightctl identify: {bad}", file=sys.stderr)
        return 2
    kw = {}
    if args.hover_alt is not None:
        kw["hover_alt_m"] = args.hover_alt
    if args.max_tilt is not None:
        kw["max_tilt_deg"] = args.max_tilt
    if args.hover_prior is not None and not (0.05 <= args.hover_prior <= 0.95):
        print("flightctl identify: --hover-prior must be within [0.05, 0.95]", file=sys.stderr)
        return 2
    try:
        plan = plan_mod.IdentifyPlan(**kw)
    except ValueError as exc:
        print(f"flightctl identify: {exc}", file=sys.stderr)
        return 2
    try:
        files = dict(parse_file_override(s) for s in args.params_file)
        params = api.load_params(args.params, files, args.overrides, rate_hz=args.rate)
    except ConfigError as exc:
        print(f"flightctl identify: parameter error: {exc}", file=sys.stderr)
        return 2
    except api.UsageError as exc:
        print(f"flightctl identify: --rate {args.rate:g}: {exc}", file=sys.stderr)
        return 2
    record = args.record or new_flight_dir()
    try:
        # the link (or the bundled SITL in lockstep, and a link to it) as every flight opens it
        vehicle = api.connect(params, args.connect, sitl=None if args.connect else "lockstep",
                              autopilot=args.autopilot, seed=args.seed)
    except (LinkError, OSError, RuntimeError, api.UsageError) as exc:
        print(f"flightctl identify: {exc}", file=sys.stderr)
        return 2
    print(vehicle.description)
    cfg, link, tick_source, overrides = vehicle.cfg, vehicle.link, vehicle.tick_source, list(vehicle.params.overrides)
    files = dict(vehicle.params.files)
    print(f"recording to {record}")
    src = IdentifySource(plan, hover_prior=args.hover_prior, g_m_s2=cfg.vehicle.gravity_m_s2)
    # estimator 'measured': the flight holds on the autopilot's own telemetry, so the identification does
    # not depend on flightctl's filters being set up for this vehicle yet
    opts = CompanionOptions(output="rates", estimator="measured", tick_source=tick_source, record_dir=record,
                            status_line=False, setpoints=src, param_overrides=tuple(overrides),
                            mission_timeout_s=plan_mod.plan_duration_s(plan) + 60.0)
    comp = Companion(cfg, link, opts, log=lambda line: print(f"  | {line}"))
    import signal

    def on_signal(signum, frame):
        comp.stop_requests += 1          # a request: the flight acts on it at its next step (lands, or exits)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupted = False
    try:
        summary = comp.run()
    except KeyboardInterrupt:            # (before the handlers were in place, or another thread's)
        comp.land_now()
        summary, interrupted = comp.summary, True
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        vehicle.close()
    interrupted = interrupted or comp.stop_requests >= 2       # (a second stop: land commanded, exited at once)
    res = analyse(src, comp.clock_lag_us, cfg.vehicle.gravity_m_s2)
    save_records(src, Path(record) / "identify.npz")
    autopilot = summary.autopilot or "unknown"
    firmware = firmware_from_tlog(Path(record) / "flight.tlog") if (Path(record) / "flight.tlog").exists() \
        else "unknown"
    if args.connect is None:
        firmware = f"bundled SITL ({firmware})"
    out = {"result": _jsonable(res.__dict__), "autopilot": autopilot, "firmware": firmware,
           "flight": summary.message, "failsafe": summary.failsafe}
    _print_result(res, autopilot, firmware)
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1))
    if interrupted:
        print("flightctl identify: interrupted: land commanded; nothing written", file=sys.stderr)
        return 130
    if res.abort or summary.failsafe:
        print(f"flightctl identify: aborted ({res.abort or summary.failsafe}); nothing written", file=sys.stderr)
        return 3
    if not (summary.completed and res.completed):
        why = summary.message if not summary.completed else "; ".join(res.notes) or "a fit failed"
        print(f"flightctl identify: not identified: {why}; nothing written", file=sys.stderr)
        return 1
    block = identified_block(res, autopilot, firmware)
    vehicle = to_dict(cfg.vehicle)
    vehicle["identification"] = block
    # validate what is written exactly as a later flight will load it
    text = ("# Vehicle identified by flightctl identify: the current vehicle section, plus what the flight "
            "measured (identification).\n# Fly with: --params-file vehicle=" + str(args.out) + "\n"
            + yaml.safe_dump(vehicle, sort_keys=False, default_flow_style=None))
    args.out.write_text(text)
    try:
        load_config(args.params, files={**files, "vehicle": args.out}, overrides=[o for o in overrides
                                                                              if not o.startswith("vehicle.")])
    except ConfigError as exc:
        print(f"flightctl identify: the file written does not load: {exc}", file=sys.stderr)
        return 1
    print(f"vehicle params written to {args.out}; fly with --params-file vehicle={args.out}")
    return 0


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _print_result(res, autopilot: str, firmware: str) -> None:
    f3 = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    print(f"identify: {autopilot} {firmware}")
    print(f"  hover thrust {f3(res.hover_thrust)} (hold, {res.hover_samples} samples); thrust curve: "
          + (f"{res.thrust_fit['gain']:.2f} m/s^2 per unit, zero at {f3(res.hover_thrust_fit)}, "
             f"tau {res.thrust_fit['tau_s'] * 1e3:.0f} ms, delay {res.thrust_fit['delay_s'] * 1e3:.0f} ms, "
             f"R^2 {res.thrust_fit['r2']:.2f}" if res.thrust_fit else "n/a"))
    for axis, f in res.rate_fits.items():
        print(f"  {axis:5s} rate: tau {f['tau_s'] * 1e3:5.1f} ms, delay {f['delay_s'] * 1e3:5.1f} ms, "
              f"gain {f['gain']:.2f}, R^2 {f['r2']:.2f} ({f['n']} samples)")
    for axis, f in res.attitude_fits.items():
        print(f"  {axis:5s} attitude: tau {f['tau_s'] * 1e3:5.1f} ms, delay {f['delay_s'] * 1e3:5.1f} ms, "
              f"gain {f['gain']:.2f}, R^2 {f['r2']:.2f} ({f['n']} samples)")
    if res.telemetry_hz:
        print("  telemetry [Hz]: " + ", ".join(f"{k} {v:.0f}" for k, v in res.telemetry_hz.items()
                                              if k in ("ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU",
                                                       "LOCAL_POSITION_NED", "ALTITUDE", "TIMESYNC")))
    if res.clock_lag_ms:
        print(f"  telemetry clock behind TIMESYNC: p10/p50/p90 {res.clock_lag_ms['p10']:.0f}/"
              f"{res.clock_lag_ms['p50']:.0f}/{res.clock_lag_ms['p90']:.0f} ms")
    if res.max_tilt_deg is not None:
        print(f"  peak tilt {res.max_tilt_deg:.1f} deg; altitude {res.alt_range_m[0]:.2f}..{res.alt_range_m[1]:.2f} m")
    for n in res.notes:
        print(f"  note: {n}")
