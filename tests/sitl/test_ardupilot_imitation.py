"""The ArduPilot personality behaves as ArduCopter 4.7 does where a companion can see it (sitl.ardupilot_rules):
one test per rule, each failing on the imitation as it was before (instant spool-up, a rate loop, ALTITUDE,
SET_MODE acknowledged, ...)."""

from __future__ import annotations

import math

import pytest

from flightctl.frames import euler_to_quaternion, quaternion_to_euler
from sitl import ardupilot_rules as apr
from sitl.autopilot import LandedState, MavResult
from sitl.modes import Personality, find_mode
from sitl.vehicle import SimVehicle
from tests.sitl.helpers import config
from tests.sitl.test_endpoint import ACK, Harness, of

AP = Personality.ARDUPILOT
LEVEL_Q = (1.0, 0.0, 0.0, 0.0)


def vehicle(*overrides) -> SimVehicle:
    return SimVehicle(config("sitl.autopilot=ardupilot", *overrides))


def step(v: SimVehicle, seconds: float, setpoint=None, stop=None) -> None:
    for _ in range(int(round(seconds * 1e6 / v.control_period_us))):
        if setpoint is not None:
            setpoint(v)
        v.step_period()
        if stop is not None and stop(v):
            return


def att(thrust: float, q=LEVEL_Q, mask: int = 7, rates=(0.0, 0.0, 0.0)):
    return lambda v: v.autopilot.attitude_target(v.t_us, mask, q, rates, thrust)


def armed_nogps(*overrides) -> SimVehicle:
    """GUIDED_NOGPS, thrust as thrust (GUID_OPTIONS 8), angle boost off, armed on the ground."""
    v = vehicle("sitl.ardupilot.guid_options=8", *overrides)
    ap = v.autopilot
    assert ap.set_mode(find_mode(AP, "GUIDED_NOGPS"), v.t_us).accepted
    assert ap.params.set("angle_boost", 0) is None
    assert ap.arm(v.t_us).accepted
    return v


def hold_height(v: SimVehicle) -> None:
    """A thrust setpoint that damps the vertical speed about the vehicle's true hover thrust."""
    hover = v.cfg.vehicle.mass_kg * v.cfg.vehicle.gravity_m_s2 / v.cfg.vehicle.u1_max_n
    att(hover + 0.1 * v.dyn.x[5])(v)


def hovering(*overrides) -> SimVehicle:
    v = armed_nogps(*overrides)
    step(v, 4.0, att(0.56))
    step(v, 2.0, hold_height)
    assert not v.autopilot.landed and -v.dyn.x[2] > 0.3 and abs(v.dyn.x[5]) < 0.05
    return v


# ------------------------------------------------------------------------------------------------ start
def test_motors_stay_off_for_the_arming_delay_then_spool_up():
    v = armed_nogps()
    ap = v.autopilot
    t_arm = v.t_us
    left = []
    step(v, 4.0, att(0.7), stop=lambda v: -v.dyn.x[2] > 0.02 and not left.append(v.t_us))
    assert left, "never left the ground"
    dt = (left[0] - t_arm) * 1e-6
    # ARMING_DELAY_SEC 2 s + MOT_SPOOL_TIME 0.5 s, then the climb (the old imitation lifted off at once)
    assert apr.ARMING_DELAY_S + apr.SPOOL_TIME_S <= dt < apr.ARMING_DELAY_S + apr.SPOOL_TIME_S + 0.3
    assert ap.landed_state is LandedState.IN_AIR


def test_on_ground_until_spooled_and_only_with_a_positive_thrust():
    v = armed_nogps()
    ap = v.autopilot
    step(v, 3.0, att(0.0))
    assert ap.landed_state is LandedState.ON_GROUND and ap.u_command == (0.0, 0.0, 0.0, 0.0)
    step(v, 0.4, att(0.1))          # thrust below hover: spooling, still on the ground
    assert ap.landed_state is LandedState.ON_GROUND
    step(v, 0.2, att(0.1))
    assert ap.landed_state is LandedState.IN_AIR and -v.dyn.x[2] < 0.01  # free to move, not flying


