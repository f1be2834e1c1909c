"""ArduPilot's IMU and pressure telemetry (RAW_IMU, SCALED_IMU/2/3, SCALED_PRESSURE/2/3) decoded by the
codec into samples, with ArduPilot's own scaling (mg, mrad/s, mgauss; hPa, cdegC), used only where
HIGHRES_IMU / ALTITUDE are missing."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightctl.mavlink.codec import Codec, ardupilot_imu_si, pressure_height_m
from flightctl.types import BaroSample, ImuSample, MagSample


@pytest.fixture()
def ap():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    c = Codec()
    c.feed_packet(mav.heartbeat_encode(2, 3, 0, 0, 3).pack(mav))     # an ArduCopter
    return c, mav


def _of(events, kind):
    return [e for e in events if isinstance(e, kind)]


def test_raw_imu_scaling_is_ardupilots():
    gyro, acc, mag = ardupilot_imu_si(0, 0, -1000, 1000, -500, 0, 200, 0, 400)
    assert acc == pytest.approx((0.0, 0.0, -9.80665))                # 1000 mg = GRAVITY_MSS
    assert gyro == pytest.approx((1.0, -0.5, 0.0))                   # mrad/s
    assert mag == pytest.approx((0.2, 0.0, 0.4))                     # mgauss -> gauss


@pytest.mark.parametrize("name", ["raw", "scaled", "scaled2", "scaled3"])
def test_each_imu_message_gives_an_imu_and_a_mag_sample(ap, name):
    c, mav = ap
    args = (10, -20, -1000, 100, 0, -50, 210, 15, 430)
    m = {"raw": lambda: mav.raw_imu_encode(123_456_789, *args),
         "scaled": lambda: mav.scaled_imu_encode(123_456, *args),
         "scaled2": lambda: mav.scaled_imu2_encode(123_456, *args),
         "scaled3": lambda: mav.scaled_imu3_encode(123_456, *args)}[name]()
    ev = c.feed_packet(m.pack(mav))
    imu, mg = _of(ev, ImuSample), _of(ev, MagSample)
    assert len(imu) == 1 and len(mg) == 1
    assert imu[0].t_us == (123_456_789 if name == "raw" else 123_456_000)
    assert imu[0].accel_frd_m_s2 == pytest.approx((0.0980665, -0.196133, -9.80665))
    assert imu[0].gyro_frd_rad_s == pytest.approx((0.1, 0.0, -0.05))
    assert mg[0].mag_frd_gauss == pytest.approx((0.21, 0.015, 0.43))


def test_one_imu_the_primary_and_highres_imu_wins(ap):
    c, mav = ap
    args = (0, 0, -1000, 0, 0, 0, 0, 0, 0)                          # no compass: zeros, no MagSample
    assert len(_of(c.feed_packet(mav.scaled_imu2_encode(1, *args).pack(mav)), ImuSample)) == 1
    assert len(_of(c.feed_packet(mav.raw_imu_encode(2000, *args).pack(mav)), ImuSample)) == 1    # IMU 0 takes over
    assert _of(c.feed_packet(mav.scaled_imu2_encode(3, *args).pack(mav)), ImuSample) == []   # IMU 1 no more
    assert _of(c.feed_packet(mav.raw_imu_encode(4000, *args).pack(mav)), MagSample) == []
    c.feed_packet(mav.highres_imu_encode(5000, 0, 0, -9.8, 0, 0, 0, 0.2, 0, 0.4, 1000, 0, 0, 20, 0x1FF, 0).pack(mav))
    assert c.feed_packet(mav.raw_imu_encode(6000, *args).pack(mav)) == []          # HIGHRES_IMU comes: it is used


def test_scaled_pressure_gives_the_height_above_the_first_sample(ap):
    c, mav = ap
    b0 = _of(c.feed_packet(mav.scaled_pressure_encode(100, 1000.0, 0.0, 2000).pack(mav)), BaroSample)
    b1 = _of(c.feed_packet(mav.scaled_pressure_encode(200, 998.8, 0.0, 2000).pack(mav)), BaroSample)
    assert b0[0].alt_m == 0.0 and b0[0].t_us == 100_000
    # 1.2 hPa at 20 degC, near 1000 hPa: about 10.3 m (dh = R T / (g p) dp)
    assert b1[0].alt_m == pytest.approx(287.053 * 293.15 / 9.80665 * 1.2 / 999.4, rel=2e-3)
    assert pressure_height_m(900.0, 1013.25, 15.0) == pytest.approx(988.5, abs=1.0)     # ISA table
    assert _of(c.feed_packet(mav.scaled_pressure2_encode(300, 990.0, 0.0, 2000).pack(mav)), BaroSample) == []
    c.feed_packet(mav.altitude_encode(400_000, 0, 0, 1.5, 0, 0, 0).pack(mav))       # ALTITUDE comes: it is used
    assert _of(c.feed_packet(mav.scaled_pressure_encode(500, 998.0, 0.0, 2000).pack(mav)), BaroSample) == []
