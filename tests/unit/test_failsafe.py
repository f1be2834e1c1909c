"""Unit tests of flightctl.safety.failsafe: every row of the transition table, latching, actions."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.safety import (EXIT, HANDBACK, LAND, NOMINAL, Failsafe, FailsafeConfig, FailsafeInputs,
                              FailsafeMemory, failsafe_step)

CFG = FailsafeConfig()

#: a healthy tick: armed, in offboard, fresh telemetry, inside the geofence
FLYING = FailsafeInputs(now_us=1_000_000, attitude_age_s=0.01, altitude_age_s=0.02, estimator_converged=True,
                        mode="OFFBOARD", in_offboard=True, armed=True, landed=False,
                        pos_from_home_ned_m=(1.0, 1.0, -1.0), stop_requests=0)
#: on the pad before arming, not yet in offboard
PAD = replace(FLYING, mode="POSCTL", in_offboard=False, armed=False, landed=True, pos_from_home_ned_m=(0, 0, 0))


def engaged() -> Failsafe:
    fs = Failsafe()
    d = fs.update(FLYING)
    assert d.state == NOMINAL and d.engaged and not d.changed
    return fs


def test_defaults():
    assert (CFG.stale_attitude_s, CFG.stale_altitude_s) == (0.5, 0.5)
    assert (CFG.geofence_max_alt_m, CFG.geofence_max_radius_m) == (10.0, 20.0)
    with pytest.raises(ValueError, match="stale_attitude_s"):
        FailsafeConfig(stale_attitude_s=0.0)


def test_nominal_stays_nominal_and_streams():
    fs = engaged()
    for k in range(5):
        d = fs.update(replace(FLYING, now_us=FLYING.now_us + k * 5000))
        assert d.state == NOMINAL and d.reason is None and d.stream_setpoints
        assert not (d.command_land or d.request_disarm or d.changed)


# ------------------------------------------------------------------------------------ NOMINAL rows
def test_row_second_stop_exits_now_and_still_commands_land():
    d = engaged().update(replace(FLYING, stop_requests=2))
    assert d.state == EXIT and d.changed and d.command_land and not d.stream_setpoints
    assert d.reason == "operator stop twice: exit now"


def test_row_first_stop_lands():
    d = engaged().update(replace(FLYING, stop_requests=1))
    assert (d.state, d.reason) == (LAND, "operator stop: landing")
    assert d.changed and d.command_land and not d.stream_setpoints


def test_row_mode_change_hands_back():
    d = engaged().update(replace(FLYING, mode="POSCTL", in_offboard=False))
    assert (d.state, d.reason) == (HANDBACK, "pilot took over: mode POSCTL")
    assert not d.stream_setpoints and not d.command_land


def test_not_in_offboard_before_engagement_is_not_a_handback():
    fs = Failsafe()
    for armed in (False, True):  # streaming before the mode switch, armed or not
        d = fs.update(replace(FLYING, mode="POSCTL", in_offboard=False, armed=armed))
        assert d.state == NOMINAL and not d.engaged
    # offboard but not armed yet: still not engaged
    d = fs.update(replace(FLYING, armed=False))
    assert d.state == NOMINAL and not d.engaged


def test_row_stale_attitude_lands():
    d = engaged().update(replace(FLYING, attitude_age_s=0.62))
    assert (d.state, d.reason) == (LAND, "telemetry stale: attitude 0.62 s old > 0.50 s")
    assert d.command_land
    d = Failsafe().update(replace(FLYING, attitude_age_s=None))
    assert (d.state, d.reason) == (LAND, "telemetry stale: no attitude received")


def test_row_stale_altitude_lands():
    d = engaged().update(replace(FLYING, altitude_age_s=0.71))
    assert (d.state, d.reason) == (LAND, "telemetry stale: altitude 0.71 s old > 0.50 s")
    d = engaged().update(replace(FLYING, altitude_age_s=float("nan")))
    assert d.state == LAND


def test_stale_limit_is_inclusive_and_configurable():
    assert engaged().update(replace(FLYING, attitude_age_s=0.5)).state == NOMINAL
    fs = Failsafe(FailsafeConfig(stale_attitude_s=0.2))
    fs.update(FLYING)
    assert fs.update(replace(FLYING, attitude_age_s=0.25)).state == LAND


def test_row_estimator_not_converged_lands_when_engaged():
    d = engaged().update(replace(FLYING, estimator_converged=False))
    assert (d.state, d.reason) == (LAND, "estimator not converged")


def test_row_geofence_altitude_lands():
    d = engaged().update(replace(FLYING, pos_from_home_ned_m=(0.0, 0.0, -10.4)))
    assert (d.state, d.reason) == (LAND, "geofence: altitude 10.4 m > 10.0 m")


def test_row_geofence_radius_lands():
    d = engaged().update(replace(FLYING, pos_from_home_ned_m=(12.0, 16.4, -2.0)))
    assert (d.state, d.reason) == (LAND, "geofence: 20.3 m from home > 20.0 m")
    assert engaged().update(replace(FLYING, pos_from_home_ned_m=None)).state == NOMINAL


def test_row_estimate_clock_ahead_lands():
    """A sample dated 1000 s ahead moved the filter there (hostile everything-px4): the estimate is not of now."""
    d = engaged().update(replace(FLYING, estimate_age_s=-1000.03))
    assert (d.state, d.reason) == (LAND, "estimate clock: 1000.03 s ahead of the autopilot's > 1.00 s")
    assert d.command_land and not d.stream_setpoints


def test_row_estimate_clock_behind_lands():
    d = engaged().update(replace(FLYING, estimate_age_s=1.2))
    assert (d.state, d.reason) == (LAND, "estimate clock: 1.20 s behind the autopilot's > 1.00 s")
    assert engaged().update(replace(FLYING, estimate_age_s=float("nan"))).state == LAND


def test_estimate_clock_within_its_limit_or_unknown_or_not_engaged_flies_on():
    # a 0.4 s clock-jump freeze dates samples 0.4 s ahead until TIMESYNC follows; 200 ms latency: 0.25 s behind
    for age in (-0.4, -1.0, 0.25, 1.0, None):
        assert engaged().update(replace(FLYING, estimate_age_s=age)).state == NOMINAL, age
    assert Failsafe().update(replace(FLYING, in_offboard=False, estimate_age_s=-1000.0)).state == NOMINAL
    fs = Failsafe(FailsafeConfig(stale_estimate_s=0.2))
    fs.update(FLYING)
    assert fs.update(replace(FLYING, estimate_age_s=0.25)).state == LAND
    with pytest.raises(ValueError, match="stale_estimate_s"):
        FailsafeConfig(stale_estimate_s=0.0)


def test_row_mission_box_lands():
    why = "left the mission's box by 0.51 m (north; limit 0.50 m)"
    d = engaged().update(replace(FLYING, excursion=why))
    assert (d.state, d.reason) == (LAND, why) and d.command_land and not d.stream_setpoints
    assert engaged().update(replace(FLYING, excursion=None)).state == NOMINAL
    # not engaged (before the mission, on the pad): no box yet
    assert Failsafe().update(replace(FLYING, in_offboard=False, excursion=why)).state == NOMINAL


def test_priority_geofence_before_the_mission_box_and_the_estimate_clock_before_not_converged():
    d = engaged().update(replace(FLYING, pos_from_home_ned_m=(12.0, 16.4, -2.0), excursion="left the box"))
    assert d.reason.startswith("geofence")
    d = engaged().update(replace(FLYING, estimator_converged=False, estimate_age_s=-1000.0))
    assert d.reason.startswith("estimate clock")


def test_priority_handback_wins_over_stale_and_stop_wins_over_all():
    d = engaged().update(replace(FLYING, mode="POSCTL", in_offboard=False, attitude_age_s=3.0))
    assert d.state == HANDBACK
    d = engaged().update(replace(FLYING, stop_requests=1, mode="POSCTL", in_offboard=False, attitude_age_s=3.0))
    assert d.state == LAND and d.reason == "operator stop: landing"


def test_disarmed_checks_block_arming_instead_of_landing():
    fs = Failsafe()
    d = fs.update(replace(PAD, estimator_converged=False))
    assert d.state == NOMINAL and not d.arm_allowed and d.arm_block_reason == "estimator not converged"
    d = fs.update(replace(PAD, attitude_age_s=2.0))
    assert d.state == NOMINAL and d.arm_block_reason == "telemetry stale: attitude 2.00 s old > 0.50 s"
    d = fs.update(replace(PAD, pos_from_home_ned_m=(50.0, 0.0, 0.0)))
    assert d.state == NOMINAL and d.arm_allowed and d.arm_block_reason is None


# --------------------------------------------------------------------------------------- LAND rows
def landing(reason_inputs=None) -> Failsafe:
    fs = engaged()
    d = fs.update(reason_inputs or replace(FLYING, attitude_age_s=0.9))
    assert d.state == LAND
    return fs


def test_row_land_is_latched_even_when_everything_recovers():
    fs = landing()
    for k in range(10):
        d = fs.update(replace(FLYING, now_us=FLYING.now_us + k, mode="AUTO.LAND", in_offboard=False,
                              in_land_mode=True))
        assert d.state == LAND and not d.changed and not d.stream_setpoints and not d.command_land
        assert d.reason == "telemetry stale: attitude 0.90 s old > 0.50 s"
    assert fs.memory.since_us == FLYING.now_us


def test_row_land_landed_and_disarmed_exits():
    fs = landing()
    ground = replace(FLYING, mode="AUTO.LAND", in_offboard=False, in_land_mode=True, landed=True)
    d = fs.update(ground)
    assert d.state == LAND and not d.request_disarm      # landed, but not yet for landed_confirm_s
    d = fs.update(replace(ground, now_us=FLYING.now_us + 1_000_000))
    assert d.state == LAND and d.request_disarm  # landed (unbroken for 1 s) but still armed: disarm
    d = fs.update(replace(FLYING, mode="AUTO.LAND", in_offboard=False, in_land_mode=True, landed=True, armed=False))
    assert d.state == EXIT and d.changed and not d.request_disarm
    assert d.reason == "landed and disarmed after: telemetry stale: attitude 0.90 s old > 0.50 s"


def test_row_land_disarmed_in_air_does_not_exit():
    fs = landing()
    d = fs.update(replace(FLYING, in_land_mode=True, in_offboard=False, armed=False, landed=False))
    assert d.state == LAND


def test_row_land_pilot_takeover_hands_back():
    fs = landing()
    fs.update(replace(FLYING, mode="AUTO.LAND", in_offboard=False, in_land_mode=True))
    d = fs.update(replace(FLYING, mode="POSCTL", in_offboard=False, in_land_mode=False))
    assert (d.state, d.reason) == (HANDBACK, "pilot took over during landing: mode POSCTL")


def test_row_land_before_land_mode_is_seen_no_handback():
    """Until the autopilot has switched to its land mode, still being in offboard is expected."""
    fs = landing()
    d = fs.update(replace(FLYING, mode="OFFBOARD", in_offboard=True))
    assert d.state == LAND
    d = fs.update(replace(FLYING, mode="POSCTL", in_offboard=False))  # land command not yet honoured
    assert d.state == LAND


def test_row_land_second_stop_exits():
    fs = landing(replace(FLYING, stop_requests=1))
    d = fs.update(replace(FLYING, stop_requests=2))
    assert d.state == EXIT and d.command_land and d.reason == "operator stop twice: exit now"


def test_first_stop_on_the_pad_exits_after_one_tick():
    fs = Failsafe()
    d = fs.update(replace(PAD, stop_requests=1))
    assert d.state == LAND and not d.command_land  # nothing to land
    assert fs.update(replace(PAD, stop_requests=1)).state == EXIT


# ------------------------------------------------------------------------------ terminal states
def test_row_handback_is_terminal_except_second_stop():
    fs = engaged()
    fs.update(replace(FLYING, mode="POSCTL", in_offboard=False))
    for inp in (FLYING, replace(FLYING, attitude_age_s=5.0), replace(FLYING, stop_requests=1)):
        d = fs.update(inp)
        assert d.state == HANDBACK and d.reason == "pilot took over: mode POSCTL" and not d.stream_setpoints
    assert fs.update(replace(FLYING, stop_requests=2)).state == EXIT


def test_row_exit_is_terminal():
    fs = engaged()
    fs.update(replace(FLYING, stop_requests=2))
    for inp in (FLYING, replace(FLYING, stop_requests=3), replace(PAD, stop_requests=0)):
        d = fs.update(inp)
        assert d.state == EXIT and not d.changed and not d.command_land


# ------------------------------------------------------------------------ pure function == class
inputs = st.builds(
    FailsafeInputs, now_us=st.integers(0, 10**9),
    attitude_age_s=st.one_of(st.none(), st.floats(0, 2)), altitude_age_s=st.one_of(st.none(), st.floats(0, 2)),
    estimator_converged=st.booleans(), mode=st.sampled_from(["OFFBOARD", "POSCTL", "AUTO.LAND"]),
    in_offboard=st.booleans(), armed=st.booleans(), landed=st.booleans(),
    pos_from_home_ned_m=st.one_of(st.none(), st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.floats(-15, 1))),
    stop_requests=st.integers(0, 3), in_land_mode=st.booleans())


@settings(max_examples=150, deadline=None)
@given(seq=st.lists(inputs, min_size=1, max_size=30))
def test_class_equals_pure_function_and_never_returns_to_nominal(seq):
    fs, mem = Failsafe(), FailsafeMemory()
    left_nominal = False
    for inp in seq:
        mem, d_pure = failsafe_step(mem, inp, CFG)
        d = fs.update(inp)
        assert d == d_pure and fs.memory == mem
        if left_nominal:
            assert d.state != NOMINAL
        left_nominal |= d.state != NOMINAL
        assert d.stream_setpoints == (d.state == NOMINAL)
        assert (d.reason is None) == (d.state == NOMINAL)
        if d.state == EXIT and not d.changed:
            assert not d.command_land


# ------------------------------------------------------------------------------------ issue 17 rows
def test_row_crash_lands_and_comes_before_a_handback():
    """A crash sign (flightctl.safety.crash) lands, with its cause as the reason, even when the crash also
    moved the autopilot out of offboard (a crashed vehicle is not a pilot's takeover)."""
    d = engaged().update(replace(FLYING, crash="crash: tilt 97 deg > 80 deg", mode="AUTO.LAND", in_offboard=False))
    assert (d.state, d.reason) == (LAND, "crash: tilt 97 deg > 80 deg")
    assert d.changed and d.command_land and not d.stream_setpoints


def test_row_crash_while_disarmed_lands_without_a_land_command_then_exits():
    fs = engaged()
    d = fs.update(replace(FLYING, crash="crash: autopilot: Crash detected", armed=False, landed=True))
    assert d.state == LAND and not d.command_land
    d = fs.update(replace(FLYING, now_us=FLYING.now_us + 5000, crash="crash: autopilot: Crash detected",
                          armed=False, landed=True))
    assert d.state == EXIT and d.reason == "landed and disarmed after: crash: autopilot: Crash detected"


def test_row_stale_heartbeat_lands():
    """Heartbeats lost while the telemetry streams on: blind to mode and armed state, so land."""
    d = engaged().update(replace(FLYING, heartbeat_age_s=5.2))
    assert (d.state, d.reason) == (LAND, "heartbeat stale: 5.20 s old > 5.00 s")
    assert d.command_land
    assert engaged().update(replace(FLYING, heartbeat_age_s=4.9)).state == NOMINAL
    assert engaged().update(replace(FLYING, heartbeat_age_s=float("nan"))).state == LAND
    # disarmed on the pad: no landing, but no heartbeat is no reason to arm either
    assert Failsafe().update(replace(PAD, heartbeat_age_s=5.0)).state == NOMINAL


def test_row_implausible_estimate_lands():
    d = engaged().update(replace(FLYING, estimate_fault="roll 1e+05 rad"))
    assert (d.state, d.reason) == (LAND, "estimate implausible: roll 1e+05 rad")
    assert d.command_land and not d.stream_setpoints


@pytest.mark.parametrize("euler,rates,pos,vel,expected", [
    ((0.1, -0.2, 3.0), (0.5, 0.5, 0.5), (1.0, 1.0, -1.0), (1.0, 0.0, 0.0), None),
    ((1e5, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "roll 1e+05 rad"),
    ((0.0, -3e8, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "pitch -3e+08 rad"),
    ((0.0, 1.6, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "pitch 1.6 rad"),
    ((0.0, 0.0, 7.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "yaw 7 rad"),
    ((0.0, 0.0, 0.0), (40.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "roll rate 40 rad/s > 35 rad/s"),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (30.0, 10.0, 0.0), "speed 31.6 m/s > 30 m/s"),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 2e3, 0.0), (0.0, 0.0, 0.0), "2e+03 m from home > 1000 m"),
    ((float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "roll nan rad"),
])
def test_estimate_fault_bounds(euler, rates, pos, vel, expected):
    from flightctl.safety.failsafe import estimate_fault

    assert estimate_fault(euler, rates, pos, vel, CFG) == expected


def test_row_slow_link_lands():
    """The link's measured one-way delay past the bound the control loop is flown with: land (the autopilot's
    land mode flies its loops on board, with no link in them)."""
    d = engaged().update(replace(FLYING, link_delay_s=0.107))
    assert (d.state, d.reason) == (LAND, "link too slow: one-way delay 0.107 s > 0.060 s")
    assert d.command_land and not d.stream_setpoints
    assert engaged().update(replace(FLYING, link_delay_s=0.060)).state == NOMINAL      # (inclusive)
    assert engaged().update(replace(FLYING, link_delay_s=None)).state == NOMINAL       # not known: no check
    assert engaged().update(replace(FLYING, link_delay_s=float("nan"))).state == LAND
    fs = Failsafe(FailsafeConfig(max_link_delay_s=0.2))
    assert fs.update(replace(FLYING, link_delay_s=0.107)).state == NOMINAL
    # the heartbeat's and the telemetry's staleness say more (the link is gone, not slow): they come first
    d = engaged().update(replace(FLYING, link_delay_s=0.2, attitude_age_s=0.7))
    assert d.reason.startswith("telemetry stale")
    # and it comes before the runaway estimate it causes
    d = engaged().update(replace(FLYING, link_delay_s=0.2, estimate_fault="pitch 1.6 rad"))
    assert d.reason.startswith("link too slow")


def test_slow_link_blocks_arming_and_never_lands_a_disarmed_vehicle():
    d = Failsafe().update(replace(PAD, link_delay_s=0.11))
    assert d.state == NOMINAL and not d.command_land
    assert not d.arm_allowed and d.arm_block_reason == "link too slow: one-way delay 0.110 s > 0.060 s"
    assert Failsafe().update(replace(PAD, link_delay_s=0.05)).arm_allowed
    with pytest.raises(ValueError, match="max_link_delay_s"):
        FailsafeConfig(max_link_delay_s=0.0)


@pytest.mark.parametrize("delay_s,expected", [
    (None, None), (0.0, None), (0.0599, None), (0.060, None),
    (0.0601, "link too slow: one-way delay 0.060 s > 0.060 s"),
    (0.2, "link too slow: one-way delay 0.200 s > 0.060 s"),
    (float("inf"), "link too slow: one-way delay inf s > 0.060 s"),
])
def test_link_delay_fault_bound(delay_s, expected):
    from flightctl.safety.failsafe import link_delay_fault

    assert link_delay_fault(delay_s, CFG) == expected


def test_land_asks_for_a_disarm_only_after_the_landed_report_held_since_land_was_entered():
    """A land detector still saying "on the ground" just after a take-off is not a landing: a hostile flight
    entered LAND 0.12 m up while PX4 still said so, and a disarm asked for at once dropped the vehicle."""
    fs = engaged()
    t0 = FLYING.now_us
    # on the ground report already there when LAND is entered: the count starts at LAND's entry
    d = fs.update(replace(FLYING, now_us=t0, attitude_age_s=0.9, landed=True))
    assert d.state == LAND and d.changed and not d.request_disarm
    assert fs.memory.landed_since_us == t0
    d = fs.update(replace(FLYING, now_us=t0 + 999_000, mode="AUTO.LAND", in_offboard=False, in_land_mode=True,
                          landed=True))
    assert not d.request_disarm                          # 0.999 s: not yet
    # the detector finds the vehicle in the air: the count starts again at the next landed report
    d = fs.update(replace(FLYING, now_us=t0 + 1_100_000, mode="AUTO.LAND", in_offboard=False, in_land_mode=True))
    assert not d.request_disarm and fs.memory.landed_since_us is None
    d = fs.update(replace(FLYING, now_us=t0 + 3_000_000, mode="AUTO.LAND", in_offboard=False, in_land_mode=True,
                          landed=True))
    assert not d.request_disarm and fs.memory.landed_since_us == t0 + 3_000_000
    d = fs.update(replace(FLYING, now_us=t0 + 4_000_000, mode="AUTO.LAND", in_offboard=False, in_land_mode=True,
                          landed=True))
    assert d.state == LAND and d.request_disarm          # unbroken for 1 s: disarm
    with pytest.raises(ValueError, match="landed_confirm_s"):
        FailsafeConfig(landed_confirm_s=0.0)
