"""The emulated autopilot's allocation gives roll and pitch priority over thrust (sitl.loops.roll_pitch_priority):
one test per case of the rule, and the tumble it fixed (a held body-rate setpoint, then the autopilot's own mode)."""

from __future__ import annotations

import math

import pytest

from sitl.loops import roll_pitch_priority
from sitl.mixer import Mixer
from tests.sitl.helpers import config
from tests.sitl.test_autopilot import airborne, px4_mode, run

VEH = config().vehicle
MIX = Mixer(VEH)
LO, HI, ARM = MIX.u1_min_n, MIX.u1_max_n, MIX.arm_m
HOVER = VEH.mass_kg * VEH.gravity_m_s2


def _rotors_unclipped(u1, u2, u3) -> bool:
    """Whether the mixer's inverse of (u1, u2, u3, 0) stays inside the rotor limits (nothing clipped)."""
    s = MIX.inverse((u1, u2, u3, 0.0))
    return all(MIX.w2_min * (1 - 1e-9) <= v <= MIX.w2_max * (1 + 1e-9) for v in s)


def test_a_command_that_fits_is_unchanged():
    assert roll_pitch_priority(HOVER, 0.3, -0.2, LO, HI, ARM) == (HOVER, 0.3, -0.2)
    assert roll_pitch_priority(HOVER, 0.0, 0.0, LO, HI, ARM) == (HOVER, 0.0, 0.0)


def test_thrust_out_of_range_is_clamped_to_it():
    assert roll_pitch_priority(10 * HI, 0.0, 0.0, LO, HI, ARM)[0] == HI
    assert roll_pitch_priority(0.0, 0.0, 0.0, LO, HI, ARM)[0] == LO


def test_near_full_thrust_the_thrust_gives_way_and_the_torques_are_kept():
    u2, u3 = 1.5, -1.0
    u1, r2, r3 = roll_pitch_priority(0.95 * HI, u2, u3, LO, HI, ARM)
    assert (r2, r3) == (u2, u3)
    assert u1 < 0.95 * HI and _rotors_unclipped(u1, r2, r3)
    assert u1 == pytest.approx(HI - 4 * 1.5 / (2 * ARM))          # lowered just enough


def test_at_low_thrust_the_thrust_is_never_raised_roll_and_pitch_shrink_together():
    u1_in = LO + 0.2 * (HI - LO)
    u1, r2, r3 = roll_pitch_priority(u1_in, 3.0, -2.0, LO, HI, ARM)
    assert u1 == u1_in                                            # a landing vehicle must be able to idle
    assert 0 < r2 < 3.0 and r3 / r2 == pytest.approx(-2.0 / 3.0)  # same direction of the torque
    assert _rotors_unclipped(u1, r2, r3)
    assert roll_pitch_priority(LO, 3.0, -2.0, LO, HI, ARM)[1:] == (0.0, -0.0)   # idle: no authority


def test_more_torque_than_the_whole_range_uses_the_whole_range_in_the_same_direction():
    top = 0.9 * HI
    u1, r2, r3 = roll_pitch_priority(top, -40.0, 20.0, LO, HI, ARM)
    assert r3 / r2 == pytest.approx(-0.5)
    assert u1 == pytest.approx(0.5 * (LO + HI))                  # lowered to the middle: the most room either way
    s = MIX.inverse((u1, r2, r3, 0.0))
    assert min(s) == pytest.approx(MIX.w2_min) and max(s) == pytest.approx(MIX.w2_max)
    u1, r2, r3 = roll_pitch_priority(HOVER, -40.0, 20.0, LO, HI, ARM)   # below the middle: kept, less room
    assert u1 == HOVER and r3 / r2 == pytest.approx(-0.5)
    assert min(MIX.inverse((u1, r2, r3, 0.0))) == pytest.approx(MIX.w2_min)


def test_non_finite_input_is_left_to_the_mixer():
    u1, r2, r3 = roll_pitch_priority(HOVER, math.nan, 0.0, LO, HI, ARM)
    assert math.isnan(r2) and u1 == HOVER


