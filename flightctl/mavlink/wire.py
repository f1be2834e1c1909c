"""The MAVLink frame header, read from raw bytes (pure): where a frame starts, how long it is, who sent it.

One reader for every place that splits bytes into frames without decoding them: the .tlog scanner,
log-format detection, the replay links and the codec's whole-frame fast paths, and the frame CRC check
they share (pymavlink's X.25 CRC with the dialect's CRC_EXTRA). Decoding and signatures stay with
pymavlink.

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
