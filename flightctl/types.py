"""Typed samples, estimates, references and control outputs (frozen dataclasses, SI units).

Timestamps are integer microseconds (``t_us``) on the autopilot's (or simulator's) clock.
Frames: NED world, FRD body, ZYX Euler angles (see :mod:`flightctl.frames`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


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
    euler_rates_rad_s : (phi_dot, theta_dot, psi_dot) [rad/s].
    """

    t_us: int
    pos_ned_m: tuple
    vel_ned_m_s: tuple
    accel_dist_ned_m_s2: tuple
    euler_rad: tuple
    euler_rates_rad_s: tuple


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


SETPOINT_KINDS = ("rates", "attitude", "actuator")


class SetpointError(ValueError):
    """A setpoint is malformed (wrong kind, missing field, non-finite value, bad length)."""


def _finite(values, what: str) -> None:
    """Raise SetpointError unless every value converts to a finite float."""
    isfinite = math.isfinite
    for v in values:
        if not isfinite(float(v)):
            raise SetpointError(f"{what} must be finite, got {tuple(float(v) for v in values)}")


#: the fields each kind needs
_NEEDS = {"rates": ("body_rates_frd_rad_s", "thrust_norm"), "attitude": ("q_wxyz", "thrust_norm"),
          "actuator": ("controls",)}


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One setpoint for the autopilot, in MAVLink units and frames.

    Attributes
    ----------
    kind : {'rates', 'attitude', 'actuator'}
        'rates' and 'attitude' become SET_ATTITUDE_TARGET, 'actuator' SET_ACTUATOR_CONTROL_TARGET.
    t_us : int
        Companion time of the tick that produced it [us] (sent as time_boot_ms / time_usec).
    body_rates_frd_rad_s : tuple of 3 float or None
        (p, q, r) body-rate setpoint, FRD [rad/s]; required for 'rates'.
    q_wxyz : tuple of 4 float or None
        Attitude setpoint quaternion (w, x, y, z), FRD body -> NED, unit norm; required for 'attitude'.
    yaw_rate_ff_rad_s : float or None
        Body yaw-rate feed-forward for 'attitude' [rad/s]; None = not sent (type_mask 7).
    thrust_norm : float or None
        Normalised collective thrust in [0, 1]; required for 'rates' and 'attitude'.
    controls : tuple of 8 float or None
        SET_ACTUATOR_CONTROL_TARGET group 0 controls (roll, pitch, yaw in [-1, 1], throttle in [0, 1],
        then four zeros); required for 'actuator'.

    Raises
    ------
    SetpointError
        If the kind is unknown, a required field is missing or any value is not finite.
    """

    kind: str
    t_us: int
    body_rates_frd_rad_s: tuple | None = None
    q_wxyz: tuple | None = None
    yaw_rate_ff_rad_s: float | None = None
    thrust_norm: float | None = None
    controls: tuple | None = None

    def __post_init__(self) -> None:
        if self.kind == "rates" and self.q_wxyz is None and self.yaw_rate_ff_rad_s is None and self.controls is None:
            # the per-tick kind: rates and thrust present and finite (anything else takes the checks below,
            # which name what is wrong)
            rates, thrust = self.body_rates_frd_rad_s, self.thrust_norm
            if rates is not None and thrust is not None and len(rates) == 3:
                isfinite = math.isfinite
                p, q, r = rates
                try:
                    if isfinite(float(p)) and isfinite(float(q)) and isfinite(float(r)) and isfinite(float(thrust)):
                        return
                except (TypeError, ValueError):
                    pass
        need = _NEEDS.get(self.kind) if isinstance(self.kind, str) else None
        if need is None:
            raise SetpointError(f"setpoint kind must be one of {SETPOINT_KINDS}, got {self.kind!r}")
        for name in need:
            if getattr(self, name) is None:
                raise SetpointError(f"a {self.kind!r} setpoint needs {name}")
        rates, q, ff, thrust, controls = (self.body_rates_frd_rad_s, self.q_wxyz, self.yaw_rate_ff_rad_s,
                                          self.thrust_norm, self.controls)
        if rates is not None:
            if len(rates) != 3:
                raise SetpointError(f"body_rates_frd_rad_s needs 3 values, got {rates}")
            _finite(rates, "body_rates_frd_rad_s")
        if q is not None:
            if len(q) != 4:
                raise SetpointError(f"q_wxyz needs 4 values, got {q}")
            _finite(q, "q_wxyz")
            w, x, y, z = (float(c) for c in q)
            norm = math.sqrt(w * w + x * x + y * y + z * z)
            if abs(norm - 1.0) > 1e-6:
                raise SetpointError(f"q_wxyz must be a unit quaternion, got norm {norm}")
        if ff is not None:
            _finite((ff,), "yaw_rate_ff_rad_s")
        if thrust is not None:
            _finite((thrust,), "thrust_norm")
        if controls is not None:
            if len(controls) != 8:
                raise SetpointError(f"controls needs 8 values, got {len(controls)}")
            _finite(controls, "controls")
