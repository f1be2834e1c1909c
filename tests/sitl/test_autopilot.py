"""Unit tests of the emulated autopilot (sitl.autopilot) driven through SimVehicle: no sockets, simulated time."""

from __future__ import annotations

import math

import pytest

from flightctl.frames import euler_to_quaternion
from sitl.autopilot import LandedState, MavResult
from sitl.modes import Behaviour, Personality, find_mode, px4_custom_mode, px4_mode_from_command
from sitl.vehicle import SimVehicle
from tests.sitl.helpers import config

PX4 = Personality.PX4
AP = Personality.ARDUPILOT
LEVEL_Q = (1.0, 0.0, 0.0, 0.0)


def px4_mode(name):
    return find_mode(PX4, name)


def ap_mode(name):
    return find_mode(AP, name)


def periods(v: SimVehicle, seconds: float) -> int:
    return int(round(seconds * 1e6 / v.control_period_us))


def run(v: SimVehicle, seconds: float, setpoint=None, stop=None) -> None:
    """Advance ``seconds``; ``setpoint(v)`` is called before every period; ``stop(v)`` ends early."""
    for _ in range(periods(v, seconds)):
        if setpoint is not None:
            setpoint(v)
        v.step_period()
        if stop is not None and stop(v):
            return


def att(thrust: float, q=LEVEL_Q, mask: int = 7):
    return lambda v: v.autopilot.attitude_target(v.t_us, mask, q, (0.0, 0.0, 0.0), thrust)


def airborne(*overrides, alt_m: float = 20.0) -> SimVehicle:
    """A PX4 vehicle hovering in OFFBOARD at ``alt_m`` (placed there, force-armed, stream established)."""
    v = SimVehicle(config(*overrides))
    ap = v.autopilot
    v.dyn.reset((0.0, 0.0, -alt_m), (0.0, 0.0, 0.0))
    ap.observe(v.dyn.x)
    ap.landed = False
    assert ap.arm(v.t_us, force=True).accepted
    run(v, 1.2, att(0.5))
    assert ap.set_mode(px4_mode("OFFBOARD"), v.t_us).accepted
    return v


def events(v: SimVehicle) -> list[str]:
    return [e.text for e in v.pop_events()]


# ------------------------------------------------------------------------------------------------ modes
def test_px4_custom_mode_encoding_matches_px4():
    assert px4_mode("OFFBOARD").custom_mode == 6 << 16
    assert px4_mode("AUTO.LAND").custom_mode == (6 << 24) | (4 << 16)
    assert px4_mode("AUTO.LOITER").custom_mode == (3 << 24) | (4 << 16)
    assert px4_mode("AUTO.TAKEOFF").custom_mode == px4_custom_mode(4, 2)
    assert px4_mode("POSCTL").custom_mode == 3 << 16
    assert px4_mode_from_command(4, 3).name == "AUTO.LOITER"
    assert px4_mode_from_command(6, 0).name == "OFFBOARD"
    assert px4_mode_from_command(3, 7).name == "POSCTL"  # sub mode ignored outside AUTO
    assert px4_mode_from_command(1, 0).name == "MANUAL"  # selectable (disarmed); cannot run without RC
    assert px4_mode_from_command(4, 4).name == "AUTO.MISSION"  # selectable; cannot run without a mission
    assert px4_mode_from_command(float("nan"), 0) is None


def test_ardupilot_mode_numbers():
    assert {m.name: m.custom_mode for m in (ap_mode(n) for n in ("STABILIZE", "ALT_HOLD", "GUIDED", "LOITER", "RTL",
                                                                  "LAND", "GUIDED_NOGPS"))} == {
        "STABILIZE": 0, "ALT_HOLD": 2, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "GUIDED_NOGPS": 20}
    assert find_mode(AP, custom_mode=3).name == "AUTO" and find_mode(AP, custom_mode=1).name == "ACRO"
    assert find_mode(AP, custom_mode=7) is None  # CIRCLE not emulated


