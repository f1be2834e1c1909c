"""PX4 ULog (.ulg) reader: pyulog for the decoding, a structure scan of our own for honest handling
of damaged files.

pyulog (1.3) reads what it can of a damaged file but says neither where nor how much it lost: it
stops silently at a cut, and on garbage it walks through random "messages" until it happens to land
on a boundary again (setting only ``file_corruption``). So before pyulog runs, :func:`scan_ulog`
walks the message headers itself (3 bytes each: uint16 size, uint8 type) and checks every message
against the log's own definitions (a data message must name a subscribed msg_id and have exactly
that topic's size; strings must fit; and so on). On the first message that does not check out it
searches forward, byte by byte, for a position where several consecutive valid messages start (the
resync point). The region from the start of the last good message (which may run into the garbage,
so it is dropped too) to the resync point is reported with its byte offsets. pyulog is fed the file
header plus the validated messages only, so all data after a corrupt region still loads; and without
the data messages of the topics this reader does not use (``TOPICS``), which pyulog would otherwise
walk through one by one only to skip them (in the 248 Hz sample log they are 60 % of its messages;
this halves pyulog's time). An undamaged file of the used topics only is read as it is. The runs of
valid data messages, nearly all of a file, are walked by a small numba kernel (:func:`_walk_data`, the
same checks as the Python loop, which handles every other message and any data message the kernel stops
at; without numba the Python loop does it all).

A ULog has no checksums, so a flipped bit that still parses is caught by plausibility only: a
sensor_combined field valid in too few messages to be a sensor (:func:`_isolated_valid`) is dropped as
damage here, an IMU value beyond any IMU's range in :func:`flightctl.logs.common.assemble`.

Topics used: sensor_combined (IMU; magnetometer and baro too in old logs, when their relative
timestamps are valid), vehicle_magnetometer and vehicle_air_data (newer logs), vehicle_attitude
(q -> ZYX Euler), vehicle_local_position (x, y, z, vx, vy, vz; PositionSample only where xy_valid),
vehicle_status (arming_state == 2 is armed; nav_state -> mode name). Multi-instance topics: instance 0.
"""

from __future__ import annotations

import contextlib
import io
import math
import struct
from pathlib import Path

import numpy as np

from flightctl.jit import JIT, jit
from flightctl.logs.common import (ISOLATED_MAX, MAX_LISTED, LogData, LogFormatError, Streams, assemble,
                                   find_timestamp_offset, fmt_list, fmt_t, quaternions_to_euler, region_warnings)
from flightctl.mavlink.codec import decode_px4_mode, px4_custom_mode

MAGIC = b"ULog\x01\x12\x35"
HEADER_SIZE = 16
SYNC_BYTES = b"\x2F\x73\x13\x20\x25\x0C\xBB\x12"
RESYNC_CHAIN = 4              # consecutive valid messages that confirm a resync point
MAX_REGION_WARNINGS = 20      # corrupt regions warned one by one; the rest in one summary warning
MAX_MSG_SIZE = 10000          # pyulog's limit for a sane message
MAX_TEXT_SIZE = 2048          # a logged text message (PX4 strings are < 128 characters)
RELATIVE_TIMESTAMP_INVALID = 0x7FFFFFFF
VALID_MIN_MESSAGES = 1000     # sensor_combined messages needed to judge a sensor's valid readings as isolated

TOPICS = ["sensor_combined", "vehicle_attitude", "vehicle_local_position", "vehicle_status",
          "vehicle_air_data", "vehicle_magnetometer"]
_XYZ = ("[0]", "[1]", "[2]")
REQUIRED_FIELDS = {
    "sensor_combined": ["timestamp"] + [f"gyro_rad{i}" for i in _XYZ] + [f"accelerometer_m_s2{i}" for i in _XYZ],
    "vehicle_attitude": ["timestamp", "q[0]", "q[1]", "q[2]", "q[3]"],
    "vehicle_local_position": ["timestamp", "x", "y", "z", "vx", "vy", "vz"],
    "vehicle_status": ["timestamp", "arming_state", "nav_state"],
    "vehicle_air_data": ["timestamp", "baro_alt_meter"],
    "vehicle_magnetometer": ["timestamp"] + [f"magnetometer_ga{i}" for i in _XYZ],
}

_TYPE_SIZES = {"int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4, "uint32_t": 4,
               "int64_t": 8, "uint64_t": 8, "float": 4, "double": 8, "bool": 1, "char": 1}

# vehicle_status.nav_state -> (PX4 main mode, sub mode) as HEARTBEAT custom_mode carries them
_NAV_STATE_MODES = {0: (1, 0), 1: (2, 0), 2: (3, 0), 3: (4, 4), 4: (4, 3), 5: (4, 5), 6: (4, 5), 7: (4, 7),
                    8: (4, 6), 9: (4, 6), 10: (5, 0), 12: (4, 6), 13: (10, 0), 14: (6, 0), 15: (7, 0),
                    16: (8, 0), 17: (4, 2), 18: (4, 6), 19: (4, 8), 20: (4, 9), 21: (3, 1), 22: (4, 10)}

