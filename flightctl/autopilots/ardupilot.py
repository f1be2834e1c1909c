"""What ArduCopter (4.x, GUIDED_NOGPS) accepts from a companion, and the companion's mapping onto it.

Pure functions and constants; the companion (flightctl.companion) does the I/O. What the firmware does,
as read from its source (ArduCopter mode_guided.cpp, GCS_MAVLink_Copter.cpp, AC_AttitudeControl) and
measured on ArduCopter 4.7.0-dev SITL (docs/real-drone.md, ArduPilot section):

* **Setpoints.** SET_ATTITUDE_TARGET only. A message that uses some body-rate fields but not all is
  dropped (and the mode re-initialised), so the rate bits of type_mask are all set or all clear
  (:func:`attitude_type_mask`). SET_ACTUATOR_CONTROL_TARGET is not handled: ``--output actuator`` is
  refused before arming (:func:`refuse_output`).
* **Body rates** are not flown by a rate loop: ArduPilot integrates them into its attitude target and
  flies that target with its own attitude and rate controllers. A companion that sends "measured rate
  plus a correction" (a rate-loop mapping) therefore stacks its own attitude loop on ArduPilot's two, and
  the target runs away from the vehicle (the 60 deg snap of the first flights). Here the companion keeps
  the target ArduPilot integrates, from ATTITUDE_TARGET plus the rates sent since
  (:func:`predict_target`), and sends the body rate that takes that target to the SMC's desired attitude
  in ``TARGET_TC_S`` (:func:`rates_toward_attitude`). The SMC's outer loop (U1, phi_d, theta_d) drives
  ArduPilot's attitude controller, as in attitude output.
* **Thrust** goes to ``set_throttle_out(thrust, apply_angle_boost=true)``: ArduPilot divides it by
  cos(tilt) (ATC_ANGLE_BOOST). The SMC's U1 already is the thrust magnitude for the tilted vehicle, so the
  companion sets ATC_ANGLE_BOOST = 0 (:data:`REQUIRED_PARAMS`). The throttle is linear in thrust:
  ArduPilot inverts its motor thrust curve (MOT_THST_EXPO) itself, so U1 maps linearly through the hover
  thrust (measured by ``flightctl identify``, else MOT_THST_HOVER).
* **GUID_OPTIONS bit 3**: thrust is thrust, not a climb rate.
* **Start.** Motors stay off ARMING_DELAY (2 s) after arming, then spool over MOT_SPOOL_TIME, and only
  with a positive thrust. EXTENDED_SYS_STATE leaves ON_GROUND when the spool-up is complete: the mission
  starts then (:func:`free_to_move`).
* **Landing.** In GUIDED_NOGPS at idle thrust ArduPilot's land detector does not fire (it reported IN_AIR
  for ~70 s on the ground). The companion hands over to LAND mode for the last ``LAND_HANDOVER_M``, and
  the flight ends when EXTENDED_SYS_STATE says ON_GROUND and the heartbeat says disarmed.
* **Altitude**: ArduPilot has no ALTITUDE (141) message (its request is DENIED): LOCAL_POSITION_NED z.
"""

from __future__ import annotations

import math

from flightctl.frames import quaternion_multiply

#: outputs ArduCopter does not take, with the reason (refused before arming)
REFUSED_OUTPUTS = {"actuator": "ArduCopter has no SET_ACTUATOR_CONTROL_TARGET handler (GUIDED_NOGPS takes "
                               "SET_ATTITUDE_TARGET only); use --output rates or --output attitude"}

#: parameters the companion sets before flying, (name, value, MAV_PARAM_TYPE, why)
REQUIRED_PARAMS = (("GUID_OPTIONS", 8, 6, "bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate"),
                   ("ATC_ANGLE_BOOST", 0, 2, "no tilt compensation on top of the SMC's U1, which has it"))

#: telemetry requested from ArduPilot: message id -> interval [us]. ALTITUDE (141) is asked for so that its
#: refusal (ArduPilot lacks it: DENIED) is seen and the altitude source falls back at once.
STREAMS_US = {105: 5_000, 30: 5_000, 32: 20_000, 141: 20_000, 83: 20_000, 245: 50_000, 1: 200_000}

