"""ArduPilot rate output over a delayed link (issue 17, link faults: 50 ms of latency ended outside the mission's
limits): the attitude-target prediction for when a setpoint arrives, with ArduPilot's rate shaping, and the
attitude-output outer-loop gains that rate output takes on ArduPilot (flightctl.autopilots.ardupilot)."""

from __future__ import annotations

import math
from collections import deque

import pytest

from flightctl.autopilots import ardupilot as apm
from flightctl.config import load_config
from flightctl.frames import euler_to_quaternion, quaternion_to_euler
from flightctl.session.flight import flight_core
from flightctl.session.options import ATTITUDE_OUTPUT_GAINS
from flightctl.types import AttitudeSample

CFG = load_config()


def test_a_setpoint_acts_from_its_arrival_and_the_prediction_is_for_when_the_next_arrives():
    """0.2 rad/s of roll sent at 0 over a 50 ms uplink acts from 50 ms; predicted at 100 ms for a setpoint that
    arrives at 150 ms, it has turned the target for 100 ms (without the delay: 100 ms too, but from the wrong
    start; a rate sent before the report whose arrival is after it still counts)."""
    q0 = euler_to_quaternion(0.0, 0.0, 0.0)
    sent = [(0, (0.2, 0.0, 0.0))]
    roll = quaternion_to_euler(*apm.predict_target(q0, 0, sent, 100_000, uplink_us=50_000))[0]
    assert roll == pytest.approx(0.2 * 0.1, abs=1e-9)
    # reported at 30 ms (before the rate arrived): the rate turns it from its arrival at 50 ms to 150 ms
    roll = quaternion_to_euler(*apm.predict_target(q0, 30_000, sent, 100_000, uplink_us=50_000))[0]
    assert roll == pytest.approx(0.2 * 0.1, abs=1e-9)
    # the same without the delay model: from the report to now only (what the companion did before)
    roll = quaternion_to_euler(*apm.predict_target(q0, 30_000, sent, 100_000))[0]
    assert roll == pytest.approx(0.2 * 0.07, abs=1e-9)


def test_drop_superseded_keeps_the_setpoints_that_had_not_arrived_at_the_report():
    sent = deque([(0, (1.0, 0.0, 0.0)), (10_000, (2.0, 0.0, 0.0)), (40_000, (3.0, 0.0, 0.0))])
    apm.drop_superseded(sent, 45_000, uplink_us=0)
    assert [t for t, _ in sent] == [40_000]
    sent = deque([(0, (1.0, 0.0, 0.0)), (10_000, (2.0, 0.0, 0.0)), (40_000, (3.0, 0.0, 0.0))])
    apm.drop_superseded(sent, 45_000, uplink_us=30_000)     # the 10 ms one arrived at 40 ms: in force at 45 ms
    assert [t for t, _ in sent] == [10_000, 40_000]


def test_the_rate_is_slewed_at_arducopters_acceleration_limits():
    """From a shaped rate of 0, a 1 rad/s roll command reaches 1 rad/s after 1 / 19.2 s (ATC_ACCEL_R_MAX
    110000 cdeg/s^2); over 20 ms the target turns by a * t^2 / 2, not by 1 rad/s * 20 ms."""
    a = apm.ACCEL_MAX_RAD_S2[0]
    assert a == pytest.approx(math.radians(1100.0))
    q0 = euler_to_quaternion(0.0, 0.0, 0.0)
    sent = [(i * 5_000, (1.0, 0.0, 0.0)) for i in range(4)]          # 200 Hz, 20 ms
    q = apm.predict_target(q0, 0, sent, 20_000, (0.0, 0.0, 0.0), apm.ACCEL_MAX_RAD_S2)
    assert quaternion_to_euler(*q)[0] == pytest.approx(0.5 * a * 0.02 ** 2, rel=1e-6)
    q_unshaped = apm.predict_target(q0, 0, sent, 20_000)
    assert quaternion_to_euler(*q_unshaped)[0] == pytest.approx(0.02, rel=1e-6)
    # already turning at the command: shaping changes nothing
    q_same = apm.predict_target(q0, 0, sent, 20_000, (1.0, 0.0, 0.0), apm.ACCEL_MAX_RAD_S2)
    assert quaternion_to_euler(*q_same)[0] == pytest.approx(0.02, rel=1e-6)


def test_uplink_delay_is_half_the_shortest_recent_round_trip():
    assert apm.uplink_delay_us([]) == 0
    assert apm.uplink_delay_us([130_000_000, 110_000_000, 120_000_000]) == 55_000
    assert apm.uplink_delay_us([1_000_000] + [100_000_000] * 16) == 50_000     # (only the last 16 count)


def test_with_overrides_applies_the_gains_except_the_flights_own():
    cfg = apm.with_overrides(CFG, ATTITUDE_OUTPUT_GAINS)
    assert cfg.controller.axes.north.k == 1.0 and cfg.controller.axes.east.boundary_layer == 0.4
    assert CFG.controller.axes.north.k == 2.0                       # (the original is untouched)
    mine = apm.with_overrides(CFG, ATTITUDE_OUTPUT_GAINS, explicit=("controller.axes.north.k=3.0",))
    assert mine.controller.axes.north.k == CFG.controller.axes.north.k and mine.controller.axes.east.k == 1.0


def _core(output, ardupilot, explicit=()):
    pending = [AttitudeSample(1_000, (0.0, 0.0, 0.0))]
    return flight_core(CFG, "kf", None, output, pending, (0.0, 0.0, 0.0), 1_000, ardupilot=ardupilot,
                       explicit=explicit)


@pytest.mark.parametrize("output", ["rates"])
def test_rate_output_to_ardupilot_flies_the_attitude_output_outer_loop(output):
    """ArduPilot flies the SMC's roll and pitch with its own attitude controller (rate output moves its attitude
    target): the north/east loop takes attitude output's slower gains. PX4's rate loop keeps the defaults."""
    ap = _core(output, ardupilot=True).controller.cfg.axes
    assert (ap.north.k, ap.north.boundary_layer, ap.east.k, ap.east.boundary_layer) == (1.0, 0.4, 1.0, 0.4)
    px = _core(output, ardupilot=False).controller.cfg.axes
    assert px.north == CFG.controller.axes.north and px.east == CFG.controller.axes.east
    own = _core(output, ardupilot=True, explicit=("controller.axes.north.k=2.5",)).controller.cfg.axes
    assert own.north.k == CFG.controller.axes.north.k and own.east.k == 1.0
