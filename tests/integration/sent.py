"""What the companion sent, read back from a flight's .tlog (which records every datagram it sends, and
its own tick/timeout/stop markers: TIMESYNC with a negative tc1, which it never transmits)."""

from __future__ import annotations

from pathlib import Path

from flightctl.companion import COMPANION_SYSID


def sent_by_companion(tlog: Path) -> list:
    """Every message in ``tlog`` whose source is the companion's system id, as ``(type, command)`` pairs
    (``command``: a COMMAND_LONG's command id, else None)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    out = []
    while True:
        m = log.recv_match()
        if m is None:
            return out
        if m.get_type() == "TIMESYNC" and m.tc1 < 0:
            continue                      # the companion's own markers in its .tlog, never transmitted
        if m.get_type() != "BAD_DATA" and m.get_srcSystem() == COMPANION_SYSID:
            out.append((m.get_type(), getattr(m, "command", None) if m.get_type() == "COMMAND_LONG" else None))


def assert_only_telemetry_requests(tlog: Path) -> None:
    """A dry run sends the SET_MESSAGE_INTERVAL requests (COMMAND_LONG 511) and nothing else."""
    sent = sent_by_companion(tlog)
    assert sent, "the dry run sent no telemetry request"
    assert set(sent) == {("COMMAND_LONG", 511)}, sorted(set(sent))
