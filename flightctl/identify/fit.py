"""The measurement maths of ``flightctl identify``: pure functions, no I/O, time passed in.

- :func:`doublet`: the excitation, a +A / -A pulse pair, as a function of time;
- :func:`fopdt_response` and :func:`fit_fopdt`: a first-order-plus-dead-time model
  ``tau y' = K u(t - delay) - y`` (plus a constant offset), simulated from a zero-order-hold input and
  fitted by least squares to a measured response (the autopilot's closed-loop rate response, and
  its thrust-to-vertical-acceleration response);
- :func:`vertical_accel_up`: the vertical acceleration (up positive) from the accelerometer and the
  attitude;
- :func:`stream_rate_hz` and :func:`percentiles_ms`: the telemetry rates actually delivered and the
  clock-lag statistics.

Times are seconds (float) on one clock; units are in the names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

#: simulation step of :func:`fopdt_response` [s] (fine against any tau or delay the fit looks for)
SIM_DT_S = 0.001


def doublet(t_s, amplitude: float, half_period_s: float, start_s: float = 0.0):
    """A doublet: ``+amplitude`` on [start, start + h), ``-amplitude`` on [start + h, start + 2h), else 0.

    Parameters
    ----------
    t_s : float or array
        Time [s].
    amplitude : float
        Pulse height (the unit of the excited quantity, e.g. rad/s or normalised thrust).
    half_period_s : float
        Length h of each pulse [s], > 0.
    start_s : float
        Start of the first pulse [s].

    Returns
    -------
    float or ndarray
        The excitation at ``t_s``; its integral over the doublet is zero, so a rate doublet returns the
        attitude to where it started.
    """
    if not half_period_s > 0.0:
        raise ValueError(f"half_period_s must be > 0, got {half_period_s!r}")
    x = (np.asarray(t_s, dtype=float) - start_s) / half_period_s
    out = np.where((x >= 0.0) & (x < 1.0), amplitude, np.where((x >= 1.0) & (x < 2.0), -amplitude, 0.0))
    return float(out) if np.ndim(out) == 0 else out


def _zoh(t_in_s: np.ndarray, u: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Zero-order hold of the input samples (t_in_s, u) at times t_s (before the first sample: u[0])."""
    k = np.searchsorted(t_in_s, t_s, side="right") - 1
    return u[np.clip(k, 0, len(u) - 1)]


def fopdt_response(t_in_s, u, t_out_s, gain: float, tau_s: float, delay_s: float, offset: float = 0.0,
                   y0: float | None = None) -> np.ndarray:
    """Response of ``tau y' = K u(t - delay) - y`` to a zero-order-hold input, plus a constant offset.

    Parameters
    ----------
    t_in_s, u : arrays
        Input sample times [s] (increasing) and values; u holds from one sample to the next.
    t_out_s : array
        Times at which the response is wanted [s] (within or after the input's span).
    gain : float
        Steady-state gain K [output unit / input unit].
    tau_s : float
        Time constant [s], > 0.
    delay_s : float
        Dead time [s], >= 0.
    offset : float
        Constant added to the output (a sensor bias, or the thrust curve's intercept).
    y0 : float or None
        Initial state (without the offset); None: at rest on the first input, K u[0].

    Returns
    -------
    ndarray
        y(t_out_s) + offset, linear interpolation of the simulation on a :data:`SIM_DT_S` grid.
    """
    t_in_s, u, t_out_s = (np.asarray(a, dtype=float) for a in (t_in_s, u, t_out_s))
    x = _unit_response(t_in_s, u, tau_s, y0 / gain if (y0 is not None and gain != 0.0) else None)
    grid0 = t_in_s[0]
    return gain * _sample(x, grid0, t_out_s - delay_s) + offset


def _unit_response(t_in_s: np.ndarray, u: np.ndarray, tau_s: float, x0: float | None = None) -> np.ndarray:
    """Unit-gain first-order response on the :data:`SIM_DT_S` grid from t_in_s[0] to past t_in_s[-1] + 1 s
    (exact for an input constant over each step)."""
    n = int(math.ceil((t_in_s[-1] - t_in_s[0] + 1.0) / SIM_DT_S)) + 2
    grid = t_in_s[0] + SIM_DT_S * np.arange(n)
    ug = _zoh(t_in_s, u, grid)
    a = math.exp(-SIM_DT_S / max(tau_s, 1e-6))
    start = ug[0] if x0 is None else x0
    # deviation from the start: v[k+1] = a v[k] + (1 - a) (u[k] - start), v[0] = 0
    v = lfilter([0.0, 1.0 - a], [1.0, -a], ug - start)
    return v + start


