"""Damage that moves time: a sample isolated by a forward time jump (one flipped timestamp bit) is
dropped with a warning naming its byte offset; a real gap (a stream that stops and resumes) is kept
and warned about with its time and length."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from flightctl.logs import read_log
from flightctl.logs.common import find_timestamp_offset, gaps_us, isolated_jumps

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"
ULOG = DATA / "px4_auavx21_handheld_pyulog_sample.ulg"
DFLOG = DATA / "ardupilot_copter33_pixhawk_dkla_log171.bin"


def test_one_sample_far_ahead_at_the_end_is_isolated_and_a_real_gap_is_not():
    t = np.arange(0, 10_000_000, 4_000, dtype=np.int64)          # 10 s at 250 Hz
    spike = np.append(t, 1_152_921_504_738_673_709)                # the F8 flip: t = 1.15e12 s, last sample
    assert isolated_jumps(spike).tolist() == [False] * len(t) + [True]
    head = np.insert(t + 50_000_000, 0, 3)                         # a first sample 50 s too early
    assert isolated_jumps(head).tolist() == [True] + [False] * len(t)
    gap = np.concatenate([t, t + 30_000_000])                       # a 20 s gap, both sides large
    assert not isolated_jumps(gap).any()
    assert gaps_us(gap) == [(int(t[-1]), 30_000_000 - int(t[-1]))]
    assert gaps_us(t) == [] and not isolated_jumps(t).any()


def test_timestamp_offset_is_found_in_the_bytes():
    data = b"\x00" * 17 + struct.pack("<Q", 1_152_921_504_738_682_129) + b"\x01" * 9
    assert find_timestamp_offset(data, 1_152_921_504_738_682_129) == 17
    assert find_timestamp_offset(data, 1_152_921_504_738_682_129 - 8_545) == 17      # timestamp + relative
    assert find_timestamp_offset(data, 5) is None


def test_f8_flipped_ulog_byte_drops_the_far_future_sample_with_its_offset(tmp_path):
    """0x00 -> 0x10 at byte 1157965 of sample.ulg: a sensor_combined sample at t = 1.15e12 s. Without the
    fix its magnetometer sample stayed (the last of its stream, so not 'backwards') and the log 'lasted'
    1.15e12 s, which a replay ticked through with unbounded memory."""
    b = bytearray(ULOG.read_bytes())
    assert b[1157965] == 0x00
    b[1157965] = 0x10
    p = tmp_path / "f8.ulg"
    p.write_bytes(bytes(b))
    good, bad = read_log(ULOG), read_log(p)
    assert bad.duration_s == good.duration_s
    assert int(bad.event_t_us.max()) == int(good.event_t_us.max())
    jumps = [w for w in bad.warnings if "forward time jump" in w]
    assert len(jumps) == 1 and "byte offset 1157958" in jumps[0] and "t=1152921504738.67" in jumps[0]
    assert bad.info["dropped_jumps"] == {"mag": 1}


def _cut_imu(src: Path, dst: Path, t0_s: float, t1_s: float) -> None:
    """A copy of a DataFlash log without its IMU records (type of the 'IMU' FMT) timed t0..t1 [s]."""
    buf = src.read_bytes()
    fmts, out, pos = {0x80: (89, "FMT", "")}, bytearray(), 0
    while pos + 3 <= len(buf):
        typ = buf[pos + 2]
        n = fmts[typ][0]
        if typ == 0x80:
            t, ln = buf[pos + 3], buf[pos + 4]
            name = buf[pos + 5:pos + 9].rstrip(b"\x00").decode()
            fmt = buf[pos + 9:pos + 25].rstrip(b"\x00").decode()
            fmts[t] = (ln, name, fmt)
        rec = buf[pos:pos + n]
        if fmts[typ][1] == "IMU":
            ms = struct.unpack_from("<I", rec, 3)[0]           # TimeMS, the first field of Copter 3.3's IMU
            if t0_s * 1000 <= ms < t1_s * 1000:
                pos += n
                continue
        out += rec
        pos += n
    dst.write_bytes(bytes(out))


def test_a_20_s_imu_gap_in_a_bin_is_warned_with_its_time_and_length(tmp_path):
    p = tmp_path / "cut.bin"
    _cut_imu(DFLOG, p, 120.0, 140.0)
    d = read_log(p)
    gaps = [w for w in d.warnings if "no IMU sample" in w]
    assert any("for 20.0" in w and "after t=119.9" in w for w in gaps), gaps
    assert any(abs(g[1] - 20_000_000) < 50_000 for g in d.info["imu_gaps"])


def test_a_stream_too_short_for_a_rate_is_judged_by_the_span_of_the_log(tmp_path):
    """One barometer sample dated 2,290 s in a 69 s log (a flipped bit, found by the damaged-log campaign):
    a stream of one sample has no rate of its own, so the log's largest stream gives the span."""
    from flightctl.logs.common import Streams, assemble

    t = np.arange(100_000_000, 110_000_000, 4_000, dtype=np.int64)
    n = len(t)
    st = Streams(imu=(t, np.zeros((n, 3)), np.tile([0.0, 0.0, -9.81], (n, 1))),
                 baro=(np.array([2_290_133_570], dtype=np.int64), np.array([5.0])),
                 source={"imu": "IMU", "baro": "BARO"})
    d = assemble(tmp_path / "x.bin", "dataflash", "ArduPilot", st, [], {})
    assert d.counts["BaroSample"] == 0 and d.duration_s < 10.0
    assert any("BARO: dropped 1 sample(s) far outside the log's time span" in w and "t=2290.133570 s" in w
               for w in d.warnings)
    near = Streams(imu=st.imu, baro=(np.array([111_000_000], dtype=np.int64), np.array([5.0])), source=st.source)
    assert assemble(tmp_path / "x.bin", "dataflash", "ArduPilot", near, [], {}).counts["BaroSample"] == 1
