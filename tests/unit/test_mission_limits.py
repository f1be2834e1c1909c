"""flightctl.safety.limits: one test per limit of its table, and the cases that must stay within them."""

import math

import numpy as np
import pytest

from flightctl.safety.crash import CrashDetector
from flightctl.safety.limits import MissionLimits, box_excursion, limits_breach


def _profile(n=200):
    """A 1 m north / east / up step along a smooth reference, then a hold at the target, NED [m]."""
    s = np.clip(np.linspace(-0.2, 2.0, n), 0, 1)[:, None]
    return s * np.array([1.0, 1.0, -1.0])


def test_a_vehicle_lagging_its_reference_inside_the_box_is_within_limits():
    ref = _profile()
    pos = np.roll(ref, 60, axis=0)          # 0.7 m behind the moving reference at worst, never outside the path
    pos[:60] = ref[0]
    assert np.linalg.norm(pos - ref, axis=1).max() > 0.5
    assert limits_breach(pos, ref, 18.0) is None


def test_overshoot_within_the_margin_is_within_limits():
    ref = _profile()
    pos = ref * 1.05                        # 5 % overshoot: 5 cm outside the box
    assert limits_breach(pos, ref, 19.0) is None


def test_excursion_row_swinging_metres_past_the_target_breaches():
    ref = _profile()
    pos = ref.copy()
    pos[150, 1] = 2.62                      # 1.62 m east of the box's east edge (1 m)
    msg = limits_breach(pos, ref, 18.0)
    assert msg == "left the mission's box by 1.62 m (east; limit 0.50 m)"


def test_excursion_below_the_start_counts_too():
    ref = _profile()
    pos = ref.copy()
    pos[60, 0] = -0.8                       # 0.8 m south of the start, in the air
    assert "north" in limits_breach(pos, ref, 10.0)


def test_tilt_row_beyond_the_limit_breaches():
    ref = _profile()
    assert limits_breach(ref, ref, 52.4) == "tilt 52 deg > 45 deg"
    assert limits_breach(ref, ref, 44.9) is None
    assert limits_breach(ref, ref, None) is None            # no attitude seen: no tilt verdict


def test_non_finite_rows_are_ignored_and_empty_records_are_no_verdict():
    ref = _profile()
    pos = ref.copy()
    pos[10] = np.nan
    assert limits_breach(pos, ref, 10.0) is None
    assert limits_breach(np.zeros((0, 3)), np.zeros((0, 3)), 10.0) is None


def test_limits_are_validated():
    with pytest.raises(ValueError, match="max_excursion_m"):
        MissionLimits(max_excursion_m=0.0)
    with pytest.raises(ValueError, match="max_tilt_deg"):
        MissionLimits(max_tilt_deg=math.nan)
    assert limits_breach(_profile() * 1.3, _profile(), 10.0, MissionLimits(max_excursion_m=0.2)) is not None


def test_the_crash_detector_keeps_the_peak_tilt_the_autopilot_reported():
    c = CrashDetector()
    assert c.peak_tilt_deg is None
    for roll_deg in (5.0, 31.0, 12.0):
        c.on_attitude(0, math.radians(roll_deg), 0.0)
    assert c.peak_tilt_deg == pytest.approx(31.0)
    assert not c.crashed


def test_ticks_on_the_ground_do_not_count():
    """Before lift-off and after touchdown the reference is on the ground: an estimate wandering there (the raw
    estimator's altitude after touchdown) is no excursion; the same wander in the air is."""
    ref = _profile()
    ref = np.vstack([ref, ref[::-1]])            # up and back down to the ground
    pos = ref.copy()
    pos[-5:, 2] = 0.8                            # 0.8 m "below ground" after touchdown
    assert limits_breach(pos, ref, 10.0) is None
    pos[200, 2] = ref[200, 2] + 0.0              # still fine
    pos[150, 2] = 0.8                            # the same error while the reference is in the air
    assert "down" in limits_breach(pos, ref, 10.0)


def test_hold_point_row_a_vehicle_that_never_went_to_its_target_breaches():
    ref = _profile()
    pos = ref.copy()
    pos[:, :2] = 0.0                        # took off and climbed, but never moved north or east
    msg = limits_breach(pos, ref, 5.0)
    assert msg == "never came within 0.25 m of the hold point (1.00, 1.00, -1.00) m: closest 1.41 m"
    pos[-1, :2] = 0.8                       # came within 0.28 m once, at the end of the hold: still short
    assert "closest 0.28 m" in limits_breach(pos, ref, 5.0)
    pos[-1, :2] = 0.85                      # 0.21 m: reached
    assert limits_breach(pos, ref, 5.0) is None


def test_a_moving_reference_has_no_hold_point():
    ref = np.clip(np.linspace(-0.2, 1.0, 200), 0, None)[:, None] * np.array([1.0, 0.0, -1.0])
    pos = ref * 0.7                         # lags, inside the box, never at any point the reference held
    assert limits_breach(pos, ref, 5.0) is None


# ------------------------------------------------------------------------------------ in flight: box_excursion
LO, HI = (0.0, 0.0, -1.0), (1.0, 1.0, 0.0)


@pytest.mark.parametrize("pos,want", [
    ((1.51, 0.5, -0.5), "left the mission's box by 0.51 m (north; limit 0.50 m)"),
    ((0.5, -0.62, -0.5), "left the mission's box by 0.62 m (east; limit 0.50 m)"),
    ((0.5, 0.5, -1.7), "left the mission's box by 0.70 m (down; limit 0.50 m)"),
    ((1.49, -0.49, -1.49), None),            # within the limit on every axis
    ((float("nan"), 0.5, -0.5), None),       # a non-finite estimate is the plausibility row's
])
def test_box_excursion_per_axis(pos, want):
    assert box_excursion(pos, LO, HI) == want


def test_box_excursion_takes_the_worst_axis_and_the_limit():
    assert box_excursion((1.6, 1.8, -0.5), LO, HI).endswith("0.80 m (east; limit 0.50 m)")
    assert box_excursion((1.3, 0.5, -0.5), LO, HI, MissionLimits(max_excursion_m=0.2)) is not None


def test_a_tick_out_of_the_box_fails_the_flight_at_its_end_too():
    """What the in-flight row lands on, the end check reports: so no flight that would end completed is stopped."""
    ref = np.array([[0.0, 0.0, -0.5], [0.5, 0.5, -1.0], [1.0, 1.0, -1.0]])
    pos = ref.copy()
    pos[1] = (0.5, 1.6, -1.0)
    assert box_excursion(pos[1], ref.min(axis=0), ref.max(axis=0)) is not None
    assert limits_breach(pos, ref, 10.0).startswith("left the mission's box by 0.60 m (east")
