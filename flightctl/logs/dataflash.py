"""ArduPilot DataFlash (.bin) reader, on pymavlink's DFReader.

Every message starts with 0xA3 0x95 and a type byte; its length comes from the FMT message of that
type. DFReader's ``_parse_next`` (behind ``recv_msg``) resynchronises on damaged data by itself: it
steps one byte at a time until 0xA3 0x95 plus a known type, and ``DFReader_binary.offset`` is then
the end of the message it returned. So the start of each message is ``offset - fmt.len``, and any
difference from the end of the previous one is a region DFReader skipped. This reader walks the file
message by message with ``recv_msg`` and turns those gaps into warnings with byte offsets:

* the message just before a gap is dropped too, because the garbage may have begun inside it (its
  tail is then garbage that DFReader decoded as data);
* after a gap, a resync point counts only once :data:`RESYNC_CHAIN` contiguous messages follow;
  messages DFReader found inside garbage (a chance 0xA3 0x95) are dropped and the gaps merged;
* a cut file ends inside a message: DFReader returns None there, and the warning names the offset.

The walk has a fast path (:func:`_fast_walk`): a numba kernel finds the same message boundaries as
DFReader's ``_parse_next`` (the same byte-by-byte resynchronisation, FMT messages handled in Python
with pymavlink's own ``DFFormat``), and the fields used are decoded per message type with numpy
(one structured-array view of all the messages of a type, with DFReader's conversions and
multipliers: ``float(int) / (1 / mult)``), instead of one DFReader message object per message; the
few event messages (MODE, EV, ARM, PARM, MSG) are decoded by pymavlink's ``DFMessage`` as before.
Where it could differ from DFReader (a format redefined in the file, an unusual field type, no
numba), the DFReader walk runs instead; both give the same result
(``tests/unit/test_logs_bad_input.py::test_dataflash_fast_walk_gives_the_dfreader_walk``).

DFReader is subclassed only to skip two start-up steps a single sequential pass does not need: the
per-type index (whose Cython builder prints a line per bad byte to the process's stderr, beyond
Python's reach) and the GPS clock search (times come from each message's TimeUS, or TimeMS x 1000 in
old logs such as Copter 3.3, on the boot clock; a message without a time field, such as EV in
Copter 3.3, takes the time of the last timed message before it). DFReader's own diagnostics
(printed to stdout / stderr) are discarded while it runs: this reader reports the same facts as
warnings.

Messages used: IMU (instance 0: GyrX/Y/Z [rad/s], AccX/Y/Z [m/s^2], FRD), MAG (MagX/Y/Z [mGauss]
-> gauss), BARO (Alt [m]), ATT (Roll, Pitch, Yaw [deg]), EKF1 / NKF1 / XKF1 (core 0: PN, PE, PD [m],
VN, VE, VD [m/s], NED), CTUN (Alt [m]: the reference altitude), MODE (ModeNum), EV (Id 10 armed,
11 disarmed) and ARM (ArmState), PARM, MSG.
"""

from __future__ import annotations

import array
import contextlib
import io
import re
import struct
from pathlib import Path

import numpy as np

from flightctl.jit import JIT, jit
from flightctl.logs.common import LogData, LogFormatError, Streams, assemble, fmt_list, region_warnings, wrap_pi_array
from flightctl.mavlink.codec import decode_mode

RESYNC_CHAIN = 3
MAX_REGION_WARNINGS = 20      # corrupt regions warned one by one; the rest in one summary warning
HEAD = b"\xa3\x95"
EV_ARMED, EV_DISARMED = 10, 11

