"""The offboard companion's driver: fly a :class:`flightctl.session.flight.FlightSession` over a MAVLink link.

The session makes every decision of the flight (the sequence, the tick, the failsafe) and does no I/O; this
module is the only place of the flight that reads the clock, waits on the link, writes the .tlog and the
per-tick table, and prints the status line. It runs the session's sequence (``FlightSession.flight``), a
generator of ``Wait`` and ``Send`` steps: a Send goes to the link (and the .tlog); a Wait pumps and ticks until
its condition holds or its time is up (:meth:`Companion._run_for`).

What ticks (``opts.tick_source``):

* ``'wall'``: the wall clock at ``rate_hz`` (a real vehicle, the SITL in real time). Each tick is stamped with
  the autopilot's time from TIMESYNC exchanges (one request a second; :class:`TimesyncEstimator`) or, with
  ``clock='telemetry'`` or before the first reply, from the newest telemetry timestamp plus its age.
* ``'telemetry'``: lockstep, the simulator's end-of-period marker (docs/sitl.md); waits are measured in
  simulation time, so a lockstep flight is deterministic.

A replay (:mod:`flightctl.replay.driver`) is a driver of its own built on this one: it shares the sequence
runner, the tick and the table, and replaces the clock, the link and the waits with the recorded records and
their times, so that a recording is checked packet for packet (docs/replay.md). Either way the core is fed the
message timestamps, never the arrival time.

Operator stops (Ctrl-C, SIGTERM): the signal handler only counts them (``stop_requests``); the driver hands the
count to the session at its next step, which lands or hands back (``FlightSession.take_stops``).
"""

from __future__ import annotations

import math
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Protocol, runtime_checkable

from flightctl.autopilot_clock import LOCKSTEP_SUMMARY, AutopilotClock
from flightctl.autopilots import ardupilot as apm
from flightctl.io.clock import monotonic, wait_readable
from flightctl.io.clock import wall_us as unix_us
from flightctl.io.flightlog import FlightTableWriter
from flightctl.io.link import LinkSpec
from flightctl.io.tlog import TlogWriter
from flightctl.mavlink.events import Timesync
from flightctl.safety.failsafe import NOMINAL
from flightctl.session.flight import _EVENT_HANDLERS, _SAMPLES, FlightSession, flight_core, warm_up  # noqa: F401
from flightctl.session.options import (ALTITUDE_SOURCES, ATTITUDE_OUTPUT_GAINS, CLOCKS, COMPANION_SYSID,  # noqa: F401
                                       GUID_TIMEOUT_S, IMU_FALLBACK_STREAMS_US, LANDED_ON_GROUND,
                                       MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE,
                                       MAV_CMD_SET_MESSAGE_INTERVAL, MAV_RESULT_ACCEPTED, OUTPUTS, REANCHOR_DRIFT_M,
                                       STREAMS_US, VEHICLE_TYPES, CompanionError, CompanionOptions, FlightSummary,
                                       HandbackError, OperatorExit, OutputRefused, Send, TargetError, Wait,
                                       needed_telemetry, streams_for)
from flightctl.session.schedule import TickSchedule
from flightctl.types import ActuatorSetpoint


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


