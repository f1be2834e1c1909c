"""The PX4 personality's rules that real PX4 (main, SIH) showed and the imitation lacked (sitl.px4_rules): each test
fails on the imitation as it was before the rule."""

from __future__ import annotations

import math

import pytest

from sitl import px4_rules
from sitl.modes import Personality, find_mode
from tests.sitl.test_autopilot import airborne, run
from tests.sitl.helpers import MavPeer
from tests.sitl.test_endpoint import Harness, of

ACK = "COMMAND_ACK"


# ------------------------------------------------------------------------------------------------ COMMAND_INT
def test_command_int_outside_global_int_is_refused_and_not_executed():
    h = Harness()
    h.v = airborne(alt_m=5.0)          # hovering in OFFBOARD
    h.ep = type(h.ep)(h.v, h.cfg.sitl.streams.onboard)
    h.peer.mav.command_int_send(1, 1, 0, 21, 0, 0, 0, 0, 0, 0, 0, 0, 0.0)   # NAV_LAND, MAV_FRAME_GLOBAL
    _, out = h.feed()
    assert [(a.command, a.result) for a in of(out, ACK)] == [(21, 9)]      # UNSUPPORTED_MAV_FRAME
    assert h.v.autopilot.mode.name == "OFFBOARD"                          # PX4 kept hovering
    h.peer.mav.command_int_send(1, 1, 1, 400, 0, 0, 1, 0, 0, 0, 0, 0, 0.0)  # LOCAL_NED: refused as well
    assert [(a.command, a.result) for a in of(h.feed()[1], ACK)] == [(400, 9)]
    h.peer.mav.command_int_send(1, 1, 5, 21, 0, 0, 0, 0, 0, 0, 0, 0, 0.0)   # GLOBAL_INT
    assert [(a.command, a.result) for a in of(h.feed()[1], ACK)] == [(21, 0)]
    assert h.v.autopilot.mode.name == "AUTO.LAND"


def test_ardupilot_command_int_keeps_any_frame():
    h = Harness("sitl.autopilot=ardupilot")
    h.peer.mav.command_int_send(1, 1, 0, 512, 0, 0, 242, 0, 0, 0, 0, 0, 0.0)
    assert of(h.feed()[1], ACK)[0].result == 0


# ------------------------------------------------------------------------------------------------ STATUSTEXT
def test_statustext_only_after_a_gcs_heartbeat_on_that_link():
    h = Harness()
    h.peer.mav.heartbeat_send(18, 8, 0, 0, 4)     # an onboard controller (flightctl, MAVSDK as companion)
    h.feed()
    h.v.autopilot.arm(h.v.t_us)
    msgs = h.step(0.1)
    assert of(msgs, "STATUSTEXT") == []           # "Armed by external command" not sent here
    gcs = MavPeer(sysid=254, compid=190)          # a ground station on the same link (a router in between)
    gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
    h.feed(gcs.take())
    h.v.autopilot.disarm(h.v.t_us)
    msgs = h.step(0.1)
    assert [m.text for m in of(msgs, "STATUSTEXT")] == ["Disarmed by external command\t"]  # PX4: a tab


def test_ardupilot_statustext_goes_to_every_link():
    h = Harness("sitl.autopilot=ardupilot")
    h.v.autopilot.set_mode(find_mode(Personality.ARDUPILOT, "LAND"), h.v.t_us)
    h.v.autopilot.arm(h.v.t_us)
    assert of(h.step(0.1), "STATUSTEXT")


# ------------------------------------------------------------------------------------------------ streams
@pytest.mark.parametrize("rate_hz, want_hz", [(200, 125), (100, 100), (50, 50)])
def test_px4_delivers_at_most_about_125_hz(rate_hz, want_hz):
    h = Harness()
    assert of(h.command(511, 30, 1e6 / rate_hz)[1], ACK)[0].result == 0   # accepted, as PX4 does
    h.out()
    n = len(of(h.step(2.0), "ATTITUDE"))
    assert n == pytest.approx(2 * want_hz, abs=2)


