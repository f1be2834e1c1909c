"""Link fault model: datagram loss per direction, added latency with jitter, and a blackout window.

Pure and seeded: decisions depend only on the generator passed in and the order of the calls; time is
simulation time in integer microseconds. For each datagram, :meth:`LinkFaults.uplink` (client -> vehicle)
or :meth:`LinkFaults.downlink` (vehicle -> client) returns the simulation time at which it is delivered, or
``None`` if it is lost:

* inside the blackout window ``[blackout_start_s, blackout_start_s + blackout_duration_s)`` everything is lost;
* otherwise it is lost with probability ``uplink_loss`` / ``downlink_loss``;
* otherwise it is delivered after ``latency_s + U(0, jitter_s)`` (jitter may reorder datagrams, as on a real
  network).
"""

from __future__ import annotations

import numpy as np

__all__ = ["LinkFaults"]

_BLOCK = 4096


class LinkFaults:
    """Per-datagram link faults (module docstring).

    Parameters
    ----------
    faults_cfg : SitlFaultsConfig (flightctl.config)
        ``uplink_loss``, ``downlink_loss`` [-], ``latency_s``, ``jitter_s``, ``blackout_start_s``,
        ``blackout_duration_s`` [s].
    rng : numpy.random.Generator
        Seeded generator (used only when loss or jitter is configured).

    Attributes
    ----------
    lost_uplink, lost_downlink, blackout_drops : int
        Datagrams lost by random loss (per direction) and by the blackout.
    """

    def __init__(self, faults_cfg, rng: np.random.Generator) -> None:
        self.uplink_loss = float(faults_cfg.uplink_loss)
        self.downlink_loss = float(faults_cfg.downlink_loss)
        self.latency_us = int(round(faults_cfg.latency_s * 1e6))
        self.jitter_us = int(round(faults_cfg.jitter_s * 1e6))
        self.blackout_start_us = int(round(faults_cfg.blackout_start_s * 1e6))
        self.blackout_end_us = self.blackout_start_us + int(round(faults_cfg.blackout_duration_s * 1e6))
        self._rng = rng
        self._buf: list[float] = []
        self._i = 0
        self.lost_uplink = 0
        self.lost_downlink = 0
        self.blackout_drops = 0

    @property
    def active(self) -> bool:
        """Whether any fault is configured."""
        return bool(self.uplink_loss or self.downlink_loss or self.latency_us or self.jitter_us
                    or self.blackout_end_us > self.blackout_start_us)

    def in_blackout(self, t_us: int) -> bool:
        """Whether ``t_us`` [us] lies in the blackout window."""
        return self.blackout_start_us <= t_us < self.blackout_end_us

    def _uniform(self) -> float:
        if self._i >= len(self._buf):
            self._buf = self._rng.random(_BLOCK).tolist()
            self._i = 0
        u = self._buf[self._i]
        self._i += 1
        return u

    def _decide(self, t_us: int, loss: float) -> int | None:
        if self.in_blackout(t_us):
            self.blackout_drops += 1
            return None
        if loss and self._uniform() < loss:
            return None
        delay = self.latency_us
        if self.jitter_us:
            delay += int(self._uniform() * self.jitter_us)
        return t_us + delay

    def uplink(self, t_us: int) -> int | None:
        """Delivery time [us] of a datagram received at ``t_us``, or None if lost."""
        out = self._decide(t_us, self.uplink_loss)
        if out is None and not self.in_blackout(t_us):
            self.lost_uplink += 1
        return out

    def downlink(self, t_us: int) -> int | None:
        """Delivery time [us] of a datagram sent at ``t_us``, or None if lost."""
        out = self._decide(t_us, self.downlink_loss)
        if out is None and not self.in_blackout(t_us):
            self.lost_downlink += 1
        return out