# ------------------------------------------------------------------------------------------------ arming
def test_px4_boots_in_hold_disarmed_standby():
    ap = SimVehicle(config()).autopilot
    assert ap.mode.name == "AUTO.LOITER" and not ap.armed and ap.landed
    assert ap.system_status == 3 and ap.landed_state is LandedState.ON_GROUND
    assert ap.prearm_failure() == ""


def test_prearm_checks_refuse_and_force_overrides():
    v = SimVehicle(config())
    ap = v.autopilot
    ap.sensors_healthy, ap.unhealthy_sensors = False, ("gyro",)
    r = ap.arm(v.t_us)
    assert r.result is MavResult.TEMPORARILY_REJECTED and "gyro" in r.reason and not ap.armed
    assert any("Arming denied" in t for t in events(v))
    ap.sensors_healthy, ap.unhealthy_sensors = True, ()
    ap.landed = False
    assert ap.arm(v.t_us).result is MavResult.TEMPORARILY_REJECTED
    ap.landed = True
    ap.failsafe = True
    assert "failsafe" in ap.arm(v.t_us).reason
    assert ap.arm(v.t_us, force=True).accepted and ap.armed  # 21196 skips the checks
    assert ap.system_status == 5  # CRITICAL while the failsafe flag is up


def test_px4_arming_refused_in_land_and_by_low_battery():
    v = SimVehicle(config())
    ap = v.autopilot
    assert ap.set_mode(px4_mode("AUTO.LAND"), v.t_us).accepted
    assert "does not allow arming" in ap.arm(v.t_us).reason
    assert ap.set_mode(px4_mode("AUTO.LOITER"), v.t_us).accepted
    ap.battery_pct = 5.0
    assert "battery" in ap.arm(v.t_us).reason


def test_ardupilot_refusals_are_failed():
    v = SimVehicle(config("sitl.autopilot=ardupilot"))
    ap = v.autopilot
    assert ap.mode.name == "STABILIZE"
    assert ap.set_mode(ap_mode("LAND"), v.t_us).accepted
    r = ap.arm(v.t_us)
    assert r.result is MavResult.FAILED and not ap.armed
    assert any(t.startswith("PreArm:") for t in events(v))


def test_disarm_in_air_needs_force():
    v = airborne()
    ap = v.autopilot
    assert ap.disarm(v.t_us).result is MavResult.TEMPORARILY_REJECTED and ap.armed
    assert ap.disarm(v.t_us, force=True).accepted and not ap.armed


def test_auto_disarm_when_no_takeoff_follows_arming():
    v = SimVehicle(config("sitl.px4.com_disarm_prflt_s=2.0"))
    ap = v.autopilot
    assert ap.arm(v.t_us).accepted
    run(v, 1.8)
    assert ap.armed
    run(v, 0.4)
    assert not ap.armed
    assert "Disarmed by auto preflight disarming" in events(v)


# ------------------------------------------------------------------------------------------------ offboard
def test_offboard_is_accepted_armed_as_soon_as_one_setpoint_is_recent():
    """PX4's offboard check: one setpoint younger than COM_OF_LOSS_T is enough (MAVSDK's examples send one
    set_attitude, then start()); the old imitation wanted more than 1 s of stream."""
    v = SimVehicle(config())
    ap = v.autopilot
    off = px4_mode("OFFBOARD")
    assert ap.arm(v.t_us).accepted  # in Hold
    assert ap.set_mode(off, v.t_us).result is MavResult.TEMPORARILY_REJECTED  # no setpoint at all
    att(0.3)(v)                     # one setpoint, no stream
    assert ap.set_mode(off, v.t_us).accepted and ap.mode.name == "OFFBOARD"