_FIELDS = {
    "IMU": ("GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"),
    "MAG": ("MagX", "MagY", "MagZ"),
    "BARO": ("Alt",),
    "ATT": ("Roll", "Pitch", "Yaw"),
    "CTUN": ("Alt",),
    "EKF1": ("PN", "PE", "PD", "VN", "VE", "VD"),
    "NKF1": ("PN", "PE", "PD", "VN", "VE", "VD"),
    "XKF1": ("PN", "PE", "PD", "VN", "VE", "VD"),
}
_INSTANCE = {"IMU": "I", "MAG": "I", "BARO": "I", "EKF1": "C", "NKF1": "C", "XKF1": "C"}
_EVENTS = ("MODE", "EV", "ARM", "PARM", "MSG")
_EVENT_FIELDS = {"EV": ("Id",), "PARM": ("Name", "Value"), "MSG": ("Message",)}


def _reader_class():
    from pymavlink import DFReader

    class _Reader(DFReader.DFReader_binary):
        """DFReader_binary for one sequential pass with recv_msg: no index, no GPS clock search.

        The index (offsets per type, for recv_match by type) is not needed for a sequential pass, and
        building it costs a pass of its own that prints a line per bad byte (the Cython indexer to
        the process's stderr, beyond Python's reach). FMT messages are still learnt as they come,
        by ``_parse_next``. Times come from the messages' own TimeUS / TimeMS fields."""

        def init_arrays(self, progress_callback=None):
            self.offsets = [[] for _ in range(256)]
            self.counts = [0] * 256
            self._count = 0
            self.name_to_id = {}
            self.id_to_name = {}
            self.offset = 0

        def init_arrays_fast(self, progress_callback=None):
            self.init_arrays(progress_callback)

        def init_clock(self):
            self.clock = None

    return _Reader


class _Discard(io.TextIOBase):
    """A text sink for DFReader's diagnostics (it prints a line per skipped region)."""

    def write(self, s: str) -> int:
        return len(s)


class _Collector:
    def __init__(self) -> None:
        # type -> list of (t_us, start, values...) while walking; then (t_us, start, values (n, k)) arrays
        # or None (:func:`_rows_to_arrays`)
        self.rows: dict = {k: [] for k in _FIELDS}
        self.modes: list = []                             # (t_us, start, armed or None, mode number or None)
        self.params: list = []                            # (t_us, start, name, value)
        self.texts: list = []                             # (t_us, start, text)
        self.counts: dict = {}
        self.regions: list = []                           # [start, end] byte offsets, end exclusive
        self.truncated_at = None
        self.truncated_need = 0
        self.trailing = None
        self.unusable: dict = {}                          # type -> fields its FMT lacks


def _time_getter(fmt):
    cols = fmt.colhash
    if "TimeUS" in cols:
        return lambda m: int(m.TimeUS)
    if "TimeMS" in cols:
        return lambda m: int(m.TimeMS) * 1000
    return None


def _walk(r, col: _Collector) -> None:
    """Read every message with recv_msg, tracking each one's byte range (see the module docstring)."""
    prev_end = 0
    prev_start = -1
    since_gap = RESYNC_CHAIN
    last_t = None
    getters: dict = {}
    rows, counts = col.rows, col.counts
    while True:
        m = r.recv_msg()
        if m is None:
            break
        fmt = m.fmt
        name = fmt.name
        end = r.offset
        start = end - fmt.len
        if start != prev_end:
            if col.regions and since_gap < RESYNC_CHAIN:
                col.regions[-1][1] = start        # the run since the last gap was not a real resync
            elif prev_start >= 0:
                col.regions.append([prev_start, start, True])
            else:
                col.regions.append([prev_end, start, False])
            since_gap = 0
        since_gap += 1
        prev_start, prev_end = start, end
        counts[name] = counts.get(name, 0) + 1
        if name in rows or name in _EVENTS:
            g = getters.get(name, 0)
            if g == 0:
                g = getters[name] = _time_getter(fmt)
                need = _FIELDS.get(name) or _EVENT_FIELDS.get(name, ())
                lacking = [f for f in need if f not in fmt.colhash]
                if lacking:
                    col.unusable[name] = lacking
            if name in col.unusable:
                continue
            t = g(m) if g is not None else last_t
            if g is not None:
                last_t = t
            if name in rows:
                if t is None:
                    continue
                inst = _INSTANCE.get(name)
                if inst is not None and inst in fmt.colhash and int(getattr(m, inst)) != 0:
                    continue
                rows[name].append((t, start) + tuple(getattr(m, f) for f in _FIELDS[name]))
            else:
                _collect_event(col, name, fmt, m, t, start)
    # what is left after the last complete message
    n = r.data_len
    if prev_end < n:
        dm = r.data_map
        tail = bytes(dm[prev_end:prev_end + 3])
        if len(tail) == 3 and tail[:2] == HEAD and tail[2] in r.formats and prev_end + r.formats[tail[2]].len > n:
            col.truncated_at, col.truncated_need = prev_end, r.formats[tail[2]].len
        else:
            col.trailing = (prev_end, n)


