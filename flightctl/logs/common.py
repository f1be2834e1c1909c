"""What the flight-log readers share: :class:`LogData`, :class:`LogFormatError`, and the assembly of
per-stream numpy arrays into the project's typed samples.

A reader (:mod:`flightctl.logs.ulog`, :mod:`flightctl.logs.dataflash`) decodes its format into
:class:`Streams` (numpy arrays, SI units, NED / FRD frames, integer microseconds on the log's clock)
and hands them to :func:`assemble`, which drops samples that go back in time or hold non-finite
values, puts the barometer in the local-position altitude datum, cuts the time window, synthesizes
the heartbeats and builds the sorted event list.
"""

from __future__ import annotations

import bisect
import contextlib
import gc
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightctl.frames import TWO_PI, quaternion_to_euler
from flightctl.mavlink.events import Heartbeat, LocalPosition
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample

AUTOPILOT_IDS = {"PX4": 12, "ArduPilot": 3}        # MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA
SENSOR_KINDS = ("ImuSample", "MagSample", "BaroSample", "AttitudeSample", "PositionSample", "LocalPosition")
KINDS = SENSOR_KINDS + ("Heartbeat",)
MAX_LISTED = 5                                      # corrupt regions / dropped samples named one by one


class LogFormatError(ValueError):
    """Nothing usable in a flight log: the message names the file and what was wrong (and the byte
    offset when there is one)."""


@dataclass
class LogData:
    """One flight log, read into the project's typed samples.

    Attributes
    ----------
    path : Path
        The file read.
    fmt : str
        'ulog' or 'dataflash'.
    autopilot : str
        'PX4' or 'ArduPilot'.
    events : list
        Every sample and event, in timestamp order (stable sort by t_us; a heartbeat comes before
        samples of the same microsecond): :class:`~flightctl.types.ImuSample` (FRD; gyro [rad/s],
        specific force [m/s^2], (0, 0, -g) at rest), :class:`~flightctl.types.MagSample` [gauss, FRD],
        :class:`~flightctl.types.BaroSample` [m, up, local-position datum: see :func:`align_baro`],
        :class:`~flightctl.types.AttitudeSample` (ZYX [rad], yaw in (-pi, pi]),
        :class:`~flightctl.types.PositionSample` (north, east [m]),
        :class:`~flightctl.mavlink.events.LocalPosition` (NED [m], [m/s]) and synthesized
        :class:`~flightctl.mavlink.events.Heartbeat` (one at the first sample, one at each change of
        arming state or flight mode).
    reference : dict
        The autopilot's own estimate as numpy arrays: 'att_t_us' (n,) int64 [us], 'att_euler_rad'
        (n, 3) ZYX [rad]; 'alt_t_us' (m,) int64 [us], 'alt_m' (m,) [m, up].
    warnings : list of str
        Human-readable problems: each corrupt region names its byte offsets, a cut file the offset
        where the data ends, dropped samples their time, missing kinds what was missing.
    counts : dict
        Number of events per kind ('ImuSample', ..., 'Heartbeat'; 0 for a missing kind).
    imu_rate_hz : float
        Mean IMU rate over the log, (n - 1) / (t_last - t_first) [Hz]; 0.0 with fewer than 2 samples.
    t0_us : int
        Time of the first event [us, log clock].
    duration_s : float
        Last minus first event time [s].
    info : dict
        'hardware', 'software', 'vehicle_type' (MAV_TYPE), 'params' (all parameters), parameters of
        interest at the top level (ArduPilot 'COMPASS_DEC' [rad], PX4 'EKF2_MAG_DECL' [deg];
        'mag_declination_rad' for both), 'baro_offset_m' and 'baro_datum' (see :func:`align_baro`),
        'message_counts' (messages per type in the file), 'corrupt_regions' ([(start, end), ...]
        byte offsets, end exclusive), 'bytes_skipped', 'truncated_at' (offset where the data of a cut
        file ends, or None), 'dropped_backwards', 'dropped_nonfinite', 'dropped_jumps' and
        'dropped_implausible' (samples dropped per stream: back in time, non-finite, isolated by a time
        jump, physically impossible or marked valid by damage), 'sources' (where each kind came from).
    event_t_us : np.ndarray
        (len(events),) int64: the time of each event [us], heartbeats included (a Heartbeat carries no
        time of its own).
    """

    path: Path
    fmt: str
    autopilot: str
    events: list
    reference: dict
    warnings: list
    counts: dict
    imu_rate_hz: float
    t0_us: int
    duration_s: float
    info: dict
    event_t_us: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


