"""Drive flightctl from a Python script: load the params, connect, fly a profile, read the summary.

The ``flightctl`` command flies through this module too (``flightctl.cli``), so a script gets the same
flight: the same params, the same safety behaviour (an operator stop lands; see :meth:`Flight.stop`)
and the same summary. ::

    from flightctl import api

    params = api.load_params(overrides=["controller.switching=super_twisting"], rate_hz=200)
    with api.connect(params, sitl="in-process") as vehicle:       # or api.connect(params, "udpin:0.0.0.0:14540")
        summary = vehicle.fly(profile="paper")
    print(summary.completed, summary.message, summary.loop_rate_hz)
    print(summary.metrics["settle_5pct_s"])                      # {'north': ..., 'east': ..., 'alt': ...} [s]

:func:`load_params` reads the YAML params (the defaults installed with flightctl, ``$FLIGHTCTL_PARAMS``, or
a directory) and applies ``--set``-style overrides; :func:`connect` opens a MAVLink link to an autopilot
(any URL of :class:`flightctl.io.link.Link`) or starts the bundled SITL; :meth:`Vehicle.fly` flies one
mission profile and returns its :class:`~flightctl.companion.FlightSummary` (:func:`summary_dict` makes it
JSON-able). Errors in what was asked (unknown profile, bad rate, bad params) raise :class:`UsageError`
or :class:`~flightctl.config.ConfigError` before anything is sent.

Units are SI (rates in Hz, times in s, distances in m); the world frame is NED.
"""

from __future__ import annotations

import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

from flightctl.companion import (ATTITUDE_OUTPUT_GAINS, OUTPUTS, Companion, CompanionOptions, FlightSummary,
                                 summary_dict)
from flightctl.config import Config, ConfigError, load_config, with_overrides
from flightctl.estimation.names import canonical

__all__ = ["Params", "Vehicle", "Flight", "UsageError", "ConfigError", "FlightSummary", "load_params",
           "connect", "fly", "summary_dict", "exit_code", "check_rate", "check_profile", "SITL_MODES"]

#: how :func:`connect` runs the bundled SITL: lockstep over UDP, real time over UDP, lockstep in this
#: process without sockets (the same bytes as over UDP), or paced in this process on a virtual clock (a
#: real-time flight that carries the link faults, deterministic and faster than real time: sitl.virtual_time)
SITL_MODES = ("lockstep", "realtime", "in-process", "virtual-time")


class UsageError(ValueError):
    """What was asked cannot be done (an unknown profile, a control rate the simulator cannot run, options
    that exclude each other); raised before anything starts."""


@dataclass(frozen=True)
class Params:
    """A validated :class:`~flightctl.config.Config` and how it was made: the params directory (None: the
    default), the replaced section files, and the ``"dotted.key=value"`` overrides applied, in order
    (recorded with a flight, so that ``flightctl replay`` rebuilds the same config)."""

    cfg: Config
    overrides: tuple[str, ...] = ()
    params_dir: Path | None = None
    files: Mapping[str, Path] = field(default_factory=dict)

    def with_overrides(self, extra: Sequence[str]) -> "Params":
        """These params with more overrides applied after the present ones (re-validated)."""
        if not extra:
            return self
        return Params(with_overrides(self.cfg, list(extra)), self.overrides + tuple(extra), self.params_dir,
                      self.files)


def check_rate(rate_hz: float, physics_rate_hz: float) -> None:
    """Raise :class:`UsageError` unless ``rate_hz`` [Hz] is a control rate the flight can run: positive and
    finite, and dividing the simulation's physics rate ``physics_rate_hz`` [Hz] a whole number of times (the
    bundled SITL advances a whole number of physics steps per control period; ``sim.physics_rate_hz``)."""
    import math

    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise UsageError(f"control rate {rate_hz!r} Hz: expected a number > 0")
    ratio = physics_rate_hz / rate_hz
    if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        n = int(physics_rate_hz)
        good = [f"{physics_rate_hz / k:g}" for k in range(1, n + 1)
                if float(physics_rate_hz / k).is_integer() and physics_rate_hz / k >= 10][::-1]
        raise UsageError(f"control rate {rate_hz:g} Hz: it must divide the physics rate sim.physics_rate_hz = "
                         f"{physics_rate_hz:g} Hz a whole number of times, e.g. {', '.join(good[-8:])} Hz")