def test_offboard_setpoint_older_than_com_of_loss_t_does_not_count():
    v = SimVehicle(config("sitl.px4.com_disarm_prflt_s=0"))
    ap = v.autopilot
    assert ap.arm(v.t_us).accepted
    att(0.3)(v)
    run(v, 1.01)                    # COM_OF_LOSS_T = 1 s
    assert ap.set_mode(px4_mode("OFFBOARD"), v.t_us).result is MavResult.TEMPORARILY_REJECTED
    v.params.set("of_loss_timeout_s", 2.0)  # the live parameter decides
    assert ap.set_mode(px4_mode("OFFBOARD"), v.t_us).accepted


def test_offboard_min_stream_is_an_optional_stricter_rule_and_inclusive():
    v = SimVehicle(config("sitl.px4.offboard_min_stream_s=0.5"))
    ap = v.autopilot
    assert ap.arm(v.t_us).accepted
    run(v, 0.495, att(0.3))         # setpoints at 0 .. 0.49 s
    assert ap.set_mode(px4_mode("OFFBOARD"), v.t_us).result is MavResult.TEMPORARILY_REJECTED
    run(v, 0.01, att(0.3))          # the stream has run exactly 0.5 s at the last setpoint + one period
    assert ap.set_mode(px4_mode("OFFBOARD"), v.t_us).accepted


def test_px4_accepts_any_mode_disarmed_but_arms_only_where_the_mode_can_run():
    v = SimVehicle(config())
    ap = v.autopilot
    for name in ("MANUAL", "ACRO", "AUTO.MISSION", "POSCTL", "STABILIZED", "ALTCTL", "OFFBOARD"):
        assert ap.set_mode(px4_mode(name), v.t_us).accepted, name   # disarmed: every mode change is accepted
        r = ap.arm(v.t_us)
        assert r.result is MavResult.TEMPORARILY_REJECTED and not ap.armed, name
    assert ap.mode.name == "OFFBOARD"  # disarmed, no setpoint: no failsafe moves it
    run(v, 1.5)
    assert ap.mode.name == "OFFBOARD"
    assert ap.set_mode(px4_mode("AUTO.LOITER"), v.t_us).accepted and ap.arm(v.t_us).accepted
    for name in ("POSCTL", "MANUAL", "AUTO.MISSION", "OFFBOARD"):  # armed: only modes that can run now
        assert ap.set_mode(px4_mode(name), v.t_us).result is MavResult.TEMPORARILY_REJECTED, name
    assert ap.mode.name == "AUTO.LOITER"


def test_px4_returns_to_the_mode_last_asked_for_after_a_disarm():
    v = SimVehicle(config("sitl.px4.com_disarm_prflt_s=0.5"))
    ap = v.autopilot
    assert ap.arm(v.t_us).accepted
    assert ap.set_mode(px4_mode("AUTO.LAND"), v.t_us).accepted
    run(v, 0.6)
    assert not ap.armed and ap.mode.name == "AUTO.LOITER"  # not AUTO.LAND (which would refuse to arm)
    att(0.3)(v)
    assert ap.set_mode(px4_mode("OFFBOARD"), v.t_us).accepted and ap.arm(v.t_us).accepted
    assert ap.land(v.t_us).accepted
    run(v, 0.6)
    assert not ap.armed and ap.mode.name == "OFFBOARD"


def test_setpoint_without_thrust_is_no_proof_of_life():
    v = SimVehicle(config())
    ap = v.autopilot
    assert ap.arm(v.t_us).accepted
    run(v, 1.5, att(0.3, mask=7 | 64))  # thrust ignored
    assert ap.set_mode(px4_mode("OFFBOARD"), v.t_us).result is MavResult.TEMPORARILY_REJECTED


@pytest.mark.parametrize("action, mode", [(4, "AUTO.LAND"), (5, "AUTO.LOITER"), (0, "AUTO.RTL"), (1, "AUTO.RTL"),
                                          (2, "AUTO.RTL"), (3, "AUTO.RTL")])  # 0-2 need RC: Return without
