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

The writer reads no clock: the caller passes ``wall_time_us``. Files are ``flight.tlog`` (current),
then ``flight.1.tlog`` (newest rotated) .. ``flight.<keep>.tlog`` (oldest); each file holds at most
``max_bytes``, so the log never takes more than ``(keep + 1) * max_bytes`` on disk.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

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
        magic, plen = data[ofs + 8], data[ofs + 9]
        if magic == 0xFD:
            if ofs + 11 > n:
                return
            size = 10 + plen + 2 + (13 if data[ofs + 10] & 1 else 0)
        elif magic == 0xFE:
            size = 6 + plen + 2
        else:
            raise ValueError(f"no MAVLink start marker at byte {ofs + 8} (0x{magic:02x})")
        end = ofs + _TS.size + size
        if end > n:
            return
        yield t_us, bytes(data[ofs + _TS.size:end])
        ofs = end