def check_profile(cfg: Config, profile: str | None) -> None:
    """Raise :class:`UsageError` unless ``profile`` (None: the params' default) is a mission profile of ``cfg``."""
    if profile is not None and profile not in cfg.mission.profiles:
        raise UsageError(f"unknown mission profile {profile!r}; the params define "
                         f"{', '.join(map(repr, cfg.mission.profiles))}")


def load_params(params_dir: str | Path | None = None, files: Mapping[str, str | Path] | None = None,
                overrides: Sequence[str] = (), *, rate_hz: float | None = None) -> Params:
    """Load and validate the params.

    Parameters
    ----------
    params_dir : directory of the YAML files (None: ``$FLIGHTCTL_PARAMS``, else the params installed with
        flightctl; :func:`flightctl.config.default_params_dir`).
    files : section -> file replacing that section's file, e.g. ``{"vehicle": "heavy.yaml"}``.
    overrides : ``"dotted.key=value"`` strings, e.g. ``"controller.axes.roll.k=12"`` (values are YAML).
    rate_hz : the control rate [Hz]: the companion's tick and the controller's time step, which are one
        value, ``sim.control_rate_hz`` (None: as in the params). Checked with :func:`check_rate`.

    Raises
    ------
    ConfigError : a file or value is wrong (the message names the file, the key and what was expected).
    UsageError : ``rate_hz`` cannot be run.
    """
    files = {k: Path(v) for k, v in (files or {}).items()}
    overrides = tuple(overrides)
    cfg = load_config(params_dir, files=files, overrides=overrides)
    if rate_hz is not None:
        check_rate(rate_hz, cfg.sim.physics_rate_hz)
        overrides += (f"sim.control_rate_hz={float(rate_hz)!r}",)
        cfg = with_overrides(cfg, overrides[-1:])
    return Params(cfg, overrides, None if params_dir is None else Path(params_dir), files)