_D, _A, _F, _B = ord("D"), ord("A"), ord("F"), ord("B")
_DEF_TYPES = frozenset(b"FIMPQB")
_DATA_TYPES = frozenset(b"ADRLCPQIMOS")
_hdr = struct.Struct("<HB").unpack_from


def px4_mode(nav_state: int) -> tuple:
    """(mode name, HEARTBEAT custom_mode) of a PX4 vehicle_status.nav_state, e.g. 14 -> ('OFFBOARD', 6 << 16).

    Unknown values give ('PX4(nav_state N)', 0).
    """
    mm = _NAV_STATE_MODES.get(int(nav_state))
    if mm is None:
        return f"PX4(nav_state {int(nav_state)})", 0
    cm = px4_custom_mode(*mm)
    return decode_px4_mode(cm), cm


class ScanResult:
    """What :func:`scan_ulog` found.

    Attributes
    ----------
    regions : list of (start, end, reason, dropped)
        Corrupt regions, byte offsets [start, end) of the original file, skipped; ``dropped``: the
        region starts with the last message before the damage, dropped because it may run into it.
    truncated_at : int or None
        Offset where the data of a cut file ends (start of the incomplete last message).
    truncated_need : int
        Size of that incomplete message [bytes] (0 when not cut inside a message).
    keep : list of (start, end)
        Byte ranges of validated messages, in file order.
    topic_counts : dict
        Data messages per topic ('name' or 'name[multi_id]').
    appended : list of int
        Appended-data offsets from the flag-bits message.
    unknown_types : dict
        Well-formed messages of types this reader does not know, by type character.
    orphans : dict
        Data messages skipped because their subscription is unknown, by msg_id.
    orphan_topics : list
        Subscriptions skipped because their topic's format is unknown.
    unused : list of [start, end]
        Byte ranges of validated data messages of topics not asked for (``scan_ulog(topics=...)``),
        in file order, consecutive ones merged: left out of the image pyulog parses (:func:`_rebuild`).
    """

    def __init__(self) -> None:
        self.regions: list = []
        self.truncated_at: int | None = None
        self.truncated_need = 0
        self.keep: list = []
        self.topic_counts: dict = {}
        self.appended: list = []
        self.unknown_types: dict = {}
        self.orphans: dict = {}
        self.orphan_topics: list = []
        self.unused: list = []


class _Defs:
    """Formats and subscriptions known while scanning."""

    def __init__(self, topics=None) -> None:
        self.topics = None if topics is None else frozenset(topics)   # topics whose data is used (None: all)
        self.formats: dict = {}          # name -> list of (type, array_size, field_name)
        self.size_cache: dict = {}
        self.subs: dict = {}             # msg_id -> (topic label, exact payload size, max payload size, used)
        self.subs_version = 0            # incremented at every change of ``subs`` (see _DataWalk)
        self.orphans: dict = {}          # msg_id -> message size of data whose subscription is unknown
        self.last_format: str | None = None

    def add_format(self, payload: bytes) -> bool:
        if b"\0" in payload:
            return False
        try:
            text = payload.decode("ascii")
        except UnicodeDecodeError:
            return False
        name, sep, body = text.partition(":")
        if not sep or not name or not name.replace("_", "a").isalnum():
            return False
        fields = []
        for f in body.split(";"):
            if not f:
                continue
            parts = f.split(" ")
            if len(parts) != 2:
                return False
            tname, fname = parts
            arr = 0
            if "[" in tname:
                a, b = tname.find("["), tname.find("]")
                if b < a or not tname[a + 1:b].isdigit():
                    return False
                arr = int(tname[a + 1:b])
                tname = tname[:a]
            fields.append((tname, arr, fname))
        self.formats[name] = fields
        self.size_cache.clear()
        self.last_format = name
        return True

    def drop_format(self, name: str) -> None:
        """Forget a format (its message was dropped as possibly damaged)."""
        self.formats.pop(name, None)
        self.size_cache.clear()

    def _size(self, name: str, depth: int = 0) -> int:
        if name in self.size_cache:
            return self.size_cache[name]
        if depth > 20 or name not in self.formats:
            raise KeyError(name)
        total = 0
        for tname, arr, _ in self.formats[name]:
            s = _TYPE_SIZES[tname] if tname in _TYPE_SIZES else self._size(tname, depth + 1)
            total += s * max(arr, 1)
        self.size_cache[name] = total
        return total

    def topic_sizes(self, name: str) -> tuple | None:
        """(exact, max) payload size of a topic: pyulog drops trailing top-level _padding fields."""
        try:
            full = self._size(name)
            exact = full
            for tname, arr, fname in reversed(self.formats[name]):
                if not fname.startswith("_padding"):
                    break
                exact -= (_TYPE_SIZES[tname] if tname in _TYPE_SIZES else self._size(tname)) * max(arr, 1)
            return exact, full
        except KeyError:
            return None


