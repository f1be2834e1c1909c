"""Flight-log format from the file's first bytes (magic), not its name."""

from __future__ import annotations

import struct
from pathlib import Path

from flightctl.io.tlog import T_MIN_US, T_MAX_US
from flightctl.mavlink.wire import parse_header

ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_HEAD = b"\xa3\x95"
DATAFLASH_FMT_TYPE = 0x80          # the first message of a DataFlash log is an FMT (89 bytes)
DATAFLASH_FMT_LEN = 89
_PROBE = 1024


def _tlog_record(buf: bytes, pos: int) -> int | None:
    """End of the tlog record (8-byte big-endian Unix time [us] + MAVLink packet) at ``pos``, or None."""
    if pos + 9 > len(buf):
        return None
    (t_us,) = struct.unpack_from(">Q", buf, pos)
    if not T_MIN_US <= t_us <= T_MAX_US:       # plausible record times: 2000 .. 2100
        return None
    try:
        h = parse_header(buf, pos + 8)
    except ValueError:
        return None
    return None if h is None else pos + 8 + h.size


def detect_bytes(head: bytes, file_size: int | None = None) -> str | None:
    """Format of a log from its first bytes: 'ulog', 'dataflash', 'tlog' or None.

    * ULog: b'ULog' 0x01 0x12 0x35 at offset 0;
    * DataFlash (binary): 0xA3 0x95 and the FMT type 0x80 at offset 0, and the next message's
      0xA3 0x95 at offset 89 (when the file is that long);
    * tlog: a plausible (2000..2100) big-endian microsecond Unix time, then 0xFD or 0xFE at byte 8;
      the next record must parse the same way, unless the first one ends the file (or the probe).
    """
    size = len(head) if file_size is None else file_size
    if head[:7] == ULOG_MAGIC:
        return "ulog"
    if head[:2] == DATAFLASH_HEAD and len(head) >= 3 and head[2] == DATAFLASH_FMT_TYPE:
        if size <= DATAFLASH_FMT_LEN + 2 or head[DATAFLASH_FMT_LEN:DATAFLASH_FMT_LEN + 2] == DATAFLASH_HEAD:
            return "dataflash"
        return None
    end = _tlog_record(head, 0)
    if end is not None:
        if end == size:
            return "tlog"                 # a single record
        if end + 9 > len(head) and end < size:
            return None                   # cannot check the next record within the probe
        if _tlog_record(head, end) is not None:
            return "tlog"
    return None


def detect_format(path) -> str | None:
    """'tlog' | 'ulog' | 'dataflash' | None for the file at ``path``, from its content (magic bytes).

    None for an empty, unreadable or unrecognised file (see :func:`detect_bytes` for the rules).
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        with open(p, "rb") as f:
            head = f.read(_PROBE)
    except OSError:
        return None
    if not head:
        return None
    return detect_bytes(head, size)