def test_offboard_loss_runs_com_obl_rc_act(action, mode):
    v = airborne(f"sitl.px4.com_obl_rc_act={action}", "sitl.px4.com_of_loss_t_s=0.5")
    ap = v.autopilot
    events(v)
    run(v, 0.45)  # no setpoints, but within COM_OF_LOSS_T
    assert ap.mode.name == "OFFBOARD" and not ap.failsafe
    run(v, 0.1)
    assert ap.mode.name == mode and ap.failsafe and ap.armed
    assert ap.system_status == 5
    assert "Failsafe activated" in events(v)
    assert ap.set_mode(px4_mode("AUTO.LOITER"), v.t_us).accepted and not ap.failsafe  # the user takes over


@pytest.mark.parametrize("action", [6, 7])
def test_offboard_loss_terminate_or_disarm_stops_motors(action):
    v = airborne(f"sitl.px4.com_obl_rc_act={action}")
    run(v, 1.1)
    ap = v.autopilot
    assert not ap.armed and ap.terminated == (action == 6)
    if action == 6:
        assert "flight termination" in ap.arm(v.t_us).reason


def test_offboard_loss_failsafe_returns_lands_at_home_and_disarms():
    """PX4's default (COM_OBL_RC_ACT 0, no RC): Return. Above home, inside the return cone, it does not climb
    to RTL_RETURN_ALT: it lands where it took off."""
    v = airborne(alt_m=3.0)
    ap = v.autopilot
    run(v, 1.05)
    assert ap.mode.name == "AUTO.RTL" and ap.failsafe
    top = [0.0]
    run(v, 20.0, setpoint=lambda v: top.__setitem__(0, max(top[0], -v.dyn.x[2])),
        stop=lambda v: not v.autopilot.armed)
    assert top[0] < 3.3
    assert not ap.armed and ap.landed and ap.landed_state is LandedState.ON_GROUND
    assert abs(v.dyn.x[2]) < 1e-9 and math.hypot(v.dyn.x[0], v.dyn.x[1]) < 0.5
    texts = events(v)
    assert texts.index("Landing detected") < texts.index("Disarmed by landing")


def test_attitude_mode_tracks_the_quaternion_and_thrust():
    v = airborne()
    q = euler_to_quaternion(math.radians(10), math.radians(-5), math.radians(30))
    # 4 s: PX4's yaw-rate loop (about 0.33 s plus 0.12 s dead time) makes the 30 deg heading step overshoot
    # and settle in about 3.5 s (it took 2 s with the old first-order 0.05 s loop)
    run(v, 4.0, att(0.5 / (math.cos(math.radians(10)) * math.cos(math.radians(5))), q=q))
    roll, pitch, yaw = v.dyn.x[6:9]
    assert math.degrees(roll) == pytest.approx(10, abs=0.5)
    assert math.degrees(pitch) == pytest.approx(-5, abs=0.5)
    assert math.degrees(yaw) == pytest.approx(30, abs=1.0)
    assert v.last_mix.u_applied[0] == pytest.approx(v.autopilot.thrust_setpoint * v.cfg.vehicle.u1_max_n, rel=1e-6)


def test_attitude_mode_yaw_rate_feedforward_only_when_bit2_clear():
    v = airborne()
    ap = v.autopilot
    assert ap.attitude_target(v.t_us, 3, LEVEL_Q, (0.0, 0.0, 0.5), 0.5) == ""  # bit 2 clear: feedforward
    run(v, 0.05)
    with_ff = ap.rates_setpoint_rad_s[2]
    assert ap.attitude_target(v.t_us, 7, LEVEL_Q, (0.0, 0.0, 0.5), 0.5) == ""
    run(v, 0.05)
    assert with_ff == pytest.approx(0.5 + ap.rates_setpoint_rad_s[2], abs=0.05)


def test_type_mask_selecting_nothing_is_ignored():
    v = airborne()
    ap = v.autopilot
    assert "neither" in ap.attitude_target(v.t_us, 128 | 1, LEVEL_Q, (0.0, 0.0, 0.0), 0.5)
    assert "quaternion" in ap.attitude_target(v.t_us, 7, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)