#: time constant of the path on which the body-rate setpoint moves ArduPilot's attitude target to the
#: SMC's desired attitude [s] (ArduPilot's own ATC_INPUT_TC default is 0.15 s)
TARGET_TC_S = 0.10
#: height above the ground below which a landing is handed to ArduPilot's LAND mode [m]
LAND_HANDOVER_M = 0.15
#: MAV_LANDED_STATE_ON_GROUND
ON_GROUND = 1

ATTITUDE_TYPE_MASK_NO_RATES = 7       # ignore roll, pitch and yaw rate: attitude only
ATTITUDE_TYPE_MASK_ALL_RATES = 0      # attitude with all three body rates as feed-forward


def refuse_output(output: str) -> str | None:
    """The one-line refusal of an output mode ArduCopter does not take, or None if it takes it."""
    why = REFUSED_OUTPUTS.get(output)
    return None if why is None else f"ArduPilot (ArduCopter) does not accept --output {output}: {why}"


def attitude_type_mask(yaw_rate_ff_rad_s: float | None) -> tuple:
    """SET_ATTITUDE_TARGET type_mask and body rates (p, q, r) [rad/s] of an attitude setpoint for ArduCopter.

    ArduCopter drops a message whose rate fields are partly used, so a yaw-rate feed-forward is sent with
    all three rates in use (roll and pitch rate 0); without one, all three are ignored (mask 7).
    """
    if yaw_rate_ff_rad_s is None:
        return ATTITUDE_TYPE_MASK_NO_RATES, (0.0, 0.0, 0.0)
    return ATTITUDE_TYPE_MASK_ALL_RATES, (0.0, 0.0, float(yaw_rate_ff_rad_s))


def tilt_at_commanded_heading(output: str) -> bool:
    """True when the SMC's desired tilt must be resolved about the commanded heading psi_d, not the estimated
    one, for this output to ArduCopter.

    Both outputs end in an attitude target that ArduCopter flies whole: an attitude setpoint is the target, and
    rate setpoints steer the integrated target to (roll_d, pitch_d, psi_d) (:func:`rates_toward_attitude`).
    ArduCopter's attitude controller tilts that target's thrust vector first and turns the heading after, so a
    tilt computed about the current heading points the acceleration the wrong way, by the heading error, while
    the vehicle still turns to psi_d (a fresh vehicle's first flight turns about 95 deg at take-off).
    """
    return output in ("rates", "attitude")


def free_to_move(armed: bool, landed_state: int | None) -> bool:
    """True once ArduPilot has spooled up after arming (EXTENDED_SYS_STATE no longer ON_GROUND)."""
    return bool(armed) and landed_state is not None and landed_state != ON_GROUND


def _rotate_body(q_wxyz: tuple, rates_frd_rad_s: tuple, dt_s: float) -> tuple:
    """q (x) exp(omega dt / 2): the attitude q after turning at body rates omega for dt [rad/s, s]."""
    p, q, r = rates_frd_rad_s
    n = math.sqrt(p * p + q * q + r * r)
    a = 0.5 * n * dt_s
    if n < 1e-12:
        return q_wxyz
    s = math.sin(a) / n
    return quaternion_multiply(q_wxyz, (math.cos(a), p * s, q * s, r * s))


#: ArduCopter's default angular-acceleration limits ATC_ACCEL_R_MAX, ATC_ACCEL_P_MAX (110000 cdeg/s^2) and
#: ATC_ACCEL_Y_MAX (27000 cdeg/s^2) [rad/s^2]: its input shaping slews a body-rate command at these before
#: integrating it into the attitude target (AC_AttitudeControl, rate feed-forward on)
ACCEL_MAX_RAD_S2 = (math.radians(1100.0), math.radians(1100.0), math.radians(270.0))


