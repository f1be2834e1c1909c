"""The one MAVLink framer (pure): where a frame starts, how long it is, who sent it, whether its CRC holds.

:func:`scan` says what lies at an offset of a byte buffer: a whole frame with a good CRC, a run of garbage
before the next start marker, a frame the buffer ends inside, a frame with invalid incompat flags, an
unknown message id, or a bad CRC. Every place that splits bytes into frames loops over it: the codec's
:meth:`~flightctl.mavlink.codec.Codec.feed` (datagrams and streams) and
:meth:`~flightctl.mavlink.codec.Codec.feed_packet` (a .tlog record), and the bundled SITL's vehicle endpoint;
each decides how far to move on and what to count, so their counters stay their own. The .tlog scanner,
log-format detection and the replay links read headers with :func:`parse_header`.

It follows pymavlink's own parser (``MAVLink.parse_char``): the same frame length from the header (plus the
13-byte signature when incompat bit 0 is set), the same garbage runs (up to the next 0xFD or 0xFE), and the
CRC is pymavlink's X.25 over the frame after its marker plus the dialect's CRC_EXTRA. Decoding and signature
checks are pymavlink's (``MAVLink.decode``). The frame boundaries are found here rather than by feeding
``parse_char``, because pymavlink's byte loop alone costs more than a whole replay may (docs/performance.md).

v2: ``0xFD len incompat compat seq sysid compid msgid(3)`` + payload + CRC(2) [+ signature(13) when
incompat bit 0]; v1: ``0xFE len seq sysid compid msgid`` + payload + CRC(2).
"""

from __future__ import annotations

from typing import NamedTuple

from pymavlink.generator import mavcrc
from pymavlink.generator.mavcrc import x25crc

#: the CRC-16/MCRF4XX function pymavlink's ``x25crc`` itself calls (fastcrc's), or None when pymavlink runs
#: its pure-Python X.25 (no fastcrc installed); called directly it saves x25crc's object and type checks
_MCRF4XX = getattr(mavcrc, "mcrf4xx", None) if x25crc is getattr(mavcrc, "x25crc_fast", None) else None
#: CRC_EXTRA as the one byte the CRC runs over last
_EXTRA_BYTE = tuple(bytes((i,)) for i in range(256))

MAGIC_V2, MAGIC_V1 = 0xFD, 0xFE


class FrameHeader(NamedTuple):
    """``size`` of the whole frame [bytes], ``msgid``, ``sysid``, ``compid`` and ``header_len`` (10 or 6)."""

    size: int
    msgid: int
    sysid: int
    compid: int
    header_len: int


#: FrameHeader from a tuple of its five fields, without the keyword handling of its ``__new__`` (half the cost
#: of a header read on the per-packet paths)
_new = tuple.__new__


def parse_header(buf, ofs: int = 0) -> FrameHeader | None:
    """The header of the frame whose start marker is at ``buf[ofs]``.

    Returns None when ``buf`` ends inside the header; raises ValueError when ``buf[ofs]`` is not a
    start marker (0xFD or 0xFE). The frame itself may extend past the end of ``buf`` (compare
    ``ofs + size`` with ``len(buf)``).
    """
    n = len(buf)
    if ofs >= n:
        return None
    magic = buf[ofs]
    if magic == MAGIC_V2:
        if ofs + 10 > n:
            return None
        size = 12 + buf[ofs + 1] + (13 if buf[ofs + 2] & 1 else 0)
        return _new(FrameHeader, (size, buf[ofs + 7] | buf[ofs + 8] << 8 | buf[ofs + 9] << 16, buf[ofs + 5],
                                  buf[ofs + 6], 10))
    if magic == MAGIC_V1:
        if ofs + 6 > n:
            return None
        return _new(FrameHeader, (8 + buf[ofs + 1], buf[ofs + 5], buf[ofs + 3], buf[ofs + 4], 6))
    raise ValueError(f"no MAVLink start marker at byte {ofs} (0x{magic:02x})")


def msgid_of(packet) -> int | None:
    """Message id of a raw frame, or None if it is not one (no marker, or shorter than its header)."""
    try:
        h = parse_header(packet)
    except ValueError:
        return None
    return None if h is None else h.msgid


def crc_extras() -> dict:
    """CRC_EXTRA byte of every message id of pymavlink's ardupilotmega v2.0 dialect."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    return {mid: cls.crc_extra for mid, cls in mavlink2.mavlink_map.items()}


def _x25(body: bytes, crc_extra: int) -> int:
    """pymavlink's X.25 CRC over ``body`` and then the CRC_EXTRA byte."""
    if _MCRF4XX is not None:
        return _MCRF4XX(_EXTRA_BYTE[crc_extra], _MCRF4XX(body, 0xFFFF))
    return x25crc(body + bytes((crc_extra,))).crc


