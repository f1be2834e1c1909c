"""What flightctl knows about PX4 as a MAVLink peer: its version, which setpoint outputs it accepts, and the
vehicle model a flight on it uses.

Pure functions; the companion calls them with what it received (AUTOPILOT_VERSION, the vehicle params).

Output modes
------------
* ``rates`` and ``attitude`` (SET_ATTITUDE_TARGET, type_mask 128 / 7 or 3): every PX4 since offboard mode
  existed.
* ``actuator`` (SET_ACTUATOR_CONTROL_TARGET, group 0): PX4 up to 1.13 only. PX4 1.14 replaced the mixers by
  control allocation and removed the actuator_controls interface, its MAVLink receiver's handler with it;
  a newer PX4 drops the message silently, so a flight would arm and never get thrust. The companion refuses
  it before arming, from AUTOPILOT_VERSION's flight_sw_version (and refuses it too when PX4 never reports
  its version: it cannot tell then).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: first PX4 version without SET_ACTUATOR_CONTROL_TARGET (major, minor)
ACTUATOR_REMOVED_IN = (1, 14)
#: FIRMWARE_VERSION_TYPE (low byte of flight_sw_version)
_VERSION_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}


@dataclass(frozen=True)
class Px4Version:
    """PX4's flight software version from AUTOPILOT_VERSION.flight_sw_version (major.minor.patch, type)."""

    major: int
    minor: int
    patch: int
    kind: str

    @classmethod
    def from_sw_version(cls, flight_sw_version: int) -> "Px4Version":
        """Decode ``major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE``."""
        v = int(flight_sw_version)
        return cls((v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF,
                   _VERSION_TYPES.get(v & 0xFF, f"type {v & 0xFF}"))

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}" + ("" if self.kind == "official" else f" {self.kind}")


def output_refusal(output: str, version: Px4Version | None) -> str | None:
    """Why PX4 ``version`` (None: it did not report one) cannot fly ``output`` ('rates' | 'attitude' |
    'actuator'), as one line naming the firmware and the mode; None when it can."""
    if output != "actuator":
        return None
    if version is None:
        return ("--output actuator refused: PX4 did not report its version (AUTOPILOT_VERSION), and PX4 1.14 "
                "and later ignore SET_ACTUATOR_CONTROL_TARGET; use --output rates or --output attitude")
    if (version.major, version.minor) >= ACTUATOR_REMOVED_IN:
        return (f"--output actuator refused: PX4 {version} does not accept SET_ACTUATOR_CONTROL_TARGET "
                f"(removed in PX4 1.14); use --output rates or --output attitude")
    return None


#: COM_OBL_RC_ACT values (what PX4 does when the offboard setpoints stop for COM_OF_LOSS_T): commander's
#: offboard-loss failsafe. 0 (the default) is "Position mode", which without RC falls back to RTL.
OFFBOARD_LOSS_ACTIONS = {0: "Position mode (no RC: RTL)", 1: "Altitude mode", 2: "Manual", 3: "Return (RTL)",
                         4: "Land", 5: "Hold", 6: "Terminate", 7: "Disarm"}


def offboard_loss_note(com_obl_rc_act: float | None) -> str:
    """One line on what PX4 does if flightctl's setpoints stop (COM_OBL_RC_ACT), with a warning for the
    actions that fly away from the spot (RTL climbs to RTL_RETURN_ALT first) or drop the vehicle."""
    if com_obl_rc_act is None:
        return "PX4 COM_OBL_RC_ACT unknown (no PARAM_VALUE): check what PX4 does when the offboard setpoints stop"
    v = int(com_obl_rc_act)
    what = OFFBOARD_LOSS_ACTIONS.get(v, f"action {v}")
    line = f"PX4 offboard loss (COM_OBL_RC_ACT {v}): {what} after COM_OF_LOSS_T"
    if v in (0, 3):
        line += "; WARNING: RTL climbs to RTL_RETURN_ALT before it returns: set COM_OBL_RC_ACT 4 (Land) near the ground"
    elif v in (6, 7):
        line += "; WARNING: the motors stop in the air"
    return line


