"""The heading reference: psi_d turns from the vehicle's heading to the profile's along the smooth step, the
shorter way, within a share of the yaw authority, and carries its rate and acceleration (the yaw
feed-forward; in attitude output the yaw-rate feed-forward of SET_ATTITUDE_TARGET)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightctl.config import load_config
from flightctl.guidance import segments
from flightctl.guidance.mission import YAW_ACCEL_SHARE, MissionReference
from flightctl.guidance.trajectory import PEAK_ACCEL, PEAK_RATE, smooth_step
from flightctl.io.tlog import scan_tlog
from tests.unit.bits import bits

CFG = load_config()
PAPER = CFG.mission.profiles["paper"]          # heading 90 deg, first segment a 2.4 s smooth goto
TICKS = [k * 0.005 for k in range(-20, int(PAPER.duration_s * 200) + 200)]
AUTHORITY = CFG.vehicle.u4_max_nm / CFG.vehicle.inertia_kg_m2[2]      # yaw acceleration at full U4 [rad/s^2]


def test_the_smooth_steps_peaks_are_where_the_turn_time_assumes():
    u = np.linspace(0.0, 1.0, 200001)
    s = np.array([smooth_step(x, 1.0) for x in u[::50]])
    assert np.max(s[:, 1]) == pytest.approx(PEAK_RATE, rel=1e-6)
    assert np.max(np.abs(s[:, 2])) == pytest.approx(PEAK_ACCEL, rel=1e-4)


def test_without_a_start_heading_or_at_the_profiles_the_reference_is_unchanged_bit_for_bit():
    plain = MissionReference(PAPER, CFG.vehicle)
    same = MissionReference(PAPER, CFG.vehicle, math.radians(PAPER.heading_deg))
    for t in TICKS:
        a, b = plain.reference(t), same.reference(t)
        assert a.yaw_rad == plain.yaw_rad and a.yaw_rate_rad_s == 0.0 and a.yaw_accel_rad_s2 == 0.0
        assert bits(tuple(getattr(a, f) for f in a.__slots__)) == bits(tuple(getattr(b, f) for f in b.__slots__)), t


def test_a_turn_from_north_to_east_follows_the_smooth_step_within_the_yaw_authority():
    m = MissionReference(PAPER, CFG.vehicle, 0.0)
    refs = {t: m.reference(t) for t in TICKS}
    turn_s = m._heading[2]
    # slower than the position's 2.4 s transition: a tenth of the yaw authority at the most
    assert turn_s > PAPER.segments[0].smooth_s
    assert max(abs(r.yaw_accel_rad_s2) for r in refs.values()) <= YAW_ACCEL_SHARE * AUTHORITY * (1 + 1e-9)
    assert max(abs(r.yaw_accel_rad_s2) for r in refs.values()) >= 0.99 * YAW_ACCEL_SHARE * AUTHORITY
    assert refs[TICKS[0]].yaw_rad == 0.0                          # before the mission: the vehicle's heading
    yaws = [refs[t].yaw_rad for t in TICKS]
    assert all(b >= a for a, b in zip(yaws, yaws[1:]))             # monotonic, no overshoot
    done = [t for t in TICKS if t >= turn_s]
    assert all(refs[t].yaw_rad == pytest.approx(math.pi / 2, abs=1e-12) and refs[t].yaw_rate_rad_s == 0.0
               for t in done)
    # the peak rate of the 7th-order step: turn * 35/16 / T at mid-turn
    assert max(r.yaw_rate_rad_s for r in refs.values()) == pytest.approx(math.pi / 2 * PEAK_RATE / turn_s, rel=1e-3)
    # rate and acceleration are the derivatives of psi_d (central differences inside the turn)
    h = 1e-4
    for t in np.linspace(0.1, turn_s - 0.1, 23):
        lo, mid, hi = m.reference(t - h), m.reference(t), m.reference(t + h)
        assert mid.yaw_rate_rad_s == pytest.approx((hi.yaw_rad - lo.yaw_rad) / (2 * h), rel=1e-5, abs=1e-9)
        assert mid.yaw_accel_rad_s2 == pytest.approx((hi.yaw_rate_rad_s - lo.yaw_rate_rad_s) / (2 * h),
                                                     rel=1e-4, abs=1e-6)


def test_the_turn_takes_the_shorter_way_across_plus_minus_pi():
    from dataclasses import replace

    profile = replace(PAPER, heading_deg=-170.0)
    m = MissionReference(profile, CFG.vehicle, math.radians(170.0))
    yaws = [m.reference(t).yaw_rad for t in TICKS]
    assert all(-math.pi < y <= math.pi for y in yaws)
    # it turns 20 deg clockwise through 180 deg, never back through 0
    assert min(abs(y) for y in yaws) >= math.radians(170.0) - 1e-12
    assert all(m.reference(t).yaw_rate_rad_s >= 0.0 for t in TICKS)
    assert yaws[-1] == pytest.approx(math.radians(-170.0), abs=1e-12)


def test_the_tilt_feedforward_during_a_turn_is_resolved_at_the_heading_of_that_moment():
    m = MissionReference(PAPER, CFG.vehicle, 0.0)
    for t in (0.4, 1.2, 2.0):
        ref = m.reference(t)
        want = segments.tilt_at(m._table, t, m.drag_per_kg, m.g, m._heading)
        assert ref.tilt_ff_rad == pytest.approx(want, abs=1e-15)
        at_final = segments.tilt_of(ref.vel_ned_m_s, ref.acc_ned_m_s2, m.drag_per_kg, m.g, m.yaw_rad)
        assert ref.tilt_ff_rad != pytest.approx(at_final, abs=1e-6)    # not the profile's heading


def test_a_step_first_segment_still_turns_smoothly_and_a_longer_transition_sets_the_turn_time():
    from dataclasses import replace

    step = (replace(PAPER.segments[0], smooth_s=0.0),) + tuple(PAPER.segments[1:])
    m = MissionReference(replace(PAPER, segments=step), CFG.vehicle, 0.0)
    assert m.reference(0.0).yaw_rad == 0.0 and m.reference(1.0).yaw_rad < math.pi / 2
    assert m._heading[2] == MissionReference(PAPER, CFG.vehicle, 0.0)._heading[2]   # the authority sets it
    slow = (replace(PAPER.segments[0], smooth_s=8.0),) + tuple(PAPER.segments[1:])
    assert MissionReference(replace(PAPER, segments=slow), CFG.vehicle, 0.0)._heading[2] == 8.0


def test_attitude_output_sends_the_turns_rate_as_yaw_rate_feedforward(tmp_path):
    """The bundled SITL starts at heading 0 and the profile flies at 90 deg: during the turn the
    SET_ATTITUDE_TARGETs carry the heading rate (type_mask 3, body_yaw_rate > 0), after it zero. The
    turn starts from the heading the vehicle reports, so its time is the reference's for about 90 deg."""
    from pymavlink.dialects.v20 import common as mav

    from flightctl.cli import main

    rec = tmp_path / "flight"
    assert main(["--in-process", "--output", "attitude", "--profile", "short", "--record", str(rec)]) == 0
    link = mav.MAVLink(None)
    sent = []
    for r in scan_tlog((rec / "flight.tlog").read_bytes()).records:
        if r.msgid == 82 and r.sysid == 245:
            m = link.decode(bytearray(r.packet))
            if m.thrust > 0.0:                                    # the mission's setpoints (not the idle stream)
                sent.append(m)
    assert len(sent) > 500
    assert all(m.type_mask == 3 for m in sent)
    rates = [m.body_yaw_rate for m in sent]
    turn_s = MissionReference(CFG.mission.profiles["short"], CFG.vehicle, 0.0)._heading[2]
    turn_ticks = int(turn_s * CFG.sim.control_rate_hz)
    assert max(rates[:turn_ticks]) == pytest.approx(math.pi / 2 * PEAK_RATE / turn_s, rel=0.05)
    assert all(r >= 0.0 for r in rates[:turn_ticks])
    assert all(r == 0.0 for r in rates[turn_ticks + 20:])