def _sample(x: np.ndarray, grid0: float, t_s: np.ndarray) -> np.ndarray:
    """Linear interpolation of a grid series (start grid0, step SIM_DT_S) at t_s (held at the ends)."""
    return np.interp(t_s, grid0 + SIM_DT_S * np.arange(len(x)), x)


@dataclass(frozen=True)
class FopdtFit:
    """A first-order-plus-dead-time fit (see :func:`fit_fopdt`).

    Attributes
    ----------
    gain : float
        Steady-state gain K [output / input].
    tau_s : float
        Time constant [s].
    delay_s : float
        Dead time [s].
    offset : float
        Constant output offset [output unit].
    r2 : float
        Coefficient of determination of the fit on the measured samples [-] (1 = perfect).
    rmse : float
        Root-mean-square residual [output unit].
    n : int
        Number of measured samples used.
    """

    gain: float
    tau_s: float
    delay_s: float
    offset: float
    r2: float
    rmse: float
    n: int


def fit_fopdt(t_in_s, u, t_out_s, y, tau_bounds_s=(0.005, 1.5), delay_bounds_s=(0.0, 0.3),
              fit_offset: bool = True) -> FopdtFit:
    """Least-squares fit of a first-order-plus-dead-time model to a measured response.

    The model is :func:`fopdt_response` (the state at rest on the first input). A grid search over
    (tau, delay), with the gain and offset solved in closed form at each point (the response is linear
    in them), gives the start; :func:`scipy.optimize.least_squares` refines all four.

    Parameters
    ----------
    t_in_s, u : arrays
        The input actually commanded: sample times [s] (increasing) and values (held between samples).
    t_out_s, y : arrays
        Measured output: sample times [s] on the same clock as t_in_s, and values.
    tau_bounds_s, delay_bounds_s : (float, float)
        Search ranges of tau (> 0) and of the delay (>= 0) [s].
    fit_offset : bool
        Fit a constant offset too (else it is 0).

    Returns
    -------
    FopdtFit

    Raises
    ------
    ValueError
        Too few samples, an input with no variation, or non-finite data.
    """
    t_in_s, u, t_out_s, y = (np.asarray(a, dtype=float) for a in (t_in_s, u, t_out_s, y))
    if len(t_in_s) < 5 or len(t_out_s) < 10 or len(t_in_s) != len(u) or len(t_out_s) != len(y):
        raise ValueError(f"too few or mismatched samples: {len(t_in_s)} inputs, {len(t_out_s)} outputs")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y)) and np.all(np.isfinite(t_in_s))
            and np.all(np.isfinite(t_out_s))):
        raise ValueError("non-finite samples")
    if np.ptp(u) <= 0.0:
        raise ValueError("the input does not vary: nothing to identify")
    order = np.argsort(t_in_s, kind="stable")
    t_in_s, u = t_in_s[order], u[order]
    keep = (t_out_s >= t_in_s[0]) & (t_out_s <= t_in_s[-1] + 0.5)
    t_out_s, y = t_out_s[keep], y[keep]
    if len(t_out_s) < 10:
        raise ValueError("too few measured samples within the input's span")
    grid0 = t_in_s[0]

    best = None
    taus = np.geomspace(tau_bounds_s[0], tau_bounds_s[1], 40)
    delays = np.arange(delay_bounds_s[0], delay_bounds_s[1] + 1e-9, 0.004)
    n = float(len(y))
    sy, syy = y.sum(), float(y @ y)
    for tau in taus:
        xg = _unit_response(t_in_s, u, tau)
        # the unit response at every (delay, sample): gain and offset in closed form for all delays at once
        x = np.stack([_sample(xg, grid0, t_out_s - d) for d in delays])
        sx, sxx, sxy = x.sum(axis=1), np.einsum("ij,ij->i", x, x), x @ y
        if fit_offset:
            det = n * sxx - sx * sx
            ok = det > 1e-12 * n * n
            k = np.where(ok, (n * sxy - sx * sy) / np.where(ok, det, 1.0), 0.0)
            b = (sy - k * sx) / n
        else:
            k = np.where(sxx > 0, sxy / np.where(sxx > 0, sxx, 1.0), 0.0)
            b = np.zeros_like(k)
        # sum of squared residuals of k x + b - y
        sse = k * k * sxx + 2 * k * b * sx + n * b * b - 2 * k * sxy - 2 * b * sy + syy
        i = int(np.argmin(sse))
        if best is None or sse[i] < best[0]:
            best = (float(sse[i]), tau, float(delays[i]), (float(k[i]), float(b[i])))
    _, tau0, d0, coef0 = best
    k0, b0 = float(coef0[0]), float(coef0[1]) if fit_offset else 0.0

    def resid(p):
        k, tau, d = p[0], p[1], p[2]
        b = p[3] if fit_offset else 0.0
        return k * _sample(_unit_response(t_in_s, u, tau), grid0, t_out_s - d) + b - y

    p0 = [k0, tau0, d0] + ([b0] if fit_offset else [])
    lo = [-np.inf, tau_bounds_s[0], delay_bounds_s[0]] + ([-np.inf] if fit_offset else [])
    hi = [np.inf, tau_bounds_s[1], delay_bounds_s[1]] + ([np.inf] if fit_offset else [])
    p0 = np.clip(p0, np.array(lo) + 1e-12 * np.isfinite(lo), np.array(hi) - 1e-12 * np.isfinite(hi))
    sol = least_squares(resid, p0, bounds=(lo, hi), x_scale="jac", diff_step=1e-3)
    p = sol.x
    r = sol.fun
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    sse = float(r @ r)
    return FopdtFit(gain=float(p[0]), tau_s=float(p[1]), delay_s=float(p[2]),
                    offset=float(p[3]) if fit_offset else 0.0,
                    r2=1.0 - sse / ss_tot if ss_tot > 0.0 else 0.0, rmse=math.sqrt(sse / len(y)), n=int(len(y)))


