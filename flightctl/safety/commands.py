"""Safety commands retried until the autopilot's state confirms them (pure and clock-free).

A safety command (land, disarm) is sent over a link that may lose it or its COMMAND_ACK: one lost LAND
once left an ArduPilot vehicle hovering in GUIDED_NOGPS after a 1.5 s blackout, because the command was
sent once. An ACK alone proves little either (it may be lost while the command took effect, or come while
the mode change is refused later). So a :class:`RetriedCommand` is re-sent every ``interval_us`` until the
caller reports the autopilot's *state* confirms it (the HEARTBEAT's mode or armed flag), or until
``timeout_us`` has passed since the first send (bounded total time; then it is ``expired`` and the caller
says so). The interval also rate-limits it: a landed-but-armed vehicle once got a disarm on every control
tick (10 in 30 ms, up to 204 in one flight).
"""

from __future__ import annotations

__all__ = ["RetriedCommand"]

IDLE, PENDING, CONFIRMED, EXPIRED = "idle", "pending", "confirmed", "expired"


class RetriedCommand:
    """One safety command's retry schedule (module docstring).

    Parameters
    ----------
    name : str
        For messages, e.g. 'land'.
    interval_us : int
        Time between two sends [us] (also the rate limit).
    timeout_us : int
        Total time from the first send after which it is given up [us].

    Attributes
    ----------
    state : str
        'idle' (never started), 'pending', 'confirmed' or 'expired'.
    sends : int
        Times it was due (sent) since the last :meth:`start`.
    """

    def __init__(self, name: str, interval_us: int, timeout_us: int) -> None:
        if interval_us <= 0 or timeout_us <= 0:
            raise ValueError("interval_us and timeout_us must be positive")
        self.name = name
        self.interval_us = int(interval_us)
        self.timeout_us = int(timeout_us)
        self.state = IDLE
        self.sends = 0
        self.total_sends = 0
        self._first_us: int | None = None
        self._last_us: int | None = None

    @property
    def pending(self) -> bool:
        """Started and neither confirmed nor expired."""
        return self.state == PENDING

    def start(self, now_us: int) -> bool:
        """Ask for the command at our time now_us [us]. Returns True if it is to be sent now (a new request;
        one already pending keeps its schedule, so that repeated asks do not send more often)."""
        if self.state == PENDING:
            return self.poll(now_us, False)
        self.state, self.sends, self._first_us, self._last_us = PENDING, 0, int(now_us), None
        return self.poll(now_us, False)

    def poll(self, now_us: int, confirmed: bool) -> bool:
        """One look at now_us [us]; confirmed: the autopilot's state shows the command's effect. Returns True
        when the command is to be (re)sent now."""
        if self.state != PENDING:
            return False
        if confirmed:
            self.state = CONFIRMED
            return False
        now_us = int(now_us)
        if now_us - self._first_us >= self.timeout_us:
            self.state = EXPIRED
            return False
        if self._last_us is not None and now_us - self._last_us < self.interval_us:
            return False
        self._last_us = now_us
        self.sends += 1
        self.total_sends += 1
        return True