def _rows_to_arrays(col: _Collector) -> None:
    """The rows collected by :func:`_walk` as arrays: (t_us int64, start int64, values float (n, k)), or None."""
    for name, rows in col.rows.items():
        if isinstance(rows, list):
            col.rows[name] = None if not rows else (np.array([x[0] for x in rows], dtype=np.int64),
                                                    np.array([x[1] for x in rows], dtype=np.int64),
                                                    np.array([x[2:] for x in rows], dtype=float))


# ------------------------------------------------------------------------------------- the fast walk
_END, _TRUNCATED, _SPECIAL, _FULL = 0, 1, 2, 3
_INT_CHARS = frozenset("bBhHiIqQM")
_FLOAT_CHARS = frozenset("fdg")
_SCALED_CHARS = frozenset("cCeEL")
_NP_CHARS = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8", "Q": "<u8",
             "f": "<f4", "d": "<f8", "e": "<f2"}
_STRUCT_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")


class _Unsupported(Exception):
    """The fast walk cannot be sure to reproduce DFReader on this file: the DFReader walk is used."""


@jit
def _df_walk(buf, pos, n, lens, special, starts, types):
    """Message boundaries from ``pos`` on, as DFReader's ``_parse_next`` finds them: a message starts at
    0xA3 0x95 and a known type (lens[type] > 0, its length), else one byte is skipped. Fills starts /
    types. Returns (pos, messages found, status): _END (fewer than 3 bytes left), _TRUNCATED (the file
    ends inside the message at pos), _SPECIAL (the message at pos needs Python: an FMT, or a type
    whose struct does not fit its length), _FULL (the output arrays are full)."""
    nm = 0
    cap = starts.shape[0]
    while True:
        if nm == cap:
            return pos, nm, 3
        if n - pos < 3:
            return pos, nm, 0
        t = buf[pos + 2]
        if buf[pos] != 0xA3 or buf[pos + 1] != 0x95 or lens[t] == 0:
            pos += 1
            continue
        if n - pos - 3 < lens[t] - 3:
            return pos, nm, 1
        if special[t]:
            return pos, nm, 2
        starts[nm] = pos
        types[nm] = t
        nm += 1
        pos += lens[t]


@jit
def _gather(buf, starts, lo, hi):
    """The bytes lo..hi-1 of every message (starts: their offsets) as an (n, hi - lo) uint8 array."""
    out = np.empty((starts.shape[0], hi - lo), dtype=np.uint8)
    for i in range(starts.shape[0]):
        s = starts[i]
        for j in range(hi - lo):
            out[i, j] = buf[s + lo + j]
    return out


