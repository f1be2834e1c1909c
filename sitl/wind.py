"""Wind models of the simulator: none, constant, 1-cos discrete gust and Dryden turbulence.

All velocities are the *air's* velocity in the world frame NED (x north, y east, z down) [m/s];
the vehicle's airspeed is ``v_vehicle - wind``. A :class:`Wind` is built from the ``wind`` block of
``params/sim.yaml`` by :meth:`Wind.from_config` and queried once or more per physics step with
non-decreasing times through :meth:`Wind.velocity_ned`.

Kinds
-----
``none``
    Zero wind.
``constant``
    ``mean_ned_m_s``.
``gust``
    ``mean_ned_m_s`` plus the "1 - cosine" discrete gust of MIL-F-8785C §3.7.3 /
    MIL-HDBK-1797 §4.9.2, applied component-wise::

        v(t) = peak / 2 * (1 - cos(2 pi (t - t0) / d))   for t0 <= t <= t0 + d,   0 otherwise,

    with ``peak = gust_peak_ned_m_s``, ``t0 = gust_start_s`` and ``d = gust_duration_s``. The
    profile and its first derivative are continuous; it reaches ``peak`` at ``t0 + d / 2``.
``turbulence``
    ``mean_ned_m_s`` plus Dryden continuous turbulence (below).

Dryden turbulence
-----------------
Reference: MIL-F-8785C (1980) §3.7.2 and MIL-HDBK-1797 (1997) §4.9.1, "Dryden form", low-altitude
model, with the shaping filters driven by unit white noise. With the frozen-turbulence (Taylor)
hypothesis the spatial spectra become temporal ones through the reference airspeed
``V = max(airspeed_m_s, 0.1)`` [m/s], and, written in MIL-F-8785C's notation::

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u/V) s)                       (longitudinal)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v/V) s) / (1 + (L_v/V) s)^2   (lateral)
    H_w(s) = sigma_w sqrt(L_w / (pi V)) (1 + sqrt(3) (L_w/V) s) / (1 + (L_w/V) s)^2   (vertical)

whose autocorrelations at time lag tau, with T_i = L_i / V, are::

    R_u(tau) = sigma_u^2 exp(-|tau| / T_u)
    R_v(tau) = sigma_v^2 (1 - |tau| / (2 T_v)) exp(-|tau| / T_v)       (same for w)

Parameters used here (one intensity and one length from the yaml; a hovering multirotor has no
well-defined flight direction, so the "longitudinal" component is tied to north):

* ``sigma_u = sigma_v = turbulence_intensity_m_s``, ``sigma_w = 0.5 * sigma_u``;
* ``L_u = L_v = turbulence_length_m``, ``L_w = turbulence_length_m / 2`` (MIL-F-8785C notation;
  in MIL-HDBK-1797's notation, whose lateral/vertical forms use ``2 L_v`` and ``2 L_w``, this is
  ``L_u = 2 L_v = L`` and ``2 L_w = L / 2``, i.e. the same spectra);
* u along north, v along east, w along down.

Discretisation (exact in distribution at the sample instants)
--------------------------------------------------------------
Each shaping filter is written as a linear SDE ``dx = A x dt + B dW`` and sampled every
``dt_s`` with the exact transition ``Phi = expm(A dt)`` and the exact process-noise covariance
``Q = int_0^dt expm(A s) B B^T expm(A s)^T ds`` (the "exact discretisation" of a linear
Gauss-Markov process; see e.g. Maybeck, *Stochastic Models, Estimation and Control* vol. 1,
§4.9). The resulting discrete sequence has exactly the continuous autocovariances above at lags
``k dt``, for any ``dt`` (no small-``dt`` approximation). In detail:

* u: first-order Gauss-Markov, ``u[k+1] = a u[k] + sigma_u sqrt(1 - a^2) n[k]``,
  ``a = exp(-dt/T_u)``.
* v, w: state ``x = (z, dz/dt)`` of ``(1 + T s)^2 z = input``, output
  ``y = z + sqrt(3) T dz/dt``; ``A = [[0, 1], [-1/T^2, -2/T]]`` has the double eigenvalue
  ``-1/T`` so ``Phi = exp(-dt/T) [[1 + dt/T, dt], [-dt/T^2, 1 - dt/T]]``. The input intensity is
  chosen so that ``var(y) = sigma^2``; then the stationary state covariance is
  ``diag(sigma^2 / 4, sigma^2 / (4 T^2))``. ``Q`` is integrated once at construction with
  composite Gauss-Legendre quadrature (machine precision, no cancellation for small ``dt``) and
  factored by a 2x2 Cholesky ``Q = L L^T``; each step is ``x <- Phi x + L n``.

The filters start in their stationary distribution (the initial state is drawn from the
stationary covariance), so the turbulence statistics hold from ``t = 0`` (no start-up transient).

Time handling: the turbulence is a sample-and-hold sequence on the grid ``t_k = k dt_s``,
``k = 0, 1, ...``; ``velocity_ned(t)`` returns sample ``k = floor(t / dt_s)`` (with a 1e-6-step
tolerance for floating-point times), advancing the filters as needed. Times must be
non-decreasing; an earlier time than the latest query returns the latest sample (no rewinding).
RK4 stage times ``t, t + h/2, t + h`` are therefore fine.

Randomness: :meth:`Wind.from_config` always spawns exactly one child generator from ``rng``
(``rng.spawn(1)``), whatever the kind, so the caller's generator state is never advanced and later
spawns by other components do not depend on the wind kind. Normals are pre-drawn in blocks of
4096 from that child; the sequence is a deterministic function of the seed.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["Wind", "WIND_KINDS"]

#: The supported values of ``wind.kind``.
WIND_KINDS = ("none", "constant", "gust", "turbulence")

_BLOCK = 4095  # normals drawn per refill (5 per turbulence step -> 819 steps per block)
_MIN_AIRSPEED_M_S = 0.1


def _spawn_child(rng: np.random.Generator) -> np.random.Generator:
    """One independent child generator of ``rng`` without advancing ``rng``'s state.

    Falls back to seeding a child from ``rng``'s output when ``rng`` was not created from a
    :class:`numpy.random.SeedSequence` (then ``rng`` *is* advanced).
    """
    try:
        return rng.spawn(1)[0]
    except (TypeError, AttributeError, ValueError):
        seed = rng.integers(0, 2**63 - 1, size=4)
        return np.random.default_rng(np.random.SeedSequence(seed.tolist()))


def _get(cfg, key, default=None):
    """Attribute or mapping lookup on a config object."""
    if isinstance(cfg, dict):
        return cfg.get(key, default)
    return getattr(cfg, key, default)


def _vec3(v, name: str) -> tuple[float, float, float]:
    vals = tuple(float(x) for x in v)
    if len(vals) != 3:
        raise ValueError(f"wind.{name} must have 3 components (NED), got {len(vals)}")
    return vals  # type: ignore[return-value]


def _second_order_coeffs(sigma: float, t_c: float, dt: float):
    """Exact discretisation of the Dryden lateral/vertical form (see the module docstring).

    Parameters
    ----------
    sigma : output standard deviation [m/s].
    t_c : time constant ``T = L / V`` [s].
    dt : sample period [s].

    Returns
    -------
    (p11, p12, p21, p22, l11, l21, l22, c2, s1, s2)
        transition matrix entries, Cholesky factor of Q, output gain on dz/dt (``sqrt(3) T``),
        and the stationary standard deviations of z and dz/dt.
    """
    r = dt / t_c
    e = math.exp(-r)
    p11 = e * (1.0 + r)
    p12 = e * dt
    p21 = -e * r / t_c
    p22 = e * (1.0 - r)
    # Q = sigma^2 * int_0^r exp(-2x) [[x^2, x(1-x)/T], [x(1-x)/T, (1-x)^2/T^2]] dx, x = s/T.
    r_int = min(r, 40.0)  # exp(-80) beyond: negligible
    n_panels = max(1, int(math.ceil(r_int / 0.25)))
    nodes, weights = np.polynomial.legendre.leggauss(16)
    edges = np.linspace(0.0, r_int, n_panels + 1)
    half = 0.5 * (edges[1:] - edges[:-1])
    mid = 0.5 * (edges[1:] + edges[:-1])
    x = (mid[:, None] + half[:, None] * nodes[None, :]).ravel()
    w = (half[:, None] * weights[None, :]).ravel() * np.exp(-2.0 * x)
    i_a = float(np.sum(w * x * x))
    i_b = float(np.sum(w * x * (1.0 - x)))
    i_c = float(np.sum(w * (1.0 - x) ** 2))
    s2 = sigma * sigma
    q11 = s2 * i_a
    q12 = s2 * i_b / t_c
    q22 = s2 * i_c / (t_c * t_c)
    l11 = math.sqrt(max(q11, 0.0))
    l21 = q12 / l11 if l11 > 0.0 else 0.0
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    return p11, p12, p21, p22, l11, l21, l22, math.sqrt(3.0) * t_c, 0.5 * sigma, 0.5 * sigma / t_c


class Wind:
    """Air velocity in NED as a function of time (none, constant, 1-cos gust or Dryden).

    Build it with :meth:`from_config`; see the module docstring for the models, the reference and
    the discretisation.

    Parameters
    ----------
    kind : {"none", "constant", "gust", "turbulence"}
        Wind model.
    mean_ned_m_s : sequence of 3 float
        Mean (constant) air velocity, NED [m/s]; added for the ``constant``, ``gust`` and
        ``turbulence`` kinds.
    gust_peak_ned_m_s : sequence of 3 float
        Peak of the 1-cos gust per NED axis [m/s].
    gust_start_s : float
        Gust onset time [s].
    gust_duration_s : float
        Gust length [s], > 0 for the ``gust`` kind.
    turbulence_intensity_m_s : float
        Dryden ``sigma_u = sigma_v`` [m/s], >= 0; ``sigma_w = 0.5 sigma_u``.
    turbulence_length_m : float
        Dryden scale length ``L_u = L_v`` [m], > 0; ``L_w`` is half of it.
    airspeed_m_s : float
        Reference airspeed for Taylor's hypothesis [m/s]; ``max(airspeed_m_s, 0.1)`` is used.
    rng : numpy.random.Generator or None
        Generator the turbulence draws from directly (required for ``turbulence``).
        :meth:`from_config` passes a spawned child of the caller's generator.
    dt_s : float
        Turbulence sample period [s], normally the physics step.

    Attributes
    ----------
    kind : str
        The wind model.
    dt_s : float
        Turbulence sample period [s].
    sigma_ned_m_s : tuple of 3 float
        Turbulence standard deviations (u north, v east, w down) [m/s]; zeros for other kinds.
    length_ned_m : tuple of 3 float
        Dryden scale lengths (L_u, L_v, L_w) [m].
    airspeed_m_s : float
        Airspeed actually used for Taylor's hypothesis [m/s].
    """

    def __init__(
        self,
        kind: str = "none",
        mean_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0),
        gust_peak_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0),
        gust_start_s: float = 0.0,
        gust_duration_s: float = 1.0,
        turbulence_intensity_m_s: float = 0.0,
        turbulence_length_m: float = 1.0,
        airspeed_m_s: float = 0.0,
        rng: np.random.Generator | None = None,
        dt_s: float = 1e-3,
    ) -> None:
        kind = str(kind).strip().lower()
        if kind not in WIND_KINDS:
            raise ValueError(f"wind.kind must be one of {WIND_KINDS}, got {kind!r}")
        dt_s = float(dt_s)
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"wind dt_s must be a positive finite time step [s], got {dt_s}")
        self.kind = kind
        self.dt_s = dt_s
        self._mean = _vec3(mean_ned_m_s, "mean_ned_m_s")
        self._peak = _vec3(gust_peak_ned_m_s, "gust_peak_ned_m_s")
        self._t0 = float(gust_start_s)
        self._dur = float(gust_duration_s)
        self.airspeed_m_s = max(float(airspeed_m_s), _MIN_AIRSPEED_M_S)
        sigma_u = float(turbulence_intensity_m_s)
        length = float(turbulence_length_m)
        self.sigma_ned_m_s = (0.0, 0.0, 0.0)
        self.length_ned_m = (length, length, 0.5 * length)

        if kind == "none":
            self._zero = (0.0, 0.0, 0.0)
            self.velocity_ned = self._velocity_const_zero  # type: ignore[method-assign]
        elif kind == "constant":
            self.velocity_ned = self._velocity_const_mean  # type: ignore[method-assign]
        elif kind == "gust":
            if not self._dur > 0.0:
                raise ValueError(f"wind.gust_duration_s must be > 0 [s], got {self._dur}")
            self._half_peak = tuple(0.5 * p for p in self._peak)
            self._omega = 2.0 * math.pi / self._dur
            self.velocity_ned = self._velocity_gust  # type: ignore[method-assign]
        else:  # turbulence
            if rng is None:
                raise ValueError("wind.kind 'turbulence' needs a numpy Generator (rng)")
            if not (sigma_u >= 0.0 and math.isfinite(sigma_u)):
                raise ValueError(f"wind.turbulence_intensity_m_s must be >= 0, got {sigma_u}")
            if not (length > 0.0 and math.isfinite(length)):
                raise ValueError(f"wind.turbulence_length_m must be > 0 [m], got {length}")
            self._init_turbulence(rng, sigma_u, length)
            self.velocity_ned = self._velocity_turbulence  # type: ignore[method-assign]

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, wind_cfg, rng: np.random.Generator, dt_s: float) -> "Wind":
        """Build the wind from the ``wind`` block of ``params/sim.yaml``.

        Parameters
        ----------
        wind_cfg : object
            Config with attributes (or keys) ``kind``, ``mean_ned_m_s``, ``gust_peak_ned_m_s``,
            ``gust_start_s``, ``gust_duration_s``, ``turbulence_intensity_m_s``,
            ``turbulence_length_m``, ``airspeed_m_s`` (units as in their names).
        rng : numpy.random.Generator
            Seeded generator. Exactly one child is spawned from it (whatever the kind); its own
            state is not advanced.
        dt_s : float
            Turbulence sample period, normally the physics step [s].

        Returns
        -------
        Wind
        """
        child = _spawn_child(rng)
        return cls(
            kind=_get(wind_cfg, "kind", "none"),
            mean_ned_m_s=_get(wind_cfg, "mean_ned_m_s", (0.0, 0.0, 0.0)),
            gust_peak_ned_m_s=_get(wind_cfg, "gust_peak_ned_m_s", (0.0, 0.0, 0.0)),
            gust_start_s=_get(wind_cfg, "gust_start_s", 0.0),
            gust_duration_s=_get(wind_cfg, "gust_duration_s", 1.0),
            turbulence_intensity_m_s=_get(wind_cfg, "turbulence_intensity_m_s", 0.0),
            turbulence_length_m=_get(wind_cfg, "turbulence_length_m", 1.0),
            airspeed_m_s=_get(wind_cfg, "airspeed_m_s", 0.0),
            rng=child,
            dt_s=dt_s,
        )

    def _init_turbulence(self, rng: np.random.Generator, sigma_u: float, length: float) -> None:
        v = self.airspeed_m_s
        dt = self.dt_s
        sig = (sigma_u, sigma_u, 0.5 * sigma_u)
        self.sigma_ned_m_s = sig
        t_u, t_v, t_w = (length_i / v for length_i in self.length_ned_m)
        self._rng = rng
        self._buf: list[float] = []
        self._i = 0
        # u: first-order Gauss-Markov.
        self._au = math.exp(-dt / t_u)
        self._bu = sig[0] * math.sqrt(-math.expm1(-2.0 * dt / t_u))
        # v, w: second-order forms.
        cv = _second_order_coeffs(sig[1], t_v, dt)
        cw = _second_order_coeffs(sig[2], t_w, dt)
        self._cv = cv[:8]
        self._cw = cw[:8]
        n = self._normals(5)
        self._xu = sig[0] * n[0]
        self._zv, self._dv = cv[8] * n[1], cv[9] * n[2]
        self._zw, self._dw = cw[8] * n[3], cw[9] * n[4]
        self._k = 0
        self._inv_dt = 1.0 / dt
        self._update_out()

    def _normals(self, count: int) -> list[float]:
        i = self._i
        if i + count > len(self._buf):
            self._buf = self._rng.standard_normal(_BLOCK).tolist()
            i = 0
        self._i = i + count
        return self._buf[i : i + count]

    def _update_out(self) -> None:
        m = self._mean
        c2v = self._cv[7]
        c2w = self._cw[7]
        self._out = (
            m[0] + self._xu,
            m[1] + self._zv + c2v * self._dv,
            m[2] + self._zw + c2w * self._dw,
        )

    def _advance(self, k_target: int) -> None:
        """Step the Dryden filters from sample ``self._k`` to ``k_target`` (plain floats)."""
        au, bu = self._au, self._bu
        p11v, p12v, p21v, p22v, l11v, l21v, l22v, _ = self._cv
        p11w, p12w, p21w, p22w, l11w, l21w, l22w, _ = self._cw
        xu, zv, dv, zw, dw = self._xu, self._zv, self._dv, self._zw, self._dw
        buf, i, nbuf = self._buf, self._i, len(self._buf)
        for _ in range(k_target - self._k):
            if i + 5 > nbuf:
                buf = self._rng.standard_normal(_BLOCK).tolist()
                nbuf = len(buf)
                i = 0
            n0, n1, n2, n3, n4 = buf[i : i + 5]
            i += 5
            xu = au * xu + bu * n0
            zv, dv = (p11v * zv + p12v * dv + l11v * n1,
                      p21v * zv + p22v * dv + l21v * n1 + l22v * n2)
            zw, dw = (p11w * zw + p12w * dw + l11w * n3,
                      p21w * zw + p22w * dw + l21w * n3 + l22w * n4)
        self._buf, self._i = buf, i
        self._xu, self._zv, self._dv, self._zw, self._dw = xu, zv, dv, zw, dw
        self._k = k_target
        self._update_out()

    # ------------------------------------------------------------------ queries
    def velocity_ned(self, t_s: float) -> tuple[float, float, float]:
        """Air velocity at time ``t_s``.

        Parameters
        ----------
        t_s : float
            Simulation time [s]; successive calls must be non-decreasing (an earlier time than
            the latest query returns the latest turbulence sample).

        Returns
        -------
        tuple of 3 float
            Air velocity (north, east, down) in NED [m/s].
        """
        # Replaced per instance by the kind-specific implementation in __init__.
        raise NotImplementedError  # pragma: no cover

    def _velocity_const_zero(self, t_s: float) -> tuple[float, float, float]:
        return self._zero

    def _velocity_const_mean(self, t_s: float) -> tuple[float, float, float]:
        return self._mean

    def _velocity_gust(self, t_s: float) -> tuple[float, float, float]:
        tau = t_s - self._t0
        if tau < 0.0 or tau > self._dur:
            return self._mean
        f = 1.0 - math.cos(self._omega * tau)
        m, h = self._mean, self._half_peak
        return (m[0] + h[0] * f, m[1] + h[1] * f, m[2] + h[2] * f)

    def _velocity_turbulence(self, t_s: float) -> tuple[float, float, float]:
        k = int(t_s * self._inv_dt + 1e-6)
        if k > self._k:
            self._advance(k)
        return self._out

    def __repr__(self) -> str:
        return f"Wind(kind={self.kind!r}, dt_s={self.dt_s})"


for _impl in (Wind._velocity_const_zero, Wind._velocity_const_mean, Wind._velocity_gust,
              Wind._velocity_turbulence):
    _impl.__doc__ = Wind.velocity_ned.__doc__
del _impl
