"""The estimation floor: the Cramér–Rao (Fisher) lower bound on the variance of the altitude estimate.

Whatever its form, an unbiased estimator of the height from these sensors cannot do better than this
bound. The model is the most favourable one a real filter can hope for, so the bound is a floor, not a
prediction:

* the vehicle leaves the pad at a known time (lift-off, ``t = 0`` here) from a known height at rest,
  and its commanded thrust is known exactly, so the height since lift-off is the known double integral of
  the thrust plus the effect of a few unknown constants ``theta``:

      h(t) = h0 + v0 t + w t^2 / 2                 (h up, m; t after lift-off, s)

  ``h0`` the height and ``v0`` the vertical speed at lift-off, ``w`` a constant unmodelled vertical
  acceleration (mass or thrust-coefficient error; docs/model.md §8.2);
* the barometer measures ``h(t_i) + b + n_i`` at its rate, ``n_i`` white with the sensor's sigma, ``b``
  its bias (a constant);
* the accelerometer measures the thrust acceleration (known) plus ``w`` plus white noise at its rate,
  ``w + n_j``.

Each unknown has a prior sigma: 0 means known exactly (removed from ``theta``), ``None`` means nothing is
known before the data (no prior information), a positive value a Gaussian prior. The measurements are
linear in ``theta`` with Gaussian noise, so the Fisher information is ``J = H^T R^-1 H + P0^-1`` and the
bound on ``h(t)`` is ``g(t)^T J^-1 g(t)`` with ``g(t) = dh(t)/dtheta`` (the bias is not part of the height).

Pure functions of numbers; time is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["AltitudeBoundModel", "altitude_bound_var", "bound_model_from_config", "constant_altitude_bound_var"]

_PARAMS = ("h0", "v0", "w", "baro_bias")


@dataclass(frozen=True)
class AltitudeBoundModel:
    """The sensors and prior knowledge the bound assumes (units in the names; ``None`` prior: unknown).

    baro_std_m, baro_rate_hz : barometer white-noise sigma [m] and sample rate [Hz].
    accel_std_m_s2, accel_rate_hz : accelerometer white-noise sigma [m/s^2] and rate [Hz]; sigma None or
        rate 0: the accelerometer is not used.
    h0_std_m, v0_std_m_s, w_std_m_s2, baro_bias_std_m : prior sigmas of the unknowns (0: known exactly,
        None: no prior information).
    """

    baro_std_m: float
    baro_rate_hz: float
    accel_std_m_s2: float | None = None
    accel_rate_hz: float = 0.0
    h0_std_m: float | None = 0.0
    v0_std_m_s: float | None = 0.0
    w_std_m_s2: float | None = None
    baro_bias_std_m: float | None = 0.0

    def priors(self) -> dict[str, float | None]:
        """Prior sigma per unknown, in the order of the parameter vector."""
        return {"h0": self.h0_std_m, "v0": self.v0_std_m_s, "w": self.w_std_m_s2, "baro_bias": self.baro_bias_std_m}


def _sample_times(t_s: float, rate_hz: float) -> np.ndarray:
    """Sample times in (0, t_s] at ``rate_hz`` [Hz], the first one period after lift-off [s]."""
    if rate_hz <= 0 or t_s <= 0:
        return np.zeros(0)
    n = int(math.floor(t_s * rate_hz + 1e-9))
    return np.arange(1, n + 1, dtype=float) / rate_hz


def altitude_bound_var(model: AltitudeBoundModel, t_after_s: Sequence[float] | float) -> np.ndarray:
    """Cramér–Rao lower bound on the variance of the height estimate [m^2] at each time after lift-off.

    Parameters
    ----------
    model : the sensors and priors (:class:`AltitudeBoundModel`).
    t_after_s : time(s) after lift-off [s]; the data used are the samples in (0, t].

    Returns
    -------
    numpy.ndarray
        The bound [m^2] per time, ``inf`` where the data and the priors do not determine the height (e.g.
        before any sample when an unknown has no prior).
    """
    ts = np.atleast_1d(np.asarray(t_after_s, dtype=float))
    priors = model.priors()
    free = [p for p in _PARAMS if priors[p] is None or priors[p] > 0]
    out = np.empty(len(ts))
    for k, t in enumerate(ts):
        if not free:
            out[k] = 0.0
            continue
        idx = {p: i for i, p in enumerate(free)}
        J = np.zeros((len(free), len(free)))
        for p in free:
            if priors[p] is not None:
                J[idx[p], idx[p]] += 1.0 / priors[p] ** 2
        tb = _sample_times(t, model.baro_rate_hz)
        if len(tb):
            cols = {"h0": np.ones_like(tb), "v0": tb, "w": 0.5 * tb ** 2, "baro_bias": np.ones_like(tb)}
            H = np.column_stack([cols[p] for p in free])
            J += H.T @ H / model.baro_std_m ** 2
        if model.accel_std_m_s2 and "w" in idx:
            n_acc = len(_sample_times(t, model.accel_rate_hz))
            J[idx["w"], idx["w"]] += n_acc / model.accel_std_m_s2 ** 2
        g = np.array([{"h0": 1.0, "v0": t, "w": 0.5 * t * t, "baro_bias": 0.0}[p] for p in free])
        try:
            # a singular J: the height is not determined (a direction of theta that moves h is unseen)
            if np.linalg.cond(J) > 1e14:
                raise np.linalg.LinAlgError
            out[k] = float(g @ np.linalg.solve(J, g))
        except np.linalg.LinAlgError:
            out[k] = math.inf
    return out


def constant_altitude_bound_var(baro_std_m: float, n_samples: int) -> float:
    """The closed form the general bound reduces to for a vehicle held at an unknown constant height and a
    barometer alone: ``sigma^2 / N`` [m^2] (the variance of the mean of N white samples)."""
    return baro_std_m ** 2 / n_samples


def bound_model_from_config(cfg, noise_scale: float = 1.0) -> AltitudeBoundModel:
    """The bound's model for the configured sensors (``cfg.sensors``) and the mission's pad start.

    The vehicle starts at rest on a known pad (``h0``, ``v0`` known); ``w`` is unknown with no prior (the
    estimator does not assume the mass or the thrust coefficient exactly); the sensors' biases are the
    constants of the params (known: the simulator's bias model is a fixed offset), so they cost nothing.
    ``noise_scale`` multiplies the sensors' sigmas, as a scenario's noise scale does.
    """
    s = cfg.sensors
    return AltitudeBoundModel(baro_std_m=s.barometer.noise_std * noise_scale, baro_rate_hz=s.barometer.rate_hz,
                              accel_std_m_s2=s.accelerometer.noise_std * noise_scale,
                              accel_rate_hz=s.accelerometer.rate_hz)
