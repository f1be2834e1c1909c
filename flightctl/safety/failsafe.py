"""Companion failsafe state machine (PX4 ``commander/failsafe`` style), pure and clock-free.

Each control tick the caller passes a :class:`FailsafeInputs` (its own ``now_us``, the ages of the
last attitude and altitude telemetry, the estimator flag, the autopilot's mode, armed and landed
state, the position relative to home and the number of operator stop requests) and gets back a
:class:`FailsafeDecision`: the state, a human reason and what to do (stream setpoints, command the
autopilot's land mode, disarm). :func:`failsafe_step` is the pure function (memory in, memory out);
:class:`Failsafe` is a thin wrapper that keeps the memory and gives the same result.

"Engaged" means the autopilot has been seen armed *and* in our offboard mode (PX4 OFFBOARD,
ArduPilot GUIDED / GUIDED_NOGPS) at least once; before that, not being in offboard is expected
(we are still streaming setpoints before the mode switch) and never triggers a handback.
The checks that need a flying vehicle (stale telemetry, geofence) apply only while armed; while
disarmed they block arming instead (``arm_allowed`` / ``arm_block_reason``).

Transitions (evaluated top to bottom, first match wins):

========  ====================================================  ========  ==============================================
from      condition                                             to        reason (example)
========  ====================================================  ========  ==============================================
any*      stop_requests >= 2 (second Ctrl-C)                    EXIT      "operator stop twice: exit now"
NOMINAL   stop_requests == 1 (first Ctrl-C / SIGTERM)           LAND      "operator stop: landing"
NOMINAL   crash seen (flightctl.safety.crash: flip, impact,     LAND      "crash: tilt 97 deg > 80 deg"
          the autopilot's crash STATUSTEXT, disarmed in air)
NOMINAL   engaged and not in_offboard (pilot / autopilot        HANDBACK  "pilot took over: mode POSCTL"
          switched mode)
NOMINAL   armed and attitude age > stale_attitude_s, or none    LAND      "telemetry stale: attitude 0.62 s old > 0.50 s"
NOMINAL   armed and altitude age > stale_altitude_s, or none    LAND      "telemetry stale: altitude 0.71 s old > 0.50 s"
NOMINAL   armed and heartbeat age > stale_heartbeat_s           LAND      "heartbeat stale: 5.10 s old > 5.00 s"
NOMINAL   engaged and the estimate's time more than             LAND      "estimate clock: 1000.03 s ahead of the
          stale_estimate_s from the tick's (either way)                   autopilot's > 1.00 s"
NOMINAL   armed and the link's one-way delay >                  LAND      "link too slow: one-way delay 0.107 s >
          max_link_delay_s (:func:`link_delay_fault`)                     0.060 s"
NOMINAL   engaged and not estimator_converged                   LAND      "estimator not converged"
NOMINAL   engaged and the estimate implausible                  LAND      "estimate implausible: roll 1e+05 rad"
          (:func:`estimate_fault`)
NOMINAL   armed and altitude above home > geofence_max_alt_m    LAND      "geofence: altitude 10.4 m > 10.0 m"
NOMINAL   armed and distance from home > geofence_max_radius_m  LAND      "geofence: 20.3 m from home > 20.0 m"
NOMINAL   engaged and the estimate outside the mission's box    LAND      "left the mission's box by 0.51 m (north;
          by more than its limit (``excursion``,                          limit 0.50 m)"
          flightctl.safety.limits.box_excursion)
NOMINAL   otherwise                                             NOMINAL   None
LAND      landed and not armed                                  EXIT      "landed and disarmed after: <LAND reason>"
LAND      armed, land mode seen, now neither land nor offboard  HANDBACK  "pilot took over during landing: mode POSCTL"
LAND      otherwise (latched: never back to NOMINAL)            LAND      the LAND reason
HANDBACK  always (terminal: stop streaming, exit cleanly)       HANDBACK  the HANDBACK reason
EXIT      always (terminal)                                     EXIT      the EXIT reason
========  ====================================================  ========  ==============================================

``*`` EXIT on a second stop request applies from NOMINAL, LAND and HANDBACK.

The heartbeat's age is its own row: without heartbeats the companion is blind to the autopilot's mode and
armed state (a pilot's takeover, a disarm), even while the telemetry streams on. Its limit is longer than the
telemetry's because autopilots send HEARTBEAT at 1 Hz: 5 s is five lost in a row (a 20 % lossy link does that
once in 3,000 windows). The plausibility row catches an estimate that is
finite but impossible (a runaway filter once reported roll and pitch of 1e5-3e8 rad while its covariance
test still passed): see :func:`estimate_fault` for the bounds.

The estimate's clock has its own row: a sample dated far ahead (a damaged or jumped timestamp) moves a filter
to that time, and from then on it drops every real sample as older than itself, so the estimate stops while the
telemetry still arrives fresh and the covariance test still passes (a hostile link's 1000 s jump froze it for 1 s
while the vehicle tipped). The tick's time is the autopilot's clock from TIMESYNC (or the simulator's period),
independent of the samples, so an estimate dated more than ``stale_estimate_s`` from it either way is not an
estimate of now. The limit is twice the telemetry's: a 0.4 s freeze of an autopilot whose clock jumps over it
dates its samples 0.4 s ahead until the next TIMESYNC exchange, and 200 ms of latency puts the filter 0.2-0.3 s
behind. The mission's box is the limit ``completed`` is judged by (flightctl.safety.limits): once the estimate has
left the box by more than that, the mission can no longer end completed, and flying on only takes the vehicle
further (60 % datagram loss once carried it 1.2 m past its target); the autopilot's land mode stops it there.

The link-delay row: the companion's control loop closes over the link, so every millisecond of delay each way
is phase lag in it; past ``max_link_delay_s`` the loop is no longer stable (its estimate runs away and the
vehicle may hit the ground before the plausibility row sees it), while the autopilot's own land mode flies its
loops on board, with no link in them. The delay is measured by round trips (TIMESYNC: half the quickest of the
last few, :func:`flightctl.autopilot_clock.one_way_delay_us`), which a clock offset cannot fake; unknown (None:
lockstep, a replay, no answer yet) is no check. The same test refuses arming (``arm_block_reason``), and the
sequence refuses to arm on it with one line. The bound and how it was measured: docs/reliability.md (flights
under faults, latency).

Actions in the decision: ``stream_setpoints`` only in NOMINAL; ``command_land`` on the tick that
enters LAND, and on entering EXIT from a second stop request (the land command is still sent
first), in both cases only while armed; ``request_disarm`` in LAND once landed but still armed, the landed
report unbroken for ``landed_confirm_s`` since LAND was entered. An autopilot's land detector says "on the
ground" for a while after a take-off (a hostile flight entered LAND 0.12 m up, just after lift-off, while PX4
still said so, and the disarm it asked for at once was accepted: the vehicle dropped); the landed report that
counts is one that has held while the autopilot's own landing had time to bring the vehicle down, or to find
it in the air.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightctl.frozen import maker

NOMINAL = "NOMINAL"
LAND = "LAND"
HANDBACK = "HANDBACK"
EXIT = "EXIT"
STATES = (NOMINAL, LAND, HANDBACK, EXIT)


@dataclass(frozen=True, slots=True)
class FailsafeConfig:
    """Failsafe thresholds.

    Attributes
    ----------
    stale_attitude_s : float
        Attitude telemetry older than this triggers LAND [s].
    stale_altitude_s : float
        Altitude / position telemetry older than this triggers LAND [s].
    geofence_max_alt_m : float
        Maximum altitude above home (up positive) [m].
    geofence_max_radius_m : float
        Maximum horizontal distance from home [m].
    stale_heartbeat_s : float
        HEARTBEAT older than this triggers LAND [s] (autopilots send it at 1 Hz).
    max_rate_rad_s : float
        Largest plausible Euler angle rate of the estimate [rad/s].
    max_speed_m_s : float
        Largest plausible speed of the estimate [m/s].
    max_distance_m : float
        Largest plausible distance of the estimate from home [m].
    stale_estimate_s : float
        The estimate's time further than this from the tick's autopilot time, either way, triggers LAND [s].
    max_link_delay_s : float
        Largest one-way link delay the control loop is flown with [s] (measured, docs/reliability.md).
    landed_confirm_s : float
        In LAND, how long the landed report must hold, unbroken and since LAND was entered, before the companion
        asks for a disarm [s] (module docstring).
    """

    stale_attitude_s: float = 0.5
    stale_altitude_s: float = 0.5
    geofence_max_alt_m: float = 10.0
    geofence_max_radius_m: float = 20.0
    stale_heartbeat_s: float = 5.0
    max_rate_rad_s: float = 35.0
    max_speed_m_s: float = 30.0
    max_distance_m: float = 1000.0
    stale_estimate_s: float = 1.0
    max_link_delay_s: float = 0.060
    landed_confirm_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("stale_attitude_s", "stale_altitude_s", "geofence_max_alt_m", "geofence_max_radius_m",
                     "stale_heartbeat_s", "max_rate_rad_s", "max_speed_m_s", "max_distance_m", "stale_estimate_s",
                     "max_link_delay_s", "landed_confirm_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0.0 and math.isfinite(v)):
                raise ValueError(f"FailsafeConfig.{name} must be a positive finite number, got {v!r}")


@dataclass(frozen=True, slots=True)
class FailsafeInputs:
    """What the failsafe sees on one tick.

    Attributes
    ----------
    now_us : int
        Caller's clock at this tick [us] (recorded as the decision and state-entry time).
    attitude_age_s : float or None
        Age of the last attitude telemetry at now [s]; None = none received yet.
    altitude_age_s : float or None
        Age of the last altitude / position telemetry at now [s]; None = none received yet.
    estimator_converged : bool
        The estimator is healthy (converged, innovations in bounds).
    mode : str
        Autopilot mode name as decoded from the HEARTBEAT, e.g. 'OFFBOARD', 'POSCTL', 'GUIDED_NOGPS'.
    in_offboard : bool
        ``mode`` is our offboard / guided mode.
    armed : bool
        The autopilot reports armed.
    landed : bool
        The vehicle is on the ground (EXTENDED_SYS_STATE ON_GROUND, or disarmed when not reported).
    pos_from_home_ned_m : tuple of 3 float or None
        Position relative to home, NED [m] (altitude = -down); None = unknown (no geofence check).
    stop_requests : int
        Operator stop requests so far (Ctrl-C / SIGTERM): 1 = land, >= 2 = exit now.
    in_land_mode : bool
        ``mode`` is the autopilot's land mode (PX4 AUTO.LAND, ArduPilot LAND).
    crash : str or None
        The first crash sign seen (:class:`flightctl.safety.crash.CrashDetector`), None = none.
    heartbeat_age_s : float or None
        Age of the autopilot's last HEARTBEAT [s]; None = not known (no check).
    estimate_fault : str or None
        Why the estimate is implausible (:func:`estimate_fault`), None = plausible.
    estimate_age_s : float or None
        The tick's autopilot time minus the estimate's time [s] (negative: the estimate is dated ahead);
        None = no estimate yet (no check).
    excursion : str or None
        How far the estimate is outside the mission's box, when by more than the mission's limit
        (:func:`flightctl.safety.limits.box_excursion`); None = inside, or not checked.
    link_delay_s : float or None
        The link's measured one-way delay [s] (half the quickest recent TIMESYNC round trip); None = not
        known (no check).
    """

    now_us: int
    attitude_age_s: float | None
    altitude_age_s: float | None
    estimator_converged: bool
    mode: str
    in_offboard: bool
    armed: bool
    landed: bool = False
    pos_from_home_ned_m: tuple | None = None
    stop_requests: int = 0
    in_land_mode: bool = False
    crash: str | None = None
    heartbeat_age_s: float | None = None
    estimate_fault: str | None = None
    estimate_age_s: float | None = None
    excursion: str | None = None
    link_delay_s: float | None = None


@dataclass(frozen=True, slots=True)
class FailsafeMemory:
    """State carried between ticks (all the failsafe remembers).

    Attributes
    ----------
    state : str
        One of NOMINAL, LAND, HANDBACK, EXIT.
    reason : str or None
        Why the current state was entered (None in NOMINAL).
    since_us : int or None
        ``now_us`` of the tick that entered the state.
    engaged : bool
        Armed and in offboard have been seen together.
    land_mode_seen : bool
        The autopilot's land mode has been seen since LAND was entered.
    landed_since_us : int or None
        ``now_us`` of the first tick of the current unbroken landed report in LAND (counted from LAND's entry);
        None: not landed, or not in LAND.
    """

    state: str = NOMINAL
    reason: str | None = None
    since_us: int | None = None
    engaged: bool = False
    land_mode_seen: bool = False
    landed_since_us: int | None = None


@dataclass(frozen=True, slots=True)
class FailsafeDecision:
    """The failsafe's output for one tick.

    Attributes
    ----------
    t_us : int
        ``now_us`` of the tick [us].
    state : str
        NOMINAL | LAND | HANDBACK | EXIT.
    reason : str or None
        Human reason for a non-NOMINAL state, e.g. "telemetry stale: attitude 0.62 s old > 0.50 s".
    changed : bool
        The state changed on this tick.
    stream_setpoints : bool
        Keep streaming setpoints (NOMINAL only).
    command_land : bool
        Send the autopilot's land command now.
    request_disarm : bool
        Landed but still armed: send disarm.
    arm_allowed : bool
        Arming may proceed (NOMINAL, estimator converged, fresh telemetry).
    arm_block_reason : str or None
        Why arming is refused, e.g. "estimator not converged".
    engaged : bool
        Offboard has been engaged (armed and in offboard seen together).
    """

    t_us: int
    state: str
    reason: str | None
    changed: bool
    stream_setpoints: bool
    command_land: bool
    request_disarm: bool
    arm_allowed: bool
    arm_block_reason: str | None
    engaged: bool


def _stale(age_s: float | None, limit_s: float, what: str) -> str | None:
    if age_s is None:
        return f"telemetry stale: no {what} received"
    if not age_s <= limit_s:  # also catches NaN
        return f"telemetry stale: {what} {age_s:.2f} s old > {limit_s:.2f} s"
    return None


def _geofence(pos: tuple | None, cfg: FailsafeConfig) -> str | None:
    if pos is None:
        return None
    alt_m = -pos[2]
    if alt_m > cfg.geofence_max_alt_m:
        return f"geofence: altitude {alt_m:.1f} m > {cfg.geofence_max_alt_m:.1f} m"
    radius_m = math.hypot(pos[0], pos[1])
    if radius_m > cfg.geofence_max_radius_m:
        return f"geofence: {radius_m:.1f} m from home > {cfg.geofence_max_radius_m:.1f} m"
    return None


def _nominal_trigger(inp: FailsafeInputs, engaged: bool, cfg: FailsafeConfig, stale: str | None) -> tuple:
    """(next_state, reason) for the NOMINAL rows of the table, after the stop requests; stale: the
    staleness reason of the tick (:func:`_stale_reason`)."""
    if inp.stop_requests == 1:
        return LAND, "operator stop: landing"
    if inp.crash:
        return LAND, inp.crash
    if engaged and not inp.in_offboard:
        return HANDBACK, f"pilot took over: mode {inp.mode}"
    if inp.armed and stale:
        return LAND, stale
    if inp.armed and inp.heartbeat_age_s is not None and not inp.heartbeat_age_s <= cfg.stale_heartbeat_s:
        return LAND, f"heartbeat stale: {inp.heartbeat_age_s:.2f} s old > {cfg.stale_heartbeat_s:.2f} s"
    if engaged and inp.estimate_age_s is not None and not abs(inp.estimate_age_s) <= cfg.stale_estimate_s:
        return LAND, _estimate_clock(inp.estimate_age_s, cfg.stale_estimate_s)
    if inp.armed:
        slow = link_delay_fault(inp.link_delay_s, cfg)
        if slow:
            return LAND, slow
    if engaged and not inp.estimator_converged:
        return LAND, "estimator not converged"
    if engaged and inp.estimate_fault:
        return LAND, f"estimate implausible: {inp.estimate_fault}"
    if inp.armed:
        reason = _geofence(inp.pos_from_home_ned_m, cfg)
        if reason:
            return LAND, reason
    if engaged and inp.excursion:
        return LAND, inp.excursion
    return NOMINAL, None


def _estimate_clock(age_s: float, limit_s: float) -> str:
    if age_s < 0.0:
        return f"estimate clock: {-age_s:.2f} s ahead of the autopilot's > {limit_s:.2f} s"
    return f"estimate clock: {age_s:.2f} s behind the autopilot's > {limit_s:.2f} s"    # (also NaN)


def link_delay_fault(delay_s: float | None, cfg: FailsafeConfig) -> str | None:
    """Why the link is too slow to fly on, or None.

    Parameters
    ----------
    delay_s : the link's measured one-way delay [s] (None: not known, no check; NaN counts as too slow).
    cfg : the bound (``max_link_delay_s``).
    """
    if delay_s is None or delay_s <= cfg.max_link_delay_s:
        return None
    return f"link too slow: one-way delay {delay_s:.3f} s > {cfg.max_link_delay_s:.3f} s"


def estimate_fault(euler_rad, euler_rates_rad_s, pos_from_home_ned_m, vel_ned_m_s, cfg: FailsafeConfig) -> str | None:
    """Why an estimate is physically implausible, or None.

    Parameters
    ----------
    euler_rad : ZYX (roll, pitch, yaw) [rad]; euler_rates_rad_s : their rates [rad/s];
    pos_from_home_ned_m : position relative to home, NED [m]; vel_ned_m_s : velocity, NED [m/s];
    cfg : the bounds (``max_rate_rad_s``, ``max_speed_m_s``, ``max_distance_m``).

    Bounds: every value finite; roll and yaw within +-pi (an estimator's angles are wrapped, so a larger
    one is a runaway, not a vehicle that turned), pitch within +-pi/2 (ZYX); each Euler rate within
    ``max_rate_rad_s``; speed within ``max_speed_m_s``; distance from home within ``max_distance_m``.
    """
    names = ("roll", "pitch", "yaw")
    for name, v, lim in zip(names, euler_rad, (math.pi, 0.5 * math.pi, math.pi)):
        if not abs(v) <= lim + 1e-6:          # (also NaN)
            return f"{name} {v:.3g} rad"
    for name, v in zip(names, euler_rates_rad_s):
        if not abs(v) <= cfg.max_rate_rad_s:
            return f"{name} rate {v:.3g} rad/s > {cfg.max_rate_rad_s:.0f} rad/s"
    speed = math.sqrt(sum(v * v for v in vel_ned_m_s))
    if not speed <= cfg.max_speed_m_s:
        return f"speed {speed:.3g} m/s > {cfg.max_speed_m_s:.0f} m/s"
    dist = math.sqrt(sum(v * v for v in pos_from_home_ned_m))
    if not dist <= cfg.max_distance_m:
        return f"{dist:.3g} m from home > {cfg.max_distance_m:.0f} m"
    return None


def _stale_reason(inp: FailsafeInputs, cfg: FailsafeConfig) -> str | None:
    """Why the telemetry is stale (the attitude's age first, then the altitude's), or None."""
    return (_stale(inp.attitude_age_s, cfg.stale_attitude_s, "attitude")
            or _stale(inp.altitude_age_s, cfg.stale_altitude_s, "altitude"))


def _arm_block(inp: FailsafeInputs, state: str, reason: str | None, stale: str | None,
               cfg: FailsafeConfig) -> str | None:
    if state != NOMINAL:
        return f"failsafe {state}: {reason}"
    if not inp.estimator_converged:
        return "estimator not converged"
    return stale or link_delay_fault(inp.link_delay_s, cfg)


def failsafe_step(mem: FailsafeMemory, inp: FailsafeInputs, cfg: FailsafeConfig) -> tuple:
    """One failsafe tick: the transition table of the module docstring.

    Parameters
    ----------
    mem : FailsafeMemory
        State from the previous tick (``FailsafeMemory()`` at start).
    inp : FailsafeInputs
        This tick's inputs.
    cfg : FailsafeConfig
        Thresholds.

    Returns
    -------
    (FailsafeMemory, FailsafeDecision)
    """
    engaged = mem.engaged or (inp.armed and inp.in_offboard)
    stale = _stale_reason(inp, cfg)       # (read by the NOMINAL rows and the arming condition: once a tick)
    state, reason = mem.state, mem.reason
    land_mode_seen = mem.land_mode_seen
    command_land = False

    if state != EXIT and inp.stop_requests >= 2:
        state, reason = EXIT, "operator stop twice: exit now"
        command_land = inp.armed
    elif state == NOMINAL:
        state, reason = _nominal_trigger(inp, engaged, cfg, stale)
        if state == LAND:
            command_land = inp.armed
    elif state == LAND:
        land_mode_seen = land_mode_seen or inp.in_land_mode
        if inp.landed and not inp.armed:
            state, reason = EXIT, f"landed and disarmed after: {mem.reason}"
        elif inp.armed and land_mode_seen and not inp.in_land_mode and not inp.in_offboard:
            state, reason = HANDBACK, f"pilot took over during landing: mode {inp.mode}"

    changed = state != mem.state
    if changed and state == LAND:
        land_mode_seen = inp.in_land_mode
    landed_since = None
    if state == LAND and inp.landed:
        landed_since = inp.now_us if changed or mem.landed_since_us is None else mem.landed_since_us
    if (changed or reason != mem.reason or engaged != mem.engaged or land_mode_seen != mem.land_mode_seen
            or landed_since != mem.landed_since_us):
        new_mem = FailsafeMemory(state=state, reason=reason, engaged=engaged, land_mode_seen=land_mode_seen,
                                 since_us=inp.now_us if changed else mem.since_us, landed_since_us=landed_since)
    else:
        new_mem = mem           # nothing to remember anew (the usual tick): the memory is immutable
    block = _arm_block(inp, state, reason, stale, cfg)
    # in field order (t_us, state, reason, changed, stream_setpoints, command_land, request_disarm,
    # arm_allowed, arm_block_reason, engaged): ten keywords cost more than the rest of the step, and the
    # dataclass's own constructor twice what flightctl.frozen.maker's does
    decision = _make_decision(inp.now_us, state, reason, changed, state == NOMINAL, command_land,
                                state == LAND and inp.armed and landed_since is not None
                                and inp.now_us - landed_since >= cfg.landed_confirm_s * 1e6,
                                block is None, block, engaged)
    return new_mem, decision


_make_decision = maker(FailsafeDecision)


class Failsafe:
    """Stateful wrapper around :func:`failsafe_step` (same results, memory kept here).

    Parameters
    ----------
    cfg : FailsafeConfig
        Thresholds (defaults: 0.5 s stale attitude and altitude, 10 m altitude, 20 m radius).
    """

    def __init__(self, cfg: FailsafeConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else FailsafeConfig()
        self.memory = FailsafeMemory()

    @property
    def state(self) -> str:
        """Current state: NOMINAL | LAND | HANDBACK | EXIT."""
        return self.memory.state

    def update(self, inp: FailsafeInputs) -> FailsafeDecision:
        """Run one tick and return the decision."""
        self.memory, decision = failsafe_step(self.memory, inp, self.cfg)
        return decision
