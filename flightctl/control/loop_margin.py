"""The linear stability of one attitude axis flown in rates output through an autopilot's rate loop.

One axis, small angles, every law in its linear region (inside the boundary layer, no clamp):

* the vehicle's angle integrates its rate, ``theta' = omega``;
* the autopilot's closed rate loop takes the rate setpoint to the rate, ``omega = G(s) omega_sp``: a first
  order plus dead time ``K e^{-D s} / (tau s + 1)`` (what ``flightctl identify`` fits) or a second order
  ``e^{-D s} wn^2 / (s^2 + 2 zeta wn s + wn^2)`` (the bundled SITL's model of PX4's loop, docs/sitl.md). That
  holds for PX4, whose rate controller closes a loop on the measured rate; ArduCopter integrates a body-rate
  command into its attitude target instead, so the fit of its doublet response is not this loop;
* the companion's law takes the estimate, made old by the loop delay (half a tick's hold, the link, the
  estimator's lag), to the setpoint:
  - the sliding-mode law through the rate mapping (docs/model.md §10b): ``omega_sp = omega + L alpha`` with
    ``alpha = lambda e' + k sat(s / Phi)``, ``s = e' + lambda e``; inside the boundary layer
    ``omega_sp = -C(s) omega`` (regulating to zero) with ``C(s) = (L (lambda + k/Phi) - 1) + L k lambda / (Phi s)``:
    the measured rate fed back with gain ``L (lambda + k/Phi) - 1``, the angle with ``L k lambda / Phi``;
  - an attitude-error-to-rate law ``omega_sp = K e`` (PX4's and ArduPilot's own): ``C(s) = K / s``.

The loop is then ``e^{-T s} G(s) C(s)``, closed with negative feedback.

Each delay is an order-8 Padé approximant; the closed loop's poles are polynomial roots, and the delay margin
is the largest extra delay with every pole in the left half-plane (bisection). docs/real-drone.md §11 has the
figures ("Which roll/pitch law an autopilot's rate loop can carry") and the limits: the laws are nonlinear, so
this says which law cannot fly a loop, not that another meets the targets.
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
    ``(num, den)`` of C(s), from the measured rate to the rate setpoint (lowest power first):
    ``(L k lambda/Phi + (L (lambda + k/Phi) - 1) s) / s``. lambda [1/s], k [rad/s^2], boundary_layer Phi [rad/s]."""
    a = lead_s * (lambda_per_s + k / boundary_layer) - 1.0
    b = lead_s * k * lambda_per_s / boundary_layer
    return (b, a), (0.0, 1.0)


def attitude_rate_law(gain_per_s: float) -> tuple:
    """``omega_sp = K e`` (K [1/s]) as ``(num, den)`` of C(s), from the measured rate to the rate setpoint: ``K / s``."""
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
