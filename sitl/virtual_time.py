"""The bundled SITL on a virtual clock: paced (not lockstep) with its link faults, and a companion-side link
whose "wall time" is a counter, so that a real-time flight, faults and all, is deterministic and runs as fast
as the CPU allows.

Lockstep cannot carry link faults (a lost setpoint would stall both sides) and a real-time flight depends on
the machine's load. Here the SITL runs as its paced server does (one control period per period of wall time,
with :class:`sitl.linkfaults.LinkFaults` on every datagram: latency, jitter, loss, blackout), but "wall time"
is a counter that only moves when the companion waits: the companion's clock, its ``select`` and the SITL's
pacing all read it (give the companion ``clock=link.clock, wall_us=link.wall_us, clock_us=link.clock_us``).
The companion's own computing takes no time. Each datagram to the companion also waits a small seeded random
host delay (``host_jitter_s``), as on a real host, so that TIMESYNC round trips differ.

Faults on top of the SITL's link faults (the test harness's; a campaign uses the link faults only):

* **freeze** ``(start_s, duration_s)``: the SITL process is stopped (SIGSTOP) and continued (SIGCONT): no
  simulation, no output, and the datagrams sent to it wait in its socket buffer until it continues.
  ``freeze_clock='pause'`` is the bundled SITL's behaviour (its paced loop re-bases its schedule, so its clock
  falls behind the wall clock by the freeze); ``'jump'`` is a firmware whose clock is the host's monotonic
  clock (it catches up the missed periods at once, in a burst).
* **kill** at ``kill_s``: the companion is killed (kill -9): :class:`CompanionKilled` is raised in its wait or
  its send; the caller may fly the SITL on (:meth:`VirtualTimeLink.fly_on`).
* **heartbeat loss** ``(start_s, duration_s)``: only the HEARTBEAT messages of the SITL are lost.
* **operator stop** at ``stop_s``: ``on_stop`` (set by the caller: what the companion's SIGINT handler does)
  is called while the companion waits, as a signal arrives during its ``select``, or with ``stop_in='send'``
  as the companion sends (a signal arriving in the middle of its work, e.g. of a tick).
* **chosen uplink loss** ``uplink_drop``: a callable ``f(datagram) -> bool``; a datagram of the companion's
  for which it is true is lost on the way (on top of the SITL's random loss).

Times ``start_s`` / ``kill_s`` / ``stop_s`` count from the moment the vehicle is first seen armed (wall time).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

from flightctl.io.link import LinkSpec
from sitl.server import SitlServer

__all__ = ["VirtualTimeLink", "CompanionKilled", "Truth", "is_heartbeat"]

_LINK = "offboard"
_WALL_EPOCH_US = 1_780_000_000_000_000      # an arbitrary Unix time of the virtual clock's 0 [us]


class CompanionKilled(BaseException):
    """Raised inside the companion's wait when the kill time comes (nothing of the companion runs after it)."""


@dataclass
class Truth:
    """What the simulated vehicle did (the truth, not the companion's estimate)."""

    max_tilt_deg: float = 0.0
    max_alt_m: float = 0.0
    crashes: int = 0
    armed_seen: bool = False
    armed_at_us: int | None = None           # virtual wall time of the first armed step [us]
    final_armed: bool = False
    final_alt_m: float = 0.0
    final_mode: str = ""
    final_tilt_deg: float = 0.0
    max_tilt_after_kill_deg: float = 0.0
    modes: list = field(default_factory=list)   # (wall s, mode, armed) on each change


