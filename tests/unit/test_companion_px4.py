"""Companion behaviour found flying real PX4 SIH: zero body rates when the landing has idled the motors, and
the mission restarting from where the autopilot says the vehicle is when its position drifted on the pad."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from flightctl.companion import REANCHOR_DRIFT_M, CompanionOptions
from flightctl.session.flight import FlightSession
from flightctl.config import load_config
from flightctl.types import ControlOutput, Estimate

CFG = load_config()


def _companion():
    lines: list = []
    comp = FlightSession(CFG, CompanionOptions(output="rates"), log=lines.append)
    comp.now_us = 4000
    return comp, lines


def _tick(idle: bool, rates=(0.4, -0.3, 0.2)):
    est = SimpleNamespace(euler_rad=(0.1, -0.05, 1.5), euler_rates_rad_s=rates)
    out = ControlOutput(1.0 if idle else 14.0, 0.0, 0.0, 0.0, (0.0, 0.0, 1.5), (0.0, 0.0, 0.0), idle)
    return SimpleNamespace(est=est, out=out, ref=None)


def test_idle_on_the_ground_holds_zero_body_rates_not_the_measured_ones():
    comp, _ = _companion()
    comp.mission_started = True
    sp, _ = comp._setpoint(_tick(idle=True), 1_000_000)
    assert sp.body_rates_frd_rad_s == (0.0, 0.0, 0.0)
    assert 0.0 < sp.thrust_norm < 0.1                     # idle thrust, not hover
    # flying (not idle), zero torque still maps to the measured rates (the rate loop keeps them)
    sp, _ = comp._setpoint(_tick(idle=False), 1_000_000)
    assert sp.body_rates_frd_rad_s != (0.0, 0.0, 0.0)


def test_reanchor_only_when_the_autopilot_position_moved_on_the_pad():
    comp, lines = _companion()
    comp.origin = (0.0, 0.0, 0.0)
    comp.ap_clock = (1_000_000, 4000)
    comp.pos_ned = (0.01, 0.0, REANCHOR_DRIFT_M * 0.5)
    made = []
    import flightctl.session.samples as c        # where the session makes its core
    orig = c.flight_core
    c.flight_core = lambda *a, **k: made.append(a[5]) or object()
    try:
        assert list(comp.sequence._reanchor_if_drifted()) == []          # no wait: nothing moved
        assert made == [] and comp.origin == (0.0, 0.0, 0.0)
        comp.pos_ned = (0.0, 0.0, 0.15)          # PX4 SIH's EKF2 moved its height 0.15 m on the pad
        steps = comp.sequence._reanchor_if_drifted()
        wait = next(steps)                        # a new core, and a wait for it to converge
        assert made == [(0.0, 0.0, 0.15)] and comp.origin == (0.0, 0.0, 0.15)
        assert wait.until == comp._converged and "re-converging" in wait.what
        with pytest.raises(StopIteration):
            steps.send(True)
        assert any("starts from where it is now" in ln for ln in lines)
    finally:
        c.flight_core = orig


def _land_tick(t_s, est_down_m, ref_down_m, vd_m_s):
    est = SimpleNamespace(pos_ned_m=(0.0, 0.0, est_down_m), vel_ned_m_s=(0.0, 0.0, vd_m_s))
    ref = SimpleNamespace(pos_ned_m=(0.0, 0.0, ref_down_m), landing=True)
    return SimpleNamespace(est=est, ref=ref, out=SimpleNamespace(idle=False))


def _check(comp, tick, t_us, fresh=True):
    """One touchdown check at t_us, with a position sample received now (fresh) or 1 s ago."""
    comp.now_us = t_us
    comp.last_t_us["PositionSample"] = (t_us, t_us if fresh else t_us - 1_000_000)
    comp._touchdown_check(tick, t_us)


def test_touchdown_idles_when_the_descent_stalls_above_the_landing_reference():
    comp, lines = _companion()
    comp.core = SimpleNamespace(controller=SimpleNamespace(idle=False))
    # descending normally, 0.3 m above a drifted ground reference: no touchdown
    for k in range(300):
        _check(comp, _land_tick(k * 0.005, -0.3 + 0.25 * k * 0.005, 0.0, 0.25), k * 5000)
    assert not comp.core.controller.idle
    # on the pad: not descending, reference 0.4 m below: idle after 1 s, not before
    t0 = 2_000_000
    for k in range(190):
        _check(comp, _land_tick(0, -0.1, 0.3, 0.01), t0 + k * 5000)
    assert not comp.core.controller.idle
    for k in range(190, 220):
        _check(comp, _land_tick(0, -0.1, 0.3, 0.01), t0 + k * 5000)
    assert comp.core.controller.idle
    assert any(ln.startswith("touchdown:") for ln in lines)


def test_touchdown_is_not_judged_on_stale_position_telemetry():
    """In a telemetry gap the estimate stops moving too: that is no touchdown (idling then dropped the vehicle)."""
    comp, _ = _companion()
    comp.core = SimpleNamespace(controller=SimpleNamespace(idle=False))
    for k in range(400):
        _check(comp, _land_tick(0, -0.1, 0.3, 0.01), 2_000_000 + k * 5000, fresh=False)
    assert not comp.core.controller.idle and not comp.touchdown.handover


def test_touchdown_on_a_live_px4_hands_the_landing_to_auto_land():
    comp, lines = _companion()
    comp.core = SimpleNamespace(controller=SimpleNamespace(idle=False))
    comp.hb = SimpleNamespace(autopilot="PX4")
    comp._lockstep = False
    for k in range(220):
        _check(comp, _land_tick(0, -0.1, 0.3, 0.01), 2_000_000 + k * 5000)
    assert comp.touchdown.handover and not comp.core.controller.idle
    assert comp.sequence._mission_over()
    assert any(ln.endswith("handing over") for ln in lines)
