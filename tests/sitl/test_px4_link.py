"""The PX4 personality's link as real PX4 main's (SIH) was measured by the conformance probe: the extra default
streams of its onboard mode."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from tests.sitl.test_endpoint import Harness, of

#: real PX4's onboard link, by default (the probe's bands): name -> (low, high) [Hz]
PX4_ONBOARD_EXTRAS = {"ODOMETRY": (25, 40), "ATTITUDE_TARGET": (7, 15), "POSITION_TARGET_LOCAL_NED": (7, 15),
                      "SERVO_OUTPUT_RAW": (7, 15), "ESTIMATOR_STATUS": (0.7, 1.5), "SYSTEM_TIME": (0.7, 1.5),
                      "MISSION_CURRENT": (0.7, 1.5), "VIBRATION": (0.1, 0.7)}


def _rates(h, seconds=4.0):
    n = Counter(m.get_type() for m in h.step(seconds))
    return {k: v / seconds for k, v in n.items()}


def test_px4_onboard_link_streams_what_real_px4_onboard_mode_streams():
    """Before, the imitation's onboard link had none of these (the accepted list named each)."""
    rates = _rates(Harness(), 8.0)
    for name, (lo, hi) in PX4_ONBOARD_EXTRAS.items():
        assert lo <= rates.get(name, 0.0) <= hi, (name, rates.get(name))


def test_the_extras_are_px4_only_and_not_on_the_ground_station_profile():
    assert not set(_rates(Harness(profile="normal"))) & set(PX4_ONBOARD_EXTRAS)
    assert not set(_rates(Harness("sitl.autopilot=ardupilot"))) & set(PX4_ONBOARD_EXTRAS)


def test_extras_can_be_stopped_and_asked_for_like_any_stream():
    h = Harness()
    _, out = h.command(511, 331, -1)                       # ODOMETRY off
    assert of(out, "COMMAND_ACK")[0].result == 0
    assert "ODOMETRY" not in _rates(h, 1.0)
    _, out = h.command(512, 36)                            # REQUEST_MESSAGE SERVO_OUTPUT_RAW
    assert of(out, "SERVO_OUTPUT_RAW")


def test_odometry_is_the_reported_position_with_body_frame_velocity():
    from flightctl.frames import quaternion_to_euler, rotation_body_to_ned

    h = Harness()
    o = of(h.step(0.2), "ODOMETRY")[-1]
    (n, e), up, v = h.v.sensed.reported_position()
    assert (o.frame_id, o.child_frame_id) == (1, 12)
    assert (o.x, o.y, o.z) == pytest.approx((n, e, -up), abs=1e-5)
    r = rotation_body_to_ned(*quaternion_to_euler(*o.q))
    v_ned = [sum(r[i][j] * b for j, b in enumerate((o.vx, o.vy, o.vz))) for i in range(3)]
    assert v_ned == pytest.approx(list(v), abs=1e-5)
    assert math.isnan(o.pose_covariance[0]) and math.isnan(o.velocity_covariance[0])


def test_servo_outputs_idle_at_1000_us_disarmed():
    s = of(Harness().step(0.2), "SERVO_OUTPUT_RAW")[-1]
    assert (s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw) == (1000, 1000, 1000, 1000)