def frame_crc(frame_without_crc, crc_extra: int) -> int:
    """X.25 CRC (pymavlink's) of a frame from its start marker to the end of its payload: over every byte
    after the marker, then the message's CRC_EXTRA."""
    return _x25(bytes(frame_without_crc[1:]), crc_extra)


def crc_ok(buf, ofs: int, header_len: int, msgid: int, crcs: dict) -> bool | None:
    """X.25 CRC check (pymavlink's) of the whole frame at ``buf[ofs]`` with header length header_len;
    None when msgid is not in ``crcs`` (:func:`crc_extras`), so the frame cannot be checked."""
    extra = crcs.get(msgid)
    if extra is None:
        return None
    end = ofs + header_len + buf[ofs + 1]
    return _x25(bytes(buf[ofs + 1:end]), extra) == (buf[end] | buf[end + 1] << 8)


#: what :func:`scan` found
FRAME, GARBAGE, PARTIAL, BAD_FLAGS, UNKNOWN, BAD_CRC = range(6)
SCAN_NAMES = ("frame", "garbage", "partial", "bad incompat flags", "unknown message id", "bad CRC")


def scan(buf, ofs: int, n: int, crcs: dict | None) -> tuple:
    """What lies at ``buf[ofs:n]``: ``(what, size, msgid, sysid, header_len)``.

    Parameters
    ----------
    buf : bytes-like
        The bytes; only ``buf[ofs:n]`` is looked at (``ofs < n``).
    ofs, n : int
        Start and end offsets [bytes].
    crcs : dict or None
        CRC_EXTRA by message id (:func:`crc_extras`); None: the frame's CRC was checked already (a .tlog
        record its reader validated), so neither the CRC nor the id is checked.

    Returns
    -------
    tuple
        ``what`` is one of

        * GARBAGE: ``size`` bytes up to the next start marker (or the end); the other fields are -1;
        * PARTIAL: the buffer ends inside the frame; ``size`` is ``n - ofs``; msgid, sysid and
          header_len are -1 when it ends inside the header itself;
        * BAD_FLAGS: a v2 frame whose incompat flags have a bit other than "signed";
        * UNKNOWN: a message id with no CRC_EXTRA in ``crcs`` (its CRC cannot be checked);
        * BAD_CRC: the CRC does not match;
        * FRAME: a whole frame with a good CRC (or an unchecked one, ``crcs`` None).

        For the last four ``size`` is the frame's length from its header [bytes] (the whole frame is in
        the buffer for UNKNOWN, BAD_CRC and FRAME) and header_len is 10 (v2) or 6 (v1).
    """
    magic = buf[ofs]
    if magic == MAGIC_V2:
        if ofs + 10 > n:
            return PARTIAL, n - ofs, -1, -1, -1
        flags = buf[ofs + 2]
        size = 12 + buf[ofs + 1] + (13 if flags & 1 else 0)
        msgid = buf[ofs + 7] | buf[ofs + 8] << 8 | buf[ofs + 9] << 16
        sysid, hlen = buf[ofs + 5], 10
        if flags & 0xFE:
            return BAD_FLAGS, size, msgid, sysid, hlen
    elif magic == MAGIC_V1:
        if ofs + 6 > n:
            return PARTIAL, n - ofs, -1, -1, -1
        size, msgid, sysid, hlen = 8 + buf[ofs + 1], buf[ofs + 5], buf[ofs + 3], 6
    else:
        j2, j1 = buf.find(b"\xfd", ofs + 1, n), buf.find(b"\xfe", ofs + 1, n)
        j = (n if j1 < 0 else j1) if j2 < 0 else (j2 if j1 < 0 or j2 < j1 else j1)
        return GARBAGE, j - ofs, -1, -1, -1
    if ofs + size > n:
        return PARTIAL, n - ofs, msgid, sysid, hlen
    if crcs is None:
        return FRAME, size, msgid, sysid, hlen
    extra = crcs.get(msgid)
    if extra is None:
        return UNKNOWN, size, msgid, sysid, hlen
    end = ofs + hlen + buf[ofs + 1]
    if _x25(bytes(buf[ofs + 1:end]), extra) != (buf[end] | buf[end + 1] << 8):
        return BAD_CRC, size, msgid, sysid, hlen
    return FRAME, size, msgid, sysid, hlen