class VirtualTimeLink:
    """The companion's link (the interface of :class:`flightctl.io.link.Link` plus ``wait``) to a paced bundled
    SITL on a virtual clock (module docstring).

    Parameters
    ----------
    cfg : Config
    seed : int
    freeze : (start_s, duration_s) or None; freeze_clock : 'pause' | 'jump'
    kill_s : float or None (after arming)
    heartbeat_loss : (start_s, duration_s) or None (after arming)
    extra_sources : callables ``f(now_us) -> list of bytes`` of other datagrams to deliver to the companion
        (e.g. a second vehicle's heartbeats); called once per SITL period.
    preamble : datagrams the companion receives before the SITL's first output.
    stop_s : float or None (after arming): an operator stop then (``on_stop``, set by :func:`fly`, does it);
        stop_in : 'wait' | 'send', where the companion is when it comes (module docstring).
    uplink_drop : callable ``f(datagram) -> bool`` or None: the companion's datagrams to lose (module docstring).
    """

    #: the companion must read this link's clocks (``clock``, ``wall_us``, ``clock_us``), not the host's
    virtual_clock = True

    def __init__(self, cfg, seed: int = 1, freeze=None, freeze_clock: str = "pause", kill_s=None,
                 heartbeat_loss=None, extra_sources=(), signing_key: bytes | None = None,
                 host_jitter_s: float = 0.0005, preamble=(), stop_s=None,
                 stop_in: str = "wait", uplink_drop=None) -> None:
        self.server = SitlServer(cfg, lockstep=False, speed=1.0, udp_links=[], tcp_port=0, seed=seed,
                                 stats_interval_s=0.0, memory_links=[(_LINK, "onboard")], signing_key=signing_key)
        self.server.open()
        self.vehicle = self.server.vehicle
        self.period_us = self.vehicle.control_period_us
        self.spec = LinkSpec("virtual-time SITL", 0, "memory")
        self.now_us = 0
        self._next_step_us = self.period_us
        self._rx: list = []
        self._arriving: list = []                # (arrival wall time [us], seq, datagram): the host's own delay
        self._seq = 0
        import numpy as np
        self._rng = np.random.default_rng(seed + 7_000)
        self._host_jitter_us = int(host_jitter_s * 1e6)
        self._uplink_buffer: list = []           # datagrams sent while the SITL is frozen
        self.freeze = freeze
        self.freeze_clock = freeze_clock
        self.kill_s = kill_s
        self.heartbeat_loss = heartbeat_loss
        self.extra_sources = tuple(extra_sources)
        self.killed = False
        self.stop_s = stop_s
        if stop_in not in ("wait", "send"):
            raise ValueError(f"stop_in {stop_in!r}: 'wait' or 'send'")
        self.stop_in = stop_in
        self.uplink_drop = uplink_drop
        self.on_stop = None                      # callable: the operator stop (the signal handler's work)
        self.stop_at_us = None                   # virtual wall time the stop was done [us]
        self.sent: list = []                     # every datagram the companion sent
        self.truth = Truth()
        self._frozen_since = None
        self._kill_wall_us = None
        self._rx.extend(bytes(d) for d in preamble)    # datagrams that come before the SITL's first output
        self.server._after_step()               # telemetry at t = 0
        self._collect()

    # ---------------------------------------------------------------- the companion's interface
    def fileno(self) -> int:
        return -1

    def clock(self) -> float:
        return self.now_us * 1e-6

    def clock_us(self) -> int:
        return self.now_us

    def wall_us(self) -> int:
        return _WALL_EPOCH_US + self.now_us

    def send(self, data: bytes) -> None:
        if self.killed:
            raise CompanionKilled()
        if not data:
            return
        if self.stop_in == "send":
            self._check_stop()
        self.sent.append(bytes(data))
        if self.uplink_drop is not None and self.uplink_drop(bytes(data)):
            return
        if self._frozen():
            self._uplink_buffer.append(bytes(data))
        else:
            self.server.memory_input(_LINK, bytes(data))
            self._collect()

    def recv(self, max_bytes: int = 65535) -> bytes:
        return self._rx.pop(0) if self._rx else b""

    def wait(self, timeout_s: float) -> None:
        """Advance the virtual clock by up to ``timeout_s``, simulating the SITL's periods that come due;
        return early as soon as a datagram is there to read (a ``select`` on the socket)."""
        end_us = self.now_us + max(0, int(timeout_s * 1e6))
        while True:
            self._arrive()
            if self._rx:
                break
            self._check_kill()
            if self.stop_in == "wait":
                self._check_stop()
            nxt = self._next_step_us if not self._arriving else min(self._next_step_us, self._arriving[0][0])
            if nxt > end_us:
                self.now_us = max(self.now_us, end_us)
                self._check_kill()
                return
            self.now_us = max(self.now_us, nxt)
            if self.now_us >= self._next_step_us:
                self._step_due()
        self._check_kill()

    def _arrive(self) -> None:
        q = self._arriving
        while q and q[0][0] <= self.now_us:
            self._rx.append(heapq.heappop(q)[2])

    def close(self) -> None:
        """Close the SITL (idempotent)."""
        self.server.close()

    def fault_counts(self) -> dict:
        """What the SITL's link faults did so far: the companion's datagrams sent (``sent_uplink``), and the
        datagrams lost at random each way and in the blackout (both ways)."""
        f = self.server.faults
        return {"sent_uplink": len(self.sent), "lost_uplink": f.lost_uplink, "lost_downlink": f.lost_downlink,
                "blackout_drops": f.blackout_drops}

    # ---------------------------------------------------------------- after the companion
    def fly_on(self, seconds: float) -> None:
        """Run the SITL alone for ``seconds`` of wall time (after the companion ended or was killed)."""
        end_us = self.now_us + int(seconds * 1e6)
        while self._next_step_us <= end_us:
            self.now_us = self._next_step_us
            self._step_due()
            self._rx.clear()
            self._arriving.clear()
        self.now_us = end_us

    # ---------------------------------------------------------------- internals
    def _since_armed_s(self) -> float | None:
        t0 = self.truth.armed_at_us
        return None if t0 is None else (self.now_us - t0) * 1e-6

    def _frozen(self) -> bool:
        if self.freeze is None:
            return False
        s = self._since_armed_s()
        return s is not None and self.freeze[0] <= s < self.freeze[0] + self.freeze[1]

    def _check_kill(self) -> None:
        if self.kill_s is None or self.killed:
            return
        s = self._since_armed_s()
        if s is not None and s >= self.kill_s:
            self.killed = True
            self._kill_wall_us = self.now_us
            raise CompanionKilled()

    def _check_stop(self) -> None:
        if self.stop_s is None or self.stop_at_us is not None or self.on_stop is None:
            return
        s = self._since_armed_s()
        if s is not None and s >= self.stop_s:
            self.stop_at_us = self.now_us
            self.on_stop()

    def _step_due(self) -> None:
        """The SITL's paced loop at the virtual wall time now (one period is due at ``_next_step_us``)."""
        if self._frozen():
            if self._frozen_since is None:
                self._frozen_since = self.now_us
            self._next_step_us += self.period_us
            return
        missed = 0
        if self._frozen_since is not None:          # continued (SIGCONT)
            missed = (self.now_us - self._frozen_since) // self.period_us
            self._frozen_since = None
            for data in self._uplink_buffer:
                self.server.memory_input(_LINK, data)
            self._uplink_buffer.clear()
            if self.freeze_clock == "pause":
                missed = 0                          # re-based: the SITL's clock now lags the wall clock
        for _ in range(1 + missed):
            srv, v = self.server, self.vehicle
            srv._deliver_due()
            v.step_period()
            srv._after_step()
            self._observe()
        for src in self.extra_sources:
            self._rx.extend(src(self.now_us))      # (at once: the other vehicle's own timing)
        self._collect()
        self._next_step_us += self.period_us

    def _collect(self) -> None:
        out = self.server.memory_output(_LINK)
        if self.heartbeat_loss is not None:
            s = self._since_armed_s()
            if s is not None and self.heartbeat_loss[0] <= s < self.heartbeat_loss[0] + self.heartbeat_loss[1]:
                out = [d for d in out if not is_heartbeat(d)]
        # each datagram reaches the companion after the host's own small random delay (a real host's
        # scheduling and socket latency), so that TIMESYNC round trips differ as on a real link
        for d in out:
            self._seq += 1
            delay = int(self._rng.random() * self._host_jitter_us) if self._host_jitter_us else 0
            heapq.heappush(self._arriving, (self.now_us + delay, self._seq, d))
        self._arrive()

    def _observe(self) -> None:
        v, tr = self.vehicle, self.truth
        ap = v.autopilot
        x = v.dyn.x
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(x[6]) * math.cos(x[7])))))
        alt = -x[2]
        tr.max_tilt_deg = max(tr.max_tilt_deg, tilt)
        tr.max_alt_m = max(tr.max_alt_m, alt)
        tr.crashes = ap.crashes
        if ap.armed and tr.armed_at_us is None:
            tr.armed_at_us = self.now_us
        tr.armed_seen = tr.armed_seen or ap.armed
        if self._kill_wall_us is not None:
            tr.max_tilt_after_kill_deg = max(tr.max_tilt_after_kill_deg, tilt)
        state = (ap.mode.name, ap.armed)
        if not tr.modes or tr.modes[-1][1:] != state:
            tr.modes.append((round(self.now_us * 1e-6, 3), *state))
        tr.final_armed, tr.final_alt_m, tr.final_mode, tr.final_tilt_deg = ap.armed, alt, ap.mode.name, tilt


def is_heartbeat(dgram: bytes) -> bool:
    """A datagram holding one MAVLink 2 (or 1) HEARTBEAT frame (message id 0)."""
    if len(dgram) >= 10 and dgram[0] == 0xFD:
        return dgram[7] == 0 and dgram[8] == 0 and dgram[9] == 0
    if len(dgram) >= 6 and dgram[0] == 0xFE:
        return dgram[5] == 0
    return False
