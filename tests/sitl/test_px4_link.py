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


# ------------------------------------------------------------------------------------------------ COMMAND_ACK latency
def _ack_latencies_s(autopilot: str, n: int = 12) -> tuple[list, list]:
    """Send n REQUEST_MESSAGE(AUTOPILOT_VERSION) to a paced SITL over loopback UDP: the wall time from each send to
    its COMMAND_ACK [s], and per command the order of what answered it."""
    import time

    from tests.sitl.helpers import UdpClient, config, sitl_server

    c = UdpClient()
    try:
        with sitl_server(config(f"sitl.autopilot={autopilot}"), c.port, speed=1.0):
            assert c.wait_type("HEARTBEAT", 5.0) is not None
            lat, orders = [], []
            for _ in range(n):
                c.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
                t0 = time.monotonic()
                c.send()
                got = []
                ack = None
                while ack is None and time.monotonic() - t0 < 2.0:
                    for m in c.pump(0.2):
                        if m.get_type() in ("COMMAND_ACK", "AUTOPILOT_VERSION"):
                            got.append(m.get_type())
                        if m.get_type() == "COMMAND_ACK" and ack is None:
                            ack = time.monotonic() - t0
                assert ack is not None, "no COMMAND_ACK"
                got += [m.get_type() for m in c.pump(0.05) if m.get_type() == "AUTOPILOT_VERSION"]
                lat.append(ack)
                orders.append(got)
            return lat, orders
    finally:
        c.close()


def test_px4_acknowledges_a_command_after_about_4_ms_paced():
    """Real PX4 SITL acknowledged commands about 4 ms after they came; the imitation answered within the same
    call (under 1 ms). Now a paced PX4 holds its ACK COMMAND_ACK_DELAY_S (the command acts at once), and the
    message a REQUEST_MESSAGE asks for still follows its ACK. (Lockstep and the ArduPilot personality answer at
    once: lockstep holds replies for the next period anyway.)"""
    from sitl import px4_rules

    lat, orders = _ack_latencies_s("px4")
    assert min(lat) >= px4_rules.COMMAND_ACK_DELAY_S, lat
    assert sorted(lat)[len(lat) // 2] < 0.05, lat          # (a loose bound: a loaded machine wakes late)
    assert all(o[:2] == ["COMMAND_ACK", "AUTOPILOT_VERSION"] for o in orders), orders
    lat_ap, _ = _ack_latencies_s("ardupilot")
    assert min(lat_ap) < px4_rules.COMMAND_ACK_DELAY_S, lat_ap


# ------------------------------------------------------------------------------------------------ TIMESYNC
def _timesync_answers_ns(autopilot: str, n: int = 40) -> list:
    import random
    import time

    from tests.sitl.helpers import UdpClient, config, sitl_server

    rng = random.Random(1)
    c = UdpClient()
    try:
        with sitl_server(config(f"sitl.autopilot={autopilot}"), c.port, speed=1.0):
            assert c.wait_type("HEARTBEAT", 5.0) is not None
            out = []
            for k in range(n):
                time.sleep(rng.uniform(0.0, 0.006))            # anywhere within a 5 ms period
                m = None
                for _ in range(3):                           # (a loaded machine may lose a datagram)
                    c.mav.timesync_send(0, 1000 + k)
                    c.send()
                    m = c.wait_type("TIMESYNC", 2.0, lambda m, k=k: m.tc1 != 0 and m.ts1 == 1000 + k)
                    if m is not None:
                        break
                assert m is not None, "no TIMESYNC answer"

                out.append(m.tc1)
            return out
    finally:
        c.close()


def test_timesync_answer_is_the_time_within_the_period_in_whole_milliseconds_on_px4():
    """Real PX4 answers TIMESYNC with its clock in whole milliseconds; the paced imitation answered with the
    current period's start, a 5 ms quantum (every answer a multiple of 5 ms). ArduPilot answers in microseconds."""
    px4 = _timesync_answers_ns("px4")
    assert all(t % 1_000_000 == 0 for t in px4), px4
    assert sum(t % 5_000_000 != 0 for t in px4) >= len(px4) // 2, px4     # (4 in 5 expected)
    assert px4 == sorted(px4)
    ap = _timesync_answers_ns("ardupilot")
    assert sum(t % 1_000_000 != 0 for t in ap) >= len(ap) // 2, ap