def _np_dtype(msg_struct: str, size: int) -> np.dtype:
    """A packed numpy structured dtype (fields f0, f1, ...) of a little-endian struct format."""
    if not msg_struct.startswith("<"):
        raise _Unsupported(msg_struct)
    names, formats, offsets, ofs = [], [], [], 0
    for count, ch in _STRUCT_TOKEN.findall(msg_struct[1:]):
        if ch == "s":
            f = f"S{int(count or 1)}"
        elif ch in _NP_CHARS and not count:
            f = _NP_CHARS[ch]
        else:
            raise _Unsupported(msg_struct)
        names.append(f"f{len(names)}")
        formats.append(f)
        offsets.append(ofs)
        ofs += np.dtype(f).itemsize
    if ofs != size:
        raise _Unsupported(msg_struct)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})


def _column(fmt, rec, field: str, kind: str) -> np.ndarray:
    """One field of every message of a type, as DFReader's ``DFMessage.__getattr__`` gives it: 'int' (an
    integer field, int()), 'float' (float(), then its multiplier: v / (1 / mult) for 0 < mult < 1)."""
    i = fmt.colhash[field]
    if i >= len(fmt.msg_fmts):
        raise _Unsupported(f"{fmt.name}.{field}")
    c = fmt.format[i]
    col = rec[f"f{i}"]
    if kind == "int":
        if c not in _INT_CHARS:
            raise _Unsupported(f"{fmt.name}.{field} of format {c!r}")
        return col.astype(np.int64)
    if c in _INT_CHARS or c in _FLOAT_CHARS:
        return col.astype(np.float64)
    if c in _SCALED_CHARS:
        mult = fmt.msg_mults[i]
        if not 0.0 < mult < 1.0:
            raise _Unsupported(f"{fmt.name}.{field}")
        return col.astype(np.float64) / (1 / mult)
    raise _Unsupported(f"{fmt.name}.{field} of format {c!r}")


def _df_message(fmt, buf: bytes, start: int):
    """pymavlink's DFMessage of the message at ``start``, as ``_parse_next`` builds it."""
    from pymavlink.DFReader import DFMessage

    elements = list(struct.Struct(fmt.msg_struct).unpack(buf[start + 3:start + fmt.len]))
    for a in fmt.a_indexes:
        with contextlib.suppress(Exception):
            elements[a] = array.array("h", elements[a])
    return DFMessage(fmt, elements, True, None)