def _key_value_ok(buf, k: int, end: int) -> bool:
    """An info / parameter key 'type name' at ``k`` (length byte first) whose value fills ``..end`` exactly."""
    if k >= end:
        return False
    klen = buf[k]
    vstart = k + 1 + klen
    if klen < 3 or vstart > end:
        return False
    try:
        key = bytes(buf[k + 1:vstart]).decode("ascii")
    except UnicodeDecodeError:
        return False
    tname, sep, name = key.partition(" ")
    if not sep or not name or not all(ch.isalnum() or ch in "_.[]" for ch in name):
        return False
    arr = 1
    if tname.endswith("]") and "[" in tname:
        a = tname.index("[")
        if not tname[a + 1:-1].isdigit():
            return False
        arr, tname = int(tname[a + 1:-1]), tname[:a]
    if tname not in _TYPE_SIZES:
        return False
    return end - vstart == _TYPE_SIZES[tname] * arr


def _text_ok(buf, a: int, b: int) -> bool:
    """A logged text: valid UTF-8 without control characters other than tab / newline."""
    try:
        text = bytes(buf[a:b]).decode("utf-8")
    except UnicodeDecodeError:
        return False
    return all(ch >= " " or ch in "\t\n\r" for ch in text)


def _check(buf, pos: int, size: int, typ: int, in_data: bool, defs: _Defs, commit: bool,
           res: ScanResult | None):
    """Validity of the message at ``pos``: returns (ok, in_data after it). ``commit`` registers formats
    and subscriptions (the main walk) instead of only checking them (the resync look-ahead)."""
    p = pos + 3
    if typ == _D:
        if not in_data or size < 2:
            return False, in_data
        msg_id = buf[p] | (buf[p + 1] << 8)
        s = defs.subs.get(msg_id)
        if s is None:
            # only the look-ahead gets here: data of a subscription whose definition may have been
            # lost counts as framed if it keeps one size
            o = defs.orphans.get(msg_id)
            return (size <= MAX_MSG_SIZE if o is None else o == size), in_data
        return s[1] <= size - 2 <= s[2], in_data
    if typ == _A:
        if size < 4:
            return False, in_data
        try:
            name = bytes(buf[p + 3:p + size]).decode("ascii")
        except UnicodeDecodeError:
            return False, in_data
        sizes = defs.topic_sizes(name)
        if sizes is None:
            # look-ahead: a subscription whose format may have been lost still frames the stream
            return (not commit and _orphan_topic(buf, pos, size)), True
        if commit:
            multi, msg_id = buf[p], buf[p + 1] | (buf[p + 2] << 8)
            defs.subs_version += 1
            defs.subs[msg_id] = (name if multi == 0 else f"{name}[{multi}]", sizes[0], sizes[1],
                                 defs.topics is None or name in defs.topics)
        return True, True
    if not in_data:
        if typ not in _DEF_TYPES:
            if typ in (ord("L"), ord("C")):
                in_data = True
            else:
                return False, in_data
    elif typ not in _DATA_TYPES:
        return False, in_data
    if typ == _F:
        if size < 3:
            return False, in_data
        if commit:
            return defs.add_format(bytes(buf[p:p + size])), in_data
        return b":" in bytes(buf[p:p + size]), in_data
    c = chr(typ)
    if c in "IPMQ":
        k = p + (0 if c in "IP" else 1)        # M: is_continued byte first; Q: default_types byte first
        return size <= MAX_MSG_SIZE and _key_value_ok(buf, k, p + size), in_data
    if c == "B":
        if pos != HEADER_SIZE or size < 40:
            return False, in_data
        if commit and res is not None:
            offs = struct.unpack_from("<3Q", buf, p + 16)
            if buf[p + 8] & 1:
                res.appended = [o for o in offs if o]
        return True, in_data
    if c == "L":
        return 9 <= size <= MAX_TEXT_SIZE and 48 <= buf[p] <= 55 and _text_ok(buf, p + 9, p + size), True
    if c == "C":
        return 11 <= size <= MAX_TEXT_SIZE and 48 <= buf[p] <= 55 and _text_ok(buf, p + 11, p + size), True
    if c in "RO":
        return size == 2, in_data
    if c == "S":
        return size == 8 and bytes(buf[p:p + 8]) == SYNC_BYTES, in_data
    return False, in_data


def _orphan_topic(buf, pos: int, size: int) -> bool:
    """An 'A' message whose topic name is a plausible identifier (its format may be unknown)."""
    if size < 4 or size > 3 + 255:
        return False
    try:
        name = bytes(buf[pos + 6:pos + 3 + size]).decode("ascii")
    except UnicodeDecodeError:
        return False
    return name.replace("_", "a").isalnum()


def _chain_ok(buf, pos: int, n: int, in_data: bool, defs: _Defs, limit: int, strict_first: bool = False) -> bool:
    """``limit`` consecutive valid messages start at ``pos`` (or valid ones run exactly to the end).

    ``strict_first``: the first one must be fully checked, not data of an unknown subscription (so a
    resync point inside garbage cannot be a chance 'D' header that happens to frame real data)."""
    for i in range(limit):
        if pos == n:
            return True
        if pos + 3 > n:
            return False
        size, typ = _hdr(buf, pos)
        end = pos + 3 + size
        if end > n:
            return False
        if i == 0 and strict_first:
            if typ == _D:
                s = defs.subs.get(buf[pos + 3] | (buf[pos + 4] << 8)) if size >= 2 else None
                if s is None or not s[1] <= size - 2 <= s[2]:
                    return False
            elif typ == _A:
                try:
                    name = bytes(buf[pos + 6:end]).decode("ascii")
                except UnicodeDecodeError:
                    return False
                if size < 4 or defs.topic_sizes(name) is None:
                    return False
        ok, in_data = _check(buf, pos, size, typ, in_data, defs, False, None)
        if not ok:
            return False
        pos = end
    return True