@dataclass
class Streams:
    """Decoded log data handed to :func:`assemble`; every array is numpy, times int64 [us].

    Each stream is a tuple of arrays or None when the log does not have it:
    imu (t, gyro (n,3) [rad/s FRD], accel (n,3) [m/s^2 FRD]); mag (t, field (n,3) [gauss FRD]);
    baro (t, alt (n,) [m, up, any datum]); att (t, euler (n,3) ZYX [rad]);
    lpos (t, pos (n,3) NED [m], vel (n,3) NED [m/s]); pos (t, north (n,), east (n,)) [m];
    ref_alt (t, alt (n,) [m, up]); modes: list of (t_us, armed or None, mode name, custom_mode) in
    time order, None meaning "unchanged".
    ``offsets`` maps a stream name to the byte offset of each sample (DataFlash), for warnings.
    ``source`` maps a stream name to where it came from, e.g. 'sensor_combined', and
    '<name>_missing' to why it is missing, e.g. 'the log has no IMU messages'.
    ``derived`` names streams taken from another one (PositionSample from the local position): they
    are cleaned the same way, but their dropped samples are not warned about twice.
    ``implausible`` maps a stream name to the number of samples the reader already dropped as damage
    its format cannot flag (e.g. a validity flag set by a flipped bit); the reader warns about them.
    """

    imu: tuple | None = None
    mag: tuple | None = None
    baro: tuple | None = None
    att: tuple | None = None
    lpos: tuple | None = None
    pos: tuple | None = None
    ref_alt: tuple | None = None
    modes: list = field(default_factory=list)
    offsets: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)
    derived: set = field(default_factory=set)
    implausible: dict = field(default_factory=dict)


_STREAM_KIND = {"imu": "ImuSample", "mag": "MagSample", "baro": "BaroSample", "att": "AttitudeSample",
                "pos": "PositionSample", "lpos": "LocalPosition"}


@contextlib.contextmanager
def gc_paused():
    """Python's cyclic garbage collector off for the duration (restored after, as it was).

    Reading a log allocates tens of thousands of sample objects at once, none of them in a reference
    cycle; with the collector on, each collection of the older generations walks all of them (and
    everything else the process holds) again: reading sample.ulg took 0.11-0.25 s instead of 0.07 s."""
    if not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