def vertical_accel_up(accel_frd_m_s2, euler_rad, g_m_s2: float = 9.81) -> np.ndarray:
    """Vertical acceleration, up positive [m/s^2], from accelerometer specific force and attitude.

    Parameters
    ----------
    accel_frd_m_s2 : array (n, 3)
        Specific force, FRD body [m/s^2] (about (0, 0, -g) at rest).
    euler_rad : array (n, 3)
        ZYX Euler angles (roll, pitch, yaw) at the same times [rad].
    g_m_s2 : float
        Gravitational acceleration [m/s^2].

    Returns
    -------
    ndarray (n,)
        ``-(R f)_down - g``: the NED down component of the specific force rotated to the world, negated,
        less gravity (0 in hover).
    """
    f = np.asarray(accel_frd_m_s2, dtype=float).reshape(-1, 3)
    e = np.asarray(euler_rad, dtype=float).reshape(-1, 3)
    phi, theta = e[:, 0], e[:, 1]
    # third row of the ZYX rotation body -> NED (independent of yaw)
    down = -np.sin(theta) * f[:, 0] + np.sin(phi) * np.cos(theta) * f[:, 1] + np.cos(phi) * np.cos(theta) * f[:, 2]
    return -down - g_m_s2


def stream_rate_hz(t_us) -> float | None:
    """Delivered rate of one telemetry stream [Hz]: samples per second of its own timestamps
    ((n - 1) / span); None with fewer than 3 distinct samples."""
    t = np.unique(np.asarray(t_us, dtype=np.int64))
    if len(t) < 3 or t[-1] <= t[0]:
        return None
    return float((len(t) - 1) / ((t[-1] - t[0]) * 1e-6))


def percentiles_ms(values_us, qs=(10, 50, 90)) -> dict | None:
    """Percentiles of values in microseconds, as milliseconds: {'p10': .., 'p50': .., 'p90': ..}
    (None without values)."""
    v = np.asarray(values_us, dtype=float)
    if v.size == 0:
        return None
    return {f"p{q}": float(np.percentile(v, q) * 1e-3) for q in qs}


def hover_thrust_from_fit(fit: FopdtFit) -> float:
    """The hover thrust of a thrust -> vertical-acceleration fit: where K T + offset = 0 [-]."""
    if fit.gain <= 0.0:
        raise ValueError(f"thrust curve slope must be positive, got {fit.gain!r} m/s^2")
    return -fit.offset / fit.gain
