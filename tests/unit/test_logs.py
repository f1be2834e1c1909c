"""Unit tests of flightctl.logs on three real logs (tests/data/logs/SOURCES.md): format detection,
sample counts and rates, units and frames, the autopilot's reference, heartbeats, time windows."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightctl.logs import LogData, LogFormatError, detect_format, read_log
from flightctl.mavlink.events import Heartbeat, LocalPosition
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"
SAMPLE = DATA / "px4_auavx21_handheld_pyulog_sample.ulg"
SMALL = DATA / "px4_cubeorange_vtol_hop_pyulog_sample_log_small.ulg"
LOG171 = DATA / "ardupilot_copter33_pixhawk_dkla_log171.bin"
T0_US = 1_700_000_000_000_000


@pytest.fixture(scope="module")
def sample() -> LogData:
    return read_log(SAMPLE)


@pytest.fixture(scope="module")
def small() -> LogData:
    return read_log(SMALL)


@pytest.fixture(scope="module")
def log171() -> LogData:
    return read_log(LOG171)


def of(log: LogData, cls) -> list:
    return [e for e in log.events if type(e) is cls]


def heartbeats(log: LogData) -> list:
    """(t_us, Heartbeat) pairs."""
    return [(t, e) for t, e in zip(log.event_t_us.tolist(), log.events) if type(e) is Heartbeat]


def write_tlog(path: Path, n: int = 4) -> None:
    """A tlog of ``n`` HEARTBEATs: each record is an 8-byte big-endian Unix time [us] + the packet."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    recs = b""
    for i in range(n):
        pkt = mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 3).pack(mav)
        recs += struct.pack(">Q", T0_US + i * 1_000_000) + pkt
    path.write_bytes(recs)


def assert_sorted_and_consistent(log: LogData) -> None:
    t = log.event_t_us
    assert len(t) == len(log.events)
    assert np.all(np.diff(t) >= 0)
    for ti, e in zip(t.tolist(), log.events):
        if hasattr(e, "t_us"):
            assert e.t_us == ti
    assert sum(log.counts.values()) == len(log.events)


# ------------------------------------------------------------------------------------ detection
def test_detect_format_from_content(tmp_path):
    assert detect_format(SAMPLE) == "ulog"
    assert detect_format(SMALL) == "ulog"
    assert detect_format(LOG171) == "dataflash"
    tlog = tmp_path / "flight.bin"              # the name says nothing: the content decides
    write_tlog(tlog)
    assert detect_format(tlog) == "tlog"
    one = tmp_path / "one.tlog"
    write_tlog(one, n=1)
    assert detect_format(one) == "tlog"
    renamed = tmp_path / "log.tlog"
    renamed.write_bytes(LOG171.read_bytes()[:5000])
    assert detect_format(renamed) == "dataflash"
    (tmp_path / "empty.ulg").write_bytes(b"")
    assert detect_format(tmp_path / "empty.ulg") is None
    (tmp_path / "text.bin").write_text("FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format\n" * 20)
    assert detect_format(tmp_path / "text.bin") is None
    rng = np.random.default_rng(0)
    (tmp_path / "noise").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    assert detect_format(tmp_path / "noise") is None
    # a plausible timestamp + 0xFE but no second record: not a tlog
    bad = struct.pack(">Q", T0_US) + b"\xfe\x09" + bytes(40)
    (tmp_path / "half.tlog").write_bytes(bad)
    assert detect_format(tmp_path / "half.tlog") is None
    assert detect_format(tmp_path / "missing.ulg") is None


def test_read_log_refuses_tlog(tmp_path):
    tlog = tmp_path / "flight.tlog"
    write_tlog(tlog)
    with pytest.raises(LogFormatError, match="tlog") as ei:
        read_log(tlog)
    assert str(tlog) in str(ei.value)