@jit
def _walk_data(buf, pos, n, stop, sub_idx, lo, hi, used, cnt, out, tail_end):
    """The data messages ('D') from ``pos`` on, as long as each one is valid by the rule of the scan's main
    loop (a subscribed msg_id, payload size within [lo, hi] of its topic, inside the file and not
    past ``stop``, the next appended-data boundary): per subscription index k = sub_idx[msg_id], count it
    in cnt[k]; the byte ranges of the unused topics' messages go into ``out`` (consecutive ones merged,
    the first one into the range that ends at ``tail_end``, the last unused range found before). Stops at
    the first other message or when ``out`` is full.

    Returns (pos after the last message walked, its start, its subscription index, rows of out used,
    tail_end); a start of -1 when nothing was walked."""
    last_start = -1
    last_k = -1
    nu = 0
    cap = out.shape[0]
    while pos + 3 <= n and pos < stop and nu < cap:
        size = np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8)
        end = pos + 3 + size
        if buf[pos + 2] != 68 or size < 2 or end > n or end > stop:
            break
        k = sub_idx[np.int64(buf[pos + 3]) | (np.int64(buf[pos + 4]) << 8)]
        if k < 0 or size - 2 < lo[k] or size - 2 > hi[k]:
            break
        cnt[k] += 1
        if not used[k]:
            if nu > 0 and out[nu - 1, 1] == pos:
                out[nu - 1, 1] = end
            elif nu == 0 and tail_end == pos:
                tail_end = end
            else:
                out[nu, 0] = pos
                out[nu, 1] = end
                nu += 1
        last_start = pos
        last_k = k
        pos = end
    return pos, last_start, last_k, nu, tail_end


class _DataWalk:
    """The compiled fast path of :func:`scan_ulog` over runs of valid data messages (:func:`_walk_data`),
    with the subscription table as arrays, rebuilt when the scan's subscriptions change. The scan's
    Python loop handles every other message, and any data message the fast path stops at, as before."""

    def __init__(self, buf, defs: _Defs) -> None:
        self.buf = np.frombuffer(buf, dtype=np.uint8)
        self.n = len(self.buf)
        self.defs = defs
        self.version = -1
        self.out = np.zeros((4096, 2), dtype=np.int64)

    def _tables(self) -> None:
        subs = self.defs.subs
        self.sub_idx = np.full(65536, -1, dtype=np.int64)
        self.labels = []
        lo, hi, used = [], [], []
        for k, (msg_id, (label, exact, full, use)) in enumerate(subs.items()):
            self.sub_idx[msg_id] = k
            self.labels.append(label)
            lo.append(exact)
            hi.append(full)
            used.append(use)
        self.lo = np.array(lo + [0], dtype=np.int64)
        self.hi = np.array(hi + [0], dtype=np.int64)
        self.used = np.array(used + [True], dtype=np.bool_)
        self.version = self.defs.subs_version

    def walk(self, pos: int, stop: int, counts: dict, unused: list) -> tuple:
        """Walk from ``pos`` (see :func:`_walk_data`), updating ``counts`` and ``unused`` as the Python loop
        does; returns (new pos, start of the last message walked or -1, its topic label)."""
        if self.version != self.defs.subs_version:
            self._tables()
        cnt = np.zeros(len(self.lo), dtype=np.int64)
        tail = unused[-1][1] if unused else -1
        p, last, k, nu, tail2 = _walk_data(self.buf, pos, self.n, stop, self.sub_idx, self.lo, self.hi, self.used,
                                           cnt, self.out, tail)
        if last < 0:
            return pos, -1, None
        for i in np.flatnonzero(cnt).tolist():
            label = self.labels[i]
            counts[label] = counts.get(label, 0) + int(cnt[i])
        if tail2 != tail:
            unused[-1][1] = int(tail2)
        if nu:
            unused.extend(self.out[:nu].tolist())
        return int(p), int(last), self.labels[k]


