"""What a flight session feeds the failsafe's estimate-clock and mission-box rows, and its lift-off backstop
(flightctl.session.safety, flightctl.session.output): each on a session with a stand-in core, no link."""

from __future__ import annotations

from types import SimpleNamespace

from flightctl.config import load_config
from flightctl.mavlink import events as ev
from flightctl.safety.failsafe import LAND, NOMINAL
from flightctl.session.flight import FlightSession
from flightctl.session.options import LIFTOFF_BACKSTOP_M, CompanionOptions
from flightctl.types import Estimate

HB = ev.Heartbeat(1, 1, "PX4", 12, 2, 129, 6 << 16, 4, True, "OFFBOARD")
#: the default mission's corners: start on the pad, 1 m north, east and up
WAYPOINTS = ((0.0, 0.0, 0.0), (1.0, 1.0, -1.0), (1.0, 1.0, 0.0))
T_US = 20_000_000


class _Estimator:
    def __init__(self, landed=True):
        self.landed_now, self.declared = landed, 0

    def converged(self, in_flight=False):
        return True

    def declare_airborne(self):
        self.declared += 1
        was, self.landed_now = self.landed_now, False
        return was


def _core(waypoints=WAYPOINTS, landed=True):
    return SimpleNamespace(mission=SimpleNamespace(waypoints_ned_m=waypoints), estimator=_Estimator(landed))


def _tick(est_pos=(0.5, 0.5, -1.0), ref_pos=(0.5, 0.5, -1.0), est_t_us=T_US):
    est = Estimate(est_t_us, est_pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return SimpleNamespace(est=est, ref=SimpleNamespace(pos_ned_m=ref_pos))


def _flying(**opts) -> FlightSession:
    """A session in its mission: PX4 armed in OFFBOARD, fresh telemetry, a core, on the live clock."""
    lines = []
    s = FlightSession(load_config(), CompanionOptions(tick_source="wall", **opts), log=lines.append, now_us=T_US)
    s.lines = lines
    s.hb, s.autopilot.hb_rx_us = HB, T_US
    s.mission_started = True
    s.origin, s.pos_ned = (0.0, 0.0, 0.0), (0.5, 0.5, -1.0)
    s.last_t_us = {"AttitudeSample": (T_US, T_US), "BaroSample": (T_US, T_US), "PositionSample": (T_US, T_US)}
    s.core = _core()
    return s


def _step(s, tick):
    s.last_tick = (T_US, tick)
    return s._failsafe_step(T_US, T_US)


def test_an_estimate_dated_far_ahead_of_the_tick_lands():
    """A sample dated 1000 s ahead moves the filter there; the failsafe sees its time against the tick's."""
    assert _step(_flying(), _tick()).state == NOMINAL
    d = _step(_flying(), _tick(est_t_us=T_US + 1_000_030_000))
    assert (d.state, d.reason) == (LAND, "estimate clock: 1000.03 s ahead of the autopilot's > 1.00 s")
    assert _step(_flying(), _tick(est_t_us=T_US - 300_000)).state == NOMINAL    # behind by a slow link's delay


def test_leaving_the_mission_box_in_the_air_lands():
    d = _step(_flying(), _tick(est_pos=(1.6, 0.5, -1.0)))
    assert (d.state, d.reason) == (LAND, "left the mission's box by 0.60 m (north; limit 0.50 m)")
    # inside the box widened by the limit: flies on
    assert _step(_flying(), _tick(est_pos=(1.45, -0.45, -1.2))).state == NOMINAL


def test_the_box_is_not_judged_on_the_ground_nor_for_a_setpoint_source():
    # the reference on the pad (before lift-off, after touchdown): an estimate wandering there is no excursion
    assert _step(_flying(), _tick(est_pos=(3.0, 0.0, 0.0), ref_pos=(0.0, 0.0, -0.04))).state == NOMINAL
    src = SimpleNamespace(setpoint=None)
    assert _step(_flying(setpoints=src), _tick(est_pos=(3.0, 0.0, -1.0))).state == NOMINAL


def test_the_box_follows_a_new_core():
    s = _flying()
    assert _step(s, _tick(est_pos=(3.0, 0.5, -1.0))).state == LAND
    s = _flying()
    _step(s, _tick())
    s.core = _core(tuple((n + 2.5, e, d) for n, e, d in WAYPOINTS))   # the mission moved (re-anchored)
    assert _step(s, _tick(est_pos=(3.0, 0.5, -1.0), ref_pos=(3.0, 0.5, -1.0))).state == NOMINAL


def test_the_liftoff_backstop_tells_an_estimator_that_missed_the_liftoff():
    """PX4's ALTITUDE is the altitude source (barometer-grade): the autopilot's fused position above the pad by
    more than LIFTOFF_BACKSTOP_M while the estimator still holds the vehicle on the ground is a missed lift-off."""
    s = _flying()
    s.streams.precise_altitude = False
    s.pos_ned = (0.0, 0.0, -(LIFTOFF_BACKSTOP_M - 0.01))
    s._check_liftoff(s.core)
    assert s.core.estimator.declared == 0 and not s.liftoff.said
    s.pos_ned = (0.0, 0.0, -(LIFTOFF_BACKSTOP_M + 0.01))
    s._check_liftoff(s.core)
    assert s.core.estimator.declared == 1 and s.liftoff.said
    assert any("lift-off missed by the estimator" in ln for ln in s.lines)


def test_the_liftoff_backstop_is_silent_when_the_estimator_saw_the_liftoff_itself():
    s = _flying()
    s.streams.precise_altitude, s.core = False, _core(landed=False)
    s.pos_ned = (0.0, 0.0, -0.5)
    s._check_liftoff(s.core)
    assert s.liftoff.said and not any("lift-off" in ln for ln in s.lines)


def test_arducopter_armed_on_the_pad_asks_again_for_a_stream_whose_request_was_lost():
    """60 % loss each way, ArduPilot seeds 2-3: EXTENDED_SYS_STATE's request was lost; the telemetry's wait ended
    without it (it is not needed to arm), and the vehicle waited armed on the pad until the spool-up wait gave up
    ("did not leave ON_GROUND"). The spool-up wait now sends lost stream requests again."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    s = FlightSession(load_config(), CompanionOptions(tick_source="wall"), log=lambda _: None, now_us=T_US)
    s.hb = ev.Heartbeat(1, 1, "ArduPilot", 3, 2, 129, 20, 4, True, "GUIDED_NOGPS")
    s._ardupilot, s.streams.sent_us = True, T_US - 5_000_000
    for name in ("ATTITUDE", "HIGHRES_IMU", "LOCAL_POSITION_NED", "ALTITUDE", "SYS_STATUS"):
        s.codec.stats.rx_by_type[name] = 1
    assert not s.sequence._free_to_move()
    parser = mavlink.MAVLink(None)
    asked = [int(m.param1) for d in s.take_outbox() for m in parser.parse_buffer(d) or []
             if m.get_type() == "COMMAND_LONG" and m.command == 511]
    assert 245 in asked, asked          # EXTENDED_SYS_STATE
    assert 30 not in asked              # (ATTITUDE came: not asked again)
