"""The flight session's collaborators, each driven alone (no session, no link): the records, the touchdown, the
lift-off, ArduPilot's attitude target, the setpoint mapping, the sample queue, the autopilot's state, the safety
commands, the stream requests, the estimate's check."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from flightctl.config import load_config
from flightctl.control import mapping
from flightctl.mavlink import events as ev
from flightctl.session.landing import HANDOVER, IDLE, Touchdown, hands_over_landing
from flightctl.session.options import (LIFTOFF_BACKSTOP_M, TOUCHDOWN_GAP_M, TOUCHDOWN_STALL_S, CompanionError,
                                       CompanionOptions)
from flightctl.session.output import ArduPilotTarget, Liftoff, SetpointMapper
from flightctl.session.records import FlightRecord
from flightctl.safety.limits import MissionLimits
from flightctl.types import ControlOutput

CFG = load_config()


def _tick(t_s=0.0, est_down=-1.0, ref_down=-1.0, vd=0.0, idle=False, landing=False):
    est = SimpleNamespace(pos_ned_m=(0.0, 0.0, est_down), vel_ned_m_s=(0.0, 0.0, vd), euler_rad=(0.1, -0.05, 1.5),
                          euler_rates_rad_s=(0.4, -0.3, 0.2))
    ref = SimpleNamespace(pos_ned_m=(0.0, 0.0, ref_down), landing=landing, yaw_rate_rad_s=0.0)
    out = ControlOutput(1.0 if idle else 14.0, 0.01, 0.0, 0.0, (0.05, 0.0, 1.5), (0.0, 0.0, 0.0), idle)
    return SimpleNamespace(t_s=t_s, est=est, ref=ref, out=out)


# ------------------------------------------------------------------------------------------ FlightRecord
def test_the_record_says_a_mission_that_never_climbed_was_not_flown():
    rec = FlightRecord()
    for k in range(20):
        rec.add(_tick(k * 0.01, est_down=-0.1, ref_down=-1.0))
    assert rec.climb_m((0.0, 0.0, 0.0)) == pytest.approx((0.1, 1.0))
    with pytest.raises(CompanionError, match="climbed 0.10 m of the profile's 1.00 m"):
        rec.check_flown((0.0, 0.0, 0.0), 0.0, MissionLimits())
    rec = FlightRecord()
    for k in range(20):
        rec.add(_tick(k * 0.01))
    rec.check_flown((0.0, 0.0, 0.0), 0.0, MissionLimits())          # climbed as asked: flown


def test_the_record_times_the_loop_against_its_period():
    rec = FlightRecord()
    assert rec.timing(0.01) == (None, None)
    rec.tick_times.extend([0.0, 0.01, 0.02, 0.035])
    rate_hz, jitter = rec.timing(0.01)
    assert rate_hz == pytest.approx(3 / 0.035)
    assert jitter["max"] == pytest.approx(5.0) and jitter["p50"] == pytest.approx(0.0, abs=1e-9)


# ------------------------------------------------------------------------------------------ Touchdown
def test_touchdown_waits_for_the_stall_and_says_idle_or_handover():
    td = Touchdown()
    pad = _tick(est_down=-0.1, ref_down=-0.1 + TOUCHDOWN_GAP_M + 0.1, vd=0.01, landing=True)
    t_end = int(TOUCHDOWN_STALL_S * 1e6)
    assert td.step(pad.est, pad.ref, 0, True, False) is None
    assert td.step(pad.est, pad.ref, t_end - 5000, True, False) is None
    assert td.step(pad.est, pad.ref, t_end, True, False) == IDLE and not td.handover
    assert td.step(pad.est, pad.ref, t_end + 5000, True, True) == HANDOVER and td.handover


def test_touchdown_restarts_its_stall_on_stale_telemetry_or_a_descent():
    td = Touchdown()
    pad = _tick(est_down=-0.1, ref_down=0.3, vd=0.01, landing=True)
    descending = _tick(est_down=-0.1, ref_down=0.3, vd=0.3, landing=True)
    td.step(pad.est, pad.ref, 0, True, False)
    assert td.step(pad.est, pad.ref, 2_000_000, False, False) is None      # stale: not judged, and reset
    assert td.stall_since_us is None
    td.step(pad.est, pad.ref, 2_000_000, True, False)
    assert td.step(descending.est, descending.ref, 4_000_000, True, False) is None and td.stall_since_us is None


def test_who_takes_the_last_centimetres():
    assert hands_over_landing(True, "ArduPilot", True)
    assert hands_over_landing(False, "PX4", False)
    assert not hands_over_landing(False, "PX4", True)           # the bundled SITL in lockstep: ours
    td = Touchdown()
    ctrl = SimpleNamespace(ground_down_m=0.0)
    assert not td.below_handover(_tick(est_down=-0.5, landing=True), ctrl)
    assert td.below_handover(_tick(est_down=-0.01, landing=True), ctrl) and td.handover


# ------------------------------------------------------------------------------------------ Liftoff
class _Est:
    def __init__(self):
        self.declared = 0

    def declare_airborne(self):
        self.declared += 1
        return self.declared == 1


def test_liftoff_on_the_fused_altitude_releases_the_held_steps_once():
    lines = []
    lo = Liftoff(lines.append)
    for h in (0.0, 0.001, -0.001, 0.0):
        lo.on_pad(h)
    mission = SimpleNamespace(horizontal_held=True, released=None)
    mission.release_horizontal = lambda t_s: setattr(mission, "released", t_s)
    est = _Est()
    lo.check(est, mission, 0.02, True, lambda: 1.5, "LOCAL_POSITION_NED")
    assert not lo.said and est.declared == 0                 # 2 cm: within the pad's reading
    lo.check(est, mission, 0.2, True, lambda: 1.5, "LOCAL_POSITION_NED")
    assert lo.said and est.declared == 1 and mission.released == 1.5
    assert lines[0] == "lift-off at mission time 1.50 s"


def test_liftoff_backstop_on_a_barometer_grade_source():
    lo = Liftoff(lambda _: None)
    est = _Est()
    lo.check(est, None, LIFTOFF_BACKSTOP_M - 0.01, False, None, "ALTITUDE")
    assert not lo.said
    lo.check(est, None, LIFTOFF_BACKSTOP_M + 0.01, False, None, "ALTITUDE")
    assert lo.said and est.declared == 1


# ------------------------------------------------------------------------------------------ ArduPilotTarget
def test_the_attitude_target_follows_the_newest_report():
    tgt = ArduPilotTarget(lambda _: None)
    level = ev.AttitudeTarget(1_000_000, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)
    old = ev.AttitudeTarget(900_000, (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)
    tgt.on_report(level)
    tgt.on_report(old)                      # older: ignored
    assert tgt.reported is level
    assert tgt.at(1_000_000, 0) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    tgt.on_sent(1_000_000, (0.5, 0.0, 0.0))
    q = tgt.at(1_200_000, 0)
    assert q[1] > 0.0                       # rolled right by the rate sent since


def test_the_attitude_target_without_reports_integrates_from_the_estimate_and_says_so_once():
    lines = []
    tgt = ArduPilotTarget(lines.append)
    q0 = tgt.at(0, 0, (0.2, 0.0, 0.0))
    assert q0 == pytest.approx(mapping.attitude_quaternion(0.2, 0.0, 0.0))
    tgt.at(10_000, 0, (0.0, 0.0, 0.0))
    assert len(lines) == 1 and "no ATTITUDE_TARGET" in lines[0]


# ------------------------------------------------------------------------------------------ SetpointMapper
def _thrust():
    v = CFG.vehicle
    return mapping.ThrustCalibration.from_model(v.mass_kg, v.gravity_m_s2, v.u1_max_n)


@pytest.mark.parametrize("output, kind", [("rates", "rates"), ("attitude", "attitude"), ("actuator", "actuator")])
def test_the_mapper_gives_one_setpoint_kind_per_output(output, kind):
    m = SetpointMapper(CFG, CompanionOptions(output=output), 0.01)
    sp, u = m.setpoint(_tick(), 1_000_000, _thrust(), False)
    assert sp.kind == kind and u == (14.0, 0.01, 0.0, 0.0)


def test_the_mapper_holds_zero_rates_at_idle_and_levels_on_the_pad():
    m = SetpointMapper(CFG, CompanionOptions(output="rates"), 0.01)
    sp, _ = m.setpoint(_tick(idle=True), 1_000_000, _thrust(), False)
    assert sp.body_rates_frd_rad_s == (0.0, 0.0, 0.0)
    att = SetpointMapper(CFG, CompanionOptions(output="attitude"), 0.01)
    tilted, _ = att.setpoint(_tick(), 1_000_000, _thrust(), False)
    level, _ = att.setpoint(_tick(), 1_000_000, _thrust(), True)
    assert level.q_wxyz == pytest.approx(mapping.attitude_quaternion(0.0, 0.0, 1.5))
    assert tilted.q_wxyz != level.q_wxyz


def test_the_mapper_limits_a_live_px4s_rates_to_what_it_may_hold():
    m = SetpointMapper(CFG, CompanionOptions(output="rates"), 0.01)
    fast = _tick()
    fast.est.euler_rates_rad_s = (5.0, -5.0, 0.0)
    free, _ = m.setpoint(fast, 1_000_000, _thrust(), False)
    held, _ = m.setpoint(fast, 1_000_000, _thrust(), False, px4_live=True)
    assert max(map(abs, held.body_rates_frd_rad_s)) < max(map(abs, free.body_rates_frd_rad_s))


# ------------------------------------------------------------------------------------------ SampleQueue
def test_the_queue_releases_every_sample_at_once_in_lockstep_and_by_the_horizon_on_a_live_link():
    from flightctl.session.samples import SampleQueue
    from flightctl.types import BaroSample

    q = SampleQueue(reorder_us=20_000)
    for t in (1_000, 30_000, 10_000, 40_000):                       # one out of order
        q.take(BaroSample(t, 0.0), "BaroSample", t + 7)
    assert q.ap_clock == (40_000, 40_007) and q.last_t_us["BaroSample"] == (40_000, 40_007) and not q.in_order
    assert [e.t_us for e in q.release(False)] == [1_000, 10_000]     # older than 40 ms - 20 ms
    assert [e.t_us for e in q.pending] == [30_000, 40_000] and q.in_order
    assert [e.t_us for e in q.release(True)] == [30_000, 40_000] and q.pending == []


def test_the_queue_drops_a_links_backlog_and_ages_the_newest_samples():
    from flightctl.session.options import STALE_BACKLOG_US
    from flightctl.session.samples import SampleQueue
    from flightctl.types import AttitudeSample, BaroSample

    q = SampleQueue()
    q.take(BaroSample(0, 0.0), "BaroSample", 100)
    q.take(AttitudeSample(STALE_BACKLOG_US + 5, (0.0, 0.0, 0.0)), "AttitudeSample", 200)
    assert q.drop_backlog() and [type(e).__name__ for e in q.pending] == ["AttitudeSample"]
    assert not q.drop_backlog()
    # lockstep: against the autopilot's clock; live: since arrival
    assert q.ages_s("AttitudeSample", "BaroSample", STALE_BACKLOG_US + 1_000_005, 0, True) == pytest.approx(
        (1.0, (STALE_BACKLOG_US + 1_000_005) * 1e-6))
    assert q.ages_s("AttitudeSample", "ImuSample", 0, 500_200, False) == pytest.approx((0.5, None))
    assert q.ages_s("AttitudeSample", "BaroSample", None, 0, True) == (None, None)


# ------------------------------------------------------------------------------------------ AutopilotState
def _hb(sysid=1, compid=1, mav_type=2, autopilot="PX4", armed=False):
    return ev.Heartbeat(sysid, compid, autopilot, 12 if autopilot == "PX4" else 3, mav_type, 129 if armed else 1,
                        6 << 16, 4, armed, "OFFBOARD")


def test_the_first_rotorcraft_autopilot_is_followed_and_another_refused():
    from flightctl.session.options import TargetError
    from flightctl.mavlink.codec import Codec
    from flightctl.session.autopilot import AutopilotState

    codec = Codec(source_system=191, auto_target=False)
    ap = AutopilotState(codec)
    assert not ap.follows(_hb(compid=190, mav_type=6, autopilot="none"))      # a ground station
    assert ap.follows(_hb(sysid=3)) and (codec.target_system, codec.target_component) == (3, 1)
    ap.heard(_hb(sysid=3), 1000)
    assert not ap.follows(_hb(sysid=4))                                       # another one: not followed
    codec.heard.update({(3, 1): (12, 2), (4, 1): (12, 2)})
    with pytest.raises(TargetError, match="systems 3, 4"):
        ap.check_one()
    named = AutopilotState(codec, target_system=4)
    assert not named.is_target(_hb(sysid=3)) and named.is_target(_hb(sysid=4)) and named.heard_autopilots() == []


def test_acks_to_another_system_are_not_ours_and_refusals_name_the_last_report():
    from flightctl.mavlink.codec import Codec
    from flightctl.session.autopilot import AutopilotState

    ap = AutopilotState(Codec(source_system=191, auto_target=False))
    assert not ap.on_ack(ev.CommandAck(1, 1, 400, 0, "ACCEPTED", 0, 0, 255, 190))     # a GCS's command
    assert ap.on_ack(ev.CommandAck(1, 1, 400, 0, "ACCEPTED", 0, 0, 245, 191)) and 400 in ap.acks
    assert ap.last_status() == "no STATUSTEXT"
    ap.statustext.append("Preflight Fail: baro")
    assert ap.last_status() == "Preflight Fail: baro"


# ------------------------------------------------------------------------------------------ SafetyCommands
def test_the_land_command_is_resent_until_the_heartbeat_shows_it():
    from flightctl.mavlink.codec import Codec
    from flightctl.session.options import _SAFETY_RETRY_US
    from flightctl.session.safety import SafetyCommands

    sent, lines = [], []
    cmds = SafetyCommands(Codec(source_system=191, target_system=1, target_component=1, auto_target=False),
                          sent.append, lines.append, 5.0)
    hb = SimpleNamespace(autopilot="PX4", armed=True, in_land_mode=False)
    cmds.land(0, hb)
    assert len(sent) == 1 and cmds.disarm_requested and cmds.land_cmd.pending
    cmds.poll(_SAFETY_RETRY_US - 1, hb)
    assert len(sent) == 1                                 # not due yet
    cmds.poll(_SAFETY_RETRY_US, hb)
    assert len(sent) == 2                                 # due, not confirmed: again
    cmds.poll(2 * _SAFETY_RETRY_US, SimpleNamespace(autopilot="PX4", armed=True, in_land_mode=True))
    assert len(sent) == 2 and not cmds.land_cmd.pending   # confirmed by the mode


# ------------------------------------------------------------------------------------------ StreamRequests
def test_the_stream_acks_are_matched_by_order_and_a_refused_altitude_source_is_replaced():
    from flightctl.mavlink.codec import Codec
    from flightctl.session.telemetry import StreamRequests

    sent, lines = [], []
    codec = Codec(source_system=191, target_system=1, target_component=1, auto_target=False)
    st = StreamRequests(codec, "kf", sent.append, lines.append)
    assert len(st.request({105: 5000, 141: 20000, 32: 20000})) == 3 and not st.settled
    st.sent_at(1000)
    st.on_ack(0)
    st.on_ack(2)                       # ALTITUDE denied
    st.take_acks(2000)
    assert st.results == {} and not st.settled           # one ack still due
    st.on_ack(0)
    st.take_acks(3000)
    assert st.settled and st.results == {105: 0, 141: 2, 32: 0}
    assert st.altitude_source == codec.baro_from == "LOCAL_POSITION_NED" and st.precise_altitude
    assert lines == ["altitude: ALTITUDE request DENIED: using LOCAL_POSITION_NED (32) -z"]


# ------------------------------------------------------------------------------------------ EstimateCheck
def test_the_estimate_check_judges_the_box_only_in_the_air_and_not_for_a_setpoint_source():
    from flightctl.safety.failsafe import FailsafeConfig
    from flightctl.session.safety import EstimateCheck
    from flightctl.types import Estimate

    chk = EstimateCheck(FailsafeConfig(), MissionLimits())
    core = SimpleNamespace(mission=SimpleNamespace(waypoints_ned_m=((0.0, 0.0, 0.0), (1.0, 1.0, -1.0))))

    def tick(pos, ref_down, est_t_us=1_000_000):
        est = Estimate(est_t_us, pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        return SimpleNamespace(est=est, ref=SimpleNamespace(pos_ned_m=(0.0, 0.0, ref_down)))
    fault, age_s, out = chk.judge(tick((2.0, 0.5, -1.0), -1.0), 1_500_000, (0.0, 0.0, 0.0), core)
    assert fault is None and age_s == pytest.approx(0.5) and out.startswith("left the mission's box by 1.00 m")
    assert chk.judge(tick((2.0, 0.5, -1.0), 0.0), 1_000_000, (0.0, 0.0, 0.0), core)[2] is None   # on the pad
    assert chk.judge(tick((2.0, 0.5, -1.0), -1.0), 1_000_000, (0.0, 0.0, 0.0), None)[2] is None  # no core