def scan_ulog(buf, path="<bytes>", topics=None) -> ScanResult:
    """Walk the messages of a ULog file image ``buf`` and validate them (see the module docstring).

    ``topics``: the topic names whose data will be used (None: all); the byte ranges of the other
    topics' data messages are listed in ``unused``. Raises LogFormatError when the 16-byte header is
    missing or wrong.
    """
    n = len(buf)
    if n < HEADER_SIZE:
        raise LogFormatError(f"{path}: not a ULog file: {n} bytes, shorter than the 16-byte header")
    if bytes(buf[:7]) != MAGIC:
        raise LogFormatError(f"{path}: not a ULog file: bad magic {bytes(buf[:7])!r} at byte offset 0")
    res = ScanResult()
    defs = _Defs(topics)
    counts: dict = {}
    unused = res.unused
    pos = HEADER_SIZE
    in_data = False
    run_start = pos          # start of the current run of validated messages
    last_start = -1          # start of the last validated message
    last_sub = None          # msg_id registered by the last validated message (an 'A')
    last_label = None        # topic of the last validated 'D' message, or the format of the last 'F'
    seg_ends: list = []      # appended-data boundaries still ahead
    subs = defs.subs
    orphans = defs.orphans
    fast = _DataWalk(buf, defs) if JIT else None      # without numba the Python loop does it all
    while True:
        if seg_ends and pos >= seg_ends[0]:
            seg_ends.pop(0)
        if pos + 3 > n:
            if pos < n:
                res.truncated_at, res.truncated_need = pos, 3
            break
        size, typ = _hdr(buf, pos)
        end = pos + 3 + size
        if seg_ends and end > seg_ends[0]:
            # a message cut by the logger where the appended data starts: not corruption
            res.keep.append((run_start, pos))
            pos = run_start = seg_ends.pop(0)
            last_start, last_sub, last_label = -1, None, None
            continue
        if end > n:
            if typ in _DATA_TYPES or typ in _DEF_TYPES:
                res.truncated_at, res.truncated_need = pos, 3 + size
                break
            ok = False
        elif typ == _D and in_data and size >= 2:
            if fast is not None:
                p, start, label = fast.walk(pos, seg_ends[0] if seg_ends else n, counts, unused)
                if start >= 0:
                    last_start, last_sub, last_label = start, None, label
                    pos = p
                    continue
            msg_id = buf[pos + 3] | (buf[pos + 4] << 8)
            s = subs.get(msg_id)
            if s is not None:
                ok = s[1] <= size - 2 <= s[2]
                if ok:
                    counts[s[0]] = counts.get(s[0], 0) + 1
                    if not s[3]:
                        if unused and unused[-1][1] == pos:
                            unused[-1][1] = end           # runs of unused messages kept as one range
                        else:
                            unused.append([pos, end])
                    last_start, last_sub, last_label = pos, None, s[0]
                    pos = end
                    continue
            else:
                # data of a subscription we have no definition for (its 'A' or 'F' message was lost in a
                # corrupt region): skipped, not corruption, if it is well framed (same size each time and
                # followed by valid messages)
                o = orphans.get(msg_id)
                if o is None:
                    orphans[msg_id] = size
                    if _chain_ok(buf, end, n, in_data, defs, RESYNC_CHAIN):
                        o = size
                    else:
                        del orphans[msg_id]
                ok = o == size
                if ok:
                    res.orphans[msg_id] = res.orphans.get(msg_id, 0) + 1
                    res.keep.append((run_start, pos))
                    pos = run_start = end
                    last_start, last_sub, last_label = -1, None, None
                    continue
        else:
            ok, in_data2 = _check(buf, pos, size, typ, in_data, defs, True, res)
            if ok and typ == _B and res.appended:
                # offsets that do not point at a data message are damage, not appended data
                res.appended = [o for o in res.appended if end < o <= n - 3 and buf[o + 2] in _DATA_TYPES]
                seg_ends = sorted(res.appended)
            if not ok and typ == _A and _orphan_topic(buf, pos, size) \
                    and _chain_ok(buf, end, n, True, defs, RESYNC_CHAIN):
                # a subscription to a topic whose format was lost in a corrupt region
                res.orphan_topics.append(bytes(buf[pos + 6:end]).decode("ascii"))
                res.keep.append((run_start, pos))
                pos = run_start = end
                in_data = True
                last_start, last_sub, last_label = -1, None, None
                continue
            if not ok and typ not in _DEF_TYPES and typ not in _DATA_TYPES and 0 < size <= MAX_MSG_SIZE \
                    and typ != 0 and _chain_ok(buf, end, n, in_data, defs, RESYNC_CHAIN):
                # a well-formed message of a type we do not know (newer ULog): pyulog skips it too
                ch = chr(typ) if 32 <= typ < 127 else f"0x{typ:02x}"
                res.unknown_types[ch] = res.unknown_types.get(ch, 0) + 1
                ok, in_data2 = True, in_data
            if ok:
                in_data = in_data2
                last_start = pos
                last_sub = (buf[pos + 4] | (buf[pos + 5] << 8)) if typ == _A else None
                last_label = defs.last_format if typ == _F else None
                pos = end
                continue
        # corruption at pos: resync from just after the start of the last good message
        dropped = last_start >= run_start
        bad_from = last_start if dropped else pos
        if dropped and last_sub is not None:
            subs.pop(last_sub, None)
            defs.subs_version += 1
        if dropped and last_label is not None:
            if buf[last_start + 2] == _F:
                defs.drop_format(last_label)
            else:
                counts[last_label] -= 1
                if unused and unused[-1][0] <= last_start < unused[-1][1]:
                    # dropped with the corrupt region: not a range to cut
                    if unused[-1][0] == last_start:
                        unused.pop()
                    else:
                        unused[-1][1] = last_start
        q = bad_from + 1
        found = -1
        while q + 3 <= n:
            t = buf[q + 2]
            if (t in _DATA_TYPES or t in _DEF_TYPES) and _chain_ok(buf, q, n, in_data, defs, RESYNC_CHAIN, True):
                found = q
                break
            q += 1
        res.keep.append((run_start, bad_from))
        if found < 0:
            res.regions.append((bad_from, n, "no valid message boundary after it", dropped))
            pos = run_start = n
            break
        res.regions.append((bad_from, found, "unparseable data", dropped))
        pos = run_start = found
        last_start, last_sub, last_label = -1, None, None
    stop = res.truncated_at if res.truncated_at is not None else min(pos, n)
    if stop > run_start:
        res.keep.append((run_start, stop))
    res.keep = [(a, b) for a, b in res.keep if b > a]
    res.topic_counts = counts
    return res


