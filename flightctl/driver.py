"""What every driver of a :class:`flightctl.session.flight.FlightSession` shares: :class:`FlightDriver`.

The session makes every decision of a flight and does no I/O; a driver owns the time. There are two kinds:
the live and lockstep driver (:class:`flightctl.companion.Companion`: a link, the wall clock or the simulator's
period markers, the .tlog, forwarding, Ctrl-C) and the replay drivers (:mod:`flightctl.replay.driver`: the
recorded records and their times, no link, no clock). Both run the flight the same way, and this base is
that way, with no link, no clock and no file but the per-tick table:

* the session's sequence (``FlightSession.flight``), a generator of ``Wait`` and ``Send`` steps
  (:meth:`FlightDriver._drive`): a Send goes to :meth:`_send`, a Wait to :meth:`_run_for`, which waits in
  lockstep (a tick at each period marker: :meth:`_wait_lockstep`, the same for both kinds) or on the driver's
  clock (:meth:`_wait_wall`, each driver's own);
* the tick (:meth:`_tick`): one snapshot of the driver's time, the tick's time on the autopilot's clock (the
  period marker's, or :class:`flightctl.autopilot_clock.AutopilotClock`'s from TIMESYNC, which a wall-clock
  replay must compute as the live flight did), our HEARTBEAT and TIMESYNC request, ``FlightSession.tick``,
  its packets out and its row into the per-tick table;
* the operator's stops (``stop_requests``, a count) handed to the session at its next step;
* the summary: the autopilot clock's figures, and the table closed.

What a driver provides: ``_snapshot()`` (its time now [us], rounded down to 4 us, the .tlog's resolution),
``_send(data)``, ``_pump(timeout_s)`` (read what came, hand the events to the session, each on a snapshot),
``_wait_wall(seconds, until, what)``, and where it records or checks them, the markers of its decisions
(``_mark_tick``, ``_mark_timeout``, ``_mark_stop``). Times are integer microseconds [us] throughout, timeouts
seconds [s].
"""

from __future__ import annotations

from pathlib import Path

from flightctl.autopilot_clock import LOCKSTEP_SUMMARY, AutopilotClock
from flightctl.autopilots import ardupilot as apm
from flightctl.io.flightlog import FlightTableWriter
from flightctl.mavlink.events import Timesync
from flightctl.safety.failsafe import NOMINAL
from flightctl.session.flight import FlightSession, warm_up
from flightctl.session.options import CompanionError, CompanionOptions, FlightSummary, Send
from flightctl.types import ActuatorSetpoint