# ------------------------------------------------------------------------------------------------ setpoints
@pytest.mark.parametrize("mask", [1, 2, 3, 4, 5, 6, 128 | 3])
def test_partly_used_body_rates_are_dropped_and_guided_reinitialised(mask):
    v = hovering()
    ap = v.autopilot
    assert ap.external_setpoint is not None
    why = ap.attitude_target(v.t_us, mask, LEVEL_Q, (0.0, 0.0, 0.1), 0.6)
    assert "ill-defined" in why and ap.external_setpoint is None
    assert ap.behaviour.name == "ALT_HOLD"   # GUIDED_NOGPS without a target: level, altitude held
    assert ap.attitude_target(v.t_us, 0, LEVEL_Q, (0.0, 0.0, 0.1), 0.6) == ""  # all three used: taken


def test_attitude_setpoints_with_mask_3_never_take_off():
    """flightctl's first attitude flights (type_mask 3) never left the ground on ArduCopter."""
    v = armed_nogps()
    step(v, 5.0, att(0.7, mask=3))
    assert v.autopilot.landed and -v.dyn.x[2] < 0.01


def test_body_rates_are_integrated_into_the_attitude_target():
    """A rate command moves ArduPilot's attitude target, which its attitude controller flies: a constant
    rate for 0.2 s leaves the vehicle at the integrated angle, held there once the command is zero (a
    rate loop would hold the rate, not the angle, and drift back only by accident)."""
    v = hovering()
    ap = v.autopilot
    step(v, 0.2, att(0.5, mask=128, rates=(0.5, 0.0, 0.0)))
    step(v, 1.0, att(0.5, mask=128, rates=(0.0, 0.0, 0.0)))
    roll_t = quaternion_to_euler(*ap.attitude_setpoint)[0]
    assert roll_t == pytest.approx(0.1, abs=0.01)        # 0.5 rad/s for 0.2 s, slewed at 19 rad/s^2
    assert v.dyn.x[6] == pytest.approx(roll_t, abs=0.01)  # the vehicle holds the target's angle
    assert abs(v.dyn.x[9]) < 0.02


def test_rate_command_is_slewed_by_the_acceleration_limit():
    w = (0.0, 0.0, 0.0)
    for _ in range(10):
        w = apr.shape_rate(w, (3.0, -3.0, 3.0), apr.ACCEL_MAX_RAD_S2, 0.004)
    assert w[0] == pytest.approx(10 * 0.004 * apr.ACCEL_MAX_RAD_S2[0])
    assert w[1] == pytest.approx(-w[0]) and w[2] == pytest.approx(10 * 0.004 * apr.ACCEL_MAX_RAD_S2[2])


# ------------------------------------------------------------------------------------------------ thrust
def test_angle_boost_divides_by_cos_tilt_and_fades_when_inverted():
    assert apr.angle_boost(0.4, math.cos(math.radians(30))) == pytest.approx(0.4 / math.cos(math.radians(30)))
    assert apr.angle_boost(0.1, 0.05) == pytest.approx(0.1 * 0.5 / 0.1)
    assert apr.angle_boost(0.9, 0.5) == 1.0


def test_thrust_curve_is_linear_while_mot_thst_expo_matches_the_motors():
    assert apr.thrust_after_curve(0.37, apr.THST_EXPO) == pytest.approx(0.37)
    assert apr.thrust_after_curve(0.37, 0.0) < 0.3    # a wrong MOT_THST_EXPO bends it
    v = hovering()
    v.autopilot.params.set("thrust_expo", 0.0)
    step(v, 0.5, att(0.5))
    assert v.dyn.x[5] > 0.3 and -v.dyn.x[2] > 0.1   # the same throttle no longer holds: it sinks


def test_hover_thrust_is_learnt_in_flight():
    v = hovering()
    ap = v.autopilot
    true_hover = v.cfg.vehicle.mass_kg * v.cfg.vehicle.gravity_m_s2 / v.cfg.vehicle.u1_max_n
    ap.params.set("hover_thrust", 0.35)
    step(v, 10.0, hold_height)
    assert 0.35 + 0.5 * (true_hover - 0.35) < ap.params["hover_thrust"] < true_hover  # 10 s time constant


