"""The identification flight as pure functions of time and state: the plan, the excitation schedule,
the hover hold that flies between the doublets, and the safety limits.

The flight: spool up until the vehicle leaves the ground, climb at ``climb_m_s`` to ``hover_alt_m``,
settle and hold (the hover-thrust measurement), then thrust doublets and roll / pitch / yaw rate
doublets, then a second of attitude setpoints and roll / pitch attitude doublets, each followed by a rest,
then land (the autopilot's own land mode, commanded by the runner). Any limit (tilt, altitude band, horizontal drift, no lift-off) ends it early in the land.

Commands are body rates (FRD, rad/s) and normalised thrust (0..1): the level hold is a proportional
attitude loop on the autopilot's attitude (the rate setpoint it gives is the input the fit sees,
doublet included), the altitude hold a PID on the autopilot's local position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flightctl.identify.fit import doublet

AXES = ("roll", "pitch", "yaw")
#: the attitude doublets' segments (attitude setpoints: the autopilot's own attitude loop answers)
ATTITUDE_AXES = ("roll_att", "pitch_att")
#: the segment before them that already flies attitude setpoints (the level hold's attitude, no doublet): on
#: PX4 SIH the first attitude doublet after the switch from body-rate setpoints was answered slowly (roll reached
#: 3.5 of 6.5 deg in 0.5 s, a fit of that doublet alone gave gain 0.64-0.93, R^2 0.76-0.98, against 0.96-1.08,
#: R^2 0.99-1.00 for the next), which made the roll attitude fit, whose window opens 0.3 s before it, unreliable
ATTITUDE_LEAD_IN = "att_hold"
#: every segment flown with attitude setpoints
ATTITUDE_SEGMENTS = (ATTITUDE_LEAD_IN,) + ATTITUDE_AXES
#: how far the climb's altitude reference may lead the vehicle [m]
ALT_LEAD_M = 0.3


@dataclass(frozen=True)
class IdentifyPlan:
    """What the identification flight does, and its limits (units in the names).

    The defaults keep a roll / pitch doublet under about 5 deg of tilt and a thrust doublet under
    about 0.2 m of climb on a vehicle whose rate loop has tau <= 0.2 s.
    """

    hover_alt_m: float = 1.5
    climb_m_s: float = 0.5
    liftoff_alt_m: float = 0.15              # above the start: the vehicle has left the ground
    spool_ramp_per_s: float = 0.25           # thrust ramp until lift-off [1/s]
    settle_s: float = 2.0                    # at hover altitude before the hold
    hold_s: float = 3.0                      # hover-thrust measurement
    thrust_step_frac: float = 0.08           # thrust doublet height, fraction of the hover thrust [-]
    thrust_half_s: float = 0.35
    thrust_count: int = 3
    rate_amp_rad_s: tuple = (0.5, 0.5, 0.8)  # roll, pitch, yaw rate doublet heights [rad/s]
    rate_half_s: tuple = (0.2, 0.2, 0.3)     # [s]
    rate_count: int = 3
    rest_s: float = 1.2                      # after each doublet [s]
    attitude_amp_rad: float = 0.07           # attitude doublet height, roll / pitch (4 deg: under the 10 deg limit with the hold's 5) [rad]
    attitude_half_s: float = 0.5             # [s]
    attitude_count: int = 2
    attitude_lead_in_s: float = 1.0          # attitude setpoints with no doublet before the first doublet [s]
    max_tilt_deg: float = 10.0
    alt_band_m: float = 0.5                  # |altitude - hover_alt| while holding / exciting [m]
    max_drift_m: float = 2.0                 # horizontal distance from the start [m]
    liftoff_timeout_s: float = 12.0          # from the start of the spool-up [s]
    # hold gains
    alt_kp_per_s2: float = 4.0
    alt_kd_per_s: float = 3.2
    alt_ki_per_s3: float = 1.5
    att_kp_per_s: float = 3.0
    yaw_kp_per_s: float = 1.5
    # the pull towards the start: about 1 rad/s, a third of the attitude loop's bandwidth (a weaker one let
    # real PX4 SIH drift 2 m on a loaded machine)
    pos_kp_per_s2: float = 1.0
    pos_kd_per_s: float = 1.4
    max_hold_tilt_deg: float = 5.0

    def __post_init__(self) -> None:
        if not (0.3 <= self.hover_alt_m <= 5.0):
            raise ValueError(f"hover_alt_m must be within [0.3, 5] m, got {self.hover_alt_m!r}")
        if not (0.0 < self.max_tilt_deg <= 30.0):
            raise ValueError(f"max_tilt_deg must be within (0, 30] deg, got {self.max_tilt_deg!r}")
        if self.thrust_count < 1 or self.rate_count < 1 or self.attitude_count < 1:
            raise ValueError("thrust_count, rate_count and attitude_count must be >= 1")
        if self.attitude_lead_in_s < 0.3:
            raise ValueError(f"attitude_lead_in_s must be >= 0.3 s (the attitude fits' window opens 0.3 s before "
                             f"the first doublet), got {self.attitude_lead_in_s!r}")


@dataclass(frozen=True)
class Segment:
    """One part of the excitation schedule: [start_s, end_s) after the hover was reached."""

    name: str              # 'hold', 'thrust', 'roll', 'pitch', 'yaw'
    start_s: float
    end_s: float
    amplitude: float = 0.0
    half_s: float = 0.0


def schedule(plan: IdentifyPlan) -> tuple:
    """The excitation schedule, in seconds after the hover altitude was reached.

    Returns
    -------
    tuple of Segment
        'hold' (settle + hold, no excitation), then one segment per doublet: ``thrust_count`` 'thrust'
        doublets (amplitude as a fraction of the hover thrust), then ``rate_count`` each of 'roll',
        'pitch', 'yaw' (amplitude [rad/s]), then 'att_hold' (``attitude_lead_in_s`` of attitude setpoints
        with no doublet: the autopilot has switched to attitude control before the first doublet), then
        ``attitude_count`` each of 'roll_att', 'pitch_att' (attitude doublets, amplitude [rad]); each doublet
        segment is 2 half periods plus the rest.
    """
    segs = [Segment("hold", 0.0, plan.settle_s + plan.hold_s)]
    t = segs[0].end_s
    for _ in range(plan.thrust_count):
        end = t + 2 * plan.thrust_half_s + plan.rest_s
        segs.append(Segment("thrust", t, end, plan.thrust_step_frac, plan.thrust_half_s))
        t = end
    for i, axis in enumerate(AXES):
        for _ in range(plan.rate_count):
            end = t + 2 * plan.rate_half_s[i] + plan.rest_s
            segs.append(Segment(axis, t, end, plan.rate_amp_rad_s[i], plan.rate_half_s[i]))
            t = end
    segs.append(Segment(ATTITUDE_LEAD_IN, t, t + plan.attitude_lead_in_s))
    t = segs[-1].end_s
    for axis in ATTITUDE_AXES:
        for _ in range(plan.attitude_count):
            end = t + 2 * plan.attitude_half_s + plan.rest_s
            segs.append(Segment(axis, t, end, plan.attitude_amp_rad, plan.attitude_half_s))
            t = end
    return tuple(segs)


def excitation(segments, t_s: float) -> tuple:
    """The excitation at ``t_s`` seconds after hover was reached.

    Returns
    -------
    (name, thrust_frac, rates_rad_s)
        The segment's name ('done' after the last), the thrust doublet as a fraction of hover thrust [-]
        and the body-rate doublet (p, q, r) FRD [rad/s]; in an attitude segment the doublet's angle
        [rad] is the axis's entry of the third element (roll, pitch, 0).
    """
    for s in segments:
        if s.start_s <= t_s < s.end_s:
            if s.name in ("hold", ATTITUDE_LEAD_IN):
                return s.name, 0.0, (0.0, 0.0, 0.0)
            d = doublet(t_s, s.amplitude, s.half_s, s.start_s)
            if s.name == "thrust":
                return "thrust", d, (0.0, 0.0, 0.0)
            if s.name in ATTITUDE_AXES:
                return s.name, 0.0, (d, 0.0, 0.0) if s.name == "roll_att" else (0.0, d, 0.0)
            rates = [0.0, 0.0, 0.0]
            rates[AXES.index(s.name)] = d
            return s.name, 0.0, tuple(rates)
    return "done", 0.0, (0.0, 0.0, 0.0)


def plan_duration_s(plan: IdentifyPlan) -> float:
    """Upper bound of the flight's time in the air before the land [s] (climb, schedule, lift-off)."""
    return plan.liftoff_timeout_s + plan.hover_alt_m / plan.climb_m_s + schedule(plan)[-1].end_s