class FlightDriver:
    """The flight of one :class:`FlightSession` (module docstring); a subclass owns the time and the I/O.

    Parameters
    ----------
    cfg : Config (flightctl.config).  opts : CompanionOptions.  log : callable taking one line of text.
    session_cls : the FlightSession class (a replay's, with its taps: flightctl.replay.run).
    wall_offset_us : Unix time of the driver's time 0 [us], a multiple of 4 (a replay's time is already the
        records' Unix time: 0).
    now_us : the driver's time at the start [us], a snapshot.
    """

    #: a replay's: every record was delivered (its waits end there); a live flight never ends so
    eof = False
    #: where the autopilot's heartbeat is awaited, for the first progress line
    _device = "the link"

    def __init__(self, cfg, opts: CompanionOptions, log, session_cls, wall_offset_us: int, now_us: int) -> None:
        self.cfg, self.opts, self.log = cfg, opts, log
        self.wall_offset_us = wall_offset_us
        self.session = s = session_cls(cfg, opts, log=log, wall_offset_us=wall_offset_us, now_us=now_us)
        self._in_tick = False
        self._tick_start_us = now_us
        #: snapshot of the first valid message received (a wait's tick schedule restarts there) [us]
        self._first_rx_us = None
        self._lockstep = opts.tick_source == "telemetry"
        #: on the wall clock: the autopilot's clock (TIMESYNC, else the telemetry's), whose answers the driver takes
        self.autopilot_clock = None if self._lockstep else AutopilotClock(
            opts.clock, wall_offset_us, probe_lag_us=int(opts.failsafe.max_link_delay_s * 1e6))
        if self.autopilot_clock is not None:
            s.route(Timesync, self._on_timesync)
        self.stop_requests = 0             # operator stops (SIGINT/SIGTERM), counted by the signal handler
        self.table = None
        if opts.record_dir is not None:
            d = Path(opts.record_dir)
            d.mkdir(parents=True, exist_ok=True)
            self.table = FlightTableWriter(d / opts.table_name)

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

    # ------------------------------------------------------------------------------ what a driver provides
    def _snapshot(self) -> int:
        """The driver's time now [us], rounded down to 4 us (the .tlog's resolution)."""
        raise NotImplementedError

    def _send(self, data: bytes) -> None:
        """Send (or capture) one encoded message; outside a tick, take a snapshot after it."""
        raise NotImplementedError

    def _pump(self, timeout_s: float) -> None:
        """Wait up to timeout_s [s] for input, then hand what came to the session, each read on a snapshot."""
        raise NotImplementedError

    def _wait_wall(self, seconds: float, until, what: str) -> bool:
        """:meth:`_run_for` on the driver's clock: a tick every period
        (:class:`flightctl.session.schedule.TickSchedule`)."""
        raise NotImplementedError

    def _mark_tick(self, t_us: int) -> None:
        """A tick on the wall clock at autopilot time t_us [us]: recorded (live) or checked (a replay)."""

    def _mark_stop(self, n: int) -> None:
        """The session took a new count n of operator stops: recorded by a live driver."""

    def _mark_timeout(self) -> None:
        """A wait on the wall clock expired: a snapshot (a live driver also records it)."""
        if not self._lockstep:
            self.session.now_us = self._snapshot()

    def _flush(self) -> None:
        """Send what the session queued outside a tick or a Send step (FlightSession.outbox)."""
        for data in self.session.take_outbox():
            self._send(data)

    # ------------------------------------------------------------------------------ the tick
    def _tick(self) -> None:
        """One control tick on one snapshot, taken here: on the wall clock the tick marker and our HEARTBEAT and
        TIMESYNC request, then the operator's stops and the session's tick; its packets out, its row to the table."""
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
        finally:
            self._in_tick = False

    def _tick_time_us(self, now_us: int) -> int | None:
        """The autopilot's time of a tick at the snapshot now_us [us] (None: unknown yet): in lockstep the
        period marker's; on the wall clock the autopilot clock's (flightctl.autopilot_clock)."""
        s = self.session
        if self._lockstep:
            return s.lockstep_time_us()
        return self.autopilot_clock.tick_time_us(now_us, s.telemetry_clock_us(now_us),
                                                 s.last_tick[0] if s.last_tick is not None else None)

    def _on_timesync(self, e: Timesync) -> None:
        """A TIMESYNC on the wall clock (routed here by the session): an answer to our request moves the clock."""
        s = self.session
        now = s.now_us
        self.autopilot_clock.on_timesync(e.tc1_ns, e.ts1_ns, now, s.telemetry_clock_us(now))
        s.uplink_us = apm.uplink_delay_us(self.autopilot_clock.timesync.rtt_ns)    # (half the quickest round trip)
        s.link_delay_us = self.autopilot_clock.delay_us()      # (the failsafe's link-delay row, the pre-arm check)
        s.link_round_trips = len(self.autopilot_clock.timesync.rtt_ns)

    # ------------------------------------------------------------------------------ operator stops
    def _collect_stops(self) -> None:
        """At a step (a wait's turn, a tick): the operator's stops to the session if their count changed (a
        replay gives the recorded stops back here)."""
        if self.stop_requests != self.session.stops_seen:
            self._observe_stops()

    def _observe_stops(self) -> None:
        """Hand the operator's stops to the session (they arrive asynchronously, from the signal handler;
        everything decides with the count it took); a new count is marked (:meth:`_mark_stop`)."""
        n = self.stop_requests
        if self.session.take_stops(n):
            self._mark_stop(n)

    def _take_stops(self, what: str) -> None:
        """At a wait's step: the operator's stops to the session, and the error that ends the wait, if one does."""
        s = self.session
        self._collect_stops()
        if s.stops_seen:
            stop = s.stop_check(what)
            if stop is not None:
                raise stop

    # ------------------------------------------------------------------------------ waiting
    def _run_for(self, seconds: float, until=None, what: str = "") -> bool:
        """Pump and tick for up to ``seconds``; return True as soon as ``until()`` holds (a Wait step).

        On the wall clock ``seconds`` is the driver's time. In lockstep it is simulation time (so that the
        same seed gives the same flight), with a guard on the driver's clock of 10x + 5 s in case the simulator
        stalls. An operator stop that ends the wait (``FlightSession.stop_check``) is raised here.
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

    def clock(self) -> float:
        """The driver's clock [s], for the lockstep wait's stall guard only."""
        raise NotImplementedError

    def _wait_lockstep(self, seconds: float, until, what: str) -> bool:
        """:meth:`_run_for` in lockstep: a tick at each period marker. The condition is looked at on entry and
        after each tick only: the simulator's output comes in bursts that end with the period marker, and a
        condition looked at after part of a burst (however much the socket happened to hold) would make the
        flight depend on thread timing. A replay's wait also ends at the recording's end (``eof``)."""
        s = self.session
        start_wall = self.clock()
        start_sim = s.marker_us
        check = True
        while True:
            if self.eof:
                return bool(until is not None and until())    # the recording has ended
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

    # ------------------------------------------------------------------------------ the flight
    def run(self) -> FlightSummary:
        """Fly the mission; return the summary (also on failure, with the reason in ``message``)."""
        s = self.session
        try:
            # numba compiles the kernels once per install (~20 s): before the link matters, not at the first
            # estimator step; the heartbeat wait counts from a snapshot taken after it (a replay's clock has
            # not moved)
            warm_up(self.cfg, self.opts.estimator)
            self._warmed()
            s.now_us = self._snapshot()
            self.log(f"waiting for an autopilot heartbeat on {self._device}")
            self._drive(s.flight())
        finally:
            self._flush()          # (a land command the flight's end decided)
            s.finish()
            self._finish()
        return s.summary

    def _warmed(self) -> None:
        """Called once the kernels are compiled, before the heartbeat wait (the live driver readies the process
        for real time there); nothing here."""

    def _drive(self, steps) -> None:
        """Run the session's steps: a Send to :meth:`_send`, a Wait through :meth:`_run_for` (its result, or the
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

    def _finish(self) -> None:
        """The autopilot clock's figures (TIMESYNC) into the summary; close the table."""
        clock = self.autopilot_clock
        self.session.summary.link["timesync"] = dict(LOCKSTEP_SUMMARY) if clock is None else clock.summary()
        if self.table is not None:
            self.table.close()


__all__ = ["FlightDriver"]
