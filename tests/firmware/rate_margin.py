"""How much loop delay a roll/pitch law tolerates through an autopilot's rate loop: the linear stability of
one attitude axis in rates output (docs/real-drone.md, "Which roll/pitch law an autopilot's rate loop can
carry"):

    python -m tests.firmware.rate_margin

One axis, small angles, the linear region of every law (inside the boundary layer, no clamp):

* the vehicle's angle integrates its rate, ``theta' = omega``;
* the autopilot's rate loop takes the rate setpoint to the rate, ``omega = G(s) omega_sp``: a first order
  plus dead time ``K e^{-D s} / (tau s + 1)`` (what ``flightctl identify`` fits) or a second order
  ``e^{-D s} wn^2 / (s^2 + 2 zeta wn s + wn^2)`` (the bundled SITL's model of PX4's loop, docs/sitl.md).
  That holds for PX4, whose rate controller closes a loop on the measured rate. It does not hold for
  ArduCopter, which integrates a body-rate command into its attitude target and flies that with its own
  attitude controller: the fit of its response to a doublet is not a model of the loop the companion closes
  around it, so ArduCopter is not in the table;
* the companion's law takes the estimate, which the loop delay ``T`` (the link both ways, half a tick's hold,
  the estimator's lag) has made old, to the setpoint:
  - **the sliding-mode law through the rate mapping** (flightctl's rates output, docs/model.md §10b):
    ``omega_sp = omega + L alpha`` with ``alpha = lambda e' + k sat(s / Phi)`` and ``s = e' + lambda e``; inside the
    boundary layer that is ``C(s) = (L (lambda + k/Phi) - 1) + L k lambda / Phi / s`` acting on the error
    (the measured rate fed back with gain ``L (lambda + k/Phi) - 1``, the angle with ``L k lambda / Phi``);
  - **an attitude-error-to-rate law**, ``omega_sp = omega_d + K_att e`` (PX4's and ArduPilot's own attitude
    controllers are of this kind): ``C(s) = K_att / s`` on the rate.

The delay is replaced by an order-8 Padé approximant and the closed loop's poles are found as polynomial
roots; the delay margin is the largest extra delay with every pole in the left half-plane (bisection). The
closed forms the computation is checked against (an integrator behind a pure delay: ``pi / (2 K)``; the
sliding-mode law on a first-order loop with ``L = tau``: poles at ``-lambda`` and ``-k/Phi``) are in
``tests/firmware/test_rate_margin.py``. This is an analysis, not a flight: the laws are nonlinear (the boundary
layer's saturation lowers the gain for large errors, and flightctl extrapolates its estimate over the uplink
delay), so a law the linear loop calls unstable may fly as a limit cycle, and a flight can do worse than its
margin when a clamp or the mixer saturates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P

PADE_ORDER = 8
DELAY_SEARCH_S = 1.0          # margins are searched up to this extra delay [s]


@dataclass(frozen=True)
class RateLoop:
    """An autopilot's closed rate loop, omega / omega_sp: ``num`` and ``den`` polynomial coefficients in s (lowest
    power first), and its own dead time ``delay_s`` [s]."""
    num: tuple
    den: tuple
    delay_s: float = 0.0


def first_order_loop(tau_s: float, delay_s: float = 0.0, gain: float = 1.0) -> RateLoop:
    """``gain e^{-delay s} / (tau s + 1)``: tau, delay [s]; tau 0 is an ideal loop with a dead time."""
    return RateLoop((gain,), (1.0, tau_s), delay_s)


def second_order_loop(wn_rad_s: float, zeta: float, delay_s: float = 0.0) -> RateLoop:
    """``e^{-delay s} wn^2 / (s^2 + 2 zeta wn s + wn^2)``: wn [rad/s], zeta [-], delay [s]."""
    return RateLoop((wn_rad_s ** 2,), (wn_rad_s ** 2, 2.0 * zeta * wn_rad_s, 1.0), delay_s)


def smc_rate_law(lead_s: float, lambda_per_s: float, k: float, boundary_layer: float) -> tuple:
    """The sliding-mode law through the rate mapping with lead ``lead_s`` [s], inside its boundary layer, as
    ``(num, den)`` of C(s) on the angle error (lowest power first): ``(L k lambda/Phi + (L (lambda + k/Phi) - 1) s) / s``.
    lambda [1/s], k [rad/s^2], boundary_layer Phi [rad/s]."""
    a = lead_s * (lambda_per_s + k / boundary_layer) - 1.0
    b = lead_s * k * lambda_per_s / boundary_layer
    return (b, a), (0.0, 1.0)


def attitude_rate_law(gain_per_s: float) -> tuple:
    """``omega_sp = K e`` on the rate, as ``(num, den)`` of C(s) on the angle error: ``K / s`` (K [1/s])."""
    return (gain_per_s,), (0.0, 1.0)


def pade(delay_s: float, order: int = PADE_ORDER) -> tuple:
    """The order-``order`` Padé approximant of ``e^{-delay s}``: (num, den), lowest power first."""
    c = [math.factorial(2 * order - j) * math.factorial(order)
         / (math.factorial(2 * order) * math.factorial(j) * math.factorial(order - j)) for j in range(order + 1)]
    return (np.array([c[j] * (-delay_s) ** j for j in range(order + 1)]),
            np.array([c[j] * delay_s ** j for j in range(order + 1)]))


def max_pole_real(loop: RateLoop, law: tuple, delay_s: float) -> float:
    """The largest real part [1/s] of the closed loop's poles, with ``delay_s`` [s] of loop delay on top of the
    rate loop's own dead time: negative when the axis is stable."""
    total = delay_s + loop.delay_s
    dn, dd = pade(total) if total > 0 else (np.ones(1), np.ones(1))
    num = P.polymul(P.polymul(loop.num, law[0]), dn)
    den = P.polymul(P.polymul(loop.den, law[1]), dd)
    char = np.zeros(max(len(num), len(den)))
    char[:len(num)] += num
    char[:len(den)] += den
    return float(np.roots(char[::-1]).real.max())