class Companion:
    """One flight over a :class:`Link`: the driver of a :class:`FlightSession` (module docstring).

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
    session_cls : the FlightSession class (a replay's, with its taps: flightctl.replay.driver).

    Time on a live link: the clock is read once per received datagram, once per control tick and once after
    each packet sent outside a tick (a *snapshot*, in whole microseconds rounded down to 4 us, the .tlog's
    resolution); everything the session decides then uses that snapshot, and the .tlog records carry it
    (Unix time = snapshot + a fixed offset). A replay of the .tlog therefore sees exactly the times the live
    companion decided with (docs/replay.md).
    """

    def __init__(self, cfg, link, opts: CompanionOptions = CompanionOptions(), clock=monotonic,
                 wall_us=unix_us, log=print, clock_us=None, forwarder=None,
                 session_cls=FlightSession) -> None:
        self.cfg, self.link, self.opts = cfg, link, opts
        self.clock, self.wall_us, self.log = clock, wall_us, log
        self._clock_us = clock_us if clock_us is not None else (lambda: int(clock() * 1e6))
        now = self._snapshot()
        #: Unix time of clock 0 [us], a multiple of 4 so that tlog times are exactly offset + snapshot
        self.wall_offset_us = (int(wall_us()) - now) & ~3
        #: lockstep: Unix time of simulated time 0 in the .tlog (the flight's start) [us]
        self._sim_epoch_us = (self.wall_offset_us + now) & ~3
        self.session = s = session_cls(cfg, opts, log=log, wall_offset_us=self.wall_offset_us, now_us=now)
        self._in_tick = False
        self._tick_start_us = now
        #: clock snapshot of the first valid message received (the .tlog's first record) [us]
        self._first_rx_us = None
        spec = None if link is None else link.spec          # (a replay driver has no link)
        self._device = "the link" if spec is None else spec.device
        self._datagrams = spec is not None and spec.kind in ("udpin", "udpout", "memory")
        self._link_waits = isinstance(link, WaitingLink)
        self._accept_peer = link.accept_peer if isinstance(link, PeerLink) else None
        self.forwarder = forwarder
        self._lockstep = opts.tick_source == "telemetry"
        #: a live link: the autopilot's clock (TIMESYNC, else the telemetry's), whose answers the driver takes
        self.autopilot_clock = None if self._lockstep else AutopilotClock(
            opts.clock, self.wall_offset_us, probe_lag_us=int(opts.failsafe.max_link_delay_s * 1e6))
        if self.autopilot_clock is not None:
            s.route(Timesync, self._on_timesync)
        self.stop_requests = 0             # operator stops (SIGINT/SIGTERM), counted by the signal handler
        self._status_prev = None           # (messages received, tick time [s]) at the last status line
        self.table = self.tlog = None
        if opts.record_dir is not None:
            d = Path(opts.record_dir)
            d.mkdir(parents=True, exist_ok=True)
            self.table = FlightTableWriter(d / opts.table_name)
            if opts.record_tlog:
                self.tlog = TlogWriter(d / "flight.tlog", max_bytes=opts.tlog_max_bytes)
                write_meta(d / META_NAME, opts, rate_hz=s.rate_hz)
                s.codec.on_message_bytes = lambda b: self.tlog.write(b, self._tlog_time_us())

    # the session's state, read by the CLI, the API and the tests
    core = property(lambda self: self.session.core)
    summary = property(lambda self: self.session.summary)
    hb = property(lambda self: self.session.hb)
    codec = property(lambda self: self.session.codec)
    clock_lag_us = property(lambda self: self.autopilot_clock.lag_us if self.autopilot_clock is not None else [])
    mission_t0_us = property(lambda self: self.session.mission_t0_us)
    last_t_us = property(lambda self: self.session.last_t_us)
    mission_started = property(lambda self: self.session.mission_started)
    period_s = property(lambda self: self.session.period_s)

    # ------------------------------------------------------------------------------ link I/O
    def _send(self, data: bytes) -> None:
        """Send (and record) one encoded message; outside a tick, take a clock snapshot after it."""
        self.link.send(data)
        if not self._in_tick:
            self.session.now_us = self._snapshot()
        if self.tlog is not None:
            self.tlog.write(data, self._tlog_time_us())

    def _flush(self) -> None:
        """Send what the session queued outside a tick or a Send step (FlightSession.outbox)."""
        for data in self.session.take_outbox():
            self._send(data)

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
        """One control tick on one clock snapshot, taken here: the tick marker and our HEARTBEAT and TIMESYNC
        request (a live link), the operator's stops, then the session's tick; its packets to the link."""
        s = self.session
        s.now_us = now = self._snapshot()
        self._tick_start_us = now
        self._in_tick = True
        try:
            t_us = self._tick_time_us(now)     # (the same all through the tick: one snapshot, no events)
            if t_us is not None and not self._lockstep:
                self._mark_tick(t_us)
                s.link_upkeep()
                if s.hb is not None and not self.opts.dry_run:
                    # measure the link: one TIMESYNC request a second, more while the telemetry looks late
                    # (its answer: _on_timesync)
                    ts1_ns = self.autopilot_clock.request(now, s.telemetry_clock_us(now))
                    if ts1_ns is not None:
                        s.emit(s.codec.timesync(0, ts1_ns))
                self._flush()
            self._collect_stops()
            packets, record = s.tick(now, t_us)
            for data in packets:
                self._send(data)
            if record is not None and self.table is not None:
                tick, sp, state = record
                thrust = 0.0 if isinstance(sp, ActuatorSetpoint) else sp.thrust_norm   # (actuators: no thrust field)
                self.table.write(tick.t_s, tick.est, tick.ref, tick.out, thrust, tick.ref.phase,
                                 state if state != NOMINAL else "", sp=sp, t_autopilot_us=tick.est.t_us)
            if self.opts.status_line and s.last_setpoint is not None and len(s.record.tick_times) % 20 == 0:
                self._status(s.last_tick[1], s.last_setpoint)
        finally:
            self._in_tick = False
        if self.forwarder is not None:
            self._forward()

    def _tick_time_us(self, now_us: int) -> int | None:
        """The autopilot's time of a tick at the snapshot now_us [us] (None: unknown yet): in lockstep the
        period marker's; on a live link the autopilot clock's (flightctl.autopilot_clock)."""
        s = self.session
        if self._lockstep:
            return s.lockstep_time_us()
        return self.autopilot_clock.tick_time_us(now_us, s.telemetry_clock_us(now_us),
                                                 s.last_tick[0] if s.last_tick is not None else None)

    def _on_timesync(self, e: Timesync) -> None:
        """A TIMESYNC on a live link (routed here by the session): an answer to our request moves the clock."""
        s = self.session
        now = s.now_us
        self.autopilot_clock.on_timesync(e.tc1_ns, e.ts1_ns, now, s.telemetry_clock_us(now))
        s.uplink_us = apm.uplink_delay_us(self.autopilot_clock.timesync.rtt_ns)    # (half the quickest round trip)
        s.link_delay_us = self.autopilot_clock.delay_us()      # (the failsafe's link-delay row, the pre-arm check)
        s.link_round_trips = len(self.autopilot_clock.timesync.rtt_ns)

    def _mark_tick(self, t_us: int) -> None:
        """Write a tick marker into the .tlog (not sent): on the wall clock, the replay needs to know when
        each tick ran, and its time (the record's) and t_us (the marker's ts1) say exactly that (a replay
        checks its tick against the recorded marker here instead)."""
        if self.tlog is not None:        # encoded only when recording (pymavlink's pack costs ~25 us)
            self.tlog.write(self.session.codec.tick_marker(t_us), self.wall_offset_us + self.session.now_us)

    def _collect_stops(self) -> None:
        """At a step (a wait's turn, a tick): the operator's stops to the session if their count changed (a
        replay gives the recorded stops back here)."""
        if self.stop_requests != self.session.stops_seen:
            self._observe_stops()

    def _observe_stops(self) -> None:
        """Hand the operator's stops to the session (they arrive asynchronously, from the signal handler;
        everything decides with the count it took); where it takes a new count, a stop marker goes into the
        .tlog (not sent), where a replay finds it again."""
        n = self.stop_requests
        s = self.session
        if s.take_stops(n) and self.tlog is not None:
            if not self._in_tick:
                s.now_us = self._snapshot()
            self.tlog.write(s.codec.stop_marker(n), self._tlog_time_us())

    def _mark_timeout(self) -> None:
        """A wait on the wall clock expired: take a clock snapshot and write a timeout marker into the
        .tlog (not sent), so that a replay expires the same wait at the same point."""
        if self._lockstep:
            return
        s = self.session
        s.now_us = self._snapshot()
        if self.tlog is not None:
            self.tlog.write(s.codec.timeout_marker(), self.wall_offset_us + s.now_us)

    # ------------------------------------------------------------------------------ waiting
    def _run_for(self, seconds: float, until=None, what: str = "") -> bool:
        """Pump and tick for up to ``seconds``; return True as soon as ``until()`` holds (a Wait step).

        On a live link ``seconds`` is wall time. In lockstep it is simulation time (so that the same
        seed gives the same flight), with a wall-clock guard of 10x + 5 s in case the simulator stalls.
        An operator stop that ends the wait (``FlightSession.stop_check``) is raised here.
        """
        s = self.session
        if until is not None:
            cond = until

            def until():
                held = cond()
                if s.outbox:       # (what the condition decided to send, e.g. a new altitude stream request)
                    self._flush()
                return held
        if self._lockstep:
            return self._wait_lockstep(seconds, until, what)
        return self._wait_wall(seconds, until, what)

    def _take_stops(self, what: str) -> None:
        """At a wait's step: the operator's stops to the session, and the error that ends the wait, if one does."""
        s = self.session
        self._collect_stops()
        if s.stops_seen:
            stop = s.stop_check(what)
            if stop is not None:
                raise stop

    def _wait_lockstep(self, seconds: float, until, what: str) -> bool:
        """:meth:`_run_for` in lockstep: a tick at each period marker. The condition is looked at on entry and
        after each tick only: the simulator's output comes in bursts that end with the period marker, and a
        condition looked at after part of a burst (however much the socket happened to hold) would make the
        flight depend on thread timing."""
        s = self.session
        start_wall = self.clock()
        start_sim = s.marker_us
        check = True
        while True:
            self._take_stops(what)
            if check and until is not None and until():
                return True
            if start_sim is None:
                start_sim = s.marker_us
            if start_sim is not None and s.marker_us - start_sim >= seconds * 1e6:
                return False
            if self.clock() - start_wall >= 10.0 * seconds + 5.0:
                return False
            self._pump(0.005)
            check = False
            if s.marker_pending:
                s.marker_pending = False
                self._tick()
                check = True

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
    def run(self) -> FlightSummary:
        """Fly the mission; return the summary (also on failure, with the reason in ``message``)."""
        s = self.session
        try:
            # numba compiles the kernels once per install (~20 s): before the link matters, not at the first
            # estimator step; the heartbeat wait counts from a snapshot taken after it (a replay's clock has
            # not moved)
            warm_up(self.cfg, self.opts.estimator)
            s.now_us = self._snapshot()
            self.log(f"waiting for an autopilot heartbeat on {self._device}")
            self._drive(s.flight())
        finally:
            self._flush()          # (a land command the flight's end decided)
            s.finish()
            self._finish()
        return s.summary

    def _drive(self, steps) -> None:
        """Run the session's steps: a Send to the link, a Wait through :meth:`_run_for` (its result, or the
        operator stop that ended it, back into the sequence)."""
        result, thrown = None, None
        while True:
            try:
                step = steps.send(result) if thrown is None else steps.throw(thrown)
            except StopIteration:
                return
            result = thrown = None
            self._flush()
            if type(step) is Send:
                if step.request or not self.opts.dry_run:     # (a dry run sends telemetry requests only)
                    self._send(step.data)
                continue
            try:
                result = self._run_for(step.timeout_s, step.until, step.what)
            except CompanionError as exc:
                thrown = exc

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

    def _finish(self) -> None:
        """The link's own figures (the clock's TIMESYNC, forwarding) into the summary; close the .tlog and the table."""
        clock = self.autopilot_clock
        self.session.summary.link["timesync"] = dict(LOCKSTEP_SUMMARY) if clock is None else clock.summary()
        if self.forwarder is not None:
            self.forwarder.flush()           # the last reads to the ground stations (theirs no longer go on)
            self.session.summary.link["forward"] = self.forwarder.stats()
        for w in (self.table, self.tlog):
            if w is not None:
                w.close()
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