def test_thrust_body_bit_uses_minus_thrust_body_z():
    v = airborne()
    ap = v.autopilot
    assert ap.attitude_target(v.t_us, 7 | 32, LEVEL_Q, (0.0, 0.0, 0.0), 0.9, thrust_body_z=-0.4) == ""
    run(v, 0.01)
    assert ap.thrust_setpoint == pytest.approx(0.4)


@pytest.mark.parametrize("tau_s", [0.05, 0.1])
def test_rate_loop_is_first_order_with_configured_time_constant(tau_s):
    v = airborne(f"sitl.inner_loops.rate_time_constant_s={tau_s}", "sitl.px4.rate_model=first_order")
    ap = v.autopilot
    sp = (1.0, -0.5, 0.0)
    t0 = v.t_us
    samples = {}
    for _ in range(periods(v, 3 * tau_s)):
        ap.attitude_target(v.t_us, 128, LEVEL_Q, sp, 0.5)
        for _ in range(v.n_sub):
            v.step_physics()
            samples[v.t_us - t0] = tuple(v.dyn.x[9:11])
    for k in (1, 2, 3):
        t_us = int(round(k * tau_s * 1e6))
        want = 1.0 - math.exp(-k)
        p, q = samples[t_us]
        assert p == pytest.approx(want * sp[0], abs=0.02)
        assert q == pytest.approx(want * sp[1], abs=0.02)


def test_rate_time_constant_is_a_live_parameter():
    v = airborne("sitl.px4.rate_model=first_order")
    v.params.set("rate_tau_s", 0.1)
    ap = v.autopilot
    t0 = v.t_us
    for _ in range(periods(v, 0.1)):
        ap.attitude_target(v.t_us, 128, LEVEL_Q, (1.0, 0.0, 0.0), 0.5)
        v.step_period()
    assert v.t_us - t0 == 100_000
    assert v.dyn.x[9] == pytest.approx(1.0 - math.exp(-1.0), abs=0.02)


def test_actuator_controls_go_straight_to_the_mixer():
    v = airborne()
    ap = v.autopilot
    veh = v.cfg.vehicle
    assert ap.actuator_controls(v.t_us, 0, [0.1, -0.05, 0.02, 0.55, 0, 0, 0, 0]) == ""
    v.step_physics()
    u = v.last_mix.u_applied
    assert u[0] == pytest.approx(0.55 * veh.u1_max_n, rel=1e-9)
    assert u[1] == pytest.approx(0.1 * veh.u2_max_nm, rel=1e-9)
    assert u[2] == pytest.approx(-0.05 * veh.u3_max_nm, rel=1e-9)
    assert u[3] == pytest.approx(0.02 * veh.u4_max_nm, rel=1e-9)
    assert "group 1" in ap.actuator_controls(v.t_us, 1, [0.0] * 8)


# ------------------------------------------------------------------------------------------------ auto modes
def test_takeoff_climbs_to_mis_takeoff_alt_then_holds():
    v = SimVehicle(config("sitl.px4.mis_takeoff_alt_m=3.0"))
    ap = v.autopilot
    assert ap.arm(v.t_us).accepted
    assert ap.takeoff(v.t_us).accepted and ap.mode.name == "AUTO.TAKEOFF"
    run(v, 0.5)
    assert ap.landed_state is LandedState.TAKEOFF
    run(v, 6.0, stop=lambda v: v.autopilot.mode.name == "AUTO.LOITER")
    assert ap.mode.name == "AUTO.LOITER"
    alts = []
    run(v, 3.0, setpoint=lambda v: alts.append(-v.dyn.x[2]))
    assert min(alts) > 2.8 and max(alts) < 3.2
    assert ap.landed_state is LandedState.IN_AIR
    assert "Takeoff detected" in events(v)