def delay_margin_s(loop: RateLoop, law: tuple, delay_s: float = 0.0, tol_s: float = 1e-5) -> float:
    """The extra loop delay [s] the axis tolerates beyond ``delay_s`` (0 when it is already unstable; at most
    :data:`DELAY_SEARCH_S`)."""
    if max_pole_real(loop, law, delay_s) >= 0.0:
        return 0.0
    lo, hi = 0.0, DELAY_SEARCH_S
    if max_pole_real(loop, law, delay_s + hi) < 0.0:
        return hi
    while hi - lo > tol_s:
        mid = 0.5 * (lo + hi)
        if max_pole_real(loop, law, delay_s + mid) < 0.0:
            lo = mid
        else:
            hi = mid
    return lo


#: the loops (docs/sitl.md, docs/real-drone.md §9) and the controllers (params/) of the table
TICK_HOLD_S = 0.0025                       # half of a 200 Hz tick: the setpoint is held for a tick
LOOPS = {
    "bundled SITL, first order 0.05 s (its default)": first_order_loop(0.05),
    "bundled SITL, PX4 model (sitl.px4.rate_model=px4; roll)": second_order_loop(17.0, 0.65),
    "real PX4 SIH, identified (roll 56 ms + 33 ms, gain 1.10)": first_order_loop(0.056, 0.033, 1.10),
}
LAWS = {
    "default (lambda 16, k 20, Phi 0.3), lead 0.0525 s": smc_rate_law(0.0525, 16.0, 20.0, 0.3),
    "default, lead 0.0785 s (the PX4 model's lag)": smc_rate_law(0.0785, 16.0, 20.0, 0.3),
    "default, lead 0.090 s (PX4 SIH's tau + delay)": smc_rate_law(0.090, 16.0, 20.0, 0.3),
    "PX4 SIH controller (lambda 8, k 7, Phi 1.0), lead 0.1 s": smc_rate_law(0.1, 8.0, 7.0, 1.0),
    "attitude error to rate, K 4 /s": attitude_rate_law(4.0),
    "attitude error to rate, K 6.5 /s (PX4's MC_ROLL_P)": attitude_rate_law(6.5),
}


def main() -> int:
    print(f"loop delay besides the rate loop's own: {1e3 * TICK_HOLD_S:.1f} ms (half a 200 Hz tick); the margin is "
          "the extra round-trip delay (link both ways, estimator lag) the axis tolerates")
    for loop_name, loop in LOOPS.items():
        print(loop_name)
        for law_name, law in LAWS.items():
            re = max_pole_real(loop, law, TICK_HOLD_S)
            margin = delay_margin_s(loop, law, TICK_HOLD_S)
            verdict = "unstable" if re >= 0 else f"margin {1e3 * margin:6.1f} ms"
            print(f"   {law_name:58s} slowest pole {re:+7.2f} /s   {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