# ------------------------------------------------------------------------------------------------ landing
def test_idle_thrust_on_the_ground_in_guided_nogps_stays_in_air():
    v = hovering()
    ap = v.autopilot
    hover = v.cfg.vehicle.mass_kg * v.cfg.vehicle.gravity_m_s2 / v.cfg.vehicle.u1_max_n
    descend = lambda v: att(hover + 0.1 * (v.dyn.x[5] - 0.3) if -v.dyn.x[2] > 0.05 else 0.02)(v)
    step(v, 12.0, descend)   # the companion's descent at 0.3 m/s, then idle thrust
    step(v, 15.0, att(0.02))
    assert -v.dyn.x[2] < 0.01 and ap.armed and not ap.landed and ap.crashes == 0
    assert ap.landed_state is LandedState.IN_AIR   # ArduCopter's land detector needs a demanded descent
    assert ap.land(v.t_us).accepted
    states = []
    step(v, 3.0, stop=lambda v: states.append(v.autopilot.landed_state) or not v.autopilot.armed)
    assert LandedState.LANDING in states and not ap.armed
    assert states.index(LandedState.LANDING) < len(states) - 1
    assert 1.0 <= len(states) * v.control_period_us * 1e-6 < 1.5  # the 1 s land detector, then disarm


def test_climb_rate_descent_is_detected():
    v = vehicle()
    ap = v.autopilot
    assert ap.set_mode(find_mode(AP, "GUIDED_NOGPS"), v.t_us).accepted and ap.arm(v.t_us).accepted
    step(v, 4.0, att(0.7))
    assert not ap.landed
    step(v, 10.0, att(0.2), stop=lambda v: v.autopilot.landed)
    assert ap.landed and ap.landed_state is LandedState.ON_GROUND


# ------------------------------------------------------------------------------------------------ modes, params
def test_acro_and_auto_are_accepted_while_disarmed():
    v = vehicle()
    ap = v.autopilot
    assert ap.set_mode(find_mode(AP, "AUTO"), v.t_us).accepted
    assert ap.arm(v.t_us).result is MavResult.FAILED       # AUTO does not allow arming
    assert ap.set_mode(find_mode(AP, "ACRO"), v.t_us).accepted
    h = Harness("sitl.autopilot=ardupilot")
    assert of(h.command(176, 1, 3)[1], ACK)[0].result == 0
    assert of(h.command(176, 1, 1)[1], ACK)[0].result == 0
    assert h.v.autopilot.mode.name == "ACRO"
    assert of(h.command(176, 1, 16)[1], ACK)[0].result == 0 and h.v.autopilot.mode.name == "POSHOLD"
    assert of(h.command(176, 1, 17)[1], ACK)[0].result == 0 and h.v.autopilot.mode.name == "BRAKE"


def test_parameters_have_arducopter_names_types_and_defaults():
    h = Harness("sitl.autopilot=ardupilot")
    want = {"ANGLE_MAX": (3000.0, 4), "LAND_SPEED": (50.0, 4), "DISARM_DELAY": (10.0, 2), "PILOT_TKOFF_ALT": (0.0, 9),
            "ATC_RATE_R_MAX": (0.0, 9), "ATC_RATE_Y_MAX": (0.0, 9), "MAV_SYSID": (1.0, 4), "GUID_OPTIONS": (0.0, 6),
            "MOT_HOVER_LEARN": (2.0, 2), "MOT_THST_EXPO": (0.65, 9), "ATC_ANGLE_BOOST": (1.0, 2)}
    for name, (value, ptype) in want.items():
        h.peer.mav.param_request_read_send(1, 1, name.encode(), -1)
        _, out = h.feed()
        pv = of(out, "PARAM_VALUE")
        assert pv, name
        assert (pv[0].param_value, pv[0].param_type) == pytest.approx((value, ptype)), name
    h.peer.mav.param_request_read_send(1, 1, b"SYSID_THISMAV", -1)
    assert of(h.feed()[1], "PARAM_VALUE") == []   # renamed MAV_SYSID in ArduCopter 4.7