def test_hold_keeps_position_against_a_gust():
    v = SimVehicle(config("sim.wind.kind=gust", "sim.wind.gust_start_s=4.0"))
    ap = v.autopilot
    ap.arm(v.t_us)
    ap.takeoff(v.t_us, 2.0)
    run(v, 12.0)
    x = v.dyn.x
    assert ap.mode.name == "AUTO.LOITER"
    assert math.hypot(x[0], x[1]) < 0.5 and abs(x[2] + 2.0) < 0.3


def test_land_detects_touchdown_and_disarms_after_com_disarm_land():
    v = SimVehicle(config("sitl.px4.com_disarm_land_s=1.0"))
    ap = v.autopilot
    ap.arm(v.t_us)
    ap.takeoff(v.t_us, 2.0)
    run(v, 4.0)
    assert ap.land(v.t_us).accepted and ap.mode.name == "AUTO.LAND"
    landed_at = []
    run(v, 10.0, setpoint=lambda v: v.autopilot.landed and not landed_at and landed_at.append(v.t_us),
        stop=lambda v: not v.autopilot.armed)
    assert landed_at and not ap.armed
    assert (v.t_us - landed_at[0]) == pytest.approx(1.0e6, abs=0.05e6)


def test_rtl_returns_home_and_lands():
    v = SimVehicle(config("sitl.px4.rtl_return_alt_m=4.0"))
    ap = v.autopilot
    ap.arm(v.t_us)
    ap.takeoff(v.t_us, 2.0)
    run(v, 4.0)
    ap._target = [6.0, -4.0, -2.0]  # move the hold target away from home
    run(v, 8.0)
    assert math.hypot(v.dyn.x[0] - 6.0, v.dyn.x[1] + 4.0) < 0.5
    assert ap.return_to_launch(v.t_us).accepted
    run(v, 40.0, stop=lambda v: not v.autopilot.armed)
    assert not ap.armed and math.hypot(v.dyn.x[0], v.dyn.x[1]) < 0.5


def test_crash_resets_on_the_ground_and_px4_does_not_notice():
    """Real PX4 SIH, dropped from 4 m with thrust 0, hit the ground at 6 m/s and stayed armed in OFFBOARD,
    with no crash text: a companion cannot count on PX4 to report a crash."""
    v = airborne(alt_m=10.0)
    ap = v.autopilot
    events(v)
    run(v, 3.0, att(0.0))
    assert ap.crashes == 1 and ap.armed and ap.mode.name == "OFFBOARD" and v.dyn.x[2] == 0.0
    assert not v.dyn.crashed and not any("Crash" in t for t in events(v))


def test_ardupilot_crash_stops_motors_and_says_so():
    v = SimVehicle(config("sitl.autopilot=ardupilot"))
    ap = v.autopilot
    v.dyn.reset((0.0, 0.0, -10.0), (0.0, 0.0, 0.0))
    ap.observe(v.dyn.x)
    ap.landed = False
    assert ap.arm(v.t_us, force=True).accepted
    ap.disarm(v.t_us, force=True)
    run(v, 3.0)
    assert ap.crashes == 1 and not ap.armed and v.dyn.x[2] == 0.0 and not v.dyn.crashed
    assert "Crash: Disarming" in events(v)       # ArduCopter's crash-check text


def test_motor_thrust_loss_scales_that_rotor():
    v = airborne("sitl.faults.motor_thrust_loss=[0.0, 0.36, 0.0, 0.0]")
    v.step_physics()
    mix = v.last_mix.rotor_rad_s
    assert v.rotor_rad_s[1] == pytest.approx(0.8 * mix[1])
    assert v.rotor_rad_s[0] == mix[0]


# ------------------------------------------------------------------------------------------------ ArduPilot
def guided_airborne(*overrides) -> SimVehicle:
    v = SimVehicle(config("sitl.autopilot=ardupilot", *overrides))
    ap = v.autopilot
    assert ap.set_mode(ap_mode("GUIDED"), v.t_us).accepted
    assert ap.arm(v.t_us).accepted
    assert ap.takeoff(v.t_us, 3.0).accepted
    run(v, 5.0)
    assert ap.mode.name == "GUIDED" and ap.behaviour is Behaviour.POS_HOLD
    assert -v.dyn.x[2] == pytest.approx(3.0, abs=0.2)
    return v


