"""Typed samples, estimates, references and control outputs (frozen dataclasses, SI units).

Timestamps are integer microseconds (``t_us``) on the autopilot's (or simulator's) clock.
Frames: NED world, FRD body, ZYX Euler angles (see :mod:`flightctl.frames`).
"""

from __future__ import annotations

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