def test_takeoff_without_an_altitude_is_refused():
    v = vehicle()
    ap = v.autopilot
    ap.set_mode(find_mode(AP, "GUIDED"), v.t_us)
    ap.arm(v.t_us)
    assert ap.takeoff(v.t_us, None).result is MavResult.FAILED
    assert ap.takeoff(v.t_us, 2.0).accepted


# ------------------------------------------------------------------------------------------------ link
def test_altitude_is_denied_with_its_text_and_never_streamed():
    """ArduCopter has no ap_message for ALTITUDE (141): a request is DENIED with its text, REQUEST_MESSAGE
    FAILED, and asking for every stream does not bring it (the imitation streamed it until 2026-12-24)."""
    assert 141 in apr.MISSING_MSG_IDS
    h = Harness("sitl.autopilot=ardupilot")
    _, out = h.command(511, 141, 20_000)
    assert of(out, ACK)[0].result == 2
    assert "No ap_message for mavlink id (141)" in [t.text for t in of(out, "STATUSTEXT")]
    assert of(h.command(512, 141)[1], ACK)[0].result == 4   # REQUEST_MESSAGE: FAILED
    h.peer.mav.request_data_stream_send(1, 1, 0, 10, 1)      # MAV_DATA_STREAM_ALL at 10 Hz
    h.feed()
    msgs = h.step(1.0)
    assert of(msgs, "LOCAL_POSITION_NED") and not of(msgs, "ALTITUDE")


#: the fused estimate of ArduCopter's EKF output (the default since 2026-12-24: docs/sitl.md)
FUSED = "sitl.ardupilot.ekf_time_constant_s=5"


def _positions(h, seconds: float):
    import numpy as np

    h.command(511, 32, 20_000)                               # LOCAL_POSITION_NED at 50 Hz, as ArduCopter sends it
    m = of(h.step(seconds), "LOCAL_POSITION_NED")
    return np.array([(p.x, p.y, p.z, p.vx, p.vy, p.vz) for p in m])


def test_local_position_is_the_autopilots_smooth_estimate_not_its_raw_sensors():
    """ArduCopter's LOCAL_POSITION_NED is its EKF's output: on the pad it held still to 0.03 mm, in flight it
    moved 0.1 mm per sample beyond what its velocity explains. The SITL sent the raw barometer (5 cm of noise)
    and position sensor (2 cm) instead; a companion trusting it as the autopilot's estimate saw lift-off on the
    pad (sitl.estimate, ``sitl.ardupilot.ekf_time_constant_s``: the default now)."""
    import numpy as np

    p = _positions(Harness("sitl.autopilot=ardupilot"), 3.0)
    assert len(p) == pytest.approx(150, abs=3)
    assert p[:, :3].std(axis=0).max() < 0.005                # before: 0.02 / 0.02 / 0.05 m
    d2 = p[2:, :3] - 2 * p[1:-1, :3] + p[:-2, :3]             # sample-to-sample noise
    assert d2.std(axis=0).max() / math.sqrt(6) < 0.0005
    dz = np.diff(p[:, 2]) - 0.02 * 0.5 * (p[1:, 5] + p[:-1, 5])
    assert np.abs(dz).max() < 0.001                         # position and velocity agree
    assert np.abs(p[:, 3:]).max() < 0.01                    # before: 5 cm/s of white noise


def test_the_estimate_follows_a_sensors_bias_slowly_and_the_raw_sensors_stay_raw():
    """The estimate's error is the sensors' error low-passed: a 0.5 m barometer bias shows after a few time
    constants (as an EKF comes to trust its barometer), its noise does not; SCALED_PRESSURE is still the
    barometer. tau 0 gives the raw sensors back (the default until 2026-12-24)."""
    h = Harness("sitl.autopilot=ardupilot", FUSED, "sensors.barometer.bias=[0.5]")
    h.command(511, 29, 20_000)
    early = _positions(h, 1.0)
    assert abs(early[:, 2].mean()) < 0.1                    # (it starts on the truth)
    late = _positions(h, 30.0)[-50:]
    assert late[:, 2].mean() == pytest.approx(-0.5, abs=0.05) and late[:, 2].std() < 0.01
    raw = _positions(Harness("sitl.autopilot=ardupilot", "sitl.ardupilot.ekf_time_constant_s=0"), 1.0)
    assert raw[:, 2].std() > 0.02                          # the barometer's 5 cm