def _fast_walk(buf: bytes, col: _Collector) -> None:
    """What :func:`_walk` collects, from the bytes (see the module docstring); raises _Unsupported where it
    might not be the same."""
    from pymavlink.DFReader import DFFormat, null_term

    n = len(buf)
    u8 = np.frombuffer(buf, dtype=np.uint8)
    formats = {0x80: DFFormat(0x80, "FMT", 89, "BBnNZ", "Type,Length,Name,Format,Columns")}
    fmt_unpack = struct.Struct(formats[0x80].msg_struct).unpack
    lens = np.zeros(256, dtype=np.int64)
    special = np.zeros(256, dtype=np.bool_)
    lens[0x80], special[0x80] = 89, True
    s_out, t_out = np.empty(65536, dtype=np.int64), np.empty(65536, dtype=np.uint8)
    chunks_s, chunks_t = [], []
    pos = 0
    while True:
        pos, nm, status = _df_walk(u8, pos, n, lens, special, s_out, t_out)
        if nm:
            chunks_s.append(s_out[:nm].copy())
            chunks_t.append(t_out[:nm].copy())
        if status in (_END, _TRUNCATED):
            break
        if status == _FULL:
            continue
        t = buf[pos + 2]
        if t != 0x80:                          # struct and length disagree: DFReader's unpack fails
            if n - pos - 3 < 528:
                break                          # (it gives up near the end of the file)
            pos += 3
            continue
        elements = list(fmt_unpack(buf[pos + 3:pos + 89]))
        try:
            ftype = elements[0]
            mfmt = DFFormat(ftype, null_term(elements[2]), elements[1], null_term(elements[3]),
                            null_term(elements[4]), oldfmt=formats.get(ftype, None))
        except Exception:
            pos += 3
            continue
        old = formats.get(ftype)
        if old is not None and (old.len, old.format, old.columns) != (mfmt.len, mfmt.format, mfmt.columns):
            # DFReader would go on unpacking with the struct it cached at that type's first message
            raise _Unsupported(f"format {ftype} redefined at byte offset {pos}")
        if mfmt.len < 3:
            raise _Unsupported(f"format {ftype} of length {mfmt.len}")
        formats[ftype] = mfmt
        lens[ftype] = mfmt.len
        special[ftype] = ftype == 0x80 or struct.calcsize(mfmt.msg_struct) != mfmt.len - 3
        chunks_s.append(np.array([pos], dtype=np.int64))
        chunks_t.append(np.array([0x80], dtype=np.uint8))
        pos += 89
    starts = np.concatenate(chunks_s) if chunks_s else np.zeros(0, dtype=np.int64)
    types = np.concatenate(chunks_t) if chunks_t else np.zeros(0, dtype=np.uint8)
    ends = starts + lens[types]

    # counts, gaps (the regions DFReader skipped), what is after the last message
    for t, k in enumerate(np.bincount(types, minlength=256).tolist()):
        if k:
            name = formats[t].name
            col.counts[name] = col.counts.get(name, 0) + k
    prev_ends = np.concatenate(([0], ends[:-1]))
    since_gap = RESYNC_CHAIN
    last_gap = None
    for i in np.flatnonzero(starts != prev_ends).tolist():
        since_gap = RESYNC_CHAIN + i if last_gap is None else i - last_gap
        start = int(starts[i])
        if col.regions and since_gap < RESYNC_CHAIN:
            col.regions[-1][1] = start
        elif i > 0:
            col.regions.append([int(starts[i - 1]), start, True])
        else:
            col.regions.append([0, start, False])
        last_gap = i
    prev_end = int(ends[-1]) if len(ends) else 0
    if prev_end < n:
        tail = buf[prev_end:prev_end + 3]
        if len(tail) == 3 and tail[:2] == HEAD and tail[2] in formats and prev_end + formats[tail[2]].len > n:
            col.truncated_at, col.truncated_need = prev_end, formats[tail[2]].len
        else:
            col.trailing = (prev_end, n)

    # the message types used: their times (a message without a time field takes the last time before it)
    used = {}
    for t, fmt in formats.items():
        if fmt.name in col.rows or fmt.name in _EVENTS:
            if fmt.name in used.values():
                raise _Unsupported(f"two formats named {fmt.name}")
            used[t] = fmt.name
    timed_idx, timed_t, per_type = [], [], {}
    for t, name in used.items():
        idx = np.flatnonzero(types == t)
        if not len(idx):
            continue
        fmt = formats[t]
        need = _FIELDS.get(name) or _EVENT_FIELDS.get(name, ())
        lacking = [f for f in need if f not in fmt.colhash]
        if lacking:
            col.unusable[name] = lacking
            continue
        rec = _gather(u8, starts[idx], 3, fmt.len).view(_np_dtype(fmt.msg_struct, fmt.len - 3)).reshape(-1)
        if "TimeUS" in fmt.colhash:
            tm = _column(fmt, rec, "TimeUS", "int")
        elif "TimeMS" in fmt.colhash:
            tm = _column(fmt, rec, "TimeMS", "int") * 1000
        else:
            tm = None
        if tm is not None:
            timed_idx.append(idx)
            timed_t.append(tm)
        per_type[t] = (name, fmt, idx, rec, tm)
    order = np.argsort(np.concatenate(timed_idx), kind="stable") if timed_idx else np.zeros(0, dtype=np.int64)
    all_idx = np.concatenate(timed_idx)[order] if timed_idx else np.zeros(0, dtype=np.int64)
    all_t = np.concatenate(timed_t)[order] if timed_t else np.zeros(0, dtype=np.int64)

    def times(idx, tm):
        """(t_us, has a time) per message."""
        if tm is not None:
            return tm, np.ones(len(idx), dtype=bool)
        k = np.searchsorted(all_idx, idx) - 1
        return np.where(k >= 0, all_t[np.maximum(k, 0)] if len(all_t) else 0, 0), k >= 0

    events = []
    for t, (name, fmt, idx, rec, tm) in per_type.items():
        tt, has_t = times(idx, tm)
        if name in col.rows:
            keep = has_t
            inst = _INSTANCE.get(name)
            if inst is not None and inst in fmt.colhash:
                keep = keep & (_column(fmt, rec, inst, "int") == 0)
            vals = np.column_stack([_column(fmt, rec, f, "float") for f in _FIELDS[name]])
            col.rows[name] = (tt[keep].astype(np.int64), starts[idx][keep], vals[keep]) if keep.any() else None
        else:
            events += zip(idx.tolist(), [name] * len(idx), tt.tolist(), has_t.tolist())
    for i, name, t, has_t in sorted(events):
        fmt = formats[int(types[i])]
        start = int(starts[i])
        m = _df_message(fmt, buf, start)
        _collect_event(col, name, fmt, m, t if has_t else None, start)
    for name in col.rows:
        if isinstance(col.rows[name], list):
            col.rows[name] = None