# ------------------------------------------------------------------------------------ PX4 sample.ulg
def test_sample_ulog_counts_and_rate(sample):
    assert (sample.fmt, sample.autopilot) == ("ulog", "PX4")
    assert sample.counts == {"ImuSample": 17070, "MagSample": 6759, "BaroSample": 0, "AttitudeSample": 6461,
                             "PositionSample": 0, "LocalPosition": 678, "Heartbeat": 1}
    assert 246.0 < sample.imu_rate_hz < 250.0
    assert 68.0 < sample.duration_s < 70.0
    assert sample.t0_us == int(sample.event_t_us[0])
    assert sample.info["hardware"] == "AUAV_X21"
    assert sample.info["message_counts"]["sensor_combined"] == 17070
    assert sample.info["corrupt_regions"] == [] and sample.info["truncated_at"] is None
    # the old sensor_combined carries no valid baro, and xy was never valid: said, not invented
    assert any(w.startswith("missing BaroSample") for w in sample.warnings)
    assert any(w.startswith("missing PositionSample") and "xy_valid" in w for w in sample.warnings)
    assert_sorted_and_consistent(sample)


def test_sample_ulog_imu_units_and_frame(sample):
    imu = of(sample, ImuSample)
    acc = np.array([s.accel_frd_m_s2 for s in imu])
    gyr = np.array([s.gyro_frd_rad_s for s in imu])
    norm = np.linalg.norm(acc, axis=1)
    assert 9.6 < np.median(norm) < 9.9                        # m/s^2, handheld: close to g
    assert np.median(acc[:500, 2]) < -9.0                      # FRD specific force at rest: (0, 0, -g)
    assert np.median(np.linalg.norm(gyr, axis=1)) < 0.5        # rad/s (not deg/s)
    assert np.max(np.abs(gyr)) > 0.3                           # but it was moved
    mag = np.array([s.mag_frd_gauss for s in of(sample, MagSample)])
    assert 0.2 < np.median(np.linalg.norm(mag, axis=1)) < 0.7  # gauss
    t_mag = [s.t_us for s in of(sample, MagSample)]
    assert len(set(t_mag)) == len(t_mag)                       # each reading once, not per IMU sample


def test_sample_ulog_attitude_reference(sample):
    ref = sample.reference
    att = of(sample, AttitudeSample)
    assert ref["att_t_us"].dtype == np.int64 and ref["att_euler_rad"].shape == (6461, 3)
    assert np.array_equal(ref["att_t_us"], [a.t_us for a in att])
    roll = np.degrees(ref["att_euler_rad"][:, 0])
    pitch = np.degrees(ref["att_euler_rad"][:, 1])
    assert np.all(np.abs(roll) < 25.0) and np.max(np.abs(roll)) > 10.0
    assert np.all(np.abs(pitch) < 12.0)
    yaw = ref["att_euler_rad"][:, 2]
    assert np.all((yaw > -math.pi) & (yaw <= math.pi))
    # the same angles as pyulog's own conversion of vehicle_attitude.q
    from pyulog import ULog
    from pyulog.px4 import PX4ULog
    u = ULog(str(SAMPLE), ["vehicle_attitude"])
    PX4ULog(u).add_roll_pitch_yaw()
    d = u.get_dataset("vehicle_attitude").data
    assert np.allclose(ref["att_euler_rad"][:, 0], d["roll"], atol=1e-5)
    assert np.allclose(ref["att_euler_rad"][:, 1], d["pitch"], atol=1e-5)
    assert np.allclose(np.cos(ref["att_euler_rad"][:, 2] - d["yaw"]), 1.0, atol=1e-8)
    # altitude reference = -vehicle_local_position.z
    lp = of(sample, LocalPosition)
    assert np.array_equal(ref["alt_t_us"], [p.t_us for p in lp])
    assert np.allclose(ref["alt_m"], [p.alt_m for p in lp])


def test_sample_ulog_heartbeat(sample):
    (t, hb), = heartbeats(sample)
    assert t == sample.t0_us
    assert (hb.autopilot, hb.autopilot_id, hb.mav_type, hb.sysid, hb.compid) == ("PX4", 12, 2, 1, 1)
    assert hb.armed is False and hb.base_mode == 0 and hb.mode == "MANUAL"