class Vehicle:
    """A MAVLink link to one autopilot, and the bundled SITL behind it if :func:`connect` started one.

    Attributes: ``params`` (:class:`Params`; for the bundled SITL with ``sitl.autopilot`` set), ``link``
    (:class:`flightctl.io.link.Link` or the in-process link), ``description`` (one line: what is connected),
    ``tick_source`` ('wall': the control loop runs on the wall clock; 'telemetry': one tick per lockstep
    period of the simulator). A context manager: leaving it closes the link and stops the SITL.
    """

    def __init__(self, params: Params, link, description: str, tick_source: str, server=None, thread=None,
                 signing_key: bytes | None = None, forwarder=None):
        self.params, self.link, self.description, self.tick_source = params, link, description, tick_source
        self._server, self._thread = server, thread
        self.signing_key = signing_key
        #: the ground stations MAVLink is forwarded to (flightctl.io.forward.Forwarder), or None
        self.forwarder = forwarder

    @property
    def cfg(self) -> Config:
        """The validated config of this vehicle's flights."""
        return self.params.cfg

    def flight(self, profile: str | None = None, output: str = "rates", estimator: str = "kf",
               rate_tau_s: float | None = None, dry_run: bool = False, dry_run_duration_s: float | None = None,
               record_dir: str | Path | None = None, clock: str = "timesync", geofence_alt_m: float | None = None,
               geofence_radius_m: float | None = None, log: Callable[[str], None] = print,
               status_line: bool = False, target_system: int = 0, target_component: int = 0,
               signing_link_id: int = 0, limits=None) -> "Flight":
        """Prepare one flight (nothing is sent until :meth:`Flight.run`).

        Parameters
        ----------
        profile : mission profile of the params (None: ``mission.default``).
        output : setpoints: 'rates' (SET_ATTITUDE_TARGET body rates + thrust), 'attitude' (attitude + thrust;
            the params' attitude-output gains apply unless overridden), 'actuator' (U1..U4).
        estimator : 'kf' (the paper's Kalman filters on the autopilot's attitude and position) or 'sensor_ekf'
            (an EKF on the raw IMU, magnetometer and barometer); the old name 'raw' with a FutureWarning
            (:mod:`flightctl.estimation.names`).
        rate_tau_s : the autopilot's rate-loop time constant [s] for the rate mapping (None: the sitl params').
        dry_run : listen, estimate and compute, send nothing (needs a link that streams by itself);
            ``dry_run_duration_s`` [s] ends it (None: at an operator stop).
        record_dir : directory for flight.tlog, flight.csv and flight.meta.json (None: record nothing).
        clock : 'timesync' or 'telemetry': the autopilot's clock on a live link (docs/real-drone.md).
        geofence_alt_m, geofence_radius_m : geofence above and around home [m] (None: the defaults).
        log : where the companion's progress lines go; status_line : a one-line status on stderr.
        target_system, target_component : the autopilot to fly, MAVLink ids (0: the first autopilot heard; two
            heard before arming stop the flight, ``summary.input_error``).
        signing_link_id : our MAVLink 2 signing link id, 0-255 (signing with :func:`connect`'s ``signing_key``).
        limits : :class:`flightctl.safety.limits.MissionLimits`, the mission's limits; a flight that breaches them
            is not completed (None: the defaults).
        """
        from flightctl.safety.failsafe import FailsafeConfig

        if output not in OUTPUTS:
            raise UsageError(f"output must be one of {', '.join(OUTPUTS)}, got {output!r}")
        check_profile(self.cfg, profile)
        if dry_run and self.tick_source == "telemetry":
            raise UsageError("a dry run sends nothing, and a lockstep SITL only advances on setpoints: fly the "
                             "bundled SITL in real time (sitl='realtime') or connect to an autopilot")
        for name, v, lo in (("target_system", target_system, 0), ("target_component", target_component, 0),
                            ("signing_link_id", signing_link_id, 0)):
            if not (isinstance(v, int) and lo <= v <= 255):
                raise UsageError(f"{name} must be 0-255, got {v!r}")
        fence = {k: v for k, v in (("geofence_max_alt_m", geofence_alt_m),
                                   ("geofence_max_radius_m", geofence_radius_m)) if v is not None}
        try:
            failsafe = FailsafeConfig(**fence)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        params = self.params
        if output == "attitude":
            explicit = {o.split("=", 1)[0].strip() for o in params.overrides}
            params = params.with_overrides([o for o in ATTITUDE_OUTPUT_GAINS if o.split("=", 1)[0] not in explicit])
        cfg = params.cfg
        tau = rate_tau_s
        if tau is None and cfg.vehicle.identification is not None:
            # flightctl identify measured the autopilot's rate loop (flightctl.identify.runner)
            from flightctl.identify.runner import rate_tau_for_mapping

            tau = rate_tau_for_mapping(cfg.vehicle.identification)
        if tau is None:  # the bundled SITL's own rate loop (PX4: its dead time + second-order model)
            from sitl.px4_rate import mapping_lag_s

            tau = mapping_lag_s(cfg.sitl)
        estimator = canonical(estimator)
        opts = CompanionOptions(failsafe=failsafe, output=output, tau_rate_s=tau,
                                tick_source=self.tick_source, dry_run=dry_run, dry_run_duration_s=dry_run_duration_s,
                                record_dir=None if record_dir is None else Path(record_dir), clock=clock,
                                profile=profile, status_line=status_line, estimator=estimator,
                                param_overrides=params.overrides, target_system=target_system,
                                target_component=target_component, signing_key=self.signing_key,
                                signing_link_id=signing_link_id, **({} if limits is None else {"mission_limits": limits}))
        clocks = {}
        if getattr(self.link, "virtual_clock", False):     # sitl.virtual_time: the companion reads its clock
            clocks = dict(clock=self.link.clock, wall_us=self.link.wall_us, clock_us=self.link.clock_us)
        return Flight(Companion(cfg, self.link, opts, log=log, forwarder=self.forwarder, **clocks))

    def fly(self, profile: str | None = None, **options) -> FlightSummary:
        """Fly one mission profile and return its summary: ``self.flight(profile, **options).run()``
        (the options of :meth:`flight`)."""
        return self.flight(profile, **options).run()

    def close(self) -> None:
        """Close the link and stop the bundled SITL (if any); idempotent."""
        if self.link is not None:
            self.link.close()
            self.link = None
        if self.forwarder is not None:
            self.forwarder.close()
            self.forwarder = None
        if self._server is not None:
            self._server.request_stop()
            self._thread.join(timeout=5.0)
            self._server = None

    def __enter__(self) -> "Vehicle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Flight:
    """One prepared flight (:meth:`Vehicle.flight`): :meth:`run` flies it, :meth:`stop` is an operator stop.

    ``companion`` is the :class:`flightctl.companion.Companion` that flies it (``companion.core`` holds the
    estimator and controller once telemetry has come)."""

    def __init__(self, companion: Companion):
        self.companion = companion

    def stop(self) -> None:
        """An operator stop, what Ctrl-C does: a request the flight acts on at its next step (within a control
        period), never sent from here. The first commands the autopilot's land mode and ends the flight once the
        vehicle has landed and disarmed (before arming: ends the flight); a second commands land again and ends
        :meth:`run` at once. Safe to call from a signal handler or another thread."""
        self.companion.stop_requests += 1

    def run(self, handle_signals: bool = True) -> FlightSummary:
        """Fly; return the summary (also when the flight failed: ``completed`` False, the reason in ``message``,
        ``failsafe`` set if a failsafe ended it).

        With ``handle_signals`` and in the main thread, SIGINT (Ctrl-C) and SIGTERM are operator stops
        (:meth:`stop`) during the flight, and the previous handlers are restored afterwards."""
        comp = self.companion

        def on_signal(signum, frame):
            self.stop()

        old = {}
        if handle_signals and threading.current_thread() is threading.main_thread():
            old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            return comp.run()
        except KeyboardInterrupt:
            # interrupted without our handler (the flight loop has unwound): still command the land first
            comp.land_now()
            comp.summary.message = "operator stop twice: land commanded, exited at once"
            return comp.summary
        finally:
            for s, h in old.items():
                signal.signal(s, h)