#: COM_OF_LOSS_T the companion sets and checks before flying [s]. PX4 flies the last setpoint until then, and a
#: body rate held for the default 1 s rolled the bundled PX4 (its measured rate model) past 90 deg after a
#: blackout (docs/real-drone.md, losing the companion). PX4 declares the offboard signal lost when no
#: setpoint came within COM_OF_LOSS_T (its range is 0-60 s, steps of 0.01 s; at 0 no setpoint is ever recent
#: and OFFBOARD cannot run): 0.3 s is 60 setpoints at 200 Hz, so neither a lossy link nor a loaded companion's
#: stall trips it by chance, while losing the companion ends within 0.3 s.
OFFBOARD_LOSS_TIMEOUT_S = 0.3
#: the smallest COM_OF_LOSS_T the companion accepts as confirmed: above 0 (OFFBOARD unusable) by 20 setpoints
COM_OF_LOSS_T_MIN_S = 0.1
#: the most a body-rate setpoint may turn the vehicle (per axis) while PX4 holds it for COM_OF_LOSS_T after the
#: companion is lost, before PX4's own failsafe (COM_OBL_RC_ACT) levels it [rad]. 30 deg (1.75 rad/s at 0.3 s)
#: kept every kill as level; 45 deg limits the flight less (the measured rate model asks for up to 2.2 rad/s).
HELD_TURN_MAX_RAD = math.radians(45.0)


def loss_timeout_confirmed(reported_s: float | None, wanted_s: float = OFFBOARD_LOSS_TIMEOUT_S) -> bool:
    """True when PX4's PARAM_VALUE of COM_OF_LOSS_T [s] (None: none came) shows the value the companion set
    (to float32's precision)."""
    return reported_s is not None and math.isfinite(reported_s) and abs(reported_s - wanted_s) < 1e-3 \
        and reported_s >= COM_OF_LOSS_T_MIN_S


def held_rate_limit(loss_timeout_s: float, rate_max_rad_s) -> tuple:
    """Per-axis body-rate limits (p, q, r) [rad/s] for PX4: the setpoint limits, and at most
    ``HELD_TURN_MAX_RAD / loss_timeout_s``, so that the last rate, held for COM_OF_LOSS_T after the companion
    dies, turns the vehicle by at most HELD_TURN_MAX_RAD before PX4's offboard-loss failsafe takes over
    (2.62 rad/s at 0.3 s)."""
    if not loss_timeout_s > 0.0:
        raise ValueError(f"COM_OF_LOSS_T must be positive, got {loss_timeout_s!r}")
    cap = HELD_TURN_MAX_RAD / loss_timeout_s
    return tuple(min(float(m), cap) for m in rate_max_rad_s)


def clamp_rates(rates_frd_rad_s, limits_rad_s) -> tuple:
    """Body rates (p, q, r) [rad/s, FRD] clamped per axis to +-limits."""
    return tuple(min(max(float(w), -m), m) for w, m in zip(rates_frd_rad_s, limits_rad_s))


#: The controller gains flightctl flies rates output to PX4 with, in place of the bundled controller's (the
#: paper vehicle's, for a loop that applies the SMC's torque at once); a controller file of the user's own, and
#: any gain changed from its default (--set), win. PX4's rate loop answers a body-rate setpoint in about 0.09 s
#: (52-57 ms plus 32-36 ms of dead time, identified on PX4 SIH), and the SMC's roll/pitch law through the rate
#: mapping feeds the measured rate back with gain L (lambda + k/Phi) - 1, 6.5 with the paper's gains: on PX4
#: SIH's loop that is unstable (the first flights there grew an oscillation and flipped), and on the bundled
#: SITL's model of PX4's loop it leaves under 6 ms of delay margin, so no flight behind 20 ms + 10 % loss or
#: 50 ms of latency settled (docs/sitl.md, docs/real-drone.md §11). These are PX4 SIH's controller file's
#: (params/vehicles/px4-sih-quadx-controller.yaml): roll/pitch lambda 8 /s, k 7, Phi 1.0 (that gain 0.5);
#: north/east slower than the attitude loop; the tilt capped at 14 deg; no disturbance feed-forward.
RATE_LOOP_GAINS = (
    "controller.axes.roll.lambda_per_s=8.0", "controller.axes.roll.k=7.0", "controller.axes.roll.boundary_layer=1.0",
    "controller.axes.pitch.lambda_per_s=8.0", "controller.axes.pitch.k=7.0",
    "controller.axes.pitch.boundary_layer=1.0",
    "controller.axes.yaw.k=2.4",
    "controller.axes.north.lambda_per_s=1.0", "controller.axes.north.k=1.5",
    "controller.axes.north.boundary_layer=0.5",
    "controller.axes.east.lambda_per_s=1.0", "controller.axes.east.k=1.5", "controller.axes.east.boundary_layer=0.5",
    "controller.max_tilt_deg=14.0", "controller.disturbance_feedforward=false",
)


def flies_rate_loop_gains(output: str, controller_source, default_controllers) -> bool:
    """True when a flight to PX4 with ``output`` takes :data:`RATE_LOOP_GAINS`: rates output, with the controller
    section read from a default params directory's file (``controller_source`` one of the paths
    ``default_controllers``), not from a controller file given for the flight."""
    if output != "rates" or controller_source is None:
        return False
    from pathlib import Path

    return Path(controller_source).resolve() in {Path(p).resolve() for p in default_controllers}
