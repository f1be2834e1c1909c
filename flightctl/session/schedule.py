"""The tick schedule of a wait: when the next control tick is due [us of the driver's clock].

Every driver's wait (the live one, :meth:`flightctl.companion.Companion._wait_wall`, and the replays',
:mod:`flightctl.replay.driver`) ticks on this one schedule, so that a replay computes the very ticks the live
flight computed:

* it counts in integer microseconds from the wait's first clock snapshot, one control period per tick;
* a wait that began before anything was received restarts its schedule at the first message (:meth:`anchor`):
  the clock before it is in no record, so a replay could not know the phase of ticks counted from it (and
  ticks with no telemetry do nothing);
* a driver that fell behind by more than a period resumes from the late tick's start instead of bursting the
  missed ticks (:meth:`ticked`).

Pure: no clock is read here; the driver passes its times in.
"""

from __future__ import annotations


class TickSchedule:
    """One wait's tick schedule (module docstring).

    Parameters
    ----------
    start_us : the wait's first clock snapshot [us]; period_us : the control period [us];
    anchored : whether anything has been received yet (False: :meth:`anchor` restarts the schedule).
    """

    __slots__ = ("next_us", "period_us", "anchored")

    def __init__(self, start_us: int, period_us: int, anchored: bool) -> None:
        self.next_us = start_us          #: when the next tick is due [us]
        self.period_us = period_us
        self.anchored = anchored

    def anchor(self, first_rx_us: int | None) -> None:
        """Restart an unanchored schedule at the first message's snapshot ``first_rx_us`` [us] (None: nothing
        received yet, no change)."""
        if not self.anchored and first_rx_us is not None:
            self.next_us, self.anchored = first_rx_us, True

    def ticked(self, tick_start_us: int) -> None:
        """A tick has run whose clock snapshot was ``tick_start_us`` [us]: the next is one period later, or at
        that snapshot if the schedule had fallen more than a period behind it (no burst of missed ticks)."""
        self.next_us += self.period_us
        if self.next_us < tick_start_us - self.period_us:
            self.next_us = tick_start_us
