"""The companion on PX4 sets COM_OF_LOSS_T (0.3 s) and reads it back before flying, refuses to fly with one line
when it never confirms, and limits its rate setpoints so that PX4 holding the last one for COM_OF_LOSS_T cannot
tip the vehicle (virtual clock, :mod:`tests.campaign.harness`). The kill -9 flights are in
test_flight_faults.py."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from tests.campaign.harness import fly


def _rate_setpoints(sent) -> list:
    mav = mavlink2.MAVLink(None)
    out = []
    for d in sent:
        for m in mav.parse_buffer(d) or []:
            if m.get_type() == "SET_ATTITUDE_TARGET" and m.type_mask & 7 == 0:
                out.append((m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate))
    return out


def test_com_of_loss_t_is_set_and_the_rate_setpoints_are_limited_on_the_px4_rate_model():
    """Each axis is at most 45 deg / COM_OF_LOSS_T = 2.62 rad/s (the setpoint limit is 3.84 rad/s), and the mission
    is still flown (on the measured PX4 rate model the mapping asked for up to 2.2 rad/s here, so this flight
    does not reach the limit: what fails here without the change is COM_OF_LOSS_T)."""
    r = fly(autopilot="px4", seed=1, profile="short", overrides=["sitl.px4.rate_model=px4"])
    assert r.summary.completed, r.summary.message
    assert abs(r.link.vehicle.params["of_loss_timeout_s"] - 0.3) < 1e-6
    rates = _rate_setpoints(r.link.sent)
    assert len(rates) > 500
    cap = math.radians(150.0) + 1e-5
    assert max(abs(w) for sp in rates for w in sp) <= cap


def _is_param_set_of(name: bytes):
    def drop(d: bytes) -> bool:
        return len(d) > 10 and d[0] == 0xFD and d[7] | d[8] << 8 | d[9] << 16 == 23 and name in d
    return drop


def test_px4_refuses_to_fly_when_com_of_loss_t_never_confirms():
    r = fly(autopilot="px4", seed=1, profile="short", uplink_drop=_is_param_set_of(b"COM_OF_LOSS_T"))
    s = r.summary
    assert not r.truth.armed_seen and not s.completed and r.exit_code == 1, s.message
    assert s.message.startswith("COM_OF_LOSS_T not confirmed at 0.3 s after 24 attempts"), s.message
    assert "\n" not in s.message
    assert abs(r.link.vehicle.params["of_loss_timeout_s"] - 1.0) < 1e-6      # PX4's default, untouched


def test_one_lost_param_set_is_retried_until_px4_confirms():
    lost = []

    def first_only(d: bytes) -> bool:
        if _is_param_set_of(b"COM_OF_LOSS_T")(d) and not lost:
            lost.append(d)
            return True
        return False

    r = fly(autopilot="px4", seed=1, profile="short", uplink_drop=first_only)
    assert lost and r.summary.completed, r.summary.message
    assert abs(r.link.vehicle.params["of_loss_timeout_s"] - 0.3) < 1e-6