def test_time_window(sample):
    t0 = 120.0
    log = read_log(SAMPLE, t_start_s=t0, t_end_s=t0 + 10.0)
    assert log.event_t_us[0] >= 120_000_000 and log.event_t_us[-1] <= 130_000_000
    assert abs(log.counts["ImuSample"] - 2480) < 10
    assert log.counts["Heartbeat"] == 1
    assert np.all((log.reference["att_t_us"] >= 120_000_000) & (log.reference["att_t_us"] <= 130_000_000))
    with pytest.raises(LogFormatError, match="time window"):
        read_log(SAMPLE, t_start_s=1000.0)


# ------------------------------------------------------------------------------------ PX4 newer format
def test_small_ulog_baro_from_air_data(small):
    assert small.counts["ImuSample"] == 1298 and small.counts["BaroSample"] == 120
    assert 195.0 < small.imu_rate_hz < 205.0
    assert small.info["sources"]["BaroSample"] == "vehicle_air_data.baro_alt_meter"
    assert small.info["sources"]["MagSample"] == "vehicle_magnetometer"
    baro = of(small, BaroSample)
    lp = of(small, LocalPosition)
    # datum: at the first local-position sample the baro equals h = -z there (baro is AMSL ~86 m raw)
    t_b = np.array([b.t_us for b in baro], dtype=float)
    h_b = np.array([b.alt_m for b in baro])
    assert abs(np.interp(lp[0].t_us, t_b, h_b) - lp[0].alt_m) < 1e-6
    assert np.all(np.abs(h_b) < 5.0)
    assert -86.5 < small.info["baro_offset_m"] < -84.0     # vehicle_air_data.baro_alt_meter is AMSL (~86 m)
    assert np.ptp(h_b) < 1.5                                # a short hop: the baro moves by decimetres
    assert_sorted_and_consistent(small)


def test_small_ulog_armed_heartbeat(small):
    hbs = heartbeats(small)
    assert [hb.armed for _, hb in hbs] == [True, False]
    t_first, first = hbs[0]
    assert t_first == small.t0_us
    assert first.base_mode == 128 and first.system_status == 4 and first.mav_type == 22   # VTOL airframe
    assert hbs[1][0] == 25_829_736                          # vehicle_status: disarmed (boot clock, us)
    assert all(hb.mode == "MANUAL" for _, hb in hbs)


# ------------------------------------------------------------------------------------ ArduPilot log171
def test_log171_counts_and_rate(log171):
    assert (log171.fmt, log171.autopilot) == ("dataflash", "ArduPilot")
    assert log171.counts == {"ImuSample": 11916, "MagSample": 2384, "BaroSample": 2383, "AttitudeSample": 2383,
                             "PositionSample": 2383, "LocalPosition": 2383, "Heartbeat": 3}
    assert 48.0 < log171.imu_rate_hz < 51.0
    assert log171.t0_us == 11_460_000                      # TimeMS x 1000 of the first IMU
    # the one real gap of this log: no IMU record while it armed (72.6 s) until the motors spun up
    assert log171.warnings == ["IMU: no IMU sample for 2.022 s after t=72.606000 s (a gap in the log)"]
    assert log171.info["imu_gaps"] == [(72_606_000, 2_022_000)]
    assert log171.info["software"] == "APM:Copter V3.3-dev (ae3192b8)"
    assert log171.info["hardware"] == "PX4v2"
    assert log171.info["COMPASS_DEC"] == pytest.approx(0.0)   # rad, as logged
    assert "COMPASS_DEC" in log171.info["params"]
    assert log171.info["message_counts"]["IMU2"] == 11916
    assert_sorted_and_consistent(log171)


