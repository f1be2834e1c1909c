"""The offboard companion's live and lockstep driver: fly a :class:`flightctl.session.flight.FlightSession` over
a MAVLink link.

The session makes every decision of the flight (the sequence, the tick, the failsafe) and does no I/O. How a
driver runs it (the sequence's ``Wait`` and ``Send`` steps, the tick and its table, the operator's stops, the
summary) is :class:`flightctl.driver.FlightDriver`, which this driver shares with the replays
(:mod:`flightctl.replay.driver`). What this one owns is the live side: the link (:class:`Link`), the wall clock
(read through :mod:`flightctl.io.clock`, in snapshots of integer microseconds [us] rounded down to 4 us), the
.tlog with its marker records, forwarding to ground stations, and the status line. A Send goes to the link and
the .tlog; a Wait pumps the link and ticks until its condition holds or its time is up.

What ticks (``opts.tick_source``):

* ``'wall'``: the wall clock at ``rate_hz`` (a real vehicle, the SITL in real time; :meth:`Companion._wait_wall`).
  Each tick is stamped with the autopilot's time from TIMESYNC exchanges (one request a second;
  :class:`flightctl.autopilot_clock.AutopilotClock`) or, with ``clock='telemetry'`` or before the first reply,
  from the newest telemetry timestamp plus its age.
* ``'telemetry'``: lockstep, the simulator's end-of-period marker (docs/sitl.md); waits are measured in
  simulation time, so a lockstep flight is deterministic (:meth:`FlightDriver._wait_lockstep`).

On the wall clock every decision taken from the clock (a tick, an expired wait, an operator stop) leaves a
marker record in the .tlog, so that a replay takes it at the same point (docs/replay.md). Either way the core is
fed the message timestamps, never the arrival time.

Operator stops (Ctrl-C, SIGTERM): the signal handler only counts them (``stop_requests``); the driver hands the
count to the session at its next step, which lands or hands back (``FlightSession.take_stops``).
"""

from __future__ import annotations

import math
import sys
from contextlib import ExitStack
from dataclasses import asdict
from pathlib import Path
from typing import Protocol, runtime_checkable

from flightctl.driver import FlightDriver
from flightctl.io.clock import monotonic, wait_readable
from flightctl.io.heap import frozen_heap
from flightctl.io.clock import wall_us as unix_us
from flightctl.io.link import LinkSpec
from flightctl.io.tlog import TlogWriter
from flightctl.session.flight import _EVENT_HANDLERS, _SAMPLES, FlightSession, flight_core, warm_up  # noqa: F401
from flightctl.session.options import (ALTITUDE_SOURCES, ATTITUDE_OUTPUT_GAINS, CLOCKS, COMPANION_SYSID,  # noqa: F401
                                       GUID_TIMEOUT_S, IMU_FALLBACK_STREAMS_US, LANDED_ON_GROUND,
                                       MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE,
                                       MAV_CMD_SET_MESSAGE_INTERVAL, MAV_RESULT_ACCEPTED, OUTPUTS, REANCHOR_DRIFT_M,
                                       STREAMS_US, VEHICLE_TYPES, CompanionError, CompanionOptions, FlightSummary,
                                       HandbackError, OperatorExit, OutputRefused, Send, TargetError, Wait,
                                       needed_telemetry, streams_for)
from flightctl.session.schedule import TickSchedule


@runtime_checkable
class Link(Protocol):
    """What the driver needs of every link: what it is (``spec``, for messages and for datagram framing),
    bytes in and out, and a file descriptor to wait on (-1: none).
    :class:`flightctl.io.link.Link`, :class:`sitl.inprocess.InProcessLink`."""

    spec: LinkSpec

    def recv(self) -> bytes | None: ...

    def send(self, data: bytes) -> None: ...

    def fileno(self) -> int: ...


@runtime_checkable
class PeerLink(Protocol):
    """A socket link whose peer moves only on a valid frame from the autopilot (:class:`flightctl.io.link.Link` on
    UDP): told after each read that held one."""

    def accept_peer(self) -> None: ...


@runtime_checkable
class WaitingLink(Protocol):
    """A link that waits itself instead of ``select`` (the in-process SITL, which runs its simulation meanwhile)."""

    def wait(self, timeout_s: float) -> None: ...