@dataclass(frozen=True)
class Measured:
    """The telemetry the hold flies on: NED position and velocity relative to the start [m, m/s],
    ZYX Euler angles [rad]."""

    pos_ned_m: tuple
    vel_ned_m_s: tuple
    euler_rad: tuple


@dataclass
class HoldState:
    """Memory of the hold between ticks."""

    phase: str = "spool"         # spool | climb | excite | land
    t_phase_s: float = 0.0       # mission time the phase began [s]
    alt_ref_m: float = 0.0
    integral: float = 0.0        # thrust integrator [-]
    yaw_hold_rad: float | None = None
    abort: str | None = None
    segment: str = ""
    #: the desired attitude (roll, pitch, yaw) [rad] of this tick: the level hold's, plus an attitude doublet
    attitude_rad: tuple = (0.0, 0.0, 0.0)
    #: this tick flies an attitude setpoint (an attitude doublet, or the lead-in before them), not the body rates
    attitude_output: bool = False
    last_t_s: float | None = None
    history: list = field(default_factory=list)    # (t_s, phase) transitions


def wrap_pi(a: float) -> float:
    """Angle wrapped to (-pi, pi] [rad]."""
    return math.atan2(math.sin(a), math.cos(a))


def check_limits(plan: IdentifyPlan, st: HoldState, m: Measured) -> str | None:
    """The first limit the vehicle is outside of, as a reason line, else None.

    Tilt (acos(cos roll cos pitch)) above ``max_tilt_deg`` in any phase; altitude above
    ``hover_alt_m + alt_band_m`` in the climb; outside ``hover_alt_m +- alt_band_m`` while holding or
    exciting; horizontal distance from the start above ``max_drift_m``.
    """
    roll, pitch = m.euler_rad[0], m.euler_rad[1]
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))
    if tilt > plan.max_tilt_deg:
        return f"tilt {tilt:.1f} deg > {plan.max_tilt_deg:.1f} deg"
    alt = -m.pos_ned_m[2]
    if st.phase in ("spool", "climb") and alt > plan.hover_alt_m + plan.alt_band_m:
        return f"altitude {alt:.2f} m > {plan.hover_alt_m + plan.alt_band_m:.2f} m in the climb"
    if st.phase == "excite" and abs(alt - plan.hover_alt_m) > plan.alt_band_m:
        return f"altitude {alt:.2f} m outside {plan.hover_alt_m:.2f} +- {plan.alt_band_m:.2f} m"
    drift = math.hypot(m.pos_ned_m[0], m.pos_ned_m[1])
    if drift > plan.max_drift_m:
        return f"drift {drift:.2f} m from the start > {plan.max_drift_m:.2f} m"
    return None


