"""Serve the simulated quadcopter over MAVLink 2, as PX4 SITL (default) or ArduPilot SITL would.

Command line of the bundled SITL: ``python -m sitl`` (also ``flightctl sitl``).

Serves the simulated quadcopter over MAVLink 2, by default as PX4 SITL does (UDP to 127.0.0.1:14540 for
offboard APIs and 127.0.0.1:14550 for ground stations), paced in real time. Every option maps onto
params/sitl.yaml (or sim.yaml) keys, applied after ``--set`` overrides; see docs/sitl.md.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import signal
import sys
from pathlib import Path

from flightctl.config import ConfigError, add_params_arguments, load_config, parse_file_override

__all__ = ["build_parser", "configure_parser", "run", "main", "parse_udp_out", "load_signing_key"]

logger = logging.getLogger("sitl")


def parse_udp_out(text: str):
    """``HOST:PORT[,onboard|normal]`` -> UdpLinkSpec (profile default: onboard for port 14540, else normal)."""
    from sitl.server import UdpLinkSpec

    addr, _, profile = text.partition(",")
    host, sep, port = addr.rpartition(":")
    try:
        port_n = int(port)
    except ValueError:
        port_n = -1
    if not sep or not host or not 1 <= port_n <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT[,onboard|normal], got {text!r}")
    profile = profile.strip() or ("onboard" if port_n == 14540 else "normal")
    if profile not in ("onboard", "normal"):
        raise argparse.ArgumentTypeError(f"stream profile must be onboard or normal, got {profile!r}")
    return UdpLinkSpec(name=f"{host}:{port_n}", remote_host=host, remote_port=port_n, local_port=0, streams=profile)


def _speed(text: str) -> float:
    if text.strip().lower() == "max":
        return 0.0
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0 or 'max', got {text!r}") from None
    if not v > 0.0:
        raise argparse.ArgumentTypeError(f"expected a number > 0 or 'max', got {text!r}")
    return v


def _tcp(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not 1 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"expected [HOST:]PORT, got {text!r}")
    return (host if sep and host else "127.0.0.1"), p


def _serial(text: str):
    from sitl.serialport import parse_serial_spec
    from sitl.server import SerialLinkSpec

    try:
        path, baud = parse_serial_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return SerialLinkSpec(path, baud, "onboard")


def _blackout(text: str) -> tuple[float, float]:
    a, sep, b = text.partition(":")
    try:
        start, dur = float(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START_S:DURATION_S, got {text!r}") from None
    if not sep or start < 0 or dur < 0:
        raise argparse.ArgumentTypeError(f"expected START_S:DURATION_S (both >= 0), got {text!r}")
    return start, dur


def _motor_loss(text: str) -> tuple[int, float]:
    a, sep, b = text.partition("=")
    try:
        i, f = int(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROTOR=FRACTION (rotor 1..4), got {text!r}") from None
    if not sep or not 1 <= i <= 4:
        raise argparse.ArgumentTypeError(f"expected ROTOR=FRACTION (rotor 1..4), got {text!r}")
    return i, f


def configure_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the SITL options to ``p`` (used by ``python -m sitl`` and by ``flightctl sitl``)."""
    g = p.add_argument_group("vehicle and links")
    g.add_argument("--autopilot", choices=("px4", "ardupilot"), default=None,
                   help="personality (default: sitl.autopilot in params, px4)")
    g.add_argument("--sysid", type=int, default=None, help="MAVLink system id (default: sitl.system_id)")
    g.add_argument("--udp-out", metavar="HOST:PORT[,PROFILE]", type=parse_udp_out, action="append", default=None,
                   help="send MAVLink to this UDP address (repeatable; replaces the params links). PROFILE is "
                        "onboard or normal (default: onboard for port 14540, else normal)")
    g.add_argument("--serial", metavar="PATH[,BAUD]", type=_serial, action="append", default=None,
                   help="serve MAVLink on this serial device (repeatable; 'onboard' profile; BAUD default 921600), "
                        "e.g. one end of a socat pty pair; without --udp-out it replaces the params' UDP links")
    g.add_argument("--tcp", metavar="[HOST:]PORT", type=_tcp, default=None,
                   help="also serve MAVLink over TCP on this port (e.g. 5760)")
    g = p.add_argument_group("time")
    g.add_argument("--speed", metavar="N|max", type=_speed, default=None,
                   help="simulated seconds per wall second; 'max' = as fast as possible (default: 1)")
    g.add_argument("--lockstep", action="store_true", default=None,
                   help="advance one control period per received setpoint (deterministic; docs/sitl.md)")
    g.add_argument("--seed", type=int, default=None, help="noise seed (default: sim.seed)")
    g.add_argument("--duration", metavar="S", type=float, default=None,
                   help="stop after S simulated seconds (default: run until Ctrl-C / SIGTERM)")
    g = p.add_argument_group("faults")
    g.add_argument("--uplink-loss", metavar="P", type=float, default=None, help="datagram loss to the vehicle [0-1]")
    g.add_argument("--downlink-loss", metavar="P", type=float, default=None,
                   help="datagram loss from the vehicle [0-1]")
    g.add_argument("--latency", metavar="S", type=float, default=None, help="added one-way latency [s]")
    g.add_argument("--jitter", metavar="S", type=float, default=None, help="extra uniform latency in [0, S] [s]")
    g.add_argument("--blackout", metavar="START:DURATION", type=_blackout, default=None,
                   help="link blackout window in simulation time [s]")
    g.add_argument("--noise-scale", metavar="K", type=float, default=None, help="factor on every sensor noise sigma")
    g.add_argument("--dropout", metavar="P", type=float, default=None, help="sensor sample loss probability")
    g.add_argument("--spike", metavar="P", type=float, default=None, help="sensor outlier probability")
    g.add_argument("--spike-sigma", metavar="K", type=float, default=None,
                   help="outlier size in noise standard deviations")
    g.add_argument("--wind", choices=("none", "constant", "gust", "turbulence"), default=None,
                   help="wind model (parameters in params/sim.yaml)")
    g.add_argument("--motor-loss", metavar="ROTOR=FRACTION", type=_motor_loss, action="append", default=[],
                   help="thrust lost by rotor 1..4 (1 front, 2 right, 3 rear, 4 left), e.g. 2=0.3 (repeatable)")
    g = p.add_argument_group("security")
    g.add_argument("--signing-passphrase", metavar="TEXT", default=None,
                   help="MAVLink 2 signing key = SHA-256 of TEXT (as MAVProxy 'signing setup' and QGC derive it)")
    g.add_argument("--signing-key-file", metavar="PATH", type=Path, default=None,
                   help="file holding the 32-byte signing key as 64 hex digits")
    add_params_arguments(p, "sitl=my_sitl.yaml", "sitl.px4.com_of_loss_t_s=0.5")
    g = p.add_argument_group("logging")
    g.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    g.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    return p


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``python -m sitl``."""
    return configure_parser(argparse.ArgumentParser(prog="python -m sitl", description=__doc__.splitlines()[0]))


def option_overrides(args) -> list[str]:
    """The ``dotted.key=value`` overrides that the command-line options stand for."""
    out = []

    def put(key: str, value) -> None:
        if value is not None:
            out.append(f"{key}={str(value).lower() if isinstance(value, bool) else value}")

    put("sitl.autopilot", args.autopilot)
    put("sitl.system_id", args.sysid)
    put("sitl.speed", args.speed)
    put("sitl.lockstep", args.lockstep)
    put("sim.seed", args.seed)
    put("sitl.faults.uplink_loss", args.uplink_loss)
    put("sitl.faults.downlink_loss", args.downlink_loss)
    put("sitl.faults.latency_s", args.latency)
    put("sitl.faults.jitter_s", args.jitter)
    if args.blackout is not None:
        put("sitl.faults.blackout_start_s", args.blackout[0])
        put("sitl.faults.blackout_duration_s", args.blackout[1])
    put("sitl.faults.sensor_noise_scale", args.noise_scale)
    put("sitl.faults.sensor_dropout_prob", args.dropout)
    put("sitl.faults.sensor_spike_prob", args.spike)
    put("sitl.faults.sensor_spike_sigma", args.spike_sigma)
    put("sim.wind.kind", args.wind)
    for rotor, frac in args.motor_loss:
        put(f"sitl.faults.motor_thrust_loss[{rotor - 1}]", frac)
    if args.tcp is not None:
        put("sitl.tcp.host", args.tcp[0])
        put("sitl.tcp.port", args.tcp[1])
    return out


def load_signing_key(args) -> bytes | None:
    """The 32-byte signing key of ``--signing-passphrase`` or ``--signing-key-file`` (ValueError if invalid)."""
    if args.signing_passphrase is not None and args.signing_key_file is not None:
        raise ValueError("give either --signing-passphrase or --signing-key-file, not both")
    if args.signing_passphrase is not None:
        if not args.signing_passphrase:
            raise ValueError("the signing passphrase is empty")
        return hashlib.sha256(args.signing_passphrase.encode("utf-8")).digest()
    if args.signing_key_file is not None:
        try:
            text = args.signing_key_file.read_text(encoding="ascii").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{args.signing_key_file}: cannot read the signing key: {exc}") from None
        try:
            key = bytes.fromhex(text)
        except ValueError:
            key = b""
        if len(key) != 32:
            raise ValueError(f"{args.signing_key_file}: expected 64 hex digits (a 32-byte key)")
        return key
    return None


def run(args) -> int:
    """Run the SITL for parsed arguments; returns the exit status (0 ok, 2 bad parameters or setup)."""
    from sitl.server import ServerError, SitlServer

    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        files = dict(parse_file_override(s) for s in args.params_file)
        cfg = load_config(args.params, files=files, overrides=list(args.overrides) + option_overrides(args))
    except ConfigError as exc:
        print(f"sitl: parameter error: {exc}", file=sys.stderr)
        return 2
    try:
        key = load_signing_key(args)
    except ValueError as exc:
        print(f"sitl: signing: {exc}", file=sys.stderr)
        return 2
    if args.duration is not None and not args.duration > 0:
        print("sitl: --duration must be > 0", file=sys.stderr)
        return 2
    try:
        udp = args.udp_out if args.udp_out is not None or not args.serial else []
        server = SitlServer(cfg, duration_s=args.duration, signing_key=key, udp_links=udp,
                            serial_links=args.serial or ()).open()
    except (ServerError, ValueError) as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 2

    def _stop(signum, _frame) -> None:
        logger.info("%s received, stopping", signal.Signals(signum).name)
        server.request_stop()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        server.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def main(argv=None) -> int:
    """Entry point of ``python -m sitl``."""
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
