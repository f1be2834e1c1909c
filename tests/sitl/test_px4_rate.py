"""The PX4 personality's closed-loop body-rate response (sitl.px4_rate): as slow and as delayed as real PX4 SIH's,
seen through the vehicle, not the imitation's old first-order tau = 0.05 s with no dead time."""

from __future__ import annotations

import numpy as np
import pytest

from flightctl.identify.fit import fit_fopdt
from sitl.px4_rate import Px4RateResponse, equivalent_lag_s, mapping_lag_s
from tests.sitl.helpers import config
from tests.sitl.test_autopilot import LEVEL_Q, airborne


def test_reference_model_delay_overshoot_and_unit_gain():
    m = Px4RateResponse(0.002, (0.01, 0.0, 0.09), (17.0, 17.0, 12.0), (0.65, 0.65, 2.0))
    m.reset((0.0, 0.0, 0.0))
    assert m.delay_ticks == (5, 0, 45)
    out = np.array([m.step((0.5, 0.5, 0.5)) for _ in range(4000)])
    assert np.all(out[:5, 0] == 0.0) and out[5, 0] > 0.0          # 10 ms dead time, then it moves
    assert np.all(out[:45, 2] == 0.0)                               # yaw: 90 ms
    assert 0.5 * 1.04 < out[:, 1].max() < 0.5 * 1.12                # zeta 0.65: about 7 % overshoot
    assert out[-1] == pytest.approx((0.5, 0.5, 0.5), abs=1e-4)      # unit steady-state gain
    assert equivalent_lag_s(0.0, 17.0, 0.65) == pytest.approx(2 * 0.65 / 17.0)


def _doublets(v, axis: int, amp: float, half_s: float, n: int = 3):
    """Body-rate doublets (type_mask 128) through the vehicle; returns (t_in, u, t_out, y) on the SITL clock,
    the output sampled as PX4 SITL's ATTITUDE is delivered when 200 Hz is asked (125 Hz)."""
    ap = v.autopilot
    period = v.control_period_us
    t_in, u, t_out, y = [], [], [], []
    k_half = int(round(half_s * 1e6 / period))
    seq = ([0.0] * 40 + [amp] * k_half + [-amp] * k_half) * n + [0.0] * 80
    for c in seq:
        sp = [0.0, 0.0, 0.0]
        sp[axis] = c
        ap.attitude_target(v.t_us, 128, LEVEL_Q, tuple(sp), 0.5)
        t_in.append(v.t_us * 1e-6)
        u.append(c)
        v.step_period()
        if v.t_us % 8000 < period:
            t_out.append(v.t_us * 1e-6)
            y.append(v.dyn.x[9 + axis])
    return t_in, u, t_out, y


@pytest.mark.parametrize("axis, amp, half_s, tau_s, delay_s", [
    (0, 0.5, 0.2, (0.045, 0.075), (0.025, 0.05)),    # real PX4 SIH: 56-65 ms, dead time 32-40 ms, gain 1.10-1.13
    (1, 0.5, 0.2, (0.045, 0.075), (0.025, 0.05)),
    (2, 0.8, 0.3, (0.25, 0.40), (0.08, 0.15)),       # yaw: 0.33 s, 0.12 s, gain 0.99
])
def test_rate_response_through_the_vehicle_fits_like_real_px4(axis, amp, half_s, tau_s, delay_s):
    f = fit_fopdt(*_doublets(airborne("sitl.px4.rate_model=px4", alt_m=20.0), axis, amp, half_s))
    assert tau_s[0] < f.tau_s < tau_s[1], f
    assert delay_s[0] < f.delay_s < delay_s[1], f
    assert 0.95 < f.gain < 1.2 and f.r2 > 0.95, f


def test_first_order_option_keeps_the_old_loop():
    f = fit_fopdt(*_doublets(airborne("sitl.px4.rate_model=first_order"), 0, 0.5, 0.2))
    assert f.tau_s == pytest.approx(0.05, abs=0.01) and f.delay_s < 0.015, f


def test_the_companion_assumes_the_models_lag():
    assert mapping_lag_s(config("sitl.px4.rate_model=px4").sitl) == pytest.approx(2 * 0.65 / 17.0)
    assert mapping_lag_s(config().sitl) == pytest.approx(2 * 0.65 / 17.0)     # the PX4 model is the default
    assert mapping_lag_s(config("sitl.px4.rate_model=first_order").sitl) == 0.05
    assert mapping_lag_s(config("sitl.autopilot=ardupilot").sitl) == 0.05