def test_ardupilot_still_meets_200_hz():
    h = Harness("sitl.autopilot=ardupilot")
    assert of(h.command(511, 30, 5000)[1], ACK)[0].result == 0
    assert len(of(h.step(1.0), "ATTITUDE")) == pytest.approx(200, abs=2)


def test_heartbeat_interval_cannot_be_set_on_px4():
    h = Harness()
    before = h.ep.interval_us(0)
    assert of(h.command(511, 0, 100_000)[1], ACK)[0].result == 4       # MAV_RESULT_FAILED
    assert of(h.command(511, 0, -1)[1], ACK)[0].result == 4
    assert h.ep.interval_us(0) == before


# ------------------------------------------------------------------------------------------------ HEARTBEAT
def test_heartbeat_base_mode_and_system_status_as_px4():
    h = Harness()
    ap = h.v.autopilot
    assert ap.set_mode(find_mode(Personality.PX4, "POSCTL"), h.v.t_us).accepted   # disarmed: accepted
    h.ep.poll(0)
    hb = of(h.out(), "HEARTBEAT")[0]
    assert hb.base_mode == 81          # custom | stabilize | manual input; no GUIDED bit
    assert hb.system_status == 0       # UNINIT: POSCTL cannot be armed without RC
    for name in ("AUTO.LAND", "AUTO.RTL", "MANUAL", "AUTO.MISSION"):
        ap.set_mode(find_mode(Personality.PX4, name), h.v.t_us)
        assert ap.system_status == 0, name
    ap.set_mode(find_mode(Personality.PX4, "AUTO.LOITER"), h.v.t_us)
    assert ap.system_status == 3       # STANDBY: ready to arm


def test_autopilot_version_capabilities_use_mavlink_bits():
    h = Harness()
    av = h.command(512, 148)[1][1]
    caps = av.capabilities
    assert caps == px4_rules.CAPABILITIES
    assert caps & 16 and caps & 64 and caps & 8 and caps & 8192     # BYTEWISE, SET_ATTITUDE_TARGET, INT, MAVLINK2
    assert not caps & (1024 | 4096 | 128)                           # reserved, compass calibration, position target


# ------------------------------------------------------------------------------------------------ RTL
def test_rtl_return_altitude_cone():
    f = px4_rules.rtl_return_alt_m
    assert f(0.0, 3.0, 10.0) == 3.0          # above home: no climb
    assert f(2.0, 1.0, 10.0) == 4.0          # inside NAV_ACC_RAD: 2 x distance
    assert f(30.0, 3.0, 10.0) == 20.0        # outside: at least 2 x NAV_ACC_RAD
    assert f(30.0, 3.0, 60.0) == 60.0        # RTL_RETURN_ALT
    assert f(30.0, 70.0, 60.0) == 70.0       # never descends first
    assert f(0.0, 3.0, 10.0, cone_half_angle_deg=0.0) == 10.0


@pytest.mark.parametrize("north_m, want_top_m", [(3.0, 6.0), (0.0, 2.0)])
def test_rtl_near_home_does_not_climb_to_rtl_return_alt(north_m, want_top_m):
    v = airborne(alt_m=2.0)
    ap = v.autopilot
    v.dyn.reset((north_m, 0.0, -2.0), (0.0, 0.0, 0.0))
    ap.observe(v.dyn.x)
    ap.home_ned_m = (0.0, 0.0, 0.0)    # home on the ground below the start
    assert ap.return_to_launch(v.t_us).accepted
    top = [0.0]
    run(v, 30.0, setpoint=lambda v: top.__setitem__(0, max(top[0], -v.dyn.x[2])), stop=lambda v: not ap.armed)
    assert not ap.armed and math.hypot(v.dyn.x[0], v.dyn.x[1]) < 1.0
    assert top[0] < want_top_m + 0.3 < ap.params["rtl_alt_m"]


