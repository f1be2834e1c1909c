"""The rate-loop margin (flightctl.control.loop_margin) against closed forms, and the figures of its table
(tests/firmware/rate_margin.py, docs/real-drone.md §11)."""

from __future__ import annotations

import math

import pytest

from flightctl.control import loop_margin as rm
from tests.firmware import rate_margin as table


@pytest.mark.parametrize("gain", [2.0, 6.5, 20.0])
def test_an_integrator_behind_a_pure_delay_tolerates_pi_over_2k(gain):
    """omega = omega_sp(t - T) and omega_sp = K e: the loop K e^{-sT} / s crosses -1 at K T = pi / 2."""
    ideal = rm.first_order_loop(0.0)
    margin = rm.delay_margin_s(ideal, rm.attitude_rate_law(gain))
    assert margin == pytest.approx(math.pi / (2.0 * gain), rel=2e-3)


@pytest.mark.parametrize("lam,k,phi", [(16.0, 20.0, 0.3), (8.0, 7.0, 1.0)])
def test_the_mapping_with_the_loops_own_lag_gives_the_sliding_mode_poles(lam, k, phi):
    """On a first-order loop with lead L = tau (continuous time, no delay) the mapping makes the loop an
    integrator of alpha, so the axis is s^2 + (lambda + k/Phi) s + k lambda / Phi: poles -lambda and -k/Phi."""
    tau = 0.05
    re = rm.max_pole_real(rm.first_order_loop(tau), rm.smc_rate_law(tau, lam, k, phi), 0.0)
    assert re == pytest.approx(-min(lam, k / phi), rel=1e-6)


def test_the_pade_delay_matches_the_exponential_where_the_margins_are_decided():
    """The approximant is all-pass, and equals e^{-j w T} to 1e-6 up to w T = 5 rad (the margins' crossovers lie
    below 2 rad of delay phase)."""
    for delay in (0.01, 0.1, 0.3):
        num, den = rm.pade(delay)
        for w in (1.0, 5.0, 10.0, 16.0, 50.0):
            if w * delay > 5.0:
                continue
            s = 1j * w
            val = sum(c * s ** j for j, c in enumerate(num)) / sum(c * s ** j for j, c in enumerate(den))
            assert abs(val) == pytest.approx(1.0, abs=1e-9)
            assert abs(val - complex(math.cos(w * delay), -math.sin(w * delay))) < 1e-6


def test_the_default_law_is_unstable_on_real_px4s_identified_loop_and_the_px4_controller_is_not():
    """What real PX4 SIH showed (the default flight flipped; the PX4 SIH controller flies): the linear axis
    agrees, on the loop identify measured."""
    px4 = table.LOOPS["real PX4 SIH, identified (roll 56 ms + 33 ms, gain 1.10)"]
    assert rm.max_pole_real(px4, table.LAWS["default, lead 0.090 s (PX4 SIH's tau + delay)"], table.TICK_HOLD_S) > 0
    assert rm.delay_margin_s(px4, table.LAWS["PX4 SIH controller (lambda 8, k 7, Phi 1.0), lead 0.1 s"],
                             table.TICK_HOLD_S) > 0.1
