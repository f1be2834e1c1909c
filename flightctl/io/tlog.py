"""MAVLink telemetry log (.tlog) writer with a size cap and rotation, and a record reader.

Format (the de-facto standard of MAVProxy, QGroundControl and pymavlink): a sequence of records, each
an 8-byte big-endian Unix timestamp in microseconds followed by one raw MAVLink packet (v1 or v2,
signed or not). There is no header and no direction flag, so received and sent packets share one log.
pymavlink reads such a file back with ``mavutil.mavlink_connection('flight.tlog')`` (memory-mapped
``mavmmaplog``) and ``recv_match()``; each message's ``_timestamp`` is the record time in seconds.

Notes on pymavlink's reader:

* it takes the low two bits of the timestamp as a link id (``msg._link = t_us & 3``), and its own
  writer clears them (``usec & ~3``); :meth:`TlogWriter.write` does the same and ORs in ``link_id``;
* it fails on a truncated last record, so records are written whole (one ``write`` each) and a file
  is rotated only between records;
* reading a MAVLink 2 log switches ``mavutil``'s process-global dialect to v2.0 (it sets
  ``os.environ['MAVLINK20']``).

The validating reader (:func:`scan_tlog`) checks the times and framing of runs of valid records with a
small numba kernel (:func:`_valid_run`: the same checks) and their CRCs with pymavlink's, and every other
record record by record in Python.

The writer reads no clock: the caller passes ``wall_time_us``. Files are ``flight.tlog`` (current),
then ``flight.1.tlog`` (newest rotated) .. ``flight.<keep>.tlog`` (oldest); each file holds at most
``max_bytes``, so the log never takes more than ``(keep + 1) * max_bytes`` on disk.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np

from flightctl.jit import JIT, jit
from flightctl.mavlink.wire import crc_extras, crc_ok, parse_header

_TS = struct.Struct(">Q")
MAX_PACKET_BYTES = 280            # MAVLink 2: 10 header + 255 payload + 2 CRC + 13 signature
MAX_RECORD_BYTES = _TS.size + MAX_PACKET_BYTES


def rotated_path(path: Path, index: int) -> Path:
    """Path of rotated file ``index`` (>= 1): ``flight.tlog`` -> ``flight.<index>.tlog``."""
    return path.with_name(f"{path.stem}.{index}{path.suffix}")


class TlogWriter:
    """Append timestamped MAVLink packets to a .tlog, rotating at a size cap.

    Parameters
    ----------
    path : str or Path
        Current log file, e.g. ``logs/flight.tlog`` (truncated on open; its directory must exist).
    max_bytes : int
        Cap per file [bytes], at least :data:`MAX_RECORD_BYTES` (288).
    keep : int
        Rotated files kept besides the current one (0 = none: the log restarts when full).
    """

    def __init__(self, path, max_bytes: int, keep: int = 3) -> None:
        if max_bytes < MAX_RECORD_BYTES:
            raise ValueError(f"max_bytes must be >= {MAX_RECORD_BYTES} (one record), got {max_bytes}")
        if keep < 0:
            raise ValueError(f"keep must be >= 0, got {keep}")
        self.path = Path(path)
        self.max_bytes = int(max_bytes)
        self.keep = int(keep)
        self.bytes_in_file = 0
        self.total_bytes = 0
        self.records = 0
        self.rotations = 0
        self._f = open(self.path, "wb")

    def write(self, packet: bytes, wall_time_us: int, link_id: int = 0) -> None:
        """Append one record.

        Parameters
        ----------
        packet : bytes
            One complete raw MAVLink packet (<= 280 bytes).
        wall_time_us : int
            Unix time of the packet [us]; the low two bits are replaced by ``link_id``.
        link_id : int
            0..3, pymavlink's per-record link number.
        """
        if self._f is None:
            raise ValueError(f"{self.path}: write on a closed TlogWriter")
        if not 0 < len(packet) <= MAX_PACKET_BYTES:
            raise ValueError(f"a MAVLink packet is 1..{MAX_PACKET_BYTES} bytes, got {len(packet)}")
        if not 0 <= link_id <= 3:
            raise ValueError(f"link_id must be 0..3, got {link_id}")
        record = _TS.pack((int(wall_time_us) & ~3) | link_id) + bytes(packet)
        if self.bytes_in_file + len(record) > self.max_bytes:
            self._rotate()
        self._f.write(record)
        self.bytes_in_file += len(record)
        self.total_bytes += len(record)
        self.records += 1

    def _rotate(self) -> None:
        self._f.close()
        if self.keep == 0:
            os.remove(self.path)
        else:
            oldest = rotated_path(self.path, self.keep)
            if oldest.exists():
                os.remove(oldest)
            for i in range(self.keep - 1, 0, -1):
                src = rotated_path(self.path, i)
                if src.exists():
                    os.replace(src, rotated_path(self.path, i + 1))
            os.replace(self.path, rotated_path(self.path, 1))
        self._f = open(self.path, "wb")
        self.bytes_in_file = 0
        self.rotations += 1

    def files(self) -> list:
        """Existing log files, oldest first (rotated ones, then the current file)."""
        old = [rotated_path(self.path, i) for i in range(self.keep, 0, -1)]
        return [p for p in old if p.exists()] + ([self.path] if self.path.exists() else [])

    def flush(self) -> None:
        """Flush buffered records to the OS."""
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def iter_tlog_records(data: bytes):
    """Split .tlog bytes into (t_us, packet) records (pure; stops at a truncated last record).

    Parameters
    ----------
    data : bytes
        The file's contents.

    Yields
    ------
    (int, bytes)
        Record timestamp [us] (with pymavlink's link bits) and the raw packet.

    Raises
    ------
    ValueError
        If a record does not start with a MAVLink start marker (0xFD or 0xFE).
    """
    ofs, n = 0, len(data)
    while ofs + _TS.size + 2 <= n:
        (t_us,) = _TS.unpack_from(data, ofs)
        try:
            h = parse_header(data, ofs + _TS.size)
        except ValueError:
            raise ValueError(f"no MAVLink start marker at byte {ofs + 8} (0x{data[ofs + 8]:02x})") from None
        if h is None:
            return
        size = h.size
        end = ofs + _TS.size + size
        if end > n:
            return
        yield t_us, bytes(data[ofs + _TS.size:end])
        ofs = end


# ---------------------------------------------------------------------------------------- validating reader
#: plausible record times: 2000-01-01 .. 2100-01-01 [us since the Unix epoch]
T_MIN_US, T_MAX_US = 946_684_800_000_000, 4_102_444_800_000_000
#: a record time this far from the previous good one is not a record boundary (resync) [us]
_T_JUMP_US = 86_400_000_000


class TlogRecord(NamedTuple):
    """One valid record: byte ``offset`` of its timestamp in the file, ``t_us`` (Unix [us], link bits
    cleared), the raw ``packet`` and its header fields ``msgid``, ``sysid``, ``compid``. A named tuple
    (immutable): a scan makes one per record, and the tuple costs a quarter of a class's ``__init__``."""

    offset: int
    t_us: int
    packet: bytes
    msgid: int
    sysid: int
    compid: int


#: a TlogRecord from the tuple of its six fields (``_make`` without its Python-level call)
_new_record = tuple.__new__


class TlogScan:
    """Result of :func:`scan_tlog`: the valid ``records`` in file order, human-readable ``warnings``
    (each naming byte offsets) and counters: ``bad_crc``, ``garbage_bytes``, ``unknown_msgid``,
    ``non_monotonic`` (records whose time goes backwards; kept, in file order), ``truncated_bytes``."""

    def __init__(self) -> None:
        self.records: list = []
        self.warnings: list = []
        self.bad_crc = 0
        self.garbage_bytes = 0
        self.garbage_regions = 0
        self.unknown_msgid = 0
        self.non_monotonic = 0
        self.truncated_bytes = 0

    @property
    def clean(self) -> bool:
        """Nothing was unreadable or out of order."""
        return not (self.bad_crc or self.garbage_bytes or self.non_monotonic or self.truncated_bytes
                    or self.unknown_msgid)


def _record_at(data, p: int, n: int, last_t, crcs: dict):
    """Classify a candidate record at byte p: (status, fields). status is 'ok', 'unknown' (message
    id outside the dialect: no CRC check), 'crc' (framing intact, checksum wrong), 'truncated' (a
    plausible record that the file ends inside) or 'invalid'; fields = (t_us, size, msgid, sysid, compid)."""
    if p + 8 + 1 > n:
        return "truncated", None
    t = int.from_bytes(data[p:p + 8], "big")
    if not T_MIN_US <= t <= T_MAX_US or (last_t is not None and abs(t - last_t) > _T_JUMP_US):
        return "invalid", None
    try:
        fr = parse_header(data, p + 8)
    except ValueError:
        return "invalid", None
    if fr is None:
        return "truncated", None
    size, msgid, sysid, compid, hlen = fr
    if p + 8 + size > n:
        return "truncated", (t, size, msgid, sysid, compid)
    ok = crc_ok(data, p + 8, hlen, msgid, crcs)
    status = "unknown" if ok is None else ("ok" if ok else "crc")
    return status, (t, size, msgid, sysid, compid)


@jit
def _valid_run(buf, ofs, n, last_t, have_last, crcs, t_min, t_max, jump, out):
    """The run of plainly framed records from byte ofs: each with a plausible time (t_min..t_max, within
    ``jump`` of the previous one and not before it) and a MAVLink v1/v2 frame inside the file whose message
    id has a CRC_EXTRA in ``crcs`` (-1: none). Their CRCs are checked afterwards, by pymavlink's
    (:meth:`_FastScan.run`). Rows of ``out``: (offset, t_us, frame size, msgid, sysid, compid). Stops at the
    first other record (left to :func:`scan_tlog`'s checks) or when ``out`` is full. Returns (offset after
    the run, rows, last time)."""
    k = 0
    while k < out.shape[0] and ofs + 9 <= n:
        t = np.int64(0)
        for j in range(8):
            t = (t << 8) | np.int64(buf[ofs + j])     # (a time of 2^63 or more wraps negative: implausible)
        if t < t_min or t > t_max or (have_last and (t < last_t or t - last_t > jump)):
            break
        p = ofs + 8
        plen = np.int64(buf[p + 1])
        if buf[p] == 0xFD:
            if p + 10 > n:
                break
            size = 12 + plen + (13 if buf[p + 2] & 1 else 0)
            msgid = np.int64(buf[p + 7]) | (np.int64(buf[p + 8]) << 8) | (np.int64(buf[p + 9]) << 16)
            sysid, compid = buf[p + 5], buf[p + 6]
        elif buf[p] == 0xFE:
            if p + 6 > n:
                break
            size = 8 + plen
            msgid = np.int64(buf[p + 5])
            sysid, compid = buf[p + 3], buf[p + 4]
        else:
            break
        if p + size > n or msgid >= crcs.shape[0] or crcs[msgid] < 0:
            break
        out[k, 0], out[k, 1], out[k, 2] = ofs, t, size
        out[k, 3], out[k, 4], out[k, 5] = msgid, sysid, compid
        k += 1
        last_t, have_last = t, True
        ofs = p + size
    return ofs, k, last_t


class _FastScan:
    """The compiled path of :func:`scan_tlog` over runs of valid records: :func:`_valid_run` checks times
    and framing, then pymavlink's CRC (:func:`flightctl.mavlink.wire.crc_ok`) each record; every record it
    stops at, a bad CRC included, goes through scan_tlog's own checks, as before."""

    def __init__(self, data, crcs: dict) -> None:
        self.data = bytes(data)          # (a slice of bytes is bytes: the packets are taken as slices)
        self.crc_extras = crcs
        self.buf = np.frombuffer(data, dtype=np.uint8)
        self.crcs = np.full(65536, -1, dtype=np.int64)
        for mid, extra in crcs.items():
            if 0 <= mid < 65536:
                self.crcs[mid] = extra
        self.out = np.zeros((8192, 6), dtype=np.int64)

    def run(self, ofs: int, last_t, records: list) -> tuple:
        """Append the records of the run at ``ofs``; returns (offset after it, last good time)."""
        data, n = self.data, len(self.buf)
        while True:
            ofs2, k, t = _valid_run(self.buf, ofs, n, 0 if last_t is None else last_t, last_t is not None, self.crcs,
                                    T_MIN_US, T_MAX_US, _T_JUMP_US, self.out)
            if not k:
                return ofs, last_t
            crcs, append = self.crc_extras, records.append
            for o, t_us, size, msgid, sysid, compid in self.out[:k].tolist():
                p = o + 8
                if not crc_ok(data, p, 10 if data[p] == 0xFD else 6, msgid, crcs):
                    return o, last_t          # scan_tlog's checks report it
                append(_new_record(TlogRecord, (o, t_us, data[p:p + size], msgid, sysid, compid)))
                last_t = t_us
            ofs = int(ofs2)
            if k < len(self.out):
                return ofs, last_t


def scan_tlog(data: bytes) -> TlogScan:
    """Split .tlog bytes into valid records, reporting everything unreadable with its byte offset (pure).

    A record must have a plausible timestamp (years 2000-2100, within a day of the previous good
    record), a MAVLink start marker and a correct CRC (message ids outside the ``ardupilotmega``
    dialect cannot be checked; they are kept, counted in ``unknown_msgid`` and warned about: a flipped
    bit in a message id gives one).

    * At a record boundary, a frame whose framing is intact but whose CRC is wrong is dropped and
      reported ("bad CRC"); the scan goes on at the next record.
    * Anything else unreadable (inserted bytes, a damaged header) is skipped byte by byte until the
      next offset where a valid record starts, and reported as one region with its first and last byte.
    * A record whose time goes backwards is kept in file order and counted (``non_monotonic``).
    * A truncated last record is reported and dropped.

    Parameters
    ----------
    data : bytes
        The whole file.

    Returns
    -------
    TlogScan
    """
    crcs = crc_extras()
    out = TlogScan()
    n = len(data)
    ofs = 0
    last_t = None
    bad_start = None          # first byte of an unreadable region being skipped
    fast = _FastScan(data, crcs) if JIT and n else None     # runs of valid records, compiled

    def close_region(end: int, note: str) -> None:
        out.garbage_bytes += end - bad_start
        out.garbage_regions += 1
        out.warnings.append(f"bytes {bad_start}..{end - 1} ({end - bad_start} bytes) unreadable: {note}")

    while ofs < n:
        if fast is not None and bad_start is None:
            ofs, last_t = fast.run(ofs, last_t, out.records)
            if ofs >= n:
                break
        status, f = _record_at(data, ofs, n, last_t, crcs)
        if status in ("ok", "unknown"):
            if bad_start is not None:
                close_region(ofs, f"skipped, resynchronised at byte {ofs}")
                bad_start = None
            t, size, msgid, sysid, compid = f
            if status == "unknown":
                # no CRC_EXTRA, so no CRC check: a flipped bit in a message id lands here (82 -> 16466)
                out.unknown_msgid += 1
                if out.unknown_msgid <= 10:
                    out.warnings.append(f"record at byte {ofs}: message id {msgid} is in no known MAVLink dialect, "
                                        "so its CRC cannot be checked (damage, or a private dialect): kept")
            if last_t is not None and t < last_t:
                out.non_monotonic += 1
                if out.non_monotonic <= 10:
                    out.warnings.append(f"record at byte {ofs}: time goes back by {(last_t - t) / 1e6:.6f} s "
                                        "(kept in file order)")
            last_t = t if last_t is None else max(last_t, t)
            out.records.append(TlogRecord(ofs, t, bytes(data[ofs + 8:ofs + 8 + size]), msgid, sysid, compid))
            ofs += 8 + size
            continue
        if bad_start is None and status == "crc":
            t, size, msgid, _, _ = f
            nxt = ofs + 8 + size
            if nxt >= n or _record_at(data, nxt, n, t, crcs)[0] != "invalid":
                out.bad_crc += 1
                out.warnings.append(f"record at byte {ofs}: bad CRC (message id {msgid}): dropped")
                ofs = nxt
                continue
        if bad_start is None and status == "truncated":
            out.truncated_bytes = n - ofs
            out.warnings.append(f"file ends inside a record at byte {ofs} ({n - ofs} bytes): truncated, dropped")
            return out
        if bad_start is None:
            bad_start = ofs
        ofs += 1
    if bad_start is not None:
        close_region(n, "skipped to the end of the file")
    if out.unknown_msgid > 10:
        out.warnings.append(f"{out.unknown_msgid} records in all have a message id in no known dialect")
    if out.non_monotonic > 10:
        out.warnings.append(f"{out.non_monotonic} records in all go back in time")
    return out
