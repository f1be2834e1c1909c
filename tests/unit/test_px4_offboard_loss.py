"""PX4's offboard-loss timeout and the held-rate limit (flightctl.autopilots.px4): PX4 flies the last setpoint
for COM_OF_LOSS_T after the companion is lost, so the companion sets a short one and limits its rates."""

from __future__ import annotations

import math

import pytest

from flightctl.autopilots import px4


def test_the_held_rate_limit_turns_the_vehicle_at_most_45_deg_in_com_of_loss_t():
    lim = px4.held_rate_limit(0.3, (3.84, 3.84, 3.49))
    assert lim == pytest.approx((math.radians(150.0),) * 3)
    assert all(w * 0.3 <= math.radians(45.0) + 1e-12 for w in lim)
    assert px4.held_rate_limit(1.0, (3.84, 3.84, 3.49)) == pytest.approx((math.radians(45.0),) * 3)
    assert px4.held_rate_limit(0.01, (3.84, 3.84, 3.49)) == (3.84, 3.84, 3.49)   # the setpoint limits still hold
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            px4.held_rate_limit(bad, (3.84, 3.84, 3.49))


def test_clamp_rates_per_axis():
    assert px4.clamp_rates((2.0, -2.0, 0.5), (1.0, 1.5, 1.0)) == (1.0, -1.5, 0.5)


@pytest.mark.parametrize("reported,ok", [(0.3, True), (0.30000001192092896, True), (1.0, False), (0.0, False),
                                         (0.2995, True), (0.31, False), (None, False), (float("nan"), False)])
def test_com_of_loss_t_is_confirmed_only_at_the_value_set(reported, ok):
    assert px4.loss_timeout_confirmed(reported) is ok


def test_zero_is_never_confirmed_pxs_offboard_would_never_run():
    """PX4 counts a setpoint as recent while now < its time + COM_OF_LOSS_T: at 0 none ever is."""
    assert not px4.loss_timeout_confirmed(0.0, 0.0)
    assert px4.COM_OF_LOSS_T_MIN_S <= px4.OFFBOARD_LOSS_TIMEOUT_S <= 60.0