def _slew(w: tuple, cmd: tuple, accel_max: tuple, dt_s: float) -> tuple:
    """The shaped body rate after dt_s: w moved towards cmd by at most accel_max * dt_s per axis [rad/s]."""
    return tuple(wi + min(max(c - wi, -a * dt_s), a * dt_s) for wi, c, a in zip(w, cmd, accel_max))


def predict_target(q_reported: tuple, t_reported_us: int, sent, now_us: int, rates_reported=None,
                   accel_max_rad_s2=None, uplink_us: int = 0) -> tuple:
    """ArduPilot's attitude target at ``now_us + uplink_us``: the reported one turned by the body rates sent since.

    Parameters
    ----------
    q_reported : ATTITUDE_TARGET attitude (w, x, y, z), FRD -> NED, at ``t_reported_us``.
    t_reported_us : its time [us] (autopilot clock).
    sent : sequence of (t_us, (p, q, r)) of the rate setpoints sent, oldest first, autopilot clock [us, rad/s];
        each holds from its arrival (``t_us + uplink_us``) until the next one's (ArduPilot keeps the last one).
    now_us : the time of the prediction [us] (our "now" on the autopilot clock).
    rates_reported : ATTITUDE_TARGET's body rates at ``t_reported_us`` (p, q, r) [rad/s, FRD]: ArduPilot's shaped
        rate then. With ``accel_max_rad_s2`` the rates are slewed from it at those limits, as ArduPilot's input
        shaping does; None: each rate applies at once.
    accel_max_rad_s2 : per-axis acceleration limits [rad/s^2] (:data:`ACCEL_MAX_RAD_S2`), or None.
    uplink_us : the link's delay from us to the autopilot [us]: a setpoint sent at t acts from t + uplink_us,
        and the prediction is for when the setpoint sent now arrives, ``now_us + uplink_us`` (the target it
        will act on). 0: no delay.

    Returns
    -------
    tuple of 4 float: the predicted target (w, x, y, z), unit norm.
    """
    q = q_reported
    items = list(sent)
    shape = rates_reported is not None and accel_max_rad_s2 is not None
    w = tuple(rates_reported) if shape else None
    end_us = now_us + uplink_us
    for i, (t_us, rates) in enumerate(items):
        t_end = items[i + 1][0] + uplink_us if i + 1 < len(items) else end_us
        t_begin = max(t_us + uplink_us, t_reported_us)
        if t_end > t_begin:
            dt = (t_end - t_begin) * 1e-6
            if shape:
                # the shaped rate moves linearly while it slews: its mean over the step turns the target
                w_end = _slew(w, rates, accel_max_rad_s2, dt)
                q = _rotate_body(q, tuple(0.5 * (a + b) for a, b in zip(w, w_end)), dt)
                w = w_end
            else:
                q = _rotate_body(q, rates, dt)
    w_, x, y, z = q
    n = math.sqrt(w_ * w_ + x * x + y * y + z * z)
    return (w_ / n, x / n, y / n, z / n)


def drop_superseded(sent, t_reported_us: int, uplink_us: int = 0) -> None:
    """Forget the rate setpoints (a deque of (t_us, rates), oldest first) that no longer matter to
    :func:`predict_target` from a report at ``t_reported_us``: those replaced before it, keeping the one in
    force then (a setpoint sent at t acts from t + uplink_us) [us]."""
    while len(sent) > 1 and sent[1][0] + uplink_us <= t_reported_us:
        sent.popleft()


