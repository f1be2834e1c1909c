"""The bundled SITL in the companion's own process: a lockstep :class:`sitl.server.SitlServer` with one memory
link, and the companion-side link object that talks to it.

No socket, no thread: :meth:`InProcessLink.send` hands each datagram to the server, which processes it exactly as
a UDP datagram (in lockstep a setpoint simulates one control period and queues its telemetry), and
:meth:`InProcessLink.recv` returns the queued datagrams one at a time. The bytes are those of a UDP lockstep
flight, so the companion's setpoints are identical (tests/integration/test_inprocess.py); what is saved is the
socket round trip and the thread switch.
"""

from __future__ import annotations

from flightctl.io.link import LinkSpec
from sitl.server import SitlServer

__all__ = ["InProcessLink", "start_in_process"]

_LINK_NAME = "offboard"


class InProcessLink:
    """Companion-side link (the interface of :class:`flightctl.io.link.Link`) to an in-process SITL server.

    Parameters
    ----------
    server : SitlServer
        Started with :meth:`SitlServer.start_in_process`, with a memory link named ``name``.
    name : str
        The memory link's name.
    """

    def __init__(self, server: SitlServer, name: str = _LINK_NAME) -> None:
        self.server = server
        self.name = name
        self.spec = LinkSpec(f"in-process SITL ({name})", 0, "memory")
        self._queue: list[bytes] = []
        self._next = 0

    def fileno(self) -> int:
        """No file descriptor (-1)."""
        return -1

    def wait(self, timeout_s: float) -> None:
        """Nothing to wait for: whatever the SITL sends in reply to a datagram is queued before ``send`` returns."""

    def recv(self, max_bytes: int = 65535) -> bytes:
        """The next datagram the SITL sent (b'' when none)."""
        if self._next >= len(self._queue):
            self._queue, self._next = self.server.memory_output(self.name), 0
            if not self._queue:
                return b""
        data = self._queue[self._next]
        self._next += 1
        return data

    def send(self, data: bytes) -> None:
        """One datagram to the SITL (processed before this returns)."""
        if data:
            self.server.memory_input(self.name, data)

    def close(self) -> None:
        """Close the server (idempotent)."""
        self.server.close()


def start_in_process(cfg, seed: int | None = None, streams: str = "onboard") -> InProcessLink:
    """Create the bundled SITL (lockstep, one memory link with the ``streams`` profile) for ``cfg`` and
    ``seed`` (None = ``sim.seed``), send its telemetry of t = 0, and return the link to it."""
    server = SitlServer(cfg, lockstep=True, speed=0.0, udp_links=[], tcp_port=0, seed=seed, stats_interval_s=0.0,
                        memory_links=[(_LINK_NAME, streams)])
    server.start_in_process()
    return InProcessLink(server, _LINK_NAME)
