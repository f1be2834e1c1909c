"""Damaged logs, made from the real ones (tests/data/logs) in tmp_path, for both formats: a cut file,
garbage inserted mid-file, a timestamp going backwards, a missing message type, and files of the
wrong format. The readable parts must load, with warnings naming byte offsets; LogFormatError only
when nothing usable is left; never a raw exception from pyulog / DFReader."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest

from flightctl.logs import LogData, LogFormatError, read_log
from flightctl.types import ImuSample

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"
ULOG = DATA / "px4_auavx21_handheld_pyulog_sample.ulg"
ULOG_SMALL = DATA / "px4_cubeorange_vtol_hop_pyulog_sample_log_small.ulg"
DFLOG = DATA / "ardupilot_copter33_pixhawk_dkla_log171.bin"


# ------------------------------------------------------------------------- independent walkers
def ulog_messages(buf: bytes) -> list:
    """(offset, size, type char) of every message after the 16-byte header."""
    out, pos = [], 16
    while pos + 3 <= len(buf):
        size, typ = struct.unpack_from("<HB", buf, pos)
        if pos + 3 + size > len(buf):
            break
        out.append((pos, size, chr(typ)))
        pos += 3 + size
    return out


def ulog_msg_ids(buf: bytes, msgs: list) -> dict:
    """topic name -> msg_id, from the 'A' (add logged message) messages."""
    ids = {}
    for pos, size, typ in msgs:
        if typ == "A":
            msg_id = struct.unpack_from("<H", buf, pos + 4)[0]
            ids[buf[pos + 6:pos + 3 + size].decode()] = msg_id
    return ids


def ulog_data_of(buf: bytes, msgs: list, msg_id: int) -> list:
    return [(p, s) for p, s, t in msgs if t == "D" and struct.unpack_from("<H", buf, p + 3)[0] == msg_id]


def df_messages(buf: bytes) -> list:
    """(offset, length, type number) of every DataFlash message; lengths from the FMT messages."""
    lengths = {0x80: 89}
    out, pos = [], 0
    while pos + 3 <= len(buf):
        assert buf[pos:pos + 2] == b"\xa3\x95", pos
        typ = buf[pos + 2]
        n = lengths[typ]
        if pos + n > len(buf):
            break
        if typ == 0x80:
            lengths[buf[pos + 3]] = buf[pos + 4]
        out.append((pos, n, typ))
        pos += n
    return out


def df_type(buf: bytes, name: str) -> int:
    for pos, n, typ in df_messages(buf):
        if typ == 0x80 and buf[pos + 5:pos + 9].rstrip(b"\0").decode() == name:
            return buf[pos + 3]
    raise KeyError(name)


# ------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def good_ulog() -> LogData:
    return read_log(ULOG)


@pytest.fixture(scope="module")
def good_df() -> LogData:
    return read_log(DFLOG)


@pytest.fixture(scope="module")
def df_bytes() -> bytes:
    return DFLOG.read_bytes()


@pytest.fixture(scope="module")
def df_msgs(df_bytes) -> list:
    return df_messages(df_bytes)


def imu_by_t(log: LogData) -> dict:
    return {e.t_us: e for e in log.events if type(e) is ImuSample}


def offsets_in(warning: str) -> tuple:
    m = re.search(r"byte offsets (\d+)\.\.(\d+)", warning)
    assert m, warning
    return int(m.group(1)), int(m.group(2))


# ------------------------------------------------------------------------- truncated
@pytest.mark.parametrize("src", [ULOG, DFLOG], ids=["ulog", "dataflash"])
def test_truncated_mid_message(src, tmp_path, request):
    buf = src.read_bytes()
    msgs = ulog_messages(buf) if src.suffix == ".ulg" else df_messages(buf)
    target = int(len(buf) * 0.6)
    start, size = next((p, s) for p, s, _ in msgs if p >= target)[:2]
    whole = size + 3 if src.suffix == ".ulg" else size
    cut = start + whole // 2                                  # in the middle of a message
    assert start < cut < start + whole
    p = tmp_path / ("cut" + src.suffix)
    p.write_bytes(buf[:cut])
    log = read_log(p)
    full = read_log(src)
    w = [x for x in log.warnings if x.startswith("truncated file")]
    assert w == [f"truncated file: it ends at byte offset {cut} inside a message starting at byte offset {start} "
                 f"({cut - start} of its {whole} bytes present); data read up to byte offset {start}"]
    assert log.info["truncated_at"] == start
    # everything before the cut is there, exactly as in the whole file
    got, ref = imu_by_t(log), imu_by_t(full)
    assert 0.5 * len(ref) < len(got) < 0.7 * len(ref)
    assert all(ref[t] == s for t, s in got.items())
    first_missing = min(t for t in ref if t not in got)
    assert all(t < first_missing for t in got)


# ------------------------------------------------------------------------- garbage inserted
@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("src", [ULOG, DFLOG], ids=["ulog", "dataflash"])
def test_garbage_inserted_resyncs(src, seed, tmp_path):
    buf = src.read_bytes()
    rng = np.random.default_rng(seed)
    ins = int(len(buf) * 0.4) + int(rng.integers(0, 1000))
    garbage = rng.integers(0, 256, 500, dtype=np.uint8).tobytes()
    p = tmp_path / ("garbage" + src.suffix)
    p.write_bytes(buf[:ins] + garbage + buf[ins:])
    log = read_log(p)
    full = read_log(src)
    corrupt = [w for w in log.warnings if w.startswith("corrupt data")]
    assert len(corrupt) == 1, log.warnings
    a, b = offsets_in(corrupt[0])
    # the reported region holds the garbage and no more than the two messages around it
    assert a <= ins and b >= ins + 499 and (b + 1 - a) - 500 < 300
    assert log.info["corrupt_regions"] == [(a, b + 1)]
    assert f"resynchronised at byte offset {b + 1}" in corrupt[0]
    # data after the garbage loads; nothing from the garbage does; at most the samples of the damaged
    # messages are lost
    got, ref = imu_by_t(log), imu_by_t(full)
    assert len(ref) - 2 <= len(got) <= len(ref)
    assert all(t in ref and ref[t] == s for t, s in got.items())
    assert max(got) == max(ref)
    for kind, n in full.counts.items():
        assert n - 2 <= log.counts[kind] <= n, kind
    assert not log.info["dropped_backwards"]


# ------------------------------------------------------------------------- time going backwards
def test_ulog_timestamp_backwards(tmp_path, good_ulog):
    buf = bytearray(ULOG.read_bytes())
    msgs = ulog_messages(buf)
    sc = ulog_data_of(buf, msgs, ulog_msg_ids(buf, msgs)["sensor_combined"])
    pos, _ = sc[len(sc) // 2]
    t_old = struct.unpack_from("<Q", buf, pos + 5)[0]          # sensor_combined starts with its timestamp
    t_new = t_old - 2_000_001                                  # not on the 4 ms grid of the real samples
    struct.pack_into("<Q", buf, pos + 5, t_new)
    p = tmp_path / "back.ulg"
    p.write_bytes(bytes(buf))
    log = read_log(p)
    assert log.counts["ImuSample"] == good_ulog.counts["ImuSample"] - 1
    assert log.info["dropped_backwards"] == {"imu": 1}
    assert (f"sensor_combined: dropped 1 sample(s) whose timestamp goes backwards (t={t_new / 1e6:.6f} s)"
            in log.warnings)
    assert t_new not in imu_by_t(log) and t_old not in imu_by_t(log)
    assert np.all(np.diff(log.event_t_us) >= 0)


def test_dataflash_timestamp_backwards(tmp_path, df_bytes, df_msgs, good_df):
    buf = bytearray(df_bytes)
    imu = df_type(buf, "IMU")
    imus = [(p, n) for p, n, t in df_msgs if t == imu]
    pos, _ = imus[len(imus) // 2]
    t_ms = struct.unpack_from("<I", buf, pos + 3)[0]          # IMU: TimeMS first (Copter 3.3)
    struct.pack_into("<I", buf, pos + 3, t_ms - 1000)
    p = tmp_path / "back.bin"
    p.write_bytes(bytes(buf))
    log = read_log(p)
    assert log.counts["ImuSample"] == good_df.counts["ImuSample"] - 1
    assert (f"IMU: dropped 1 sample(s) whose timestamp goes backwards (t={(t_ms - 1000) / 1e3:.6f} s at byte "
            f"offset {pos})") in log.warnings


# ------------------------------------------------------------------------- missing message types
def test_ulog_without_sensor_combined(tmp_path, good_ulog):
    buf = ULOG.read_bytes()
    msgs = ulog_messages(buf)
    drop = {p for p, _ in ulog_data_of(buf, msgs, ulog_msg_ids(buf, msgs)["sensor_combined"])}
    out = buf[:16] + b"".join(buf[p:p + 3 + s] for p, s, _ in msgs if p not in drop)
    p = tmp_path / "no_imu.ulg"
    p.write_bytes(out)
    log = read_log(p)
    assert log.counts["ImuSample"] == 0 and log.counts["MagSample"] == 0 and log.imu_rate_hz == 0.0
    assert log.counts["AttitudeSample"] == good_ulog.counts["AttitudeSample"]
    assert "missing ImuSample: the log has no sensor_combined messages" in log.warnings
    assert any(w.startswith("missing MagSample") for w in log.warnings)


def test_ulog_without_any_sensor_data(tmp_path):
    buf = ULOG_SMALL.read_bytes()
    msgs = ulog_messages(buf)
    ids = ulog_msg_ids(buf, msgs)
    used = {ids[n] for n in ("sensor_combined", "vehicle_attitude", "vehicle_local_position",
                             "vehicle_air_data", "vehicle_magnetometer")}
    out = buf[:16] + b"".join(buf[p:p + 3 + s] for p, s, t in msgs
                              if not (t == "D" and struct.unpack_from("<H", buf, p + 3)[0] in used))
    p = tmp_path / "nothing.ulg"
    p.write_bytes(out)
    with pytest.raises(LogFormatError, match="no usable sensor data") as ei:
        read_log(p)
    assert str(p) in str(ei.value) and "missing ImuSample" in str(ei.value)


def test_dataflash_without_imu(tmp_path, df_bytes, df_msgs, good_df):
    imu = df_type(df_bytes, "IMU")
    out = b"".join(df_bytes[p:p + n] for p, n, t in df_msgs if t != imu)
    p = tmp_path / "no_imu.bin"
    p.write_bytes(out)
    log = read_log(p)
    assert log.counts["ImuSample"] == 0
    assert log.counts["AttitudeSample"] == good_df.counts["AttitudeSample"]
    assert log.counts["MagSample"] == good_df.counts["MagSample"]
    assert "missing ImuSample: the log has no IMU messages" in log.warnings
    assert not any(w.startswith("corrupt") for w in log.warnings)


# ------------------------------------------------------------------------- wrong format
def test_wrong_format(tmp_path):
    rng = np.random.default_rng(3)
    cases = {
        "random.ulg": rng.integers(0, 256, 20000, dtype=np.uint8).tobytes(),
        "text.bin": b"This is a text file, not a flight log.\n" * 100,
        "empty.ulg": b"",
        "header_only.ulg": ULOG.read_bytes()[:16],
        "short.ulg": b"ULog\x01\x12",
    }
    expect = {"random.ulg": "not a ULog, DataFlash or tlog file", "text.bin": "not a ULog, DataFlash or tlog file",
              "empty.ulg": "empty file", "header_only.ulg": "no usable sensor data",
              "short.ulg": "not a ULog, DataFlash or tlog file"}
    for name, content in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(LogFormatError) as ei:
            read_log(p)
        assert str(p) in str(ei.value) and expect[name] in str(ei.value), (name, str(ei.value))
    with pytest.raises(LogFormatError, match="cannot read"):
        read_log(tmp_path / "does_not_exist.bin")


def test_dataflash_header_only_and_ulog_defs_cut(tmp_path, df_bytes, df_msgs):
    p = tmp_path / "fmt_only.bin"
    p.write_bytes(df_bytes[:df_msgs[5][0]])                   # a few FMT messages, no data
    with pytest.raises(LogFormatError, match="no usable sensor data"):
        read_log(p)
    buf = ULOG.read_bytes()
    q = tmp_path / "defs_cut.ulg"
    q.write_bytes(buf[:5000])                                  # cut inside the definitions
    with pytest.raises(LogFormatError, match="truncated file"):
        read_log(q)


# ------------------------------------------------------------------------- never a raw exception
@pytest.mark.parametrize("src", [ULOG_SMALL, DFLOG], ids=["ulog", "dataflash"])
def test_scattered_damage_never_raises_raw(src, tmp_path):
    buf = bytearray(src.read_bytes())
    rng = np.random.default_rng(7)
    for _ in range(6):                                         # overwrite 64 bytes at 6 places
        at = int(rng.integers(2000, len(buf) - 64))
        buf[at:at + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
    p = tmp_path / ("damaged" + src.suffix)
    p.write_bytes(bytes(buf))
    try:
        log = read_log(p)
    except LogFormatError:
        return
    corrupt = [w for w in log.warnings if w.startswith("corrupt data")]
    assert 1 <= len(corrupt) <= 6
    assert log.counts["ImuSample"] > 0 and np.all(np.diff(log.event_t_us) >= 0)


# ------------------------------------------------------------------------- ULog specifics
def test_ulog_garbage_in_definitions(tmp_path, good_ulog):
    """Garbage among the format definitions costs the formats it hits (their topics are then skipped
    as undefined, with one warning), not a corrupt region per data message of those topics."""
    buf = ULOG.read_bytes()
    rng = np.random.default_rng(2000)
    p = tmp_path / "defs.ulg"
    p.write_bytes(buf[:2000] + rng.integers(0, 256, 300, dtype=np.uint8).tobytes() + buf[2000:])
    log = read_log(p)
    corrupt = [w for w in log.warnings if w.startswith("corrupt data")]
    assert len(corrupt) == 1
    a, b = offsets_in(corrupt[0])
    assert a <= 2000 and b >= 2299
    assert any(w.startswith("skipped") and "definition is missing" in w for w in log.warnings)
    assert imu_by_t(log) == imu_by_t(good_ulog)


def test_ulog_appended_data(tmp_path):
    """A log whose flag bits announce appended data (the logger's crash recovery): the message cut at
    the append point is not corruption, and the appended part is read too."""
    buf = ULOG_SMALL.read_bytes()
    msgs = ulog_messages(buf)
    assert msgs[0][2] == "B"
    mid = next(m for m in msgs if m[0] > len(buf) * 0.5 and m[2] == "D")
    later = next(m for m in msgs if m[0] > len(buf) * 0.7)
    cut = mid[0] + (mid[1] + 3) // 2
    out = bytearray(buf[:cut] + buf[later[0]:])
    flags = msgs[0][0] + 3
    out[flags + 8] |= 1                                        # incompat flag: data appended
    struct.pack_into("<Q", out, flags + 16, cut)               # ... at this offset
    p = tmp_path / "appended.ulg"
    p.write_bytes(bytes(out))
    log = read_log(p)
    full = read_log(ULOG_SMALL)
    assert f"the file has appended data at byte offset(s) [{cut}] (read as well)" in log.warnings
    assert not any(w.startswith(("corrupt", "truncated")) for w in log.warnings)
    got, ref = imu_by_t(log), imu_by_t(full)
    assert all(ref[t] == s for t, s in got.items())
    assert max(got) == max(ref) and 0.7 * len(ref) < len(got) < 0.85 * len(ref)


# ------------------------------------------------------------------------- the compiled scan
def _damaged_ulogs() -> list:
    """Images of the two ULog files: whole, cut, with garbage inserted (among the data and among the
    definitions), overwritten at scattered places, and with appended data."""
    out = []
    rng = np.random.default_rng(11)
    for src in (ULOG, ULOG_SMALL):
        buf = src.read_bytes()
        out += [buf, buf[:int(len(buf) * 0.6) + 1]]
        for at in (2000, int(len(buf) * 0.4), int(len(buf) * 0.8)):
            out.append(buf[:at] + rng.integers(0, 256, 500, dtype=np.uint8).tobytes() + buf[at:])
        b = bytearray(buf)
        for _ in range(6):
            at = int(rng.integers(2000, len(b) - 64))
            b[at:at + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
        out.append(bytes(b))
    buf = ULOG_SMALL.read_bytes()
    msgs = ulog_messages(buf)
    mid = next(m for m in msgs if m[0] > len(buf) * 0.5 and m[2] == "D")
    later = next(m for m in msgs if m[0] > len(buf) * 0.7)
    cut = mid[0] + (mid[1] + 3) // 2
    b = bytearray(buf[:cut] + buf[later[0]:])
    b[msgs[0][0] + 3 + 8] |= 1
    struct.pack_into("<Q", b, msgs[0][0] + 3 + 16, cut)
    out.append(bytes(b))
    return out


def test_ulog_scan_fast_path_gives_the_python_scan(monkeypatch):
    """scan_ulog's compiled walk over runs of data messages finds exactly what its Python loop finds
    (regions, kept and unused ranges, counts, orphans, truncation), on whole and damaged files."""
    from flightctl.jit import JIT
    from flightctl.logs import ulog

    if not JIT:
        pytest.skip("numba is not compiling: the scan is the Python loop only")
    for img in _damaged_ulogs():
        fast = vars(ulog.scan_ulog(img, topics=ulog.TOPICS))
        with monkeypatch.context() as m:
            m.setattr(ulog, "JIT", False)
            slow = vars(ulog.scan_ulog(img, topics=ulog.TOPICS))
        assert fast == slow
        assert fast["unused"]                  # the fast path had unused topics to cut


def _damaged_dataflash() -> list:
    """Images of log171.bin (FMT: type, length, name[4], format[16], columns[64]): whole, cut (inside the formats and inside the data), with garbage inserted
    (some of it a chance 0xA3 0x95 header of a known type), overwritten at scattered places, a struct that
    does not fit its FMT length, an FMT damaged so that pymavlink cannot build it, and an FMT redefined
    (the fast walk's fallback)."""
    buf = DFLOG.read_bytes()
    msgs = df_messages(buf)
    rng = np.random.default_rng(5)
    out = [buf, buf[:msgs[5][0] + 40], buf[:int(len(buf) * 0.6) + 7], buf[:len(buf) - 200]]
    for at in (int(len(buf) * 0.3), int(len(buf) * 0.5), int(len(buf) * 0.9)):
        g = bytearray(rng.integers(0, 256, 500, dtype=np.uint8).tobytes())
        g[100:103] = b"\xa3\x95" + bytes((df_type(buf, "IMU"),))
        out.append(buf[:at] + bytes(g) + buf[at:])
    b = bytearray(buf)
    for _ in range(6):
        at = int(rng.integers(2000, len(b) - 64))
        b[at:at + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
    out.append(bytes(b))
    fmts = [p for p, n, t in msgs if t == 0x80]
    b = bytearray(buf)
    b[fmts[10] + 4] += 1                       # a length one more than its struct: unpack fails
    out.append(bytes(b))
    b = bytearray(buf)
    b[fmts[12] + 9] = ord("X")                 # an unsupported format character: DFFormat raises
    out.append(bytes(b))
    imu_fmt = next(p for p in fmts if buf[p + 3] == df_type(buf, "IMU"))
    redefined = bytearray(buf[imu_fmt:imu_fmt + 89])
    redefined[9:25] = b"Iffffff".ljust(16, b"\0")        # the same type, another format
    half = next(p for p, n, t in msgs if p > len(buf) // 2)
    out.append(buf[:half] + bytes(redefined) + buf[half:])
    return out


def test_dataflash_fast_walk_gives_the_dfreader_walk(tmp_path):
    """The DataFlash fast walk (numba boundaries, numpy decoding) collects exactly what the walk on
    DFReader collects, on whole and damaged files; where it cannot be sure it refuses (_Unsupported)."""
    from flightctl.jit import JIT
    from flightctl.logs import dataflash as df

    if not JIT:
        pytest.skip("numba is not compiling: DFReader's walk is the only one")
    refused = 0
    for img in _damaged_dataflash():
        fast = df._Collector()
        try:
            df._fast_walk(img, fast)
        except df._Unsupported:
            refused += 1
            continue
        slow = df._Collector()
        p = tmp_path / "x.bin"                 # (DFReader reads a file)
        p.write_bytes(img)
        df._dfreader_walk(p, slow, [])
        df._rows_to_arrays(fast)
        df._rows_to_arrays(slow)
        for k, v in vars(fast).items():
            w = vars(slow)[k]
            if k == "rows":
                assert v.keys() == w.keys()
                for name in v:
                    assert (v[name] is None) == (w[name] is None), name
                    if v[name] is not None:
                        for a, b in zip(v[name], w[name]):
                            assert a.dtype == b.dtype and np.array_equal(a, b), name
            else:
                assert v == w, k
    assert refused == 1                        # the redefined format only