# ------------------------------------------------------------------------------------- numerics
def wrap_pi_array(a: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to (-pi, pi] (vectorized :func:`flightctl.frames.wrap_pi`)."""
    w = np.mod(np.asarray(a, dtype=float) + math.pi, TWO_PI)
    w[w <= 0.0] += TWO_PI
    return w - math.pi


def quaternions_to_euler(q: np.ndarray) -> np.ndarray:
    """(n, 3) ZYX Euler angles (roll, pitch, yaw) [rad], yaw in (-pi, pi], of (n, 4) quaternions
    (w, x, y, z) rotating FRD into NED: :func:`flightctl.frames.quaternion_to_euler`, vectorised
    (the same formulas; the pitch sine is clamped to [-1, 1] as there, a NaN sine giving +90 deg)."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    if len(q) == 0:
        return np.zeros((0, 3))
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    e = np.empty((len(q), 3))
    e[:, 0] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    s = np.where(s < 1.0, s, 1.0)          # max(-1, min(1, s)) with Python's NaN semantics
    s = np.where(s > -1.0, s, -1.0)
    e[:, 1] = np.arcsin(s)
    e[:, 2] = wrap_pi_array(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
    return e


def monotonic_keep(t: np.ndarray) -> np.ndarray:
    """Boolean mask keeping the longest non-decreasing subsequence of times ``t``.

    The fewest samples are dropped to make the stream monotonic, so a single sample that jumps back
    (or a single one that jumps far ahead) is what goes, not the samples around it. Equal times are
    kept. O(n log n); only called when ``t`` is not already sorted.
    """
    t = np.asarray(t)
    keep = np.ones(len(t), dtype=bool)
    if len(t) < 2 or not np.any(t[1:] < t[:-1]):
        return keep
    vals = t.tolist()
    tails: list = []          # smallest tail value of a subsequence of each length
    tails_idx: list = []
    prev = [-1] * len(vals)
    for i, v in enumerate(vals):
        k = bisect.bisect_right(tails, v)
        if k == len(tails):
            tails.append(v)
            tails_idx.append(i)
        else:
            tails[k] = v
            tails_idx[k] = i
        prev[i] = tails_idx[k - 1] if k > 0 else -1
    keep[:] = False
    i = tails_idx[-1]
    while i >= 0:
        keep[i] = True
        i = prev[i]
    return keep


#: a forward time step is a jump when it exceeds both this [us] and JUMP_INTERVALS median intervals
JUMP_MIN_US = 1_000_000
JUMP_INTERVALS = 1000
#: a run of samples cut off by jumps is damage when it holds at most this many samples (and at most
#: 1/1000 of its stream): a flipped timestamp bit moves one sample, never a whole stretch of a stream
ISOLATED_MAX = 3
#: an IMU gap this long [us] (and over GAP_INTERVALS median intervals) is warned about
GAP_MIN_US = 500_000
GAP_INTERVALS = 20


#: no IMU measures beyond these (the widest MEMS full-scale ranges are about +-4000 deg/s = 70 rad/s and
#: +-64 g = 630 m/s^2; log171's crash saturates its MPU6000 at 35.3 rad/s and reads up to 105 m/s^2): a
#: component beyond them is a damaged value, not a measurement [rad/s], [m/s^2]
IMU_GYRO_LIMIT_RAD_S = 100.0
IMU_ACCEL_LIMIT_M_S2 = 1000.0


def imu_out_of_range(gyro: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Boolean mask of the IMU samples (gyro (n, 3) [rad/s], accel (n, 3) [m/s^2]) with a component beyond
    any IMU's measuring range (:data:`IMU_GYRO_LIMIT_RAD_S`, :data:`IMU_ACCEL_LIMIT_M_S2`): a flipped
    exponent bit, or a record whose fields are another record's bytes (a duplicated piece of a DataFlash
    log that still frames). Non-finite values are not flagged here (they are dropped as non-finite)."""
    g = np.abs(np.asarray(gyro, dtype=float).reshape(-1, 3))
    a = np.abs(np.asarray(accel, dtype=float).reshape(-1, 3))
    return np.any(g > IMU_GYRO_LIMIT_RAD_S, axis=1) | np.any(a > IMU_ACCEL_LIMIT_M_S2, axis=1)


def median_interval_us(t: np.ndarray) -> float:
    """Median of the positive steps of times ``t`` [us] (0.0 when there are none)."""
    d = np.diff(np.asarray(t, dtype=np.int64))
    d = d[d > 0]
    return float(np.median(d)) if d.size else 0.0


def isolated_jumps(t: np.ndarray, min_jump_us: int = JUMP_MIN_US) -> np.ndarray:
    """Boolean mask of the samples of a non-decreasing time series ``t`` [us] that a forward time jump
    isolates from the rest: damage, not data.

    The series is cut at every step longer than ``max(min_jump_us, JUMP_INTERVALS x`` the median step``)``
    (relative to the stream's own rate). Every piece but the largest that holds at most
    ``max(ISOLATED_MAX, n // 1000)`` samples is flagged: one flipped bit in a timestamp moves one sample
    far ahead (into the future of the log, e.g. t = 1.15e12 s), and a replay would tick all the way to it.
    A real gap (a stream that stops and resumes) leaves large pieces on both sides, which are kept.
    """
    t = np.asarray(t, dtype=np.int64)
    bad = np.zeros(len(t), dtype=bool)
    if len(t) < 3:
        return bad
    med = median_interval_us(t)
    cuts = np.flatnonzero(np.diff(t) > max(min_jump_us, JUMP_INTERVALS * med)) + 1
    if cuts.size == 0:
        return bad
    bounds = np.concatenate(([0], cuts, [len(t)]))
    sizes = np.diff(bounds)
    big = int(np.argmax(sizes))
    small = max(ISOLATED_MAX, len(t) // 1000)
    for k in range(len(sizes)):
        if k != big and sizes[k] <= small:
            bad[bounds[k]:bounds[k + 1]] = True
    return bad


def gaps_us(t: np.ndarray) -> list:
    """(start [us], length [us]) of each gap of a time series ``t``: a step longer than
    ``max(GAP_MIN_US, GAP_INTERVALS x`` the median step``)``."""
    t = np.asarray(t, dtype=np.int64)
    if len(t) < 3:
        return []
    d = np.diff(t)
    lim = max(GAP_MIN_US, GAP_INTERVALS * median_interval_us(t))
    return [(int(t[i]), int(d[i])) for i in np.flatnonzero(d > lim)]


def find_timestamp_offset(data: bytes | None, t_us: int) -> int | None:
    """Byte offset of the 8-byte little-endian timestamp ``t_us`` in a ULog's bytes (a damaged time is
    all but unique in a file), or None."""
    if data is None:
        return None
    if not 0 <= t_us < 2 ** 64:
        return None
    b = int(t_us).to_bytes(8, "little", signed=False)
    i = data.find(b)
    if i < 0 and t_us >= 1 << 32:
        # a time made of a message timestamp plus a small relative one (PX4's *_timestamp_relative):
        # the message's timestamp shares the high five bytes
        i = data.find(b[3:])
        i = i - 3 if i >= 3 else -1
    return i if i >= 0 else None


def fmt_t(t_us: int) -> str:
    """'12.345678 s' for a time in microseconds."""
    return f"{t_us / 1e6:.6f} s"


def fmt_list(items: list, limit: int = MAX_LISTED) -> str:
    """Comma-separated items, the first ``limit`` then '... (N more)'."""
    head = ", ".join(str(i) for i in items[:limit])
    return head + (f", ... ({len(items) - limit} more)" if len(items) > limit else "")


def corrupt_warning(start: int, end: int, why: str, dropped: bool, resynced: bool) -> str:
    """The warning for a skipped region [start, end) of byte offsets (end exclusive)."""
    text = f"corrupt data: skipped {end - start} bytes at byte offsets {start}..{end - 1} ({why}"
    if dropped:
        text += f"; the message at byte offset {start}, which runs into it, is dropped too"
    text += "); " + (f"resynchronised at byte offset {end}" if resynced else "nothing readable after it")
    return text


def region_warnings(regions: list, file_size: int, limit: int = 20) -> list:
    """Warnings for corrupt regions [(start, end, why, dropped), ...]: one each for the first
    ``limit``, then one summary of the rest."""
    out = [corrupt_warning(a, b, why, dropped, b < file_size) for a, b, why, dropped in regions[:limit]]
    if len(regions) > limit:
        rest = regions[limit:]
        out.append(f"corrupt data: {len(rest)} more corrupt regions, {sum(r[1] - r[0] for r in rest)} bytes in all, "
                   f"between byte offsets {rest[0][0]} and {rest[-1][1] - 1} (info['corrupt_regions'] lists "
                   f"them all)")
    return out


def align_baro(baro_t: np.ndarray, baro_alt: np.ndarray, lpos_t: np.ndarray | None,
               lpos_z: np.ndarray | None) -> tuple:
    """Barometric altitude [m, up] moved to the local-position datum.

    The baro is offset so that at the first local-position sample its altitude (linearly
    interpolated at that time, held at the ends) equals h = -z of that sample. Without local
    position, the altitude is relative to the first baro sample. Returns (alt, offset_m, datum text).
    """
    if len(baro_t) == 0:
        return baro_alt, 0.0, "none"
    if lpos_t is not None and len(lpos_t):
        at = float(np.interp(float(lpos_t[0]), baro_t.astype(float), baro_alt))
        off = -float(lpos_z[0]) - at
        return baro_alt + off, off, f"local position (h = -z = {-float(lpos_z[0]):.3f} m at {fmt_t(int(lpos_t[0]))})"
    off = -float(baro_alt[0])
    return baro_alt + off, off, "first baro sample (no local position in the log)"


# ------------------------------------------------------------------------------------- assembly
def _clean(name: str, arrays: tuple, offsets, warnings: list, dropped_back: dict, dropped_nan: dict,
           what: str, dropped_jump: dict | None = None, locate=None, dropped_range: dict | None = None) -> tuple:
    """Drop samples whose time goes backwards (longest monotonic run kept), hold non-finite values, are
    (IMU only, when ``dropped_range`` is given) beyond any IMU's range (:func:`imu_out_of_range`), or
    are isolated by a forward time jump (:func:`isolated_jumps`); each with a warning. ``locate(t_us)``
    gives the byte offset of a sample when ``offsets`` is None (or None)."""
    dropped_jump = {} if dropped_jump is None else dropped_jump
    t = arrays[0]
    keep = monotonic_keep(t)
    nb = int(len(t) - keep.sum())
    if nb:
        bad = np.nonzero(~keep)[0]
        if offsets is not None:
            where = [f"t={fmt_t(int(t[i]))} at byte offset {int(offsets[i])}" for i in bad[:MAX_LISTED]]
        else:
            where = []
            for i in bad[:MAX_LISTED].tolist():
                ofs = locate(int(t[i])) if locate is not None and t[i] >= 1 << 32 else None
                where.append(f"t={fmt_t(int(t[i]))}" + (f" at byte offset {ofs}" if ofs is not None else ""))
        if nb > MAX_LISTED:
            where.append(f"... ({nb - MAX_LISTED} more)")
        warnings.append(f"{what}: dropped {nb} sample(s) whose timestamp goes backwards ({', '.join(where)})")
        dropped_back[name] = nb
    fin = keep.copy()
    for a in arrays[1:]:
        a2 = a.reshape(len(t), -1)
        fin &= np.all(np.isfinite(a2), axis=1)
    nn = int(keep.sum() - fin.sum())
    if nn:
        bad = np.nonzero(keep & ~fin)[0]
        warnings.append(f"{what}: dropped {nn} sample(s) with non-finite values (first at t={fmt_t(int(t[bad[0]]))})")
        dropped_nan[name] = nn
    if nb or nn:
        arrays = tuple(a[fin] for a in arrays)
        if offsets is not None:
            offsets = np.asarray(offsets)[fin]
    if name == "imu" and dropped_range is not None:
        out = imu_out_of_range(arrays[1], arrays[2])
        nr = int(out.sum())
        if nr:
            t = arrays[0]
            where = []
            for i in np.flatnonzero(out)[:MAX_LISTED].tolist():
                ofs = int(offsets[i]) if offsets is not None else (locate(int(t[i])) if locate else None)
                where.append(f"t={fmt_t(int(t[i]))}" + (f" at byte offset {ofs}" if ofs is not None else ""))
            if nr > MAX_LISTED:
                where.append(f"... ({nr - MAX_LISTED} more)")
            warnings.append(f"{what}: dropped {nr} sample(s) beyond any IMU's measuring range (|gyro| > "
                            f"{IMU_GYRO_LIMIT_RAD_S:g} rad/s or |accel| > {IMU_ACCEL_LIMIT_M_S2:g} m/s^2; damage: "
                            f"{'; '.join(where)})")
            dropped_range[name] = nr
            arrays = tuple(a[~out] for a in arrays)
            if offsets is not None:
                offsets = np.asarray(offsets)[~out]
    t = arrays[0]
    jump = isolated_jumps(t)
    nj = int(jump.sum())
    if nj:
        bad = np.flatnonzero(jump)
        where = []
        for i in bad[:MAX_LISTED].tolist():
            ofs = int(offsets[i]) if offsets is not None else (locate(int(t[i])) if locate else None)
            step = int(t[i] - t[i - 1]) if i > 0 and not jump[i - 1] else None
            where.append(f"t={fmt_t(int(t[i]))}" + (f", {step / 1e6:.6g} s after the previous sample" if step else "")
                         + (f", at byte offset {ofs}" if ofs is not None else ""))
        if nj > MAX_LISTED:
            where.append(f"... ({nj - MAX_LISTED} more)")
        warnings.append(f"{what}: dropped {nj} sample(s) isolated by a forward time jump (damage: "
                        f"{'; '.join(where)})")
        dropped_jump[name] = nj
        arrays = tuple(a[~jump] for a in arrays)
        if offsets is not None:
            offsets = np.asarray(offsets)[~jump]
    return arrays, offsets


#: a sample further than max(SPAN_MARGIN_MIN_US, SPAN_MARGIN_FRACTION x span) outside the span of the
#: log's largest stream is damage (a stream of one or two samples has no rate of its own to judge by)
SPAN_MARGIN_MIN_US = 10_000_000
SPAN_MARGIN_FRACTION = 0.5


def _drop_outside_span(clean: dict, streams: Streams, labels: dict, warnings: list, dropped_jump: dict,
                       locate) -> None:
    """Drop (in place, with a warning) the samples of every stream that lie far outside the time span of
    the log's largest stream: what :func:`isolated_jumps` cannot see in a stream too short to have a rate
    (a single barometer sample dated 2,290 s in a 69 s log, from one flipped bit, made a replay tick for
    36 minutes of log time)."""
    if not clean:
        return
    main = max(clean, key=lambda k: len(clean[k][0]))
    tm = clean[main][0]
    span = int(tm[-1] - tm[0])
    margin = max(SPAN_MARGIN_MIN_US, int(SPAN_MARGIN_FRACTION * span))
    lo, hi = int(tm[0]) - margin, int(tm[-1]) + margin
    for name in list(clean):
        arrs = clean[name]
        t = arrs[0]
        out = (t < lo) | (t > hi)
        n = int(out.sum())
        if not n:
            continue
        offs = streams.offsets.get(name)
        where = []
        for i in np.flatnonzero(out)[:MAX_LISTED].tolist():
            ofs = int(offs[i]) if offs is not None and len(offs) == len(t) else (locate(int(t[i])) if locate else None)
            where.append(f"t={fmt_t(int(t[i]))}" + (f" at byte offset {ofs}" if ofs is not None else ""))
        if n > MAX_LISTED:
            where.append(f"... ({n - MAX_LISTED} more)")
        if name not in streams.derived:
            warnings.append(f"{labels.get(name, name)}: dropped {n} sample(s) far outside the log's time span "
                            f"{fmt_t(int(tm[0]))}..{fmt_t(int(tm[-1]))} (damage: {'; '.join(where)})")
        dropped_jump[name] = dropped_jump.get(name, 0) + n
        keep = ~out
        if keep.any():
            clean[name] = tuple(a[keep] for a in arrs)
        else:
            del clean[name]


def _window(arrays: tuple, lo: int | None, hi: int | None) -> tuple:
    if lo is None and hi is None:
        return arrays
    t = arrays[0]
    m = np.ones(len(t), dtype=bool)
    if lo is not None:
        m &= t >= lo
    if hi is not None:
        m &= t <= hi
    return tuple(a[m] for a in arrays)


def _tuples(a: np.ndarray):
    return map(tuple, a.tolist())


def assemble(path: Path, fmt: str, autopilot: str, streams: Streams, warnings: list, info: dict,
             t_start_s: float | None = None, t_end_s: float | None = None, mav_type: int = 2) -> LogData:
    """Build a :class:`LogData` from decoded ``streams``.

    Steps: per stream, drop samples going back in time (:func:`monotonic_keep`), non-finite, beyond any
    IMU's range (:func:`imu_out_of_range`) or isolated by a time jump (each with a warning); put the baro
    in the local-position datum (:func:`align_baro`, on the whole log); keep t_start_s <= t <= t_end_s
    [s on the log clock, inclusive; None = open]; synthesize the heartbeats; sort. Raises LogFormatError
    when no sensor sample of any kind is left.
    """
    dropped_back: dict = {}
    dropped_nan: dict = {}
    dropped_jump: dict = {}
    dropped_range: dict = dict(streams.implausible)
    clean: dict = {}
    labels = streams.source
    file_bytes: list = []

    def locate(t_us: int):          # a ULog's samples carry no byte offset: find the damaged time's bytes
        if fmt != "ulog":
            return None
        if not file_bytes:
            try:
                file_bytes.append(Path(path).read_bytes())
            except OSError:
                file_bytes.append(None)
        return find_timestamp_offset(file_bytes[0], t_us)

    for name in ("imu", "mag", "baro", "att", "lpos", "pos", "ref_alt"):
        arrs = getattr(streams, name)
        if arrs is None or len(arrs[0]) == 0:
            continue
        arrs = tuple(np.asarray(a) for a in arrs)
        arrs = (arrs[0].astype(np.int64),) + arrs[1:]
        what = labels.get(name, name)
        sink = [] if name in streams.derived else warnings
        arrs, _ = _clean(name, arrs, streams.offsets.get(name), sink, dropped_back, dropped_nan, what,
                         dropped_jump, locate, dropped_range)
        if len(arrs[0]):
            clean[name] = arrs
    _drop_outside_span(clean, streams, labels, warnings, dropped_jump, locate)
    file_bytes.clear()
    info["imu_gaps"] = gaps_us(clean["imu"][0]) if "imu" in clean else []
    for t_gap, d_gap in info["imu_gaps"][:MAX_LISTED]:
        warnings.append(f"{labels.get('imu', 'imu')}: no IMU sample for {d_gap / 1e6:.3f} s after t={fmt_t(t_gap)} "
                        "(a gap in the log)")
    if len(info["imu_gaps"]) > MAX_LISTED:
        warnings.append(f"{labels.get('imu', 'imu')}: {len(info['imu_gaps']) - MAX_LISTED} more IMU gaps")

    if "baro" in clean:
        bt, balt = clean["baro"]
        lp = clean.get("lpos")
        alt, off, datum = align_baro(bt, balt.astype(float), lp[0] if lp else None, lp[1][:, 2] if lp else None)
        clean["baro"] = (bt, alt)
        info["baro_offset_m"] = off
        info["baro_datum"] = datum

    lo = None if t_start_s is None else int(math.ceil(t_start_s * 1e6))
    hi = None if t_end_s is None else int(math.floor(t_end_s * 1e6))
    for name in list(clean):
        clean[name] = _window(clean[name], lo, hi)

    blocks_t: list = []
    blocks_obj: list = []
    counts = {k: 0 for k in KINDS}

    def add(kind: str, t: np.ndarray, objs: list) -> None:
        counts[kind] += len(objs)
        blocks_t.append(t)
        blocks_obj.append(objs)

    sample_t: list = []
    if "imu" in clean:
        t, g, a = clean["imu"]
        add("ImuSample", t, list(map(ImuSample, t.tolist(), _tuples(g.astype(float)), _tuples(a.astype(float)))))
    if "mag" in clean:
        t, m = clean["mag"]
        add("MagSample", t, list(map(MagSample, t.tolist(), _tuples(m.astype(float)))))
    if "baro" in clean:
        t, h = clean["baro"]
        add("BaroSample", t, list(map(BaroSample, t.tolist(), h.astype(float).tolist())))
    if "att" in clean:
        t, e = clean["att"]
        add("AttitudeSample", t, list(map(AttitudeSample, t.tolist(), _tuples(e.astype(float)))))
    if "pos" in clean:
        t, n, e = clean["pos"]
        add("PositionSample", t, list(map(PositionSample, t.tolist(), n.astype(float).tolist(),
                                          e.astype(float).tolist())))
    if "lpos" in clean:
        t, p, v = clean["lpos"]
        add("LocalPosition", t, list(map(LocalPosition, t.tolist(), _tuples(p.astype(float)),
                                         _tuples(v.astype(float)))))
    for t in blocks_t:
        if len(t):
            sample_t.append((int(t[0]), int(t[-1])))

    for kind, name in zip(SENSOR_KINDS, ("imu", "mag", "baro", "att", "pos", "lpos")):
        if counts[kind] == 0:
            why = labels.get(name + "_missing") or f"no {labels.get(name, name)} data"
            if (lo is not None or hi is not None) and getattr(streams, name) is not None \
                    and len(getattr(streams, name)[0]):
                why = f"{labels.get(name, name)}: no sample in the time window"
            warnings.append(f"missing {kind}: {why}")
    if not sample_t:
        window = "" if lo is None and hi is None else f" in the time window {t_start_s}..{t_end_s} s"
        problems = "; ".join(warnings) if warnings else "no sensor messages"
        raise LogFormatError(f"{path}: no usable sensor data{window} ({problems})")

    t0 = min(s[0] for s in sample_t)
    t1 = max(s[1] for s in sample_t)

    # Heartbeats: the state at the first sample, then one at every change of arming or mode.
    hb_t, hbs = _heartbeats(streams.modes, t0, t1, autopilot, mav_type)
    counts["Heartbeat"] = len(hbs)
    blocks_t.insert(0, np.asarray(hb_t, dtype=np.int64))
    blocks_obj.insert(0, hbs)

    all_t = np.concatenate(blocks_t) if blocks_t else np.zeros(0, np.int64)
    order = np.argsort(all_t, kind="stable")
    flat = [o for objs in blocks_obj for o in objs]
    events = [flat[i] for i in order.tolist()]
    event_t = all_t[order]

    reference = {"att_t_us": np.zeros(0, np.int64), "att_euler_rad": np.zeros((0, 3)),
                 "alt_t_us": np.zeros(0, np.int64), "alt_m": np.zeros(0)}
    if "att" in clean:
        reference["att_t_us"] = clean["att"][0].astype(np.int64)
        reference["att_euler_rad"] = clean["att"][1].astype(float)
    if "ref_alt" in clean:
        reference["alt_t_us"] = clean["ref_alt"][0].astype(np.int64)
        reference["alt_m"] = clean["ref_alt"][1].astype(float)
    else:
        warnings.append("reference altitude missing: " + labels.get("ref_alt_missing", "no data"))

    imu_rate = 0.0
    if "imu" in clean and len(clean["imu"][0]) >= 2:
        ti = clean["imu"][0]
        span = float(ti[-1] - ti[0])
        imu_rate = (len(ti) - 1) / span * 1e6 if span > 0 else 0.0

    info["dropped_backwards"] = dropped_back
    info["dropped_nonfinite"] = dropped_nan
    info["dropped_jumps"] = dropped_jump
    info["dropped_implausible"] = dropped_range
    info["sources"] = {_STREAM_KIND.get(k, k): v for k, v in labels.items() if not k.endswith("_missing")}
    return LogData(path=Path(path), fmt=fmt, autopilot=autopilot, events=events, reference=reference,
                   warnings=warnings, counts=counts, imu_rate_hz=imu_rate, t0_us=int(t0),
                   duration_s=(t1 - t0) / 1e6, info=info, event_t_us=event_t)


def _heartbeats(modes: list, t0: int, t1: int, autopilot: str, mav_type: int) -> tuple:
    """Synthesized heartbeats: (times, list of Heartbeat) for the window t0..t1 [us]."""
    armed, mode, custom = False, "UNKNOWN", 0
    times: list = []
    hbs: list = []
    i = 0
    while i < len(modes) and modes[i][0] <= t0:
        a, m, c = modes[i][1:]
        armed = armed if a is None else a
        if m is not None:
            mode, custom = m, c
        i += 1

    def make(a: bool, m: str, c: int) -> Heartbeat:
        return Heartbeat(sysid=1, compid=1, autopilot=autopilot, autopilot_id=AUTOPILOT_IDS[autopilot],
                         mav_type=mav_type, base_mode=128 if a else 0, custom_mode=int(c),
                         system_status=4 if a else 3, armed=bool(a), mode=m)

    times.append(t0)
    hbs.append(make(armed, mode, custom))
    for t, a, m, c in modes[i:]:
        if t > t1:
            break
        na = armed if a is None else a
        nm, nc = (mode, custom) if m is None else (m, c)
        if na != armed or nm != mode:
            armed, mode, custom = na, nm, nc
            times.append(int(t))
            hbs.append(make(armed, mode, custom))
    return times, hbs