def connect(params: Params | None = None, url: str | None = None, *, sitl: str | None = None,
            autopilot: str = "px4", seed: int | None = None, signing_key: bytes | None = None,
            forward: Sequence[str] = ()) -> Vehicle:
    """Connect to an autopilot, or start the bundled SITL and connect to it.

    Parameters
    ----------
    params : :class:`Params` (None: :func:`load_params` with the defaults).
    url : the autopilot's MAVLink link: ``udpin:0.0.0.0:14540``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
        ``/dev/ttyACM0,921600``, ``udpin://...`` (None: the bundled SITL).
    sitl : with ``url`` None, how the bundled SITL runs, one of :data:`SITL_MODES` (None: 'lockstep').
    autopilot : the bundled SITL's personality, 'px4' or 'ardupilot' (ignored with ``url``).
    seed : the bundled SITL's noise seed (None: ``sim.seed``).
    signing_key : MAVLink 2 signing key, 32 bytes (None: unsigned); the bundled SITL then signs with it too
        (over UDP only: the in-process link is not signed).
    forward : ground-station URLs (``udpout:127.0.0.1:14550``, ``udpin:HOST:PORT``) to forward MAVLink to while
        flying, like MAVProxy's ``--out`` (:class:`flightctl.io.forward.Forwarder`).

    Raises
    ------
    UsageError : ``url`` and ``sitl`` both given, an unknown mode or personality, a bad signing key.
    OSError, RuntimeError, flightctl.io.link.LinkError : the link or a forward cannot be opened, or the SITL not
        started.
    """
    from flightctl.io.link import Link

    params = load_params() if params is None else params
    if url is not None and sitl is not None:
        raise UsageError(f"sitl={sitl!r} starts the bundled SITL: it excludes a link URL ({url})")
    sitl = None if url is not None else (sitl or "lockstep")
    if sitl is not None and sitl not in SITL_MODES:
        raise UsageError(f"sitl must be one of {', '.join(SITL_MODES)}, got {sitl!r}")
    if sitl is not None and autopilot not in ("px4", "ardupilot"):
        raise UsageError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
    if signing_key is not None and len(signing_key) != 32:
        raise UsageError(f"a signing key has 32 bytes, got {len(signing_key)}")
    if signing_key is not None and sitl in ("in-process", "virtual-time"):
        raise UsageError("signing signs a link: use the bundled SITL over UDP (not in-process) or a link URL")
    forwarder = link = server = None
    try:
        if forward:
            from flightctl.io.forward import Forwarder

            forwarder = Forwarder(list(forward))
        if url is not None:
            return Vehicle(params, Link(url), f"autopilot link {url}", "wall", signing_key=signing_key,
                           forwarder=forwarder)
        params = params.with_overrides([f"sitl.autopilot={autopilot}"])
        cfg = params.cfg
        if sitl == "in-process":
            from sitl.inprocess import start_in_process

            return Vehicle(params, start_in_process(cfg, seed=seed), f"bundled SITL ({autopilot}, lockstep) in "
                                                                       "this process", "telemetry", forwarder=forwarder)
        if sitl == "virtual-time":
            from sitl.virtual_time import VirtualTimeLink

            return Vehicle(params, VirtualTimeLink(cfg, seed=cfg.sim.seed if seed is None else seed),
                           f"bundled SITL ({autopilot}, paced on a virtual clock) in this process", "wall",
                           forwarder=forwarder)
        from sitl.server import SitlServer, UdpLinkSpec

        realtime = sitl == "realtime"
        # listen before the SITL sends its first telemetry, on a port the OS picks as it binds
        link = Link("udpin:127.0.0.1:0")
        server = SitlServer(cfg, lockstep=not realtime, speed=1.0 if realtime else 0.0,
                            udp_links=[UdpLinkSpec("offboard", "127.0.0.1", link.local_port, 0, "onboard")],
                            tcp_port=0, seed=seed, stats_interval_s=0.0, signing_key=signing_key)
        server.open()
    except BaseException:
        if server is not None:
            server.request_stop()
        for closable in (link, forwarder):
            if closable is not None:
                closable.close()
        raise
    thread = threading.Thread(target=server.run, name="sitl", daemon=True)
    thread.start()
    return Vehicle(params, link, f"bundled SITL ({autopilot}, {'real time' if realtime else 'lockstep'}) on "
                                 f"{link.spec.device}", "wall" if realtime else "telemetry", server, thread,
                   signing_key=signing_key, forwarder=forwarder)


def fly(params: Params | None = None, url: str | None = None, *, sitl: str | None = None, autopilot: str = "px4",
        seed: int | None = None, signing_key: bytes | None = None, forward: Sequence[str] = (),
        profile: str | None = None, **options) -> FlightSummary:
    """Connect (:func:`connect`), fly one profile (:meth:`Vehicle.fly`, with its ``options``), disconnect,
    and return the summary."""
    with connect(params, url, sitl=sitl, autopilot=autopilot, seed=seed, signing_key=signing_key,
                 forward=forward) as vehicle:
        return vehicle.fly(profile, **options)


def exit_code(summary: FlightSummary, interrupted: bool = False) -> int:
    """The ``flightctl`` exit code of a flight: 0 completed; 2 the input could not be flown (two autopilots heard
    and none chosen: ``summary.input_error``); 3 ended by a failsafe (the landing that an operator
    stop, Ctrl-C, commands once the mission flies is one); 130 stopped by the operator before any failsafe took
    over (``interrupted``: while waiting for the autopilot or its telemetry); 1 any other failure. (A dry run ends
    at an operator stop: completed, 0.)"""
    if summary.completed:
        return 0
    if summary.input_error:
        return 2
    if summary.failsafe:
        return 3
    return 130 if interrupted else 1