def test_the_capability_bits_are_mavlinks_and_the_claimed_ones_arducopters():
    """Each named bit of sitl.ardupilot_rules has MAVLink's value (pymavlink's common dialect), the real set is
    what ArduCopter 4.7 announced (64495: Copter::init_capabilities plus the GCS library's MAVLINK2, FTP and
    compass calibration), and the SITL claims only bits of that set."""
    from pymavlink.dialects.v20 import common as mav

    for name in ("MISSION_FLOAT", "PARAM_FLOAT", "MISSION_INT", "COMMAND_INT", "FTP", "SET_ATTITUDE_TARGET",
                 "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "TERRAIN", "FLIGHT_TERMINATION",
                 "COMPASS_CALIBRATION", "MAVLINK2", "MISSION_FENCE", "MISSION_RALLY"):
        assert getattr(apr, f"_{name}") == getattr(mav, f"MAV_PROTOCOL_CAPABILITY_{name}"), name
    assert apr.REAL_CAPABILITIES == 64495
    assert apr.CAPABILITIES & ~apr.REAL_CAPABILITIES == 0


def test_only_heartbeat_before_any_request():
    h = Harness("sitl.autopilot=ardupilot")
    msgs = h.step(10.0)
    assert {m.get_type() for m in msgs} <= {"HEARTBEAT", "STATUSTEXT"}
    assert len(of(msgs, "HEARTBEAT")) == pytest.approx(10, abs=1)   # (and no TIMESYNC requests of its own)
    assert of(h.command(512, 300)[1], ACK)[0].result == 4   # a message it cannot send: FAILED, as ArduPilot


def test_stream_groups_and_message_intervals_start_what_is_asked():
    h = Harness("sitl.autopilot=ardupilot")
    h.peer.mav.request_data_stream_send(1, 1, 10, 10, 1)   # EXTRA1: ATTITUDE
    h.feed()
    assert len(of(h.step(1.0), "ATTITUDE")) == pytest.approx(10, abs=1)
    assert of(h.command(511, 83, 20_000)[1], ACK)[0].result == 0   # ATTITUDE_TARGET, no group
    assert len(of(h.step(1.0), "ATTITUDE_TARGET")) == pytest.approx(50, abs=1)


def test_set_mode_message_gets_no_ack():
    h = Harness("sitl.autopilot=ardupilot")
    h.peer.mav.set_mode_send(1, 1, 20)
    _, out = h.feed()
    assert of(out, ACK) == [] and h.v.autopilot.mode.name == "GUIDED_NOGPS"


def test_highres_imu_magnetometer_has_arducopter_scale_and_vtol_state_is_mc():
    h = Harness("sitl.autopilot=ardupilot")
    h.command(511, 105, 20_000)
    h.command(511, 245, 100_000)
    msgs = h.step(0.5)
    imu = of(msgs, "HIGHRES_IMU")[-1]
    field = math.sqrt(imu.xmag ** 2 + imu.ymag ** 2 + imu.zmag ** 2)
    gauss = math.sqrt(sum(b * b for b in h.v.sitl.telemetry.mag_field_ned_gauss))
    assert field == pytest.approx(gauss * 1e6, rel=0.05)   # ArduPilot's milligauss x 1000
    assert of(msgs, "EXTENDED_SYS_STATE")[-1].vtol_state == 3


def test_disarm_text_is_arducopters():
    v = vehicle()
    ap = v.autopilot
    ap.set_mode(find_mode(AP, "GUIDED"), v.t_us)
    ap.arm(v.t_us)
    step(v, 10.5)
    texts = [e.text for e in v.pop_events()]
    assert not ap.armed and "Disarming motors" in texts
    assert not any("preflight" in t for t in texts)