def test_log171_units(log171):
    imu = of(log171, ImuSample)
    acc = np.array([s.accel_frd_m_s2 for s in imu])
    assert np.median(acc[:100, 2]) < -9.4                  # on the ground before take-off
    assert 9.5 < np.median(np.linalg.norm(acc[:3000], axis=1)) < 10.0
    mag = of(log171, MagSample)
    assert mag[0].mag_frd_gauss == pytest.approx((0.217, 0.004, -0.586))   # MAG 217, 4, -586 mGauss
    norm = np.linalg.norm([m.mag_frd_gauss for m in mag], axis=1)
    assert 0.3 < np.median(norm) < 0.8
    baro = of(log171, BaroSample)
    assert 8.0 < max(b.alt_m for b in baro) < 15.0        # climbs to about 11 m


def test_log171_references(log171):
    ref = log171.reference
    assert len(ref["att_t_us"]) == 2383 and len(ref["alt_t_us"]) == 2383
    assert ref["att_euler_rad"][0] == pytest.approx(np.radians([-0.38, -0.27, 359.05 - 360.0]))
    yaw = ref["att_euler_rad"][:, 2]
    assert np.all((yaw > -math.pi) & (yaw <= math.pi))
    assert 8.0 < ref["alt_m"].max() < 15.0 and ref["alt_m"].min() < -5.0   # CTUN.Alt; the end looks like a crash
    roll = np.degrees(ref["att_euler_rad"][:, 0])
    t = ref["att_t_us"]
    assert np.all(np.abs(roll[t < 230_000_000]) < 45.0)


def test_log171_arming_and_modes(log171):
    hbs = heartbeats(log171)
    assert [(hb.armed, hb.mode) for _, hb in hbs] == [(False, "LOITER"), (True, "LOITER"), (True, "ACRO")]
    assert all((hb.autopilot, hb.autopilot_id, hb.mav_type) == ("ArduPilot", 3, 2) for _, hb in hbs)
    # EV ARMED (id 10) has no time field in Copter 3.3: it takes the time of the message before it.
    # On the boot clock that is 72.6 s (61.1 s after the first sample); the motors spin from 74.6 s.
    t_arm, armed = hbs[1]
    assert abs(t_arm - 72_606_000) <= 20_000
    assert armed.base_mode == 128 and armed.custom_mode == 5
    assert abs(hbs[2][0] - 217_209_000) <= 1000 and hbs[2][1].custom_mode == 1


def test_ulog_image_without_unused_topics_gives_pyulog_the_same_data():
    """read_ulog hands pyulog the file without the data messages of topics it does not use; pyulog then
    decodes exactly the same arrays of the topics it does use as from the whole file."""
    import contextlib
    import io

    from pyulog import ULog

    from flightctl.logs.ulog import TOPICS, _rebuild, scan_ulog

    for path in (SAMPLE, SMALL):
        buf = path.read_bytes()
        res = scan_ulog(buf, path, topics=TOPICS)
        assert res.unused                                  # both logs have many other topics
        image = _rebuild(buf, res)
        assert len(image) < len(buf)
        with contextlib.redirect_stdout(io.StringIO()):
            whole, pruned = ULog(io.BytesIO(buf), TOPICS), ULog(io.BytesIO(image), TOPICS)
        assert not pruned.file_corruption
        a = {(d.name, d.multi_id): d.data for d in whole.data_list}
        b = {(d.name, d.multi_id): d.data for d in pruned.data_list}
        assert a.keys() == b.keys() and a
        for k in a:
            assert a[k].keys() == b[k].keys()
            for f in a[k]:
                assert np.array_equal(a[k][f], b[k][f]), (k, f)
        assert pruned.initial_parameters == whole.initial_parameters
        assert pruned.msg_info_dict == whole.msg_info_dict


def test_used_ranges_cut_only_whole_unused_ranges():
    from flightctl.logs.ulog import _used_ranges

    keep = [(16, 100), (150, 300)]
    unused = [[20, 30], [30, 40], [90, 100], [120, 160], [200, 210], [290, 310]]
    # [120, 160) and [290, 310) are not wholly inside a kept range: never cut
    assert _used_ranges(keep, unused) == [(16, 20), (40, 90), (150, 200), (210, 300)]
    assert _used_ranges(keep, []) == keep