def _collect_event(col, name: str, fmt, m, t, start: int) -> None:
    """Add one non-sample message to the collection: PARM (a parameter), MSG (a text), and with a time
    t [us] MODE (the mode number), EV (armed / disarmed) and ARM (the arm state). m is the decoded
    message, fmt its DFFormat, start its byte offset; t None where no time is known yet."""
    if name == "PARM":
        col.params.append((t, start, str(m.Name), float(m.Value)))
    elif name == "MSG":
        col.texts.append((t, start, str(m.Message)))
    elif t is None:
        return
    elif name == "MODE":
        num = getattr(m, "ModeNum", None) if "ModeNum" in fmt.colhash else getattr(m, "Mode", None)
        try:
            col.modes.append((t, start, None, int(num)))
        except (TypeError, ValueError):
            pass
    elif name == "EV":
        e = int(m.Id)
        if e in (EV_ARMED, EV_DISARMED):
            col.modes.append((t, start, e == EV_ARMED, None))
    elif name == "ARM" and "ArmState" in fmt.colhash:
        col.modes.append((t, start, bool(int(m.ArmState)), None))


def _drop_rows_in_regions(rows, regions: list):
    """The (t, start, values) arrays without the messages that start inside a region [a, b)."""
    if rows is None or not regions:
        return rows
    lo = np.array([a for a, _ in regions])
    hi = np.array([b for _, b in regions])
    k = np.searchsorted(lo, rows[1], side="right") - 1
    bad = (k >= 0) & (rows[1] < hi[np.maximum(k, 0)])
    if not bad.any():
        return rows
    if bad.all():
        return None
    return tuple(a[~bad] for a in rows)


def _drop_in_regions(rows: list, regions: list) -> list:
    if not regions or not rows:
        return rows
    lo = np.array([a for a, _ in regions])
    hi = np.array([b for _, b in regions])
    starts = np.array([r[1] for r in rows])
    k = np.searchsorted(lo, starts, side="right") - 1
    bad = (k >= 0) & (starts < hi[np.maximum(k, 0)])
    if not bad.any():
        return rows
    return [r for r, b in zip(rows, bad.tolist()) if not b]


def _dfreader_walk(path: Path, col: _Collector, warnings: list) -> None:
    """:func:`_walk` on pymavlink's DFReader (its diagnostics discarded)."""
    out = _Discard()
    r = None
    try:
        with contextlib.redirect_stderr(out), contextlib.redirect_stdout(out):
            try:
                r = _reader_class()(str(path), zero_time_base=True)
            except Exception as e:          # DFReader raises anything from struct.error to IndexError
                raise LogFormatError(f"{path}: DFReader cannot open the file: {type(e).__name__}: {e}") from e
            try:
                _walk(r, col)
            except Exception as e:          # keep what was read before the failure
                warnings.append(f"DFReader failed at byte offset {getattr(r, 'offset', '?')}: "
                                f"{type(e).__name__}: {e}; data read up to there")
    finally:
        if r is not None:
            with contextlib.suppress(Exception):
                r.close()