class Companion(FlightDriver):
    """One flight over a :class:`Link`: the live and lockstep driver of a :class:`FlightSession` (module docstring).

    Parameters
    ----------
    cfg : Config (flightctl.config).
    link : a :class:`Link` (what else it is, by the protocols above: a link that waits itself, one whose peer moves).
    opts : CompanionOptions.
    clock : monotonic clock [s]; wall_us : Unix time [us] (read once, to date the tlog records).
    clock_us : the same monotonic clock in integer microseconds (default: from ``clock``).
    log : callable taking one line of text.
    forwarder : flightctl.io.forward.Forwarder, optional
        Ground stations (``--forward``): every read from the link is copied to them, and what they send passes
        its filter to the link, after each tick.
    session_cls : the FlightSession class.

    Time on a live link: the clock is read once per received datagram, once per control tick and once after
    each packet sent outside a tick (a *snapshot*, in whole microseconds rounded down to 4 us, the .tlog's
    resolution); everything the session decides then uses that snapshot, and the .tlog records carry it
    (Unix time = snapshot + a fixed offset). A replay of the .tlog therefore sees exactly the times the live
    companion decided with (docs/replay.md).
    """

    def __init__(self, cfg, link, opts: CompanionOptions = CompanionOptions(), clock=monotonic,
                 wall_us=unix_us, log=print, clock_us=None, forwarder=None,
                 session_cls=FlightSession) -> None:
        self.link = link
        self.clock, self.wall_us = clock, wall_us
        self._clock_us = clock_us if clock_us is not None else (lambda: int(clock() * 1e6))
        now = self._snapshot()
        # Unix time of clock 0 [us], a multiple of 4 so that tlog times are exactly offset + snapshot
        wall_offset_us = (int(wall_us()) - now) & ~3
        #: lockstep: Unix time of simulated time 0 in the .tlog (the flight's start) [us]
        self._sim_epoch_us = (wall_offset_us + now) & ~3
        super().__init__(cfg, opts, log, session_cls, wall_offset_us, now)
        s = self.session
        spec = link.spec
        self._device = spec.device
        self._datagrams = spec.kind in ("udpin", "udpout", "memory")
        self._link_waits = isinstance(link, WaitingLink)
        self._accept_peer = link.accept_peer if isinstance(link, PeerLink) else None
        self.forwarder = forwarder
        self._heap = ExitStack()           # the heap's freeze for a wall-clock flight (_warmed, _finish)
        self._status_prev = None           # (messages received, tick time [s]) at the last status line
        self.tlog = None
        if opts.record_dir is not None and opts.record_tlog:
            d = Path(opts.record_dir)
            self.tlog = TlogWriter(d / "flight.tlog", max_bytes=opts.tlog_max_bytes)
            write_meta(d / META_NAME, opts, rate_hz=s.rate_hz)
            s.codec.on_message_bytes = lambda b: self.tlog.write(b, self._tlog_time_us())

    # ------------------------------------------------------------------------------ link I/O
    def _send(self, data: bytes) -> None:
        """Send (and record) one encoded message; outside a tick, take a clock snapshot after it."""
        self.link.send(data)
        if not self._in_tick:
            self.session.now_us = self._snapshot()
        if self.tlog is not None:
            self.tlog.write(data, self._tlog_time_us())

    def _tlog_time_us(self) -> int:
        """Time of a .tlog record [us, Unix]: on a live link our clock snapshot (Unix time = snapshot + a fixed
        offset); in lockstep the simulated time (the last period marker, or a newer telemetry timestamp) after
        the Unix time the flight started, so that log viewers show the flight's own duration."""
        s = self.session
        if self._lockstep:
            ap = s.ap_clock
            sim_us = max(s.marker_us or 0, ap[0] if ap is not None else 0)
            return self._sim_epoch_us + sim_us
        return self.wall_offset_us + s.now_us

    def _snapshot(self) -> int:
        """The clock now [us], rounded down to 4 us (the .tlog's resolution)."""
        return int(self._clock_us()) & ~3

    def _pump(self, timeout_s: float) -> None:
        """Wait up to timeout_s for link data (a link with ``wait(timeout_s)`` does its own waiting: the
        in-process SITL), parse it and hand the events to the session."""
        if self._link_waits:
            self.link.wait(timeout_s)
        elif timeout_s > 0:
            wait_readable(self.link.fileno(), timeout_s)
        # up to 64 reads, each decoded (bytes of the stream or a datagram) and its events dispatched, on a
        # clock snapshot taken after the read
        s = self.session
        recv, codec, clock_us, on_event = self.link.recv, s.codec, self._clock_us, s.on_event
        st, datagrams, accept_peer = codec.stats, self._datagrams, self._accept_peer
        fwd = self.forwarder
        for _ in range(64):
            data = recv()
            if not data:
                break
            if fwd is not None:
                fwd.queue(data)          # sent after the next tick (flightctl.io.forward)
            s.now_us = now = int(clock_us()) & ~3       # self._snapshot()
            before = st.rx_messages
            events = codec.feed(data, datagram=datagrams)
            if st.rx_messages > before:
                if self._first_rx_us is None:
                    self._first_rx_us = now
                if accept_peer is not None:
                    accept_peer()      # only a valid frame from the autopilot moves the peer
            for e in events:
                on_event(e)

    def _forward(self) -> None:
        """After a tick: send what the pumps read to the ground stations, and what they sent (filtered) to the
        autopilot (not the companion's own packets: not in the .tlog)."""
        gcs = self.forwarder.flush()
        if self.opts.dry_run:        # a dry run sends nothing to the autopilot, a ground station's packets included
            if gcs:
                self.forwarder.blocked["dry run"] += len(gcs)
            return
        send = self.link.send
        for data in gcs:
            send(data)

    # ------------------------------------------------------------------------------ the tick
    def _tick(self) -> None:
        """One control tick (:meth:`FlightDriver._tick`), then the status line and forwarding."""
        super()._tick()
        s = self.session
        if self.opts.status_line and s.last_setpoint is not None and len(s.record.tick_times) % 20 == 0:
            self._status(s.last_tick[1], s.last_setpoint)
        if self.forwarder is not None:
            self._forward()

    # ------------------------------------------------------------------------------ the .tlog's markers
    def _mark_tick(self, t_us: int) -> None:
        """Write a tick marker into the .tlog (not sent): on the wall clock, the replay needs to know when
        each tick ran, and its time (the record's) and t_us (the marker's ts1) say exactly that (a replay
        checks its tick against the recorded marker here instead)."""
        if self.tlog is not None:        # encoded only when recording (pymavlink's pack costs ~25 us)
            self.tlog.write(self.session.codec.tick_marker(t_us), self.wall_offset_us + self.session.now_us)

    def _mark_stop(self, n: int) -> None:
        """The session took a new count of operator stops: a stop marker goes into the .tlog (not sent), where a
        replay finds it again."""
        if self.tlog is not None:
            s = self.session
            if not self._in_tick:
                s.now_us = self._snapshot()
            self.tlog.write(s.codec.stop_marker(n), self._tlog_time_us())

    def _mark_timeout(self) -> None:
        """A wait on the wall clock expired: take a clock snapshot and write a timeout marker into the
        .tlog (not sent), so that a replay expires the same wait at the same point."""
        super()._mark_timeout()
        if self.tlog is not None and not self._lockstep:
            self.tlog.write(self.session.codec.timeout_marker(), self.wall_offset_us + self.session.now_us)

    # ------------------------------------------------------------------------------ waiting
    def _wait_wall(self, seconds: float, until, what: str) -> bool:
        """:meth:`_run_for` on the wall clock: ticks every period, the schedule in integer microseconds counted
        from the last clock snapshot (what a replay of the .tlog knows), so that a replay computes the very same
        schedule (flightctl.replay.driver)."""
        s = self.session
        start_us = s.now_us
        end_us = start_us + int(round(seconds * 1e6))
        sched = TickSchedule(start_us, s.period_us, self._first_rx_us is not None)
        clock_us, pump = self._clock_us, self._pump
        while True:
            self._take_stops(what)
            if until is not None and until():
                return True
            now_us = int(clock_us())
            if now_us >= end_us:
                self._mark_timeout()
                return False
            pump(max(0, min(sched.next_us, end_us) - now_us) * 1e-6)
            sched.anchor(self._first_rx_us)
            if int(clock_us()) >= sched.next_us:
                # What this pump received may have ended the wait: look before ticking, so that a
                # tick never depends on whether the data came just before or just after it was due
                # (which the recording cannot tell a replay).
                if until is not None and until():
                    return True
                self._tick()
                sched.ticked(self._tick_start_us)

    # ------------------------------------------------------------------------------ the flight
    def land_now(self) -> None:
        """Command the autopilot's land mode now (after the flight loop has ended, e.g. interrupted before the
        signal handlers were in place), retried by the session's ticks if any follow."""
        self.session.command_land()
        self._flush()

    def _status(self, tick, sp) -> None:
        """The terminal's status line (every 20 ticks): phase ('pre' before the mission), mission time,
        altitude, attitude, U1..U4, received messages per second since the last line, drops, setpoints
        sent, the loop's largest deviation from its period over the last 20 ticks, and the last TIMESYNC
        round trip."""
        s = self.session
        ts = self.autopilot_clock.timesync if self.autopilot_clock is not None else None
        e, o = tick.est, tick.out
        t = s.record.tick_times[-21:]
        jitter_ms = max(abs(b - a - s.period_s) for a, b in zip(t, t[1:])) * 1e3 if len(t) > 1 else 0.0
        rx, now_s = s.codec.stats.rx_messages, t[-1]
        prev = self._status_prev
        rate = (rx - prev[0]) / (now_s - prev[1]) if prev is not None and now_s > prev[1] else 0.0
        self._status_prev = (rx, now_s)
        phase, t_s = (tick.ref.phase, tick.t_s) if s.mission_started else ("pre", 0.0)
        line = (f"\r{phase:5s} t={t_s:6.2f}s h={-e.pos_ned_m[2]:6.3f}m "
                f"att=({math.degrees(e.euler_rad[0]):5.1f},{math.degrees(e.euler_rad[1]):5.1f},"
                f"{math.degrees(e.euler_rad[2]):6.1f})deg U=({o.u1_n:5.2f}N,{o.u2_nm:+.3f},{o.u3_nm:+.3f},"
                f"{o.u4_nm:+.3f})Nm rx={rate:4.0f}/s drop={s.codec.stats.rx_dropped} "
                f"sent={s.summary.setpoints_sent} jit={jitter_ms:4.1f}ms"
                + (f" rtt={ts.rtt_ns[-1] * 1e-6:.1f}ms" if ts is not None and ts.rtt_ns else ""))
        sys.stderr.write(line)
        sys.stderr.flush()

    def _warmed(self) -> None:
        """On the wall clock, freeze the heap for the flight (:mod:`flightctl.io.heap`: a full collector pass
        over the warmed process would hold the loop for 40-150 ms or more; thawed in :meth:`_finish`)."""
        self._heap.enter_context(frozen_heap(not self._lockstep))

    def _finish(self) -> None:
        """The summary (:meth:`FlightDriver._finish`) with forwarding's figures; close the .tlog; thaw the heap."""
        self._heap.close()
        super()._finish()
        if self.forwarder is not None:
            self.forwarder.flush()           # the last reads to the ground stations (theirs no longer go on)
            self.session.summary.link["forward"] = self.forwarder.stats()
        if self.tlog is not None:
            self.tlog.close()
        if self.opts.status_line:
            sys.stderr.write("\n")


META_NAME = "flight.meta.json"
#: options a replay needs to run the recorded flight's companion again (flightctl replay)
META_KEYS = ("output", "tau_rate_s", "tick_source", "clock", "dry_run", "profile", "estimator",
             "reorder_s", "param_overrides", "target_system", "target_component", "heartbeat_hz")


def write_meta(path: Path, opts: CompanionOptions, rate_hz: float) -> None:
    """Write the options of a recorded flight next to its .tlog (read back by ``flightctl replay``);
    ``rate_hz``: the control rate flown [Hz] (the params' sim.control_rate_hz)."""
    import json

    d = {k: getattr(opts, k) for k in META_KEYS}
    d["rate_hz"] = float(rate_hz)
    d["param_overrides"] = list(d["param_overrides"])
    d["failsafe"] = asdict(opts.failsafe)
    Path(path).write_text(json.dumps({"format": "flightctl-flight-meta", "version": 1, "options": d}, indent=1))


def summary_dict(summary: FlightSummary) -> dict:
    """The summary as a JSON-ready dict (the study's metric keys at the top level)."""
    d = asdict(summary)
    metrics = d.pop("metrics") or {}
    return {**metrics, **d}
