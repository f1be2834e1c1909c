"""Sensor measurement models of the simulator: true state in, noisy measurement out.

Every sensor is ``measurement = truth + bias + sigma * n``, ``n ~ N(0, 1)`` white and independent
per axis and per sample, with ``sigma = noise_std * noise_scale`` (``noise_scale`` is the study's
``--noise-scale`` option; the bias is not scaled). Parameters come from ``params/sensors.yaml``.

===============  =====================================  =======================================
sensor           measured quantity                      frame / units
===============  =====================================  =======================================
gyro             body rates p, q, r                     FRD [rad/s]
accelerometer    specific force f = R^T (a - g e_z)     FRD [m/s^2] (at rest level: (0, 0, -g))
attitude         roll, pitch, yaw (ZYX Euler)           [rad]; yaw wrapped to (-pi, pi]
barometer        altitude h = -z                        [m], up positive
position         north, east                            NED [m]
===============  =====================================  =======================================

``R = Rz(psi) Ry(theta) Rx(phi)`` rotates FRD body vectors into NED. The accelerometer's specific
force is computed by the caller (e.g. with :func:`specific_force_frd`, or the ground-reaction value
while on the ground) and passed in.

Random streams
--------------
:meth:`SensorSuite.from_config` spawns exactly five children of the caller's generator
(``rng.spawn(5)``), one per sensor in the fixed order :data:`SENSOR_NAMES`, whether or not a
sensor is enabled; each child is split again (``spawn(2)``) into a *noise* stream and a *fault*
stream. A sensor's noise therefore depends only on the seed, its own sigma and how many samples it
has taken: enabling/disabling another sensor, changing another sensor's sigma or rate, or turning
on fault injection does not change it. Noise is pre-drawn in blocks of about 4096 normals and
consumed as plain Python floats (deterministic for a given seed). The caller's generator state is
not advanced by the spawning.

Scheduling
----------
A sensor at ``rate_hz`` inside a physics loop at ``physics_rate_hz`` is sampled every
``N = physics_rate_hz / rate_hz`` ticks, at ticks 0, N, 2N, ...; ``N`` must be a whole number
(ValueError otherwise) and the test is the integer ``tick_index % N == 0`` (no float drift).
The sampling methods themselves do not check the schedule.

Fault hooks
-----------
Per sensor ``dropout_prob`` (the sample is lost: the method returns ``None``), ``spike_prob`` and
``spike_magnitude`` (an outlier: every axis of the sample gets ``+-spike_magnitude`` with a random
sign, in the sensor's units). All default to 0 and come from constructor keywords or
:meth:`SensorSuite.set_fault`, never from the yaml. Fault decisions use the fault stream only,
and a sample's noise is drawn whether or not it is dropped, so faults never shift the noise
sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from flightctl.frames import wrap_pi

__all__ = ["SENSOR_NAMES", "SensorSpec", "SensorSuite", "specific_force_frd", "wrap_pi"]

#: Sensor names, in the fixed order their random streams are spawned.
SENSOR_NAMES = ("gyro", "accelerometer", "attitude", "barometer", "position")

_DIMS = {"gyro": 3, "accelerometer": 3, "attitude": 3, "barometer": 1, "position": 2}
_BLOCK = 4096


def specific_force_frd(
    accel_ned_m_s2: Sequence[float], euler_rad: Sequence[float], g_m_s2: float
) -> tuple[float, float, float]:
    """Specific force in the body frame, ``f = R^T (a - g e_z)``.

    Parameters
    ----------
    accel_ned_m_s2 : sequence of 3 float
        Inertial acceleration of the body, NED [m/s^2].
    euler_rad : sequence of 3 float
        Roll phi, pitch theta, yaw psi (ZYX; ``R = Rz(psi) Ry(theta) Rx(phi)``, FRD -> NED) [rad].
    g_m_s2 : float
        Gravity magnitude [m/s^2] (gravity is ``+g e_z`` in NED).

    Returns
    -------
    tuple of 3 float
        Specific force, FRD [m/s^2]; ``(0, 0, -g)`` at rest and level, zero in free fall.
    """
    ax, ay, az = accel_ned_m_s2
    az -= g_m_s2
    phi, theta, psi = euler_rad
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    sps, cps = math.sin(psi), math.cos(psi)
    # Rotate by Rz^T, then Ry^T, then Rx^T (R^T = Rx^T Ry^T Rz^T).
    x1 = cps * ax + sps * ay
    y1 = -sps * ax + cps * ay
    x2 = cth * x1 - sth * az
    z2 = sth * x1 + cth * az
    return (x2, cph * y1 + sph * z2, -sph * y1 + cph * z2)


@dataclass(frozen=True)
class SensorSpec:
    """Static parameters of one sensor.

    Attributes
    ----------
    noise_std : float
        White-noise standard deviation per axis, before ``noise_scale`` [sensor units].
    bias : tuple of float
        Constant bias per axis [sensor units] (3 for gyro/accelerometer/attitude, 1 for the
        barometer, 2 for position).
    rate_hz : float
        Sample rate [Hz]; must divide the physics rate.
    """

    noise_std: float
    bias: tuple[float, ...]
    rate_hz: float


def _get(cfg, key, default=None):
    if isinstance(cfg, Mapping):
        return cfg.get(key, default)
    return getattr(cfg, key, default)


class _Channel:
    """Mutable per-sensor state: effective sigma, bias, noise buffer and fault settings."""

    __slots__ = (
        "name", "dim", "sigma", "bias", "rate_hz", "noise_rng", "fault_rng", "buf", "i", "n",
        "ubuf", "ui", "dropout_prob", "spike_prob", "spike_magnitude", "faulty",
    )

    def __init__(self, name: str, spec: SensorSpec, noise_scale: float, rng: np.random.Generator):
        self.name = name
        self.dim = _DIMS[name]
        self.sigma = float(spec.noise_std) * float(noise_scale)
        self.bias = tuple(float(b) for b in spec.bias)
        self.rate_hz = float(spec.rate_hz)
        self.noise_rng, self.fault_rng = rng.spawn(2)
        self.n = _BLOCK - _BLOCK % self.dim  # whole samples per block
        self.buf: list[float] = []
        self.i = self.n  # empty: refill on first use
        self.ubuf: list[float] = []
        self.ui = 0
        self.dropout_prob = 0.0
        self.spike_prob = 0.0
        self.spike_magnitude = 0.0
        self.faulty = False

    def refill(self) -> None:
        self.buf = self.noise_rng.standard_normal(self.n).tolist()
        self.i = 0

    def uniforms(self, count: int) -> list[float]:
        i = self.ui
        if i + count > len(self.ubuf):
            self.ubuf = self.fault_rng.random(_BLOCK - _BLOCK % count).tolist()
            i = 0
        self.ui = i + count
        return self.ubuf[i : i + count]

    def apply_faults(self, out):
        """Dropout -> None; spike -> +-magnitude per axis. Draws 2 + dim uniforms per sample."""
        u = self.uniforms(2 + self.dim)
        if u[0] < self.dropout_prob:
            return None
        if u[1] < self.spike_prob:
            m = self.spike_magnitude
            if self.dim == 1:
                return out + (m if u[2] < 0.5 else -m)
            return tuple(v + (m if s < 0.5 else -m) for v, s in zip(out, u[2:]))
        return out


def _disabled(name: str):
    def method(*_args, **_kwargs):
        raise RuntimeError(f"sensor {name!r} is disabled in this SensorSuite")

    return method


class SensorSuite:
    """The simulator's sensors (gyro, accelerometer, attitude, barometer, position).

    Build it with :meth:`from_config`. See the module docstring for the models, the random
    streams, scheduling and fault hooks.

    Parameters
    ----------
    specs : mapping of str to SensorSpec or None
        Parameters per sensor name (:data:`SENSOR_NAMES`); a missing or ``None`` entry disables
        that sensor (its method raises RuntimeError and :meth:`is_due` is always False).
    rng : numpy.random.Generator
        Seeded generator; exactly five children are spawned from it (see the module docstring).
    noise_scale : float, optional
        Multiplies every noise standard deviation (>= 0). Default 1.
    dropout_prob, spike_prob, spike_magnitude : float or mapping of str to float, optional
        Fault hooks: one value for all sensors, or per sensor name. Default 0 (no faults).
        ``spike_magnitude`` is in each sensor's units.
    """

    def __init__(
        self,
        specs: Mapping[str, SensorSpec | None],
        rng: np.random.Generator,
        noise_scale: float = 1.0,
        *,
        dropout_prob: float | Mapping[str, float] | None = None,
        spike_prob: float | Mapping[str, float] | None = None,
        spike_magnitude: float | Mapping[str, float] | None = None,
    ) -> None:
        noise_scale = float(noise_scale)
        if not (noise_scale >= 0.0 and math.isfinite(noise_scale)):
            raise ValueError(f"noise_scale must be finite and >= 0, got {noise_scale}")
        unknown = set(specs) - set(SENSOR_NAMES)
        if unknown:
            raise ValueError(f"unknown sensor name(s) {sorted(unknown)}; expected {SENSOR_NAMES}")
        self.noise_scale = noise_scale
        children = _spawn(rng, len(SENSOR_NAMES))
        self._channels: dict[str, _Channel] = {}
        for name, child in zip(SENSOR_NAMES, children):
            spec = specs.get(name)
            if spec is None:
                setattr(self, name, _disabled(name))
                continue
            _validate_spec(name, spec)
            self._channels[name] = _Channel(name, spec, noise_scale, child)
        ch = self._channels
        self._gyro = ch.get("gyro")
        self._acc = ch.get("accelerometer")
        self._att = ch.get("attitude")
        self._baro = ch.get("barometer")
        self._pos = ch.get("position")
        self._period_cache: dict[tuple[str, float], int] = {}
        for name in self._channels:
            self.set_fault(
                name,
                dropout_prob=_per_sensor(dropout_prob, name),
                spike_prob=_per_sensor(spike_prob, name),
                spike_magnitude=_per_sensor(spike_magnitude, name),
            )

    @classmethod
    def from_config(
        cls,
        sensors_cfg,
        rng: np.random.Generator,
        noise_scale: float = 1.0,
        *,
        disabled: Sequence[str] = (),
        dropout_prob: float | Mapping[str, float] | None = None,
        spike_prob: float | Mapping[str, float] | None = None,
        spike_magnitude: float | Mapping[str, float] | None = None,
    ) -> "SensorSuite":
        """Build the suite from ``params/sensors.yaml``.

        Parameters
        ----------
        sensors_cfg : object
            Config with one attribute (or key) per sensor name, each having ``noise_std``
            [sensor units], ``bias`` (sequence) [sensor units] and ``rate_hz`` [Hz]. A missing or
            ``None`` sensor is disabled.
        rng : numpy.random.Generator
            Seeded generator (five children are spawned; its state is not advanced).
        noise_scale : float, optional
            Multiplies every noise standard deviation. Default 1.
        disabled : sequence of str, optional
            Sensor names to disable even if configured.
        dropout_prob, spike_prob, spike_magnitude : float or mapping, optional
            Fault hooks (see the class docstring). Default none.

        Returns
        -------
        SensorSuite
        """
        bad = set(disabled) - set(SENSOR_NAMES)
        if bad:
            raise ValueError(f"unknown sensor name(s) to disable {sorted(bad)}")
        specs: dict[str, SensorSpec | None] = {}
        for name in SENSOR_NAMES:
            sub = _get(sensors_cfg, name)
            if sub is None or name in disabled:
                specs[name] = None
                continue
            bias = _get(sub, "bias", (0.0,) * _DIMS[name])
            if isinstance(bias, (int, float)):
                bias = (bias,)
            specs[name] = SensorSpec(
                noise_std=float(_get(sub, "noise_std", 0.0)),
                bias=tuple(float(b) for b in bias),
                rate_hz=float(_get(sub, "rate_hz")),
            )
        return cls(specs, rng, noise_scale, dropout_prob=dropout_prob, spike_prob=spike_prob,
                   spike_magnitude=spike_magnitude)

    # ------------------------------------------------------------------ configuration
    @property
    def enabled(self) -> tuple[str, ...]:
        """Names of the enabled sensors, in :data:`SENSOR_NAMES` order."""
        return tuple(n for n in SENSOR_NAMES if n in self._channels)

    def rate_hz(self, name: str) -> float:
        """Sample rate of sensor ``name`` [Hz]."""
        return self._channel(name).rate_hz

    def noise_std(self, name: str) -> float:
        """Effective noise standard deviation of ``name`` (``noise_std * noise_scale``) [units]."""
        return self._channel(name).sigma

    def bias(self, name: str) -> tuple[float, ...]:
        """Constant bias of ``name`` per axis [sensor units]."""
        return self._channel(name).bias

    def set_fault(
        self,
        name: str,
        *,
        dropout_prob: float | None = None,
        spike_prob: float | None = None,
        spike_magnitude: float | None = None,
    ) -> None:
        """Set the fault hooks of one sensor (``None`` leaves a value unchanged).

        Parameters
        ----------
        name : str
            Sensor name.
        dropout_prob : float, optional
            Probability in [0, 1] that a sample is lost (the method returns ``None``).
        spike_prob : float, optional
            Probability in [0, 1] that a sample is an outlier.
        spike_magnitude : float, optional
            Outlier size added with a random sign to every axis [sensor units], >= 0.
        """
        c = self._channel(name)
        for key, val in (("dropout_prob", dropout_prob), ("spike_prob", spike_prob)):
            if val is not None:
                val = float(val)
                if not 0.0 <= val <= 1.0:
                    raise ValueError(f"{name}.{key} must be in [0, 1], got {val}")
                setattr(c, key, val)
        if spike_magnitude is not None:
            spike_magnitude = float(spike_magnitude)
            if not (spike_magnitude >= 0.0 and math.isfinite(spike_magnitude)):
                raise ValueError(f"{name}.spike_magnitude must be finite and >= 0")
            c.spike_magnitude = spike_magnitude
        c.faulty = c.dropout_prob > 0.0 or c.spike_prob > 0.0

    def _channel(self, name: str) -> _Channel:
        try:
            return self._channels[name]
        except KeyError:
            if name in SENSOR_NAMES:
                raise RuntimeError(f"sensor {name!r} is disabled in this SensorSuite") from None
            raise ValueError(f"unknown sensor {name!r}; expected one of {SENSOR_NAMES}") from None

    # ------------------------------------------------------------------ scheduling
    def ticks_per_sample(self, name: str, physics_rate_hz: float) -> int:
        """Physics ticks between two samples of ``name``.

        Parameters
        ----------
        name : str
            Sensor name.
        physics_rate_hz : float
            Physics (truth integration) rate [Hz].

        Returns
        -------
        int
            ``physics_rate_hz / rate_hz`` (>= 1).

        Raises
        ------
        ValueError
            If the sensor rate does not divide the physics rate (or exceeds it).
        """
        key = (name, physics_rate_hz)
        n = self._period_cache.get(key)
        if n is None:
            rate = self._channel(name).rate_hz
            ratio = float(physics_rate_hz) / rate
            n = int(round(ratio))
            if n < 1 or abs(ratio - n) > 1e-9 * n:
                raise ValueError(
                    f"sensor {name!r} rate {rate:g} Hz does not divide the physics rate "
                    f"{float(physics_rate_hz):g} Hz (ratio {ratio:g} is not a whole number >= 1)"
                )
            self._period_cache[key] = n
        return n

    def check_rates(self, physics_rate_hz: float) -> dict[str, int]:
        """Validate every enabled sensor's rate against the physics rate.

        Parameters
        ----------
        physics_rate_hz : float
            Physics rate [Hz].

        Returns
        -------
        dict of str to int
            Ticks per sample for each enabled sensor.

        Raises
        ------
        ValueError
            If any sensor rate does not divide the physics rate.
        """
        return {n: self.ticks_per_sample(n, physics_rate_hz) for n in self._channels}

    def is_due(self, name: str, tick_index: int, physics_rate_hz: float) -> bool:
        """Whether sensor ``name`` samples at physics tick ``tick_index``.

        Parameters
        ----------
        name : str
            Sensor name; a disabled sensor is never due.
        tick_index : int
            Physics tick counter, 0 at the start [-].
        physics_rate_hz : float
            Physics rate [Hz].

        Returns
        -------
        bool
            ``tick_index % ticks_per_sample == 0`` (due at tick 0, N, 2N, ...).

        Raises
        ------
        ValueError
            If the sensor rate does not divide the physics rate.
        """
        n = self._period_cache.get((name, physics_rate_hz))
        if n is None:
            if name not in self._channels and name in SENSOR_NAMES:
                return False
            n = self.ticks_per_sample(name, physics_rate_hz)
        return tick_index % n == 0

    # ------------------------------------------------------------------ measurements
    def gyro(self, rates_frd_rad_s: Sequence[float]) -> tuple[float, float, float] | None:
        """Gyro sample: true body rates + bias + noise.

        Parameters
        ----------
        rates_frd_rad_s : sequence of 3 float
            True body angular rates p, q, r, FRD [rad/s].

        Returns
        -------
        tuple of 3 float or None
            Measured rates, FRD [rad/s]; ``None`` if the sample dropped out.
        """
        c = self._gyro
        i = c.i
        if i >= c.n:
            c.refill()
            i = 0
        b = c.buf
        c.i = i + 3
        s = c.sigma
        bx, by, bz = c.bias
        out = (rates_frd_rad_s[0] + bx + s * b[i], rates_frd_rad_s[1] + by + s * b[i + 1],
               rates_frd_rad_s[2] + bz + s * b[i + 2])
        if c.faulty:
            return c.apply_faults(out)
        return out

    def accelerometer(
        self, specific_force_frd_m_s2: Sequence[float]
    ) -> tuple[float, float, float] | None:
        """Accelerometer sample: true specific force + bias + noise.

        Parameters
        ----------
        specific_force_frd_m_s2 : sequence of 3 float
            True specific force ``f = R^T (a - g e_z)``, FRD [m/s^2] (see
            :func:`specific_force_frd`; the caller passes the ground-reaction value on the ground).

        Returns
        -------
        tuple of 3 float or None
            Measured specific force, FRD [m/s^2]; ``None`` if the sample dropped out.
        """
        c = self._acc
        i = c.i
        if i >= c.n:
            c.refill()
            i = 0
        b = c.buf
        c.i = i + 3
        s = c.sigma
        bx, by, bz = c.bias
        f = specific_force_frd_m_s2
        out = (f[0] + bx + s * b[i], f[1] + by + s * b[i + 1], f[2] + bz + s * b[i + 2])
        if c.faulty:
            return c.apply_faults(out)
        return out

    def attitude(self, euler_rad: Sequence[float]) -> tuple[float, float, float] | None:
        """Attitude sample: true ZYX Euler angles + bias + noise, yaw wrapped to (-pi, pi].

        Parameters
        ----------
        euler_rad : sequence of 3 float
            True roll phi, pitch theta, yaw psi (ZYX, FRD -> NED) [rad].

        Returns
        -------
        tuple of 3 float or None
            Measured (roll, pitch, yaw) [rad]; roll and pitch are not wrapped; ``None`` if the
            sample dropped out.
        """
        c = self._att
        i = c.i
        if i >= c.n:
            c.refill()
            i = 0
        b = c.buf
        c.i = i + 3
        s = c.sigma
        bx, by, bz = c.bias
        e = euler_rad
        out = (e[0] + bx + s * b[i], e[1] + by + s * b[i + 1],
               wrap_pi(e[2] + bz + s * b[i + 2]))
        if c.faulty:
            out = c.apply_faults(out)
            if out is not None:
                out = (out[0], out[1], wrap_pi(out[2]))
        return out

    def barometer(self, alt_m: float) -> float | None:
        """Barometric altitude sample: true altitude + bias + noise.

        Parameters
        ----------
        alt_m : float
            True altitude h = -z_NED [m], up positive.

        Returns
        -------
        float or None
            Measured altitude [m], up positive; ``None`` if the sample dropped out.
        """
        c = self._baro
        i = c.i
        if i >= c.n:
            c.refill()
            i = 0
        c.i = i + 1
        out = alt_m + c.bias[0] + c.sigma * c.buf[i]
        if c.faulty:
            return c.apply_faults(out)
        return out

    def position(self, north_m: float, east_m: float) -> tuple[float, float] | None:
        """Horizontal position sample: true north/east + bias + noise.

        Parameters
        ----------
        north_m : float
            True north position, NED [m].
        east_m : float
            True east position, NED [m].

        Returns
        -------
        tuple of 2 float or None
            Measured (north, east), NED [m]; ``None`` if the sample dropped out.
        """
        c = self._pos
        i = c.i
        if i >= c.n:
            c.refill()
            i = 0
        b = c.buf
        c.i = i + 2
        s = c.sigma
        bn, be = c.bias
        out = (north_m + bn + s * b[i], east_m + be + s * b[i + 1])
        if c.faulty:
            return c.apply_faults(out)
        return out


def _spawn(rng: np.random.Generator, n: int) -> list[np.random.Generator]:
    """``n`` independent children of ``rng`` (``rng.spawn``), without advancing its state.

    Falls back to seeding from ``rng``'s output if it was not created from a SeedSequence.
    """
    try:
        return rng.spawn(n)
    except (TypeError, AttributeError, ValueError):
        seed = rng.integers(0, 2**63 - 1, size=4).tolist()
        return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def _per_sensor(value, name: str):
    if value is None:
        return None
    if isinstance(value, Mapping):
        bad = set(value) - set(SENSOR_NAMES)
        if bad:
            raise ValueError(f"unknown sensor name(s) in fault settings: {sorted(bad)}")
        return value.get(name)
    return value


def _validate_spec(name: str, spec: SensorSpec) -> None:
    dim = _DIMS[name]
    if len(spec.bias) != dim:
        raise ValueError(f"{name}.bias must have {dim} component(s), got {len(spec.bias)}")
    if not (spec.noise_std >= 0.0 and math.isfinite(spec.noise_std)):
        raise ValueError(f"{name}.noise_std must be finite and >= 0, got {spec.noise_std}")
    if not (spec.rate_hz > 0.0 and math.isfinite(spec.rate_hz)):
        raise ValueError(f"{name}.rate_hz must be a positive finite rate [Hz], got {spec.rate_hz}")