def hold_step(plan: IdentifyPlan, segments, st: HoldState, t_s: float, m: Measured, hover_prior: float,
              g_m_s2: float = 9.81) -> tuple:
    """One tick of the identification flight: phase logic, limits, hold and excitation.

    Parameters
    ----------
    plan : IdentifyPlan; segments : :func:`schedule` of the plan.
    st : HoldState (updated in place).
    t_s : mission time [s] (0 = offboard confirmed).
    m : Measured (relative to the start point).
    hover_prior : the thrust the hold starts from (the autopilot's hover parameter) [-].
    g_m_s2 : gravity [m/s^2].

    Returns
    -------
    (rates_rad_s, thrust, excitation_name)
        Body-rate setpoint FRD [rad/s] and normalised thrust [-] to send; the excitation segment
        ('' outside the excite phase). After a limit or the schedule's end ``st.phase`` is 'land'
        (``st.abort`` says why, for a limit) and the commands hold level at the last thrust. In an
        attitude segment (a doublet or the lead-in) ``st.attitude_output`` is True and ``st.attitude_rad``
        (the level hold's desired attitude plus the doublet) is what to send; the rates returned are then not
        flown.
    """
    dt = 0.0 if st.last_t_s is None else max(0.0, min(t_s - st.last_t_s, 0.1))
    st.last_t_s = t_s
    roll, pitch, yaw = m.euler_rad
    if st.yaw_hold_rad is None:
        st.yaw_hold_rad = yaw
    alt, climb = -m.pos_ned_m[2], -m.vel_ned_m_s[2]

    if st.phase != "land":
        reason = check_limits(plan, st, m)
        if reason is None and st.phase == "spool" and t_s - st.t_phase_s > plan.liftoff_timeout_s:
            reason = f"no lift-off within {plan.liftoff_timeout_s:.0f} s"
        if reason is not None:
            st.abort = reason
            _enter(st, "land", t_s)

    exc_name, exc_thrust, exc_rates = "", 0.0, (0.0, 0.0, 0.0)
    if st.phase == "spool":
        thrust = min(hover_prior * 0.6 + plan.spool_ramp_per_s * (t_s - st.t_phase_s),
                     hover_prior * (1.0 + 3.0 * plan.thrust_step_frac))
        if alt > plan.liftoff_alt_m:
            _enter(st, "climb", t_s)
            st.alt_ref_m = alt
            # the thrust that lifted it is an upper bound of the hover thrust (the ramp runs ahead of
            # the spool-up): start the integrator there only when it is below the prior
            st.integral = min(0.0, thrust - hover_prior)
    if st.phase in ("climb", "excite", "land"):
        v_ref = 0.0
        if st.phase == "climb":
            # the reference leads the vehicle by at most ALT_LEAD_M (a slow spool-up or a lagging climb never
            # leaves the vehicle far below a reference that has already arrived)
            st.alt_ref_m = min(st.alt_ref_m + plan.climb_m_s * dt, plan.hover_alt_m, alt + ALT_LEAD_M)
            v_ref = plan.climb_m_s if st.alt_ref_m < plan.hover_alt_m else 0.0
            if st.alt_ref_m >= plan.hover_alt_m:
                _enter(st, "excite", t_s)
        if st.phase == "excite":
            exc_name, exc_thrust, exc_rates = excitation(segments, t_s - st.t_phase_s)
            if exc_name == "done":
                _enter(st, "land", t_s)
                exc_name = ""
        e = st.alt_ref_m - alt
        if st.phase != "land":
            st.integral += hover_prior * plan.alt_ki_per_s3 / g_m_s2 * e * dt
            st.integral = max(-0.3 * hover_prior, min(0.3 * hover_prior, st.integral))
        a_cmd = plan.alt_kp_per_s2 * e + plan.alt_kd_per_s * (v_ref - climb)
        a_cmd = max(-0.3 * g_m_s2, min(0.3 * g_m_s2, a_cmd))
        cos_tilt = max(math.cos(roll) * math.cos(pitch), 0.8)
        thrust = (hover_prior * (1.0 + a_cmd / g_m_s2) + st.integral) / cos_tilt
        thrust *= 1.0 + exc_thrust
    st.segment = exc_name
    # level hold: tilt towards the start point, gently (small angles: body rates ~ Euler rates)
    if st.phase == "spool":
        roll_d = pitch_d = 0.0
    else:
        an = -plan.pos_kp_per_s2 * m.pos_ned_m[0] - plan.pos_kd_per_s * m.vel_ned_m_s[0]
        ae = -plan.pos_kp_per_s2 * m.pos_ned_m[1] - plan.pos_kd_per_s * m.vel_ned_m_s[1]
        c, s = math.cos(yaw), math.sin(yaw)
        lim = math.radians(plan.max_hold_tilt_deg)
        pitch_d = max(-lim, min(lim, -(an * c + ae * s) / g_m_s2))
        roll_d = max(-lim, min(lim, (-an * s + ae * c) / g_m_s2))
    st.attitude_output = exc_name in ATTITUDE_SEGMENTS
    if st.attitude_output:
        roll_d, pitch_d = roll_d + exc_rates[0], pitch_d + exc_rates[1]
        exc_rates = (0.0, 0.0, 0.0)
    st.attitude_rad = (roll_d, pitch_d, st.yaw_hold_rad)
    rates = (plan.att_kp_per_s * (roll_d - roll) + exc_rates[0],
             plan.att_kp_per_s * (pitch_d - pitch) + exc_rates[1],
             plan.yaw_kp_per_s * wrap_pi(st.yaw_hold_rad - yaw) + exc_rates[2])
    return rates, min(max(thrust, 0.0), 1.0), exc_name


def _enter(st: HoldState, phase: str, t_s: float) -> None:
    st.phase, st.t_phase_s = phase, t_s
    st.history.append((t_s, phase))

