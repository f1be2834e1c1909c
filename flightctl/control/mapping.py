"""U1..U4 -> MAVLink setpoints: thrust normalisation, rate, attitude and actuator modes (docs/model.md §10).

MAVLink's local frame is NED and its body frame FRD, so the controller's quantities are used without
sign changes (docs/model.md §10). Four pieces, all pure functions of their arguments:

* **(a) thrust** ``thrust = U1 * hover / (m g)``, linear through 0, so that m g maps to the hover thrust.
  The hover thrust is *calibrated*, and :class:`ThrustCalibration` records where it came from
  (``'MPC_THR_HOVER param'``, ``'measured in hover'`` or ``'model m g / U1_max'``) so the companion can
  say which one it used. With the model source, hover = m g / U1_max and the map is exactly U1 / U1_max.
* **(b) rate mode** ``omega_sp = omega_hat + alpha_cmd * Ts / (1 - exp(-Ts / tau_rate))`` with
  ``alpha_cmd = J^-1 (U_{2..4} - omega x J omega + tau_g)`` (:func:`body_rate_setpoint`). For an
  autopilot rate loop that behaves as ``omega_dot = (omega_sp - omega) / tau_rate``, holding omega_sp
  over one tick Ts moves omega from omega_hat to exactly ``omega_hat + alpha_cmd Ts``.
* **(c) attitude mode** quaternion (w, x, y, z) of (phi_d, theta_d, psi_d), ZYX, FRD -> NED, with an
  optional yaw-rate feed-forward (:func:`attitude_setpoint`).
* **(d) actuator mode** ``[U2/U2_max, U3/U3_max, U4/U4_max, U1/U1_max, 0, 0, 0, 0]``, torques clipped
  to [-1, 1] and throttle to [0, 1] (:func:`actuator_controls`).

:func:`clamp_setpoint` then applies the safety clamps (thrust range, tilt, body rates) and reports
which fired. Paper: Darwito & Agustina (2023), J. Intell. Syst. Control 2(2):70-81, corrected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from flightctl.frames import euler_to_quaternion, quaternion_to_euler
from flightctl.types import ActuatorSetpoint, AttitudeSetpoint, RatesSetpoint, Setpoint, SetpointError  # noqa: F401

THRUST_SOURCES = ("MPC_THR_HOVER param", "measured in hover", "model m g / U1_max", "MOT_THST_HOVER param")


# ------------------------------------------------------------------------------------- (a) thrust
def thrust_normalized(u1_n: float, hover_thrust_norm: float, mass_kg: float, g: float) -> float:
    """Normalised thrust in [0, 1] for a collective thrust U1 (docs/model.md §10a).

    The map is linear through 0 and sends m g to ``hover_thrust_norm``:
    ``thrust = clip(U1 * hover_thrust_norm / (m g), 0, 1)``.

    Parameters
    ----------
    u1_n : float
        Collective thrust magnitude U1 [N] (along -z_b).
    hover_thrust_norm : float
        Normalised thrust that holds hover, in (0, 1) [-].
    mass_kg : float
        Vehicle mass m [kg].
    g : float
        Gravitational acceleration [m/s^2].

    Returns
    -------
    float
        Normalised thrust in [0, 1] [-].
    """
    return min(max(u1_n * hover_thrust_norm / (mass_kg * g), 0.0), 1.0)


@dataclass(frozen=True, slots=True)
class ThrustCalibration:
    """Where the hover thrust comes from, so the companion can say which one it used.

    Attributes
    ----------
    hover_thrust_norm : float
        Normalised thrust that holds hover, in (0, 1) [-].
    source : str
        One of :data:`THRUST_SOURCES`: 'MPC_THR_HOVER param', 'measured in hover' or
        'model m g / U1_max'.
    mass_kg : float
        Vehicle mass m [kg] used by the map.
    g_m_s2 : float
        Gravitational acceleration [m/s^2].
    """

    hover_thrust_norm: float
    source: str
    mass_kg: float
    g_m_s2: float

    def __post_init__(self) -> None:
        if self.source not in THRUST_SOURCES:
            raise ValueError(f"thrust calibration source must be one of {THRUST_SOURCES}, got {self.source!r}")
        if not (0.0 < self.hover_thrust_norm < 1.0):
            raise ValueError(f"hover thrust must be in (0, 1), got {self.hover_thrust_norm!r} ({self.source})")
        if not (self.mass_kg > 0.0 and self.g_m_s2 > 0.0):
            raise ValueError(f"mass and g must be positive, got {self.mass_kg!r} kg, {self.g_m_s2!r} m/s^2")

    @classmethod
    def from_param(cls, hover_thrust: float, mass_kg: float, g_m_s2: float,
                   name: str = "MPC_THR_HOVER") -> "ThrustCalibration":
        """From the autopilot's hover-thrust parameter: MPC_THR_HOVER (PX4) or MOT_THST_HOVER
        (ArduPilot) [-]."""
        return cls(float(hover_thrust), f"{name} param", mass_kg, g_m_s2)

    @classmethod
    def from_measurement(cls, hover_thrust_norm: float, mass_kg: float, g_m_s2: float) -> "ThrustCalibration":
        """From a hover measurement, e.g. :func:`measure_hover_thrust` [-]."""
        return cls(float(hover_thrust_norm), THRUST_SOURCES[1], mass_kg, g_m_s2)

    @classmethod
    def from_model(cls, mass_kg: float, g_m_s2: float, u1_max_n: float) -> "ThrustCalibration":
        """From the vehicle model, hover = m g / U1_max (then thrust = U1 / U1_max exactly)."""
        return cls(mass_kg * g_m_s2 / u1_max_n, THRUST_SOURCES[2], mass_kg, g_m_s2)

    @property
    def full_thrust_n(self) -> float:
        """Force the map assigns to thrust 1, m g / hover [N]."""
        return self.mass_kg * self.g_m_s2 / self.hover_thrust_norm

    def normalize(self, u1_n: float) -> float:
        """Normalised thrust in [0, 1] for U1 [N] (:func:`thrust_normalized`)."""
        return thrust_normalized(u1_n, self.hover_thrust_norm, self.mass_kg, self.g_m_s2)

    def describe(self) -> str:
        """Human line, e.g. ``"hover thrust 0.500 (model m g / U1_max)"``."""
        return f"hover thrust {self.hover_thrust_norm:.3f} ({self.source})"


def measure_hover_thrust(thrust_norms, climb_rates_m_s, max_climb_rate_m_s: float = 0.1,
                         min_samples: int = 20) -> float:
    """Mean normalised thrust over the samples taken while hovering (|climb rate| small).

    Parameters
    ----------
    thrust_norms : sequence of float
        Normalised thrust actually commanded at each sample [-].
    climb_rates_m_s : sequence of float
        Vertical speed at the same samples (either sign convention) [m/s].
    max_climb_rate_m_s : float
        A sample counts as hover when |climb rate| <= this [m/s].
    min_samples : int
        Minimum number of hover samples required.

    Returns
    -------
    float
        Hover thrust estimate in (0, 1) [-].

    Raises
    ------
    ValueError
        If the sequences differ in length or fewer than ``min_samples`` hover samples exist.
    """
    if len(thrust_norms) != len(climb_rates_m_s):
        raise ValueError(f"{len(thrust_norms)} thrust samples but {len(climb_rates_m_s)} climb-rate samples")
    hover = [t for t, v in zip(thrust_norms, climb_rates_m_s) if abs(v) <= max_climb_rate_m_s]
    if len(hover) < min_samples:
        raise ValueError(f"only {len(hover)} hover samples (|climb rate| <= {max_climb_rate_m_s} m/s), "
                         f"need {min_samples}")
    return sum(hover) / len(hover)


# ---------------------------------------------------------------------------------- (b) rate mode
def angular_accel_command(rates_frd_rad_s, u_torque_nm, omega_r: float, inertia, rotor_inertia: float,
                          spin_sign: float) -> tuple:
    """Body angular acceleration the torques produce on the rigid body, alpha = J^-1 (U - w x Jw + tau_g).

    ``alpha_p = [U2 + (J_y - J_z) q r + tau_g,x] / J_x``, ``alpha_q = [U3 + (J_z - J_x) p r + tau_g,y] / J_y``,
    ``alpha_r = [U4 + (J_x - J_y) p q] / J_z`` with ``tau_g = s (-J_r q Omega_r, +J_r p Omega_r, 0)``,
    s = +1 for rotors 1 and 3 clockwise from above (docs/model.md §3), -1 for the mirror spin set.

    Parameters
    ----------
    rates_frd_rad_s : tuple of 3 float
        Body rates (p, q, r), FRD [rad/s] (the autopilot's estimate, ATTITUDE rollspeed..).
    u_torque_nm : tuple of 3 float
        (U2, U3, U4) FRD torques [N m].
    omega_r : float
        Omega_r = w1 - w2 + w3 - w4 [rad/s].
    inertia : tuple of 3 float
        Principal moments (J_x, J_y, J_z) [kg m^2].
    rotor_inertia : float
        Rotor inertia J_r [kg m^2].
    spin_sign : float
        +1 if rotors 1 and 3 spin clockwise from above, -1 for the mirror set.

    Returns
    -------
    tuple of 3 float
        alpha_cmd (p_dot, q_dot, r_dot), FRD [rad/s^2].
    """
    p, q, r = rates_frd_rad_s
    jx, jy, jz = inertia
    u2, u3, u4 = u_torque_nm
    hz = spin_sign * rotor_inertia * omega_r
    return ((u2 + (jy - jz) * q * r - hz * q) / jx,
            (u3 + (jz - jx) * p * r + hz * p) / jy,
            (u4 + (jx - jy) * p * q) / jz)


def rate_lead_s(tau_rate_s: float, dt_s: float) -> float:
    """Lead time Ts / (1 - exp(-Ts / tau)) [s] that makes a first-order rate loop reach w + alpha Ts in Ts.

    Tends to tau + Ts / 2 for tau >> Ts and to Ts for tau -> 0 (an ideal rate loop).

    Parameters
    ----------
    tau_rate_s : float
        Rate-loop time constant tau_rate >= 0 [s].
    dt_s : float
        Tick period Ts > 0 [s].
    """
    if dt_s <= 0.0 or tau_rate_s < 0.0:
        raise ValueError(f"need Ts > 0 and tau >= 0, got Ts = {dt_s!r} s, tau = {tau_rate_s!r} s")
    return lead_time_s(tau_rate_s, dt_s)


def lead_time_s(tau_rate_s: float, dt_s: float) -> float:
    """:func:`rate_lead_s` without its argument check (the formula; compiled code cannot format the
    check's message): Ts / (1 - exp(-Ts / tau)) [s], Ts for tau = 0."""
    if tau_rate_s == 0.0:
        return dt_s
    return dt_s / -math.expm1(-dt_s / tau_rate_s)


def body_rate_setpoint(rates_frd_rad_s, u_torque_nm, omega_r: float, inertia, rotor_inertia: float,
                       spin_sign: float, tau_rate_s: float, dt_s: float, rate_max_rad_s=None) -> tuple:
    """Body-rate setpoint from the torque command (docs/model.md §10b).

    ``omega_sp = omega_hat + alpha_cmd * Ts / (1 - exp(-Ts / tau_rate))`` with alpha_cmd from
    :func:`angular_accel_command`: the SMC subtracted the coupling when it built U2..U4, this adds it
    back, so it is not subtracted twice. Optionally clamped per axis to +-``rate_max_rad_s``.

    Parameters
    ----------
    rates_frd_rad_s : tuple of 3 float
        omega_hat = (p, q, r), the rates the autopilot controls to, FRD [rad/s].
    u_torque_nm : tuple of 3 float
        (U2, U3, U4) FRD torques [N m].
    omega_r : float
        Omega_r [rad/s].
    inertia : tuple of 3 float
        (J_x, J_y, J_z) [kg m^2].
    rotor_inertia : float
        J_r [kg m^2].
    spin_sign : float
        +1 if rotors 1 and 3 spin clockwise from above, else -1.
    tau_rate_s : float
        Autopilot rate-loop time constant [s].
    dt_s : float
        Tick period Ts over which the setpoint is held [s].
    rate_max_rad_s : tuple of 3 float or None
        Per-axis limits (p, q, r) [rad/s]; None = no clamp.

    Returns
    -------
    tuple of 3 float
        omega_sp (p, q, r), FRD [rad/s].
    """
    ap, aq, ar = angular_accel_command(rates_frd_rad_s, u_torque_nm, omega_r, inertia, rotor_inertia, spin_sign)
    lead = rate_lead_s(tau_rate_s, dt_s)
    p, q, r = rates_frd_rad_s
    p, q, r = p + ap * lead, q + aq * lead, r + ar * lead
    if rate_max_rad_s is None:
        return p, q, r
    mp, mq, mr = rate_max_rad_s
    return float(min(max(p, -mp), mp)), float(min(max(q, -mq), mq)), float(min(max(r, -mr), mr))


def rates_setpoint(body_rates_frd_rad_s, thrust_norm: float, t_us: int) -> RatesSetpoint:
    """A :class:`~flightctl.types.RatesSetpoint` (SET_ATTITUDE_TARGET, type_mask 128) [rad/s, FRD; thrust 0..1]."""
    # positional, in field order (t_us, body_rates_frd_rad_s, thrust_norm): once a tick in rates mode, and
    # keywords cost a fifth of the construction
    return RatesSetpoint(int(t_us), tuple(map(float, body_rates_frd_rad_s)), float(thrust_norm))


# ------------------------------------------------------------------------------ (c) attitude mode
def attitude_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple:
    """Quaternion (w, x, y, z) of ZYX Euler angles, FRD -> NED (docs/model.md §10c; frames.euler_to_quaternion)."""
    return euler_to_quaternion(roll_rad, pitch_rad, yaw_rad)


def attitude_setpoint(euler_des_rad, thrust_norm: float, t_us: int,
                      yaw_rate_ff_rad_s: float | None = None) -> AttitudeSetpoint:
    """A :class:`~flightctl.types.AttitudeSetpoint` from (phi_d, theta_d, psi_d).

    Parameters
    ----------
    euler_des_rad : tuple of 3 float
        Desired (roll, pitch, yaw), ZYX [rad].
    thrust_norm : float
        Normalised thrust in [0, 1] [-].
    t_us : int
        Tick time [us].
    yaw_rate_ff_rad_s : float or None
        Body yaw-rate feed-forward [rad/s] (type_mask 3 instead of 7); None = none.
    """
    q = attitude_quaternion(*euler_des_rad)
    return AttitudeSetpoint(int(t_us), q, float(thrust_norm),
                            None if yaw_rate_ff_rad_s is None else float(yaw_rate_ff_rad_s))


# ------------------------------------------------------------------------------ (d) actuator mode
def actuator_controls(u1_n: float, u2_nm: float, u3_nm: float, u4_nm: float, u1_max_n: float,
                      u2_max_nm: float, u3_max_nm: float, u4_max_nm: float) -> tuple:
    """SET_ACTUATOR_CONTROL_TARGET group 0 controls from U1..U4 (docs/model.md §10d).

    ``[U2/U2_max, U3/U3_max, U4/U4_max, U1/U1_max, 0, 0, 0, 0]``, the torques clipped to [-1, 1]
    (roll + = right side down, pitch + = nose up, yaw + = clockwise from above; FRD, no sign flips)
    and the throttle to [0, 1].

    Parameters
    ----------
    u1_n : float
        Collective thrust U1 [N].
    u2_nm, u3_nm, u4_nm : float
        FRD torques [N m].
    u1_max_n, u2_max_nm, u3_max_nm, u4_max_nm : float
        What the autopilot's mixer produces for +-1 (throttle 1) [N, N m].

    Returns
    -------
    tuple of 8 float
    """
    def clip(x: float, lo: float) -> float:
        return min(max(x, lo), 1.0)
    return (clip(u2_nm / u2_max_nm, -1.0), clip(u3_nm / u3_max_nm, -1.0), clip(u4_nm / u4_max_nm, -1.0),
            clip(u1_n / u1_max_n, 0.0), 0.0, 0.0, 0.0, 0.0)


def actuator_setpoint(controls, t_us: int) -> ActuatorSetpoint:
    """A :class:`~flightctl.types.ActuatorSetpoint` from 8 normalised controls (see :func:`actuator_controls`)."""
    return ActuatorSetpoint(int(t_us), tuple(map(float, controls)))


# ----------------------------------------------------------------------------------------- clamps
@dataclass(frozen=True, slots=True)
class SetpointLimits:
    """Safety limits applied by :func:`clamp_setpoint`.

    Attributes
    ----------
    thrust_min_norm, thrust_max_norm : float
        Normalised thrust range, 0 <= min <= max <= 1 [-].
    max_tilt_rad : float
        Maximum tilt (angle between body z and world z, acos(cos phi cos theta)) in (0, pi/2) [rad].
    rate_max_rad_s : tuple of 3 float
        Per-axis body-rate limits (p, q, r) > 0, FRD [rad/s].
    """

    thrust_min_norm: float = 0.0
    thrust_max_norm: float = 1.0
    max_tilt_rad: float = math.radians(35.0)
    rate_max_rad_s: tuple = (math.radians(220.0), math.radians(220.0), math.radians(200.0))

    def __post_init__(self) -> None:
        if not (0.0 <= self.thrust_min_norm <= self.thrust_max_norm <= 1.0):
            raise ValueError(f"need 0 <= thrust_min <= thrust_max <= 1, got "
                             f"{self.thrust_min_norm!r}, {self.thrust_max_norm!r}")
        if not (0.0 < self.max_tilt_rad < math.pi / 2):
            raise ValueError(f"max tilt must be in (0, pi/2) rad, got {self.max_tilt_rad!r}")
        if len(self.rate_max_rad_s) != 3 or not all(r > 0.0 for r in self.rate_max_rad_s):
            raise ValueError(f"rate limits must be 3 positive values [rad/s], got {self.rate_max_rad_s!r}")


@dataclass(frozen=True, slots=True)
class ClampReport:
    """Which clamps fired in :func:`clamp_setpoint`.

    Attributes
    ----------
    thrust : bool
        Thrust (or actuator throttle) was moved into [thrust_min, thrust_max].
    tilt : bool
        The attitude quaternion's tilt was reduced to max_tilt.
    rates : tuple of 3 bool
        Body rate p, q, r (or the yaw-rate feed-forward, third entry) was clamped.
    controls : bool
        An actuator torque control was clipped to [-1, 1].
    """

    thrust: bool = False
    tilt: bool = False
    rates: tuple = (False, False, False)
    controls: bool = False

    @property
    def any(self) -> bool:
        """True if any clamp fired."""
        return self.thrust or self.tilt or any(self.rates) or self.controls

    @property
    def fired(self) -> tuple:
        """Names of the clamps that fired, e.g. ``('thrust', 'rate_q')``."""
        names = [n for n, f in (("thrust", self.thrust), ("tilt", self.tilt)) if f]
        names += [f"rate_{a}" for a, f in zip("pqr", self.rates) if f]
        if self.controls:
            names.append("controls")
        return tuple(names)


#: the report of a setpoint that no clamp changed
NO_CLAMP = ClampReport()


def tilt_rad(roll_rad: float, pitch_rad: float) -> float:
    """Tilt angle between body z and world z, acos(cos phi cos theta) [rad] (independent of yaw)."""
    return math.acos(min(1.0, max(-1.0, math.cos(roll_rad) * math.cos(pitch_rad))))


def _limit_tilt(roll: float, pitch: float, max_tilt: float) -> tuple:
    """Scale (roll, pitch) by the largest s in [0, 1] with tilt(s roll, s pitch) <= max_tilt (bisection)."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if tilt_rad(mid * roll, mid * pitch) <= max_tilt:
            lo = mid
        else:
            hi = mid
    return lo * roll, lo * pitch


def _clip(x: float, lo: float, hi: float) -> tuple:
    y = float(min(max(x, lo), hi))
    return y, y != x


def clamp_setpoint(sp: Setpoint, limits: SetpointLimits) -> tuple:
    """Apply the safety clamps to a setpoint and report which fired.

    * thrust (rates, attitude) and the actuator throttle ``controls[3]``: into
      [thrust_min_norm, thrust_max_norm];
    * tilt (attitude): if acos(cos phi cos theta) > max_tilt, roll and pitch are scaled by a common
      factor until the tilt equals max_tilt (yaw kept);
    * body rates (rates) and the yaw-rate feed-forward (attitude): into +-rate_max_rad_s per axis;
    * actuator torques ``controls[0:3]``: into [-1, 1].

    Parameters
    ----------
    sp : RatesSetpoint, AttitudeSetpoint or ActuatorSetpoint (:mod:`flightctl.types`)
    limits : SetpointLimits

    Returns
    -------
    (setpoint of the same type, ClampReport)
        The clamped setpoint (the same object if nothing fired) and the report.
    """
    lo, hi = limits.thrust_min_norm, limits.thrust_max_norm
    kind = type(sp)
    # the usual case, nothing out of range, without building a report: every value inside its range is
    # what _clip would leave unchanged and unreported (a NaN is never inside, so it takes the long way)
    if kind is RatesSetpoint:
        p, q, r = sp.body_rates_frd_rad_s
        mp, mq, mr = limits.rate_max_rad_s
        if lo <= sp.thrust_norm <= hi and -mp <= p <= mp and -mq <= q <= mq and -mr <= r <= mr:
            return sp, NO_CLAMP
    elif kind is ActuatorSetpoint:
        c = sp.controls
        if -1.0 <= c[0] <= 1.0 and -1.0 <= c[1] <= 1.0 and -1.0 <= c[2] <= 1.0 and lo <= c[3] <= hi:
            return sp, NO_CLAMP
    if kind is ActuatorSetpoint:
        c = list(sp.controls)
        torque_fired = False
        for i in range(3):
            c[i], f = _clip(c[i], -1.0, 1.0)
            torque_fired |= f
        c[3], thrust_fired = _clip(c[3], lo, hi)
        report = ClampReport(thrust=thrust_fired, controls=torque_fired)
        return (replace(sp, controls=tuple(c)) if report.any else sp), report

    thrust, thrust_fired = _clip(sp.thrust_norm, lo, hi)
    if kind is RatesSetpoint:
        pairs = [_clip(w, -m, m) for w, m in zip(sp.body_rates_frd_rad_s, limits.rate_max_rad_s)]
        report = ClampReport(thrust=thrust_fired, rates=tuple(f for _, f in pairs))
        if not report.any:
            return sp, report
        return replace(sp, body_rates_frd_rad_s=tuple(w for w, _ in pairs), thrust_norm=thrust), report

    if kind is not AttitudeSetpoint:
        raise SetpointError(f"not a setpoint: {sp!r}")
    roll, pitch, yaw = quaternion_to_euler(*sp.q_wxyz)
    q, tilt_fired = sp.q_wxyz, False
    if tilt_rad(roll, pitch) > limits.max_tilt_rad:
        roll, pitch = _limit_tilt(roll, pitch, limits.max_tilt_rad)
        q, tilt_fired = euler_to_quaternion(roll, pitch, yaw), True
    ff, ff_fired = sp.yaw_rate_ff_rad_s, False
    if ff is not None:
        ff, ff_fired = _clip(ff, -limits.rate_max_rad_s[2], limits.rate_max_rad_s[2])
    report = ClampReport(thrust=thrust_fired, tilt=tilt_fired, rates=(False, False, ff_fired))
    if not report.any:
        return sp, report
    return replace(sp, q_wxyz=q, thrust_norm=thrust, yaw_rate_ff_rad_s=ff), report
