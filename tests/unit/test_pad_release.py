"""The companion's release from the pad (ArduPilot, altitude from LOCAL_POSITION_NED): the mission's north/east
steps wait for lift-off (flightctl.guidance.mission.MissionReference.hold_horizontal / release_horizontal), and
lift-off is judged against how still the altitude reads on the pad (flightctl.session.options.liftoff_height_m)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightctl.config import load_config
from flightctl.guidance import segments
from flightctl.guidance.mission import _FF_STEP_S, MissionReference
from flightctl.session.options import LIFTOFF_MEASURED_M, RunningStats, liftoff_height_m

CFG = load_config()
PAPER = CFG.mission.profiles["paper"]
TIMES = [k * 0.005 for k in range(-4, int(PAPER.duration_s * 200) + 40)]


def _ref(m, t):
    r = m.reference(t)
    return (r.pos_ned_m, r.vel_ned_m_s, r.acc_ned_m_s2, r.tilt_ff_rad, r.tilt_rate_ff_rad_s, r.tilt_accel_ff_rad_s2)


def test_without_a_hold_the_reference_is_unchanged_bit_for_bit():
    """A mission that never holds (PX4, or ALTITUDE available) flies the same reference as before the hold
    existed: the delayed north/east is the plain transition when the delay is 0 (golden replays rely on it)."""
    a, b = MissionReference(PAPER, CFG.vehicle), MissionReference(PAPER, CFG.vehicle)
    b.hold_horizontal()
    b._table[0, segments.HOLD] = 0.0          # released at the segment's start
    for t in TIMES:
        assert _ref(a, t) == _ref(b, t), t


def test_held_north_east_wait_at_the_start_while_the_climb_runs():
    plain, held = MissionReference(PAPER, CFG.vehicle), MissionReference(PAPER, CFG.vehicle)
    held.hold_horizontal()
    assert held.horizontal_held
    for t in TIMES[:400]:                      # 2 s on the pad: the vehicle never lifts off here
        p, h = plain.reference(t), held.reference(t)
        assert h.pos_ned_m[:2] == tuple(PAPER.start_ned_m[:2]) and h.vel_ned_m_s[:2] == (0.0, 0.0)
        assert h.acc_ned_m_s2[:2] == (0.0, 0.0)
        assert h.pos_ned_m[2] == p.pos_ned_m[2] and h.vel_ned_m_s[2] == p.vel_ned_m_s[2]


@pytest.mark.parametrize("t_lift", [0.64, 0.9, 3.0])
def test_released_north_east_follow_the_same_transition_from_lift_off(t_lift):
    """After release at t_lift, north/east are the unheld reference's at t - t_lift (the climb unchanged), and
    the reference comes to rest at the same target; the attitude feed-forward is the tilt of that reference."""
    plain, held = MissionReference(PAPER, CFG.vehicle), MissionReference(PAPER, CFG.vehicle)
    held.hold_horizontal()
    held.reference(t_lift - 0.005)
    held.release_horizontal(t_lift)
    assert not held.horizontal_held
    held.release_horizontal(t_lift + 1.0)      # a second release changes nothing
    for t in TIMES:
        h, late, now = held.reference(t), plain.reference(t - t_lift), plain.reference(t)
        if t < PAPER.segments[0].end_s:
            assert h.pos_ned_m[:2] == pytest.approx(late.pos_ned_m[:2] if t >= t_lift else PAPER.start_ned_m[:2],
                                                    abs=1e-12)
            assert h.vel_ned_m_s[:2] == pytest.approx(late.vel_ned_m_s[:2] if t >= t_lift else (0.0, 0.0),
                                                      abs=1e-12)
        assert h.pos_ned_m[2] == now.pos_ned_m[2]
        g = CFG.vehicle.gravity_m_s2
        drag = [d / CFG.vehicle.mass_kg for d in CFG.vehicle.linear_drag_n_s_per_m]
        want = segments.tilt_of(h.vel_ned_m_s, h.acc_ned_m_s2, drag, g, h.yaw_rad)
        assert h.tilt_ff_rad == pytest.approx(want, abs=1e-12)
    end = held.reference(9.99)
    assert end.pos_ned_m == pytest.approx(tuple(PAPER.segments[0].target_ned_m), abs=1e-12)


def test_compiled_held_reference_equals_the_plain_functions():
    m = MissionReference(PAPER, CFG.vehicle)
    m.hold_horizontal()
    rest_c, rest_p = np.zeros_like(m._rest_tilt), np.zeros_like(m._rest_tilt)
    for k, t in enumerate(TIMES):
        if k == 150:
            m.release_horizontal(t)
        args = (m._table, t, _FF_STEP_S, m.drag_per_kg, m.g, m._heading)
        got = segments.compiled_reference_values(*args, rest_c)
        want = segments.reference_values(*args, rest_p)
        assert np.allclose(np.hstack([np.ravel(x) for x in got]).astype(float),
                           np.hstack([np.ravel(x) for x in want]).astype(float), rtol=0, atol=0), t


def test_running_stats():
    s = RunningStats()
    assert s.std == 0.0 and s.mean == 0.0
    xs = [0.03, -0.05, 0.01, 0.07, -0.02]
    for x in xs:
        s.add(x)
    assert s.n == 5 and s.mean == pytest.approx(np.mean(xs)) and s.std == pytest.approx(np.std(xs))


def test_liftoff_height_is_8_cm_on_a_still_estimate_and_four_sigma_on_a_noisy_one():
    """ArduCopter's EKF altitude holds still to 0.03 mm on the pad: 8 cm means lift-off. A barometer-grade
    source (5 cm of noise, the bundled SITL's raw sensors) read 8 cm on noise in the first ticks."""
    assert liftoff_height_m(0.00003) == LIFTOFF_MEASURED_M == 0.08
    assert liftoff_height_m(0.05) == pytest.approx(0.20)
    assert math.isfinite(liftoff_height_m(0.0))