def test_ardupilot_thrust_is_a_climb_rate_by_default():
    v = guided_airborne()
    run(v, 2.0, att(0.5))
    assert abs(v.dyn.x[5]) < 0.15  # 0.5 holds altitude
    run(v, 2.0, att(1.0))
    assert -v.dyn.x[5] == pytest.approx(2.5, abs=0.3)  # WPNAV_SPEED_UP
    run(v, 2.0, att(0.0))
    assert v.dyn.x[5] == pytest.approx(1.5, abs=0.3)  # WPNAV_SPEED_DN


def test_ardupilot_guid_options_bit3_makes_thrust_thrust():
    v = guided_airborne("sitl.ardupilot.guid_options=8")
    run(v, 0.5, att(0.5))
    assert v.autopilot.thrust_setpoint == 0.5
    run(v, 1.0, att(0.6))
    assert v.autopilot.thrust_setpoint == 0.6
    assert -v.dyn.x[5] > 1.5  # 0.6 > hover (0.5): keeps accelerating upwards


def test_ardupilot_rejects_non_unit_quaternion_partial_rates_and_other_modes():
    v = guided_airborne()
    ap = v.autopilot
    assert "unit" in ap.attitude_target(v.t_us, 7, (0.9, 0.0, 0.0, 0.0), (0, 0, 0), 0.5)
    assert ap.attitude_target(v.t_us, 7, (1.0005, 0.0, 0.0, 0.0), (0, 0, 0), 0.5) == ""  # within 1e-3
    assert "ill-defined" in ap.attitude_target(v.t_us, 128 | 4, LEVEL_Q, (0.1, 0.1, 0.0), 0.5)
    assert ap.external_setpoint is None  # dropped, and GUIDED re-initialised (as ArduCopter does)
    assert ap.attitude_target(v.t_us, 128, LEVEL_Q, (0.0, 0.0, 0.0), 0.5) == ""
    ap.set_mode(ap_mode("LOITER"), v.t_us)
    assert "not in GUIDED" in ap.attitude_target(v.t_us, 7, LEVEL_Q, (0, 0, 0), 0.5)
    assert "not supported" in ap.actuator_controls(v.t_us, 0, [0.0] * 8)


def test_ardupilot_guid_timeout_levels_and_holds_altitude():
    v = guided_airborne("sitl.ardupilot.guid_timeout_s=1.0")
    ap = v.autopilot
    q = euler_to_quaternion(math.radians(8), 0.0, 0.0)
    run(v, 0.5, att(0.5, q=q))
    assert math.degrees(v.dyn.x[6]) == pytest.approx(8, abs=1.0)
    run(v, 0.9)
    assert not ap._guided_timed_out
    run(v, 1.5)
    assert ap._guided_timed_out and abs(math.degrees(v.dyn.x[6])) < 1.0 and abs(v.dyn.x[5]) < 0.3
    assert not any("timeout" in t for t in events(v))  # ArduCopter levels without a STATUSTEXT


def test_ardupilot_land_disarms_on_touchdown():
    v = guided_airborne()
    ap = v.autopilot
    assert ap.land(v.t_us).accepted and ap.mode.name == "LAND"
    run(v, 12.0, stop=lambda v: not v.autopilot.armed)
    assert not ap.armed and ap.landed
    assert "Disarming motors" in events(v)  # ArduCopter's own text


def test_ardupilot_takeoff_needs_guided_and_armed():
    v = SimVehicle(config("sitl.autopilot=ardupilot"))
    ap = v.autopilot
    assert ap.takeoff(v.t_us, 2.0).result is MavResult.FAILED
    ap.set_mode(ap_mode("GUIDED"), v.t_us)
    assert "armed" in ap.takeoff(v.t_us, 2.0).reason
