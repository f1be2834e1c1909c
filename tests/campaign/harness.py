"""Flights under faults on a virtual clock: the bundled SITL (paced, not lockstep) and the companion (on its
wall clock, as on a real vehicle) in one process, sharing one simulated wall clock. The link and its faults
are :mod:`sitl.virtual_time` (the package's, which campaigns fly too); :func:`fly` flies the companion on it.

Lockstep cannot carry link faults (a lost setpoint would stall both sides) and a real-time flight depends on
the machine's load. Here the SITL runs as its paced server does (one control period per period of wall time,
with :class:`sitl.linkfaults.LinkFaults` on every datagram), but "wall time" is a counter that only moves when
the companion waits: the companion's clock, its ``select`` and the SITL's pacing all read it. The companion's
own computing takes no time. The result is a real-time flight, faults and all, that is deterministic (same
seed, same flight) and runs as fast as the CPU allows.

Faults on top of the SITL's link faults:

* **freeze** ``(start_s, duration_s)``: the SITL process is stopped (SIGSTOP) and continued (SIGCONT): no
  simulation, no output, and the datagrams sent to it wait in its socket buffer until it continues.
  ``freeze_clock='pause'`` is the bundled SITL's behaviour (its paced loop re-bases its schedule, so its clock
  falls behind the wall clock by the freeze); ``'jump'`` is a firmware whose clock is the host's monotonic
  clock (it catches up the missed periods at once, in a burst).
* **kill** at ``kill_s``: the companion is killed (kill -9): it stops dead (no land command, no last word);
  the SITL flies on for ``after_kill_s``.
* **heartbeat loss** ``(start_s, duration_s)``: only the HEARTBEAT messages of the SITL are lost.
* **operator stop** at ``stop_s``: what the companion's SIGINT handler does (an operator stop, as
  :meth:`flightctl.api.Flight.stop`'s first call) is done while the companion waits, as a signal arrives
  during its ``select`` (the wait goes on, PEP 475, and the companion sees the stop when it returns), or with
  ``stop_in='send'`` as the companion sends (a signal arriving in the middle of its work, e.g. of a tick).
* **latency onset** ``latency_onset=(start_s, latency_s, jitter_s)``: from ``start_s`` after arming on, every
  datagram both ways is delayed by ``latency_s`` plus up to ``jitter_s`` (the SITL's link-fault latency, set
  mid-flight: a link that slows down in the air, after the companion's pre-arm check saw a fast one).
* **chosen uplink loss** ``uplink_drop``: a callable ``f(datagram) -> bool``; a datagram of the companion's
  for which it is true is lost on the way (on top of the SITL's random loss), e.g. the first PARAM_SET of a
  parameter, so that a retry is exercised whatever the random draws.

Times ``start_s`` / ``kill_s`` / ``stop_s`` count from the moment the vehicle is first seen armed (wall time), like the
campaign's "6 s after arming".
"""

from __future__ import annotations

from dataclasses import dataclass

from sitl.px4_rate import mapping_lag_s
from sitl.virtual_time import CompanionKilled, Truth, VirtualTimeLink, is_heartbeat as _is_heartbeat  # noqa: F401


@dataclass
class FaultFlight:
    """The result of :func:`fly`: the companion's summary (None if killed), its log lines, the truth, the link."""

    summary: object
    lines: list
    truth: Truth
    link: VirtualTimeLink
    exit_code: int | None


def _latency_onset(link, start_s: float, latency_s: float, jitter_s: float):
    """A per-period hook of ``link`` (its ``extra_sources``: it delivers nothing) that sets the SITL's link-fault
    latency and jitter once ``start_s`` after arming has come."""
    def hook(_now_us: int) -> list:
        s = link._since_armed_s()
        faults = link.server.faults
        if s is not None and s >= start_s and faults.latency_us == 0:
            faults.latency_us = int(round(latency_s * 1e6))
            faults.jitter_us = int(round(jitter_s * 1e6))
        return []
    return hook


def fly(autopilot: str = "px4", output: str = "rates", seed: int = 1, overrides=(), profile: str | None = "short",
        opts_kw: dict | None = None, after_s: float = 0.0, after_kill_s: float = 8.0, latency_onset=None,
        **link_kw) -> FaultFlight:
    """Fly the companion against the bundled SITL on a virtual clock (module docstring) and return what
    happened. ``overrides``: --set style parameter overrides (e.g. ``sitl.faults.latency_s=0.2``)."""
    from flightctl.companion import ATTITUDE_OUTPUT_GAINS, Companion, CompanionOptions
    from flightctl.config import load_config

    ov = [f"sitl.autopilot={autopilot}", *overrides]
    if output == "attitude":
        ov = list(ATTITUDE_OUTPUT_GAINS) + ov
    cfg = load_config(overrides=ov)
    link = VirtualTimeLink(cfg, seed=seed, **link_kw)
    if latency_onset is not None:
        link.extra_sources += (_latency_onset(link, *latency_onset),)
    lines: list = []
    kw = dict(output=output, tick_source="wall", profile=profile, tau_rate_s=mapping_lag_s(cfg.sitl))
    kw.update(opts_kw or {})
    comp = Companion(cfg, link, CompanionOptions(**kw), clock=link.clock, wall_us=link.wall_us,
                     log=lines.append, clock_us=link.clock_us)

    def operator_stop():                         # what flightctl.api.Flight.stop does on the first SIGINT
        comp.stop_requests += 1

    link.on_stop = operator_stop
    try:
        summary = comp.run()
        code = 0 if summary.completed else (2 if summary.input_error else (3 if summary.failsafe else 1))
        if after_s:
            link.fly_on(after_s)
    except CompanionKilled:
        summary, code = None, None
        link.fly_on(after_kill_s)
    finally:
        link.close()
    return FaultFlight(summary, lines, link.truth, link, code)