def _tumble_then(mode: str, alt_m: float = 20.0, rate_model: str = "first_order"):
    """Held body rates of (-0.78, -0.67, 0.11) rad/s for 1 s (a companion's last setpoint before its link
    died: 49 deg of roll and 31 of pitch), then the autopilot's own ``mode``; (crashes, peak tilt [deg],
    altitude lost [m], tilt after 3 s [deg], descent rate after 3 s [m/s]). On the first-order rate loop: the
    test is about the allocation; with PX4's own, slower and delayed rate response the vehicle turns on for
    about 0.1 s after the mode change and AUTO.LAND peaks at 63.0 deg (RTL and Hold stay under 60)."""
    v = airborne(f"sitl.px4.rate_model={rate_model}", alt_m=alt_m)
    ap = v.autopilot
    run(v, 1.0, lambda v: v.autopilot.attitude_target(v.t_us, 128, (1.0, 0.0, 0.0, 0.0), (-0.78, -0.67, 0.11), 0.5))
    z0 = v.dyn.x[2]
    assert ap.set_mode(px4_mode(mode), v.t_us).accepted
    peak, lowest = 0.0, z0
    for _ in range(int(3.0e6 / v.control_period_us)):
        v.step_period()
        x = v.dyn.x
        peak = max(peak, math.degrees(math.acos(max(-1.0, min(1.0, math.cos(x[6]) * math.cos(x[7]))))))
        lowest = max(lowest, x[2])
        if ap.crashes:
            break
    x = v.dyn.x
    return ap.crashes, peak, lowest - z0, math.degrees(math.acos(math.cos(x[6]) * math.cos(x[7]))), x[5]


@pytest.mark.parametrize("mode", ["AUTO.LAND", "AUTO.RTL", "AUTO.LOITER"])
def test_the_autopilot_recovers_a_tumbling_vehicle_in_its_own_modes(mode):
    """Before: clipping each rotor on its own turned the torque away from the error; 20 m up the vehicle tumbled
    past 85 deg and crashed in Land, and fell 18-19 m in RTL and Hold."""
    crashes, peak, lost_m, tilt_end, vd_end = _tumble_then(mode)
    assert crashes == 0
    assert peak < 70.0                 # the tumble took it to 58 deg: no further tumble (before: 85 deg, a crash)
    if mode == "AUTO.LAND":
        assert 0.0 < vd_end < 1.5      # descending at a landing speed, not falling
    else:
        assert lost_m < 3.0            # caught within a few metres
    assert tilt_end < 35.0             # levelled (Land and RTL then tilt to fly back to their point)


@pytest.mark.parametrize("mode", ["AUTO.LAND", "AUTO.RTL", "AUTO.LOITER"])
def test_the_autopilots_own_modes_recover_as_well_on_px4s_slower_rate_loop(mode):
    """With PX4's own closed-loop rate response (sitl.px4_rate: dead time and a second-order lag, about twice as
    slow as the 0.05 s first-order loop) the imitation's Land, Return and Hold catch the same tumble within a few
    degrees of the first-order loop: their attitude and position loops need no retuning for it. (A companion
    killed mid-flight on the default vehicle crashes instead because its last body-rate setpoint, up to 1.7 rad/s
    while its controller chatters on the slower loop, is held for COM_OF_LOSS_T = 1 s in OFFBOARD and tips the
    vehicle past 90 deg before the failsafe: docs/sitl.md, inner loops.)"""
    crashes, peak, lost_m, tilt_end, vd_end = _tumble_then(mode, rate_model="px4")
    _, peak_fo, lost_fo, _, _ = _tumble_then(mode)
    assert crashes == 0
    assert peak < 70.0 and peak < peak_fo + 8.0
    if mode == "AUTO.LAND":
        assert 0.0 < vd_end < 1.5
    else:
        assert lost_m < 3.0 and lost_m < lost_fo + 1.0
    assert tilt_end < 35.0
