"""CI part of the hostile-autopilot campaign: the companion behind tests/campaign/hostile.py, the scenarios named
in :data:`tests.campaign.hostile.CI_SCENARIOS` (deterministic: virtual time, in-process lockstep SITL); all of
them in ``python -m tests.campaign.hostile_run``."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightctl.control.mapping import SetpointLimits
from tests.campaign.hostile import CI_SCENARIOS, SCENARIOS, SetpointChecker, fly

#: scenarios that fail today, each with its reason; strict, so the fix flips them (and they stay visible)
KNOWN: dict = {
}


def _params():
    for sc in SCENARIOS:
        if sc.name not in CI_SCENARIOS:
            continue
        marks = [pytest.mark.xfail(strict=True, reason=KNOWN[sc.name])] if sc.name in KNOWN else []
        yield pytest.param(sc, id=sc.name, marks=marks)


@pytest.mark.parametrize("scenario", list(_params()))
def test_hostile_scenario(scenario):
    r = fly(scenario)
    assert not r.traceback, r.traceback
    assert r.bad_setpoints == 0, r.first_bad
    assert r.setpoints_checked > 0 or not r.ever_armed, r.line()
    for f in scenario.faults:  # the fault was really injected (else the scenario tests nothing)
        kinds = {"blackout": ("blackout_uplink", "blackout_downlink")}.get(f.kind, (f.kind,))
        assert any(r.injected.get(k, 0) > 0 for k in kinds), (f.kind, r.injected)
    assert r.defined_end, r.line()
    kinds = {f.kind for f in scenario.faults}
    if not kinds or scenario.target_system:
        assert r.completed, r.line()
    if scenario.name == "foreign-first-px4":  # two autopilots and no --target-system: refuse, saying so
        assert not r.ever_armed and r.setpoints_checked == 0 and "--target-system" in r.message, r.line()
    if "stop_heartbeat" in kinds:  # flying blind to mode and armed state is a failsafe
        assert r.failsafe and "heartbeat" in r.failsafe and r.landed_disarmed, r.line()
    if kinds & {"stop", "blackout"}:
        assert r.failsafe and r.landed_disarmed, r.line()  # a failsafe that lands
    if "huge" in kinds:  # a huge attitude is damage on the link (rejected, counted), not a flip
        assert not (r.failsafe or "").startswith("crash") and not r.crashed, r.line()
    if "mode_change" in kinds:
        assert "pilot took over" in (r.failsafe or ""), r.line()  # handed back to the pilot's mode
        assert r.end_mode in ("AUTO.LOITER", "LOITER") and not r.crashed  # PX4: Hold (POSCTL needs RC)


def _sat(mask=7, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust=0.5) -> bytes:
    m = mavlink.MAVLink(None, 245, 191)
    return bytes(m.set_attitude_target_encode(0, 1, 1, mask, list(q), *rates, thrust).pack(m))


def _act(controls) -> bytes:
    m = mavlink.MAVLink(None, 245, 191)
    return bytes(m.set_actuator_control_target_encode(0, 0, 1, 1, list(controls)).pack(m))


def test_the_setpoint_checker_flags_each_violation():
    c = SetpointChecker(SetpointLimits())
    tilt60 = (math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0, 0.0)
    good = [_sat(), _sat(mask=128, rates=(1.0, -1.0, 0.5)), _act([0.1, -0.2, 0.0, 0.6, 0, 0, 0, 0]),
            _sat(mask=0xC7, thrust=math.nan)]  # a null setpoint is not a setpoint
    for d in good:
        c.check(d)
    assert (c.checked, c.bad) == (3, 0)
    bad = [_sat(thrust=math.nan), _sat(thrust=1.5), _sat(q=tilt60), _sat(q=(0.5, 0.0, 0.0, 0.0)),
           _sat(mask=128, rates=(10.0, 0.0, 0.0)), _sat(mask=128, rates=(0.0, math.inf, 0.0)),
           _act([2.0, 0, 0, 0.5, 0, 0, 0, 0]), _act([0, 0, 0, math.nan, 0, 0, 0, 0])]
    for d in bad:
        c.check(d)
    assert c.bad == len(bad)


def test_a_hostile_flight_is_deterministic():
    """Virtual time and the in-process lockstep SITL: the same scenario and seed give the same flight."""
    sc = next(s for s in SCENARIOS if s.name == "everything-px4")
    a, b = fly(sc), fly(sc)
    assert a.line() == b.line() and a.sim_s == b.sim_s