def _used_ranges(keep: list, unused: list) -> list:
    """The byte ranges ``keep`` without the ranges ``unused`` (both sorted, non-overlapping)."""
    out = []
    j, nu = 0, len(unused)
    for a, b in keep:
        while j < nu and unused[j][1] <= a:
            j += 1
        cur = a
        while j < nu and unused[j][0] < b:
            s, e = unused[j]
            if s >= cur and e <= b:           # (a range not wholly inside is never cut)
                if s > cur:
                    out.append((cur, s))
                cur = e
            j += 1
        if cur < b:
            out.append((cur, b))
    return out


def _rebuild(buf, res: ScanResult) -> bytes:
    """File header + validated messages only, without the data messages of unused topics
    (``res.unused``: pyulog would walk through them only to skip them), with any appended-data flag
    cleared (pyulog would seek)."""
    buf = bytes(buf)
    image = buf[:HEADER_SIZE] + b"".join([buf[a:b] for a, b in _used_ranges(res.keep, res.unused)])
    if not res.appended:
        return image
    out = bytearray(image)
    if res.keep and res.keep[0][0] == HEADER_SIZE and buf[HEADER_SIZE + 2] == _B:
        # the flag-bits message is the first one, right after the header, in the rebuilt image too
        p = HEADER_SIZE + 3
        out[p + 8] &= 0xFE
        out[p + 16:p + 40] = bytes(24)
    return bytes(out)


def _arr(d: dict, keys: list) -> np.ndarray:
    return np.column_stack([np.asarray(d[k], dtype=float) for k in keys])


def read_ulog(path, *, t_start_s: float | None = None, t_end_s: float | None = None) -> LogData:
    """Read a PX4 ULog file into a :class:`~flightctl.logs.common.LogData`.

    Parameters
    ----------
    path : str or Path
        The .ulg file (recognised by its content, not its name).
    t_start_s, t_end_s : float, optional
        Keep samples with t_start_s <= t <= t_end_s [s, log clock = PX4 boot time, the same clock as
        ``t_us``]; None = from the start / to the end.

    Samples: ImuSample from sensor_combined (gyro_rad, accelerometer_m_s2, FRD, t = timestamp);
    MagSample [gauss FRD] from sensor_combined.magnetometer_ga (old logs; t = timestamp +
    magnetometer_timestamp_relative, each new reading once) or vehicle_magnetometer; BaroSample from
    sensor_combined.baro_alt_meter (old logs, when baro_timestamp_relative is valid) or
    vehicle_air_data.baro_alt_meter, offset so that at the first vehicle_local_position sample it
    equals h = -z there (relative to its first value without local position); AttitudeSample from
    vehicle_attitude.q (w, x, y, z); LocalPosition from vehicle_local_position x, y, z, vx, vy, vz
    (NED; x, y as logged even when xy_valid is false) and PositionSample (x, y) only where xy_valid;
    Heartbeat from vehicle_status (armed: arming_state == 2; mode from nav_state).

    Damaged files: see the module docstring. Every corrupt region and a cut are warnings with byte
    offsets; the data after a corrupt region is read (resynchronised on a validated message
    boundary). Raises LogFormatError when the file is not a ULog or holds no usable sensor data.
    """
    path = Path(path)
    try:
        buf = path.read_bytes()
    except OSError as e:
        raise LogFormatError(f"{path}: cannot read: {e}") from e
    res = scan_ulog(buf, path, topics=TOPICS)
    warnings: list = []
    warnings += region_warnings(res.regions, len(buf), MAX_REGION_WARNINGS)
    if res.orphans:
        warnings.append(f"skipped {sum(res.orphans.values())} data messages of {len(res.orphans)} subscription(s) "
                        f"whose definition is missing (lost in a corrupt region?): "
                        + fmt_list([f"msg_id {k} ({v})" for k, v in sorted(res.orphans.items())]))
    if res.orphan_topics:
        warnings.append("skipped subscriptions to topics whose format is missing (lost in a corrupt region?): "
                        + fmt_list(res.orphan_topics))
    if res.truncated_at is not None:
        have = len(buf) - res.truncated_at
        warnings.append(f"truncated file: it ends at byte offset {len(buf)} inside a message starting at byte "
                        f"offset {res.truncated_at} ({have} of its {res.truncated_need} bytes present); "
                        f"data read up to byte offset {res.truncated_at}")
    if res.unknown_types:
        warnings.append(f"skipped well-formed messages of unknown type(s): {res.unknown_types}")
    if res.appended:
        warnings.append(f"the file has appended data at byte offset(s) {res.appended} (read as well)")
    damaged = res.keep != [(HEADER_SIZE, len(buf))] or bool(res.appended)
    image = _rebuild(buf, res) if damaged or res.unused else buf
    from pyulog import ULog
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            ulog = ULog(io.BytesIO(image), TOPICS)
    except Exception as e:      # pyulog raises ULogException, but also struct/Key/Index errors on odd input
        raise LogFormatError(f"{path}: pyulog cannot parse the file: {type(e).__name__}: {e}") from e
    if ulog.file_corruption:
        detail = out.getvalue().strip()[:200] or "no detail"
        warnings.append(f"pyulog reports corruption in the validated data: {detail}")
    data = {}
    for d in ulog.data_list:
        if d.multi_id != 0:
            continue
        lacking = [f for f in REQUIRED_FIELDS.get(d.name, []) if f not in d.data]
        if lacking:
            warnings.append(f"{d.name} lacks the field(s) {', '.join(lacking)} (a message version this reader "
                            f"does not know): not used")
        else:
            data[d.name] = d.data
    streams = _streams(data, warnings, buf)
    params = dict(ulog.initial_parameters)
    info = _info(ulog, params, res, buf)
    try:
        mav_type = int(params.get("MAV_TYPE", 2))
    except (TypeError, ValueError):
        mav_type = 2
    return assemble(path, "ulog", "PX4", streams, warnings, info, t_start_s, t_end_s, mav_type=mav_type)


