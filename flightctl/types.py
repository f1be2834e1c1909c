"""Typed samples, estimates, references, control outputs and setpoints (frozen dataclasses, SI units).

Timestamps are integer microseconds (``t_us``) on the autopilot's (or simulator's) clock.
Frames: NED world, FRD body, ZYX Euler angles (see :mod:`flightctl.frames`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Gyro [rad/s, FRD] and accelerometer specific force [m/s^2, FRD; (0, 0, -g) at rest]."""

    t_us: int
    gyro_frd_rad_s: tuple
    accel_frd_m_s2: tuple


@dataclass(frozen=True, slots=True)
class MagSample:
    """Magnetometer field [gauss, FRD] (any consistent unit: only its direction is used)."""

    t_us: int
    mag_frd_gauss: tuple


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """AHRS attitude: ZYX Euler (roll, pitch, yaw) [rad], yaw in (-pi, pi]."""

    t_us: int
    euler_rad: tuple


@dataclass(frozen=True, slots=True)
class PositionSample:
    """Horizontal position fix (north, east) [m, NED]."""

    t_us: int
    north_m: float
    east_m: float


@dataclass(frozen=True, slots=True)
class BaroSample:
    """Barometric altitude h [m, up positive; down = -h]."""

    t_us: int
    alt_m: float


@dataclass(frozen=True, slots=True)
class Estimate:
    """State the controller uses (estimate or raw measurement).

    pos_ned_m, vel_ned_m_s : NED [m], [m/s]; accel_dist_ned_m_s2 : estimated unmodelled
    acceleration w (NED) [m/s^2], zeros when the estimator has none; euler_rad : ZYX [rad];
    euler_rates_rad_s : (phi_dot, theta_dot, psi_dot) [rad/s]; thrust_scale : estimated true thrust per mass
    over the design model's, k [-] (1 when the estimator has none; :mod:`flightctl.estimation.thrust_scale`).
    """

    t_us: int
    pos_ned_m: tuple
    vel_ned_m_s: tuple
    accel_dist_ned_m_s2: tuple
    euler_rad: tuple
    euler_rates_rad_s: tuple
    thrust_scale: float = 1.0


@dataclass(frozen=True, slots=True)
class Reference:
    """Guidance output at one time.

    pos/vel/acc_ned : reference trajectory (NED) [m, m/s, m/s^2]; yaw_rad : heading psi_d [rad];
    tilt_ff_rad : (roll, pitch) the reference acceleration implies [rad], with its first and second
    time derivatives tilt_rate_ff_rad_s [rad/s] and tilt_accel_ff_rad_s2 [rad/s^2];
    phase : 'goto' | 'land'; idle : motors to idle (landed at the end of a landing);
    yaw_rate_rad_s, yaw_accel_rad_s2 : psi_d's first and second time derivatives [rad/s, rad/s^2]
    (non-zero only while the heading turns from the vehicle's to the profile's).
    """

    pos_ned_m: tuple
    vel_ned_m_s: tuple
    acc_ned_m_s2: tuple
    yaw_rad: float
    tilt_ff_rad: tuple
    tilt_rate_ff_rad_s: tuple
    tilt_accel_ff_rad_s2: tuple
    phase: str
    landing: bool
    yaw_rate_rad_s: float = 0.0
    yaw_accel_rad_s2: float = 0.0


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """Controller output: U1 thrust [N], U2..U4 FRD torques [N m], desired attitude [rad], and the
    virtual angular accelerations nu_phi, nu_theta, nu_psi [rad/s^2] (for the rate-mode mapping)."""

    u1_n: float
    u2_nm: float
    u3_nm: float
    u4_nm: float
    euler_des_rad: tuple
    nu_att_rad_s2: tuple
    idle: bool


class SetpointError(ValueError):
    """A setpoint is malformed (missing field, non-finite value, bad length, not a unit quaternion)."""


def _finite(values, what: str) -> None:
    """Raise SetpointError unless every value converts to a finite float."""
    isfinite = math.isfinite
    for v in values:
        if not isfinite(float(v)):
            raise SetpointError(f"{what} must be finite, got {tuple(float(v) for v in values)}")


def _vector(values, n: int, what: str, kind: str) -> None:
    """Raise SetpointError unless ``values`` holds n finite numbers."""
    if values is None:
        raise SetpointError(f"a {kind!r} setpoint needs {what}")
    if len(values) != n:
        raise SetpointError(f"{what} needs {n} values, got {values}")
    _finite(values, what)


