"""ArduPilot holds the last body-rate setpoint for GUID_TIMEOUT after the companion is lost, integrating it into its
attitude target: the companion's rate setpoints are limited so that this turns the target by at most
HELD_TURN_MAX_RAD (flightctl.autopilots.ardupilot.held_rate_limit)."""

from __future__ import annotations

import math

import pytest

from flightctl.autopilots import ardupilot as apm


def test_held_rate_limit_bounds_the_turn_over_guid_timeout():
    lim = apm.held_rate_limit(0.2, (math.radians(220.0), math.radians(220.0), math.radians(200.0)))
    assert all(m * 0.2 == pytest.approx(apm.HELD_TURN_MAX_RAD) for m in lim)
    assert apm.held_rate_limit(0.2, (0.5, 0.5, 0.5)) == (0.5, 0.5, 0.5)   # tighter setpoint limits stay


def test_rates_toward_a_far_attitude_respect_the_held_limit():
    lim = apm.held_rate_limit(0.2, (3.84, 3.84, 3.49))
    q_far = (math.cos(math.radians(15.0)), math.sin(math.radians(15.0)), 0.0, 0.0)   # 30 deg of roll
    rates = apm.rates_toward_attitude((1.0, 0.0, 0.0, 0.0), q_far, apm.TARGET_TC_S, lim)
    assert rates[0] == pytest.approx(lim[0]) and rates[0] * 0.2 <= apm.HELD_TURN_MAX_RAD + 1e-12