def _later_than_all_before(t: np.ndarray) -> np.ndarray:
    """Mask of the times later than every earlier one: the new readings of a value sensor_combined
    repeats (t = timestamp + *_timestamp_relative) until the next reading arrives."""
    new = np.ones(len(t), dtype=bool)
    if len(t) > 1:
        new[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return new


def _isolated_valid(ok: np.ndarray) -> bool:
    """Whether the valid readings ``ok`` (one flag per sensor_combined message) are too few to be a sensor:
    at most max(ISOLATED_MAX, n // 1000) of n >= VALID_MIN_MESSAGES messages. A real sensor is valid at its
    own rate (a 10 Hz barometer in 1 of 25 messages of a 250 Hz log); one flipped bit turns one
    RELATIVE_TIMESTAMP_INVALID (0x7FFFFFFF) into a valid-looking time (0xFFFFFFFF = -1 us), and a replay
    then had one barometer sample in a log without a barometer."""
    n = len(ok)
    return n >= VALID_MIN_MESSAGES and not ok.all() and int(ok.sum()) <= max(ISOLATED_MAX, n // 1000)


def _relative_stream(sc, rel_key: str, keys: list, damage: list | None = None):
    """(times [us], values (n, len(keys))) of a sensor_combined field sampled at its own rate: each reading
    is stamped timestamp + ``rel_key`` (invalid ones dropped) and repeated until the next one, so only the
    readings later than all before are kept. None when sensor_combined lacks the fields or none is valid,
    or (with ``damage``, a list) when the valid ones are isolated (:func:`_isolated_valid`): they are damage,
    and (rel_key, message timestamps [us]) is appended to ``damage``."""
    if sc is None or rel_key not in sc or any(k not in sc for k in keys):
        return None
    rel = sc[rel_key].astype(np.int64)
    ok = rel != RELATIVE_TIMESTAMP_INVALID
    if not ok.any():
        return None
    if damage is not None and _isolated_valid(ok):
        damage.append((rel_key, sc["timestamp"].astype(np.int64)[ok]))
        return None
    t = sc["timestamp"].astype(np.int64)[ok] + rel[ok]
    v = _arr(sc, keys)[ok]
    new = _later_than_all_before(t)
    return t[new], v[new]


def _streams(data: dict, warnings: list, buf=None) -> Streams:
    """The streams of the decoded topics ``data``; warnings appended to ``warnings``; ``buf`` (the file's
    bytes) only to name the byte offsets of damage."""
    st = Streams()
    src = st.source
    damage: list = []                     # (relative-time field, message times) of isolated valid readings
    sc = data.get("sensor_combined")
    if sc is not None:
        t = sc["timestamp"].astype(np.int64)
        st.imu = (t, _arr(sc, ["gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"]),
                  _arr(sc, ["accelerometer_m_s2[0]", "accelerometer_m_s2[1]", "accelerometer_m_s2[2]"]))
        src["imu"] = "sensor_combined"
    else:
        src["imu_missing"] = "the log has no sensor_combined messages"

    # magnetometer
    st.mag = _relative_stream(sc, "magnetometer_timestamp_relative",
                              ["magnetometer_ga[0]", "magnetometer_ga[1]", "magnetometer_ga[2]"], damage)
    if damage:
        st.implausible["mag"] = len(damage[-1][1])
    if st.mag is not None:
        src["mag"] = "sensor_combined.magnetometer_ga"
    if st.mag is None and "vehicle_magnetometer" in data:
        vm = data["vehicle_magnetometer"]
        st.mag = (vm["timestamp"].astype(np.int64),
                  _arr(vm, ["magnetometer_ga[0]", "magnetometer_ga[1]", "magnetometer_ga[2]"]))
        src["mag"] = "vehicle_magnetometer"
    if st.mag is None:
        src["mag_missing"] = "no magnetometer data (no valid sensor_combined.magnetometer_ga, no vehicle_magnetometer)"

    # barometer
    nd = len(damage)
    baro = _relative_stream(sc, "baro_timestamp_relative", ["baro_alt_meter"], damage)
    if len(damage) > nd:
        st.implausible["baro"] = len(damage[-1][1])
    if baro is not None:
        st.baro = (baro[0], baro[1][:, 0])
        src["baro"] = "sensor_combined.baro_alt_meter"
    if st.baro is None and "vehicle_air_data" in data:
        ad = data["vehicle_air_data"]
        st.baro = (ad["timestamp"].astype(np.int64), np.asarray(ad["baro_alt_meter"], dtype=float))
        src["baro"] = "vehicle_air_data.baro_alt_meter"
    if st.baro is None:
        why = "valid only in damaged messages" if "baro" in st.implausible else "never valid"
        src["baro_missing"] = f"no barometer data (sensor_combined.baro_timestamp_relative {why}, no vehicle_air_data)"
    for key, t_msg in damage:
        where = []
        for t in t_msg[:MAX_LISTED].tolist():
            ofs = find_timestamp_offset(buf, int(t))
            where.append(f"t={fmt_t(int(t))}" + (f", the message's timestamp at byte offset {ofs}" if ofs is not None
                                                 else ""))
        if len(t_msg) > MAX_LISTED:
            where.append(f"... ({len(t_msg) - MAX_LISTED} more)")
        warnings.append(f"sensor_combined.{key}: ignored {len(t_msg)} valid reading(s) among {len(sc['timestamp'])} "
                        f"messages marked invalid (too few to be a sensor: damage, e.g. a flipped bit in "
                        f"the invalid marker 0x7FFFFFFF; {'; '.join(where)})")

    va = data.get("vehicle_attitude")
    if va is not None:
        st.att = (va["timestamp"].astype(np.int64),
                  quaternions_to_euler(_arr(va, ["q[0]", "q[1]", "q[2]", "q[3]"])))
        src["att"] = "vehicle_attitude.q"
    else:
        src["att_missing"] = "the log has no vehicle_attitude messages"

    lp = data.get("vehicle_local_position")
    if lp is not None:
        t = lp["timestamp"].astype(np.int64)
        pos = _arr(lp, ["x", "y", "z"])
        vel = _arr(lp, ["vx", "vy", "vz"])
        st.lpos = (t, pos, vel)
        src["lpos"] = "vehicle_local_position"
        st.ref_alt = (t, -pos[:, 2])
        st.derived |= {"pos", "ref_alt"}
        src["ref_alt"] = "-vehicle_local_position.z"
        xy_ok = np.asarray(lp["xy_valid"], dtype=bool) if "xy_valid" in lp else np.ones(len(t), dtype=bool)
        if xy_ok.any():
            st.pos = (t[xy_ok], pos[xy_ok, 0], pos[xy_ok, 1])
            src["pos"] = "vehicle_local_position.x/y (xy_valid)"
        else:
            src["pos_missing"] = "vehicle_local_position.xy_valid is never true (no horizontal position estimate)"
    else:
        src["lpos_missing"] = src["pos_missing"] = "the log has no vehicle_local_position messages"
        src["ref_alt_missing"] = "the log has no vehicle_local_position messages"

    vs = data.get("vehicle_status")
    if vs is not None:
        t = vs["timestamp"].astype(np.int64)
        armed = np.asarray(vs["arming_state"]) == 2
        nav = np.asarray(vs["nav_state"]).astype(int)
        order = np.argsort(t, kind="stable")
        for i in order.tolist():
            name, cm = px4_mode(int(nav[i]))
            st.modes.append((int(t[i]), bool(armed[i]), name, cm))
    else:
        warnings.append("no vehicle_status messages: arming state and flight mode unknown "
                        "(the heartbeat says disarmed, mode UNKNOWN)")
    return st


def _info(ulog, params: dict, res: ScanResult, buf) -> dict:
    mi = ulog.msg_info_dict
    info = {
        "hardware": mi.get("ver_hw"),
        "software": mi.get("ver_sw"),
        "software_release": ulog.get_version_info_str(),
        "sys_name": mi.get("sys_name"),
        "vehicle_type": params.get("MAV_TYPE"),
        "params": params,
        "message_counts": dict(sorted(res.topic_counts.items())),
        "corrupt_regions": [(a, b) for a, b, _, _ in res.regions],
        "bytes_skipped": int(sum(b - a for a, b, _, _ in res.regions)),
        "truncated_at": res.truncated_at,
        "file_size": len(buf),
        "start_timestamp_us": int(ulog.start_timestamp),
        "logged_messages": len(ulog.logged_messages),
        "dropouts": len(ulog.dropouts),
        "dropout_ms": int(sum(d.duration for d in ulog.dropouts)),
    }
    decl = params.get("EKF2_MAG_DECL")
    if decl is not None:
        info["EKF2_MAG_DECL"] = decl                                # [deg]
        info["mag_declination_rad"] = math.radians(float(decl))
    if res.regions:
        info["corrupt_summary"] = fmt_list([f"{a}..{b - 1}" for a, b, _, _ in res.regions])
    return info