# ------------------------------------------------------------------------------------------------ parameters
def test_px4_parameter_defaults_and_names_as_px4_main():
    h = Harness()
    h.peer.mav.param_request_list_send(1, 1)
    values = {m.param_id: m for m in of(h.feed()[1], "PARAM_VALUE")}
    assert values["MC_ROLLRATE_MAX"].param_value == 220.0          # not 220.0158 (3.84 rad/s)
    assert values["MC_YAWRATE_MAX"].param_value == 200.0
    assert values["MPC_TILTMAX_AIR"].param_value == 45.0
    assert values["MC_ROLL_P"].param_value == 6.5  # PX4 main: 4.0, kept (docs/sitl.md: what still differs)
    for name in ("SYS_AUTOSTART", "COM_FAIL_ACT_T", "COM_RC_IN_MODE", "NAV_DLL_ACT", "COM_ARM_WO_GPS"):
        assert name in values, name
    assert values["COM_RC_IN_MODE"].param_type == 6 and values["COM_FAIL_ACT_T"].param_type == 9


# ------------------------------------------------------------------------------------------------ landing
def _landed_after(v, stop_s: float = 30.0) -> float:
    t0 = v.t_us
    run(v, stop_s, stop=lambda v: v.autopilot.landed)
    return (v.t_us - t0) * 1e-6


def test_auto_land_crawls_the_last_metre_and_detects_in_one_trigger_time():
    v = airborne(alt_m=3.0)
    ap = v.autopilot
    ap.home_ned_m = (0.0, 0.0, 0.0)
    assert ap.land(v.t_us).accepted
    speeds = []
    run(v, 30.0, setpoint=lambda v: speeds.append((-v.dyn.x[2], v.dyn.x[5])), stop=lambda v: v.autopilot.landed)
    low = [vd for h, vd in speeds if 0.2 < h < 0.6]  # (it decelerates from 0.7 m/s over the first 0.4 m)
    assert low and max(low) < px4_rules.LAND_CRAWL_SPEED_M_S + 0.05     # crawl below MPC_LAND_ALT3
    t_touch = next(i for i, (h, _) in enumerate(speeds) if h < 0.05) * v.control_period_us * 1e-6
    t_land = len(speeds) * v.control_period_us * 1e-6
    assert 6.0 < t_land < 10.0                                         # real PX4 SIH: 8.6 s from about 3 m
    assert 1.0 <= t_land - t_touch < 1.4   # one trigger time once every landed condition holds (thrust low too)


def test_offboard_touchdown_is_detected_after_three_trigger_times():
    v = airborne(alt_m=0.5)
    ap = v.autopilot
    hit = []

    def low_thrust(v):
        ap.attitude_target(v.t_us, 7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.3)
        if not hit and -v.dyn.x[2] < 0.05 and abs(v.dyn.x[5]) < 0.3:
            hit.append(v.t_us)
    run(v, 10.0, setpoint=low_thrust, stop=lambda v: v.autopilot.landed)
    assert ap.landed and ap.mode.name == "OFFBOARD"
    assert (v.t_us - hit[0]) * 1e-6 == pytest.approx(3.0, abs=0.15)   # real PX4 SIH: 3.1 s


def test_offboard_heartbeat_base_mode_has_no_control_flags():
    h = Harness()
    ap = h.v.autopilot
    assert ap.set_mode(find_mode(Personality.PX4, "OFFBOARD"), h.v.t_us).accepted   # disarmed, no setpoint
    h.ep.poll(0)
    assert of(h.out(), "HEARTBEAT")[0].base_mode == 1                                # real PX4: 1 (was 29)
    ap.attitude_target(h.v.t_us, 128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.3)
    assert ap.arm(h.v.t_us).accepted
    h.ep.poll(2_000_000)
    assert of(h.out(), "HEARTBEAT")[0].base_mode == 129                              # armed: 129 (was 157)