def uplink_delay_us(rtt_ns) -> int:
    """The link's one-way delay from us to the autopilot [us], from the TIMESYNC round trips [ns] (the recent
    ones, newest last): half the shortest of the last 16 (queueing only adds delay; a symmetric link), 0 without
    any."""
    recent = list(rtt_ns)[-16:]
    return int(min(recent) // 2000) if recent else 0


#: the outer-loop gains of attitude output (the autopilot's attitude loop flies the SMC's roll and pitch,
#: slower than the SMC's own, so north and east must be slower too): on ArduPilot, rate output ends in the
#: same attitude controller (:func:`rates_toward_attitude`), so it takes them too. With the default (torque-
#: output) gains there the bundled ArduPilot's hover swung 4 deg RMS about the SMC's attitude with no fault,
#: 18-22 deg with 50 ms of one-way latency (to 44 deg of tilt), and crashed with 100 ms.
def softened_outer_loop(output: str) -> bool:
    """True when this output to ArduCopter needs the attitude-output outer-loop gains (the SMC's roll and
    pitch are flown by ArduPilot's attitude controller): 'rates' and 'attitude'."""
    return output in ("rates", "attitude")


def with_overrides(cfg, overrides, explicit=()):
    """``cfg`` (a Config) with ``overrides`` ("dotted.key=value") applied and re-validated
    (:func:`flightctl.config.with_overrides`), except the keys in ``explicit`` (the flight's own --set
    overrides, which win)."""
    from flightctl.config import with_overrides as apply_overrides

    keys = {str(e).split("=", 1)[0].strip() for e in explicit}
    chosen = [o for o in overrides if o.split("=", 1)[0].strip() not in keys]
    return apply_overrides(cfg, chosen) if chosen else cfg


def rates_toward_attitude(q_target: tuple, q_desired: tuple, tau_s: float, rate_max_rad_s=None) -> tuple:
    """Body rates (p, q, r) [rad/s, FRD] that turn the target attitude into the desired one in about tau_s.

    The rotation from target to desired, in the target's body frame, as a rotation vector (axis times
    angle, the short way round), divided by tau_s, and clamped per axis to +-rate_max_rad_s.
    """
    tw, tx, ty, tz = q_target
    ew, ex, ey, ez = quaternion_multiply((tw, -tx, -ty, -tz), q_desired)
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    vn = math.sqrt(ex * ex + ey * ey + ez * ez)
    if vn < 1e-12:
        return 0.0, 0.0, 0.0
    angle = 2.0 * math.atan2(vn, ew)
    k = angle / (vn * tau_s)
    rates = [ex * k, ey * k, ez * k]
    if rate_max_rad_s is not None:
        rates = [min(max(w, -m), m) for w, m in zip(rates, rate_max_rad_s)]
    return tuple(float(w) for w in rates)


#: a requested stream that has not come is asked for again this often [s] (ArduPilot streams only what was
#: asked, so a SET_MESSAGE_INTERVAL lost on the link means that stream never comes)
STREAM_RETRY_S = 1.0


def streams_to_request_again(requested_us: dict, received: set, refused: set) -> dict:
    """The stream requests to send again: those not refused whose message has not come yet.

    Parameters
    ----------
    requested_us : message id -> interval [us] of the SET_MESSAGE_INTERVAL requests sent.
    received : names of the message types received so far ("ATTITUDE", ...).
    refused : message ids whose request was answered with something other than ACCEPTED, or given up.

    Returns
    -------
    dict: message id -> interval [us], in the order of ``requested_us``.
    """
    from pymavlink.dialects.v20 import ardupilotmega as _mav

    out = {}
    for mid, us in requested_us.items():
        cls = _mav.mavlink_map.get(mid)
        if mid in refused or cls is None or cls.msgname in received:
            continue
        out[mid] = us
    return out


#: the most a body-rate setpoint may turn ArduPilot's attitude target while it is held for GUID_TIMEOUT
#: after the companion is lost [rad]: ArduCopter integrates the last rate until then
HELD_TURN_MAX_RAD = math.radians(20.0)


def held_rate_limit(guid_timeout_s: float, rate_max_rad_s) -> tuple:
    """Per-axis body-rate limits (p, q, r) [rad/s] for ArduPilot: the setpoint limits, and at most
    ``HELD_TURN_MAX_RAD / guid_timeout_s``, so that the last rate, held for GUID_TIMEOUT after the companion
    dies, turns the attitude target by at most HELD_TURN_MAX_RAD before ArduPilot levels."""
    cap = HELD_TURN_MAX_RAD / guid_timeout_s
    return tuple(min(float(m), cap) for m in rate_max_rad_s)