def read_dataflash(path, *, t_start_s: float | None = None, t_end_s: float | None = None) -> LogData:
    """Read an ArduPilot DataFlash binary log into a :class:`~flightctl.logs.common.LogData`.

    Parameters
    ----------
    path : str or Path
        The .bin file (recognised by its content, not its name).
    t_start_s, t_end_s : float, optional
        Keep samples with t_start_s <= t <= t_end_s [s, log clock = ArduPilot boot time, the same
        clock as ``t_us``]; None = from the start / to the end.

    Samples: ImuSample from IMU (first IMU only; FRD, specific force); MagSample from MAG
    (milligauss -> gauss, FRD); BaroSample from BARO.Alt, offset so that at the first EKF1 sample it
    equals h = -PD there (relative to its first value without EKF1); AttitudeSample from ATT (deg ->
    rad, yaw wrapped to (-pi, pi]); LocalPosition and PositionSample from EKF1 (or NKF1 / XKF1)
    PN, PE, PD, VN, VE, VD; Heartbeat from MODE (ArduCopter mode names) and EV / ARM (armed; before
    the first such message: disarmed). reference: ATT and CTUN.Alt. info['COMPASS_DEC'] [rad].

    Damaged files: see the module docstring. Raises LogFormatError when the file is not a DataFlash
    log, DFReader cannot open it, or no usable sensor data is left.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(3)
    except OSError as e:
        raise LogFormatError(f"{path}: cannot read: {e}") from e
    if size == 0:
        raise LogFormatError(f"{path}: empty file")
    if head[:2] != HEAD:
        raise LogFormatError(f"{path}: not a DataFlash log: byte offset 0 holds {head[:2].hex()} instead of a3 95")
    col = _Collector()
    warnings: list = []
    fast = False
    if JIT:
        try:
            with contextlib.redirect_stderr(_Discard()), contextlib.redirect_stdout(_Discard()):
                _fast_walk(path.read_bytes(), col)      # (pymavlink's DFFormat prints its complaints)
            fast = True
        except Exception:       # _Unsupported, or anything unforeseen: DFReader's walk, as without numba
            col = _Collector()
    if not fast:
        _dfreader_walk(path, col, warnings)
    _rows_to_arrays(col)

    warnings += region_warnings([(a, b, "unparseable data", d) for a, b, d in col.regions], size + 1,
                                MAX_REGION_WARNINGS)
    if col.truncated_at is not None:
        have = size - col.truncated_at
        warnings.append(f"truncated file: it ends at byte offset {size} inside a message starting at byte offset "
                        f"{col.truncated_at} ({have} of its {col.truncated_need} bytes present); data read up to "
                        f"byte offset {col.truncated_at}")
    if col.trailing is not None:
        a, b = col.trailing
        warnings.append(f"{b - a} bytes after the last complete message, byte offsets {a}..{b - 1}, are not a "
                        f"message (ignored)")
    for name, lacking in col.unusable.items():
        warnings.append(f"{name} messages lack the field(s) {', '.join(lacking)} (a format this reader does not "
                        f"know): not used")
    regions = [(a, b) for a, b, _ in col.regions]
    for k in col.rows:
        col.rows[k] = _drop_rows_in_regions(col.rows[k], regions)
    modes = _drop_in_regions(col.modes, regions)
    params = {name: value for _, _, name, value in _drop_in_regions(col.params, regions)}
    texts = [text for _, _, text in _drop_in_regions(col.texts, regions)]

    st = Streams()
    src = st.source
    vehicle = next((s for s in texts if re.search(r"(Copter|Plane|Rover|Sub|Tracker|Blimp)", s)), None)
    mav_type = 2
    if vehicle and "Plane" in vehicle:
        mav_type = 1
    elif vehicle and "Rover" in vehicle:
        mav_type = 10
    elif vehicle and "Sub" in vehicle:
        mav_type = 12

    def arr(name):
        rows = col.rows[name]
        if rows is None:
            return None, None, None
        t, o, a = rows
        return t, o, a

    t, o, a = arr("IMU")
    if t is not None:
        st.imu, st.offsets["imu"], src["imu"] = (t, a[:, 0:3], a[:, 3:6]), o, "IMU"
    else:
        src["imu_missing"] = "the log has no IMU messages"
    t, o, a = arr("MAG")
    if t is not None:
        st.mag, st.offsets["mag"], src["mag"] = (t, a / 1000.0), o, "MAG"
    else:
        src["mag_missing"] = "the log has no MAG messages"
    t, o, a = arr("BARO")
    if t is not None:
        st.baro, st.offsets["baro"], src["baro"] = (t, a[:, 0]), o, "BARO.Alt"
    else:
        src["baro_missing"] = "the log has no BARO messages"
    t, o, a = arr("ATT")
    if t is not None:
        e = np.radians(a)
        e[:, 2] = wrap_pi_array(e[:, 2])
        st.att, st.offsets["att"], src["att"] = (t, e), o, "ATT"
    else:
        src["att_missing"] = "the log has no ATT messages"
    for ek in ("EKF1", "NKF1", "XKF1"):
        t, o, a = arr(ek)
        if t is not None:
            st.lpos, st.offsets["lpos"], src["lpos"] = (t, a[:, 0:3], a[:, 3:6]), o, f"{ek}.PN/PE/PD"
            st.pos, st.offsets["pos"], src["pos"] = (t, a[:, 0], a[:, 1]), o, f"{ek}.PN/PE"
            st.derived.add("pos")
            break
    else:
        src["lpos_missing"] = src["pos_missing"] = "the log has no EKF1 (or NKF1 / XKF1) messages"
    t, o, a = arr("CTUN")
    if t is not None:
        st.ref_alt, st.offsets["ref_alt"], src["ref_alt"] = (t, a[:, 0]), o, "CTUN.Alt"
    else:
        src["ref_alt_missing"] = "the log has no CTUN messages"

    modes.sort(key=lambda x: x[0])
    for tm, _, armed, num in modes:
        if num is None:
            st.modes.append((tm, armed, None, 0))
        else:
            st.modes.append((tm, None, decode_mode(3, mav_type, 1, num), num))
    if not any(x[2] is not None for x in modes):
        warnings.append("no EV/ARM arming messages: arming state unknown (heartbeat says disarmed)")

    info = {
        "software": vehicle,
        "hardware": None,
        "vehicle_type": mav_type,
        "params": params,
        "messages": texts[:20],
        "message_counts": dict(sorted(col.counts.items())),
        "corrupt_regions": regions,
        "bytes_skipped": int(sum(b - a for a, b in regions)),
        "truncated_at": col.truncated_at,
        "file_size": size,
    }
    for s in texts:
        mm = re.match(r"^(\S+) [0-9A-F]{8} [0-9A-F]{8} [0-9A-F]{8}", s)
        if mm:
            info["hardware"] = mm.group(1)
        if s.startswith("Frame: "):
            info["frame"] = s[7:]
    if "COMPASS_DEC" in params:
        info["COMPASS_DEC"] = params["COMPASS_DEC"]                 # [rad]
        info["mag_declination_rad"] = params["COMPASS_DEC"]
    if regions:
        info["corrupt_summary"] = fmt_list([f"{a}..{b - 1}" for a, b in regions])
    return assemble(path, "dataflash", "ArduPilot", st, warnings, info, t_start_s, t_end_s, mav_type=mav_type)