def _thrust(thrust, kind: str) -> None:
    if thrust is None:
        raise SetpointError(f"a {kind!r} setpoint needs thrust_norm")
    _finite((thrust,), "thrust_norm")


# One type per kind of setpoint: a field another kind uses cannot be given (the constructor has no such
# argument), and each checks its own fields. ``kind`` is the class's name for the kind, as ``--output`` spells it.
@dataclass(frozen=True, slots=True)
class RatesSetpoint:
    """Body rates and collective thrust: SET_ATTITUDE_TARGET with type_mask 128 (attitude ignored).

    Attributes
    ----------
    t_us : int
        Companion time of the tick that produced it [us] (sent as time_boot_ms).
    body_rates_frd_rad_s : tuple of 3 float
        (p, q, r) body-rate setpoint, FRD [rad/s].
    thrust_norm : float
        Normalised collective thrust in [0, 1] [-].

    Raises
    ------
    SetpointError
        If a field is missing, has the wrong length or is not finite.
    """

    kind: ClassVar[str] = "rates"
    t_us: int
    body_rates_frd_rad_s: tuple
    thrust_norm: float

    def __post_init__(self) -> None:
        rates, thrust = self.body_rates_frd_rad_s, self.thrust_norm
        # the per-tick case first, in one pass (anything else takes the checks below, which name what is wrong)
        if rates is not None and thrust is not None and len(rates) == 3:
            isfinite = math.isfinite
            p, q, r = rates
            try:
                if isfinite(float(p)) and isfinite(float(q)) and isfinite(float(r)) and isfinite(float(thrust)):
                    return
            except (TypeError, ValueError):
                pass
        _vector(rates, 3, "body_rates_frd_rad_s", self.kind)
        _thrust(thrust, self.kind)


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """Attitude quaternion and collective thrust: SET_ATTITUDE_TARGET with type_mask 7 (rates ignored), or 3
    with a body yaw-rate feed-forward.

    Attributes
    ----------
    t_us : int
        Companion time of the tick that produced it [us] (sent as time_boot_ms).
    q_wxyz : tuple of 4 float
        Attitude setpoint (w, x, y, z), FRD body -> NED, unit norm.
    thrust_norm : float
        Normalised collective thrust in [0, 1] [-].
    yaw_rate_ff_rad_s : float or None
        Body yaw-rate feed-forward [rad/s]; None = not sent (type_mask 7).

    Raises
    ------
    SetpointError
        If a field is missing, has the wrong length, is not finite, or the quaternion is not a unit one.
    """

    kind: ClassVar[str] = "attitude"
    t_us: int
    q_wxyz: tuple
    thrust_norm: float
    yaw_rate_ff_rad_s: float | None = None

    def __post_init__(self) -> None:
        q = self.q_wxyz
        _vector(q, 4, "q_wxyz", self.kind)
        w, x, y, z = (float(c) for c in q)
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(norm - 1.0) > 1e-6:
            raise SetpointError(f"q_wxyz must be a unit quaternion, got norm {norm}")
        _thrust(self.thrust_norm, self.kind)
        if self.yaw_rate_ff_rad_s is not None:
            _finite((self.yaw_rate_ff_rad_s,), "yaw_rate_ff_rad_s")


@dataclass(frozen=True, slots=True)
class ActuatorSetpoint:
    """Normalised actuator controls: SET_ACTUATOR_CONTROL_TARGET, group 0.

    Attributes
    ----------
    t_us : int
        Companion time of the tick that produced it [us] (sent as time_usec).
    controls : tuple of 8 float
        Roll, pitch, yaw in [-1, 1], throttle in [0, 1], then four zeros.

    Raises
    ------
    SetpointError
        If the controls are missing, not 8 values or not finite.
    """

    kind: ClassVar[str] = "actuator"
    t_us: int
    controls: tuple

    def __post_init__(self) -> None:
        _vector(self.controls, 8, "controls", self.kind)


#: a setpoint of any kind (for annotations and ``isinstance``)
Setpoint = RatesSetpoint | AttitudeSetpoint | ActuatorSetpoint
#: the setpoint type of each kind, by the name ``--output`` gives it
SETPOINT_TYPES = {t.kind: t for t in (RatesSetpoint, AttitudeSetpoint, ActuatorSetpoint)}
SETPOINT_KINDS = tuple(SETPOINT_TYPES)
