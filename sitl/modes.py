"""Flight modes of the emulated autopilots and their MAVLink encoding (HEARTBEAT custom_mode, base_mode).

PX4 (``src/modules/mavlink/streams/HEARTBEAT.hpp``, ``px4_custom_mode.h``): ``custom_mode`` holds the main
mode in byte 2 and the sub mode in byte 3, so OFFBOARD is ``6 << 16`` and AUTO.LAND ``(6 << 24) | (4 << 16)``.
Main modes: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub modes: READY 1,
TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6.

ArduPilot Copter (``ArduCopter/mode.h``): ``custom_mode`` is the mode number: STABILIZE 0, ACRO 1, ALT_HOLD 2,
AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16, BRAKE 17, GUIDED_NOGPS 20.

Every mode maps to a personality-neutral :class:`Behaviour` that the autopilot executes. PX4 accepts every mode
while disarmed, including MANUAL, ACRO and AUTO.MISSION, but a mode that needs manual control (MANUAL, ACRO,
STABILIZED, ALTCTL, POSCTL) or a mission cannot run here: arming in it, or switching to it armed, is refused
(:mod:`sitl.px4_rules`). ArduPilot accepts ACRO and (disarmed) AUTO, as ArduCopter does; its STABILIZE, ALT_HOLD
and LOITER behave as if the sticks were centred.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

__all__ = [
    "Behaviour", "ModeSpec", "Personality", "PX4_MODES", "ARDUPILOT_MODES", "px4_custom_mode", "mode_table",
    "find_mode", "px4_mode_from_command", "PX4_FAILSAFE_MODES", "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED",
    "MAV_MODE_FLAG_SAFETY_ARMED",
]

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

_PX4_AUTO_FLAGS = MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
_PX4_MANUAL_FLAGS = MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED


class Personality(str, Enum):
    """Which autopilot the SITL impersonates."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class Behaviour(Enum):
    """What the autopilot does in a mode (personality-neutral)."""

    LEVEL = "level"          #: level attitude, heading held, hover thrust (sticks centred)
    ALT_HOLD = "alt_hold"    #: level attitude, heading held, altitude held
    POS_HOLD = "pos_hold"    #: position and heading held (PX4 Hold/POSCTL, ArduPilot LOITER)
    TAKEOFF = "takeoff"      #: climb to the takeoff altitude, then hold
    LAND = "land"            #: descend at the land speed, detect touchdown, disarm
    RTL = "rtl"              #: climb to the return altitude, fly home, land
    EXTERNAL = "external"    #: follow the companion's setpoints (PX4 OFFBOARD, ArduPilot GUIDED*)


@dataclass(frozen=True)
class ModeSpec:
    """One flight mode of a personality.

    Attributes
    ----------
    name : str
        Display name ("AUTO.LOITER", "GUIDED", ...).
    custom_mode : int
        HEARTBEAT.custom_mode of the mode.
    behaviour : Behaviour
        What the autopilot executes.
    arming_allowed : bool
        Whether the vehicle may be armed in this mode (without force).
    base_flags : int
        MAV_MODE_FLAG bits of HEARTBEAT.base_mode besides CUSTOM_MODE_ENABLED and SAFETY_ARMED.
    idle_behaviour : Behaviour or None
        For EXTERNAL modes that accept entry without a setpoint (ArduPilot GUIDED / GUIDED_NOGPS): what the
        vehicle does until the first setpoint arrives.
    """

    name: str
    custom_mode: int
    behaviour: Behaviour
    arming_allowed: bool
    base_flags: int
    idle_behaviour: Behaviour | None = None


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 HEARTBEAT custom_mode: main mode in byte 2, sub mode in byte 3.

    Parameters
    ----------
    main_mode : int
        PX4 main mode (1..7).
    sub_mode : int, optional
        PX4 sub mode (AUTO: 1..6). Default 0.

    Returns
    -------
    int
        ``(sub_mode << 24) | (main_mode << 16)``.
    """
    return ((int(sub_mode) & 0xFF) << 24) | ((int(main_mode) & 0xFF) << 16)


PX4_MODES: tuple[ModeSpec, ...] = (
    # MANUAL, ACRO (manual control) and AUTO.MISSION (a mission) can be selected disarmed but never run here
    # (sitl.px4_rules); their behaviour only matters after a forced arm.
    ModeSpec("MANUAL", px4_custom_mode(1), Behaviour.LEVEL, True, _PX4_MANUAL_FLAGS),
    ModeSpec("ALTCTL", px4_custom_mode(2), Behaviour.ALT_HOLD, True, _PX4_MANUAL_FLAGS),
    ModeSpec("POSCTL", px4_custom_mode(3), Behaviour.POS_HOLD, True, _PX4_MANUAL_FLAGS),
    ModeSpec("AUTO.TAKEOFF", px4_custom_mode(4, 2), Behaviour.TAKEOFF, True, _PX4_AUTO_FLAGS),
    ModeSpec("AUTO.LOITER", px4_custom_mode(4, 3), Behaviour.POS_HOLD, True, _PX4_AUTO_FLAGS),
    ModeSpec("AUTO.MISSION", px4_custom_mode(4, 4), Behaviour.POS_HOLD, True, _PX4_AUTO_FLAGS),
    ModeSpec("ACRO", px4_custom_mode(5), Behaviour.LEVEL, True, MAV_MODE_FLAG_MANUAL_INPUT_ENABLED),
    ModeSpec("AUTO.RTL", px4_custom_mode(4, 5), Behaviour.RTL, False, _PX4_AUTO_FLAGS),
    ModeSpec("AUTO.LAND", px4_custom_mode(4, 6), Behaviour.LAND, False, _PX4_AUTO_FLAGS),
    # PX4 sets no control flags in OFFBOARD (base_mode 1, 129 armed)
    ModeSpec("OFFBOARD", px4_custom_mode(6), Behaviour.EXTERNAL, True, 0),
    ModeSpec("STABILIZED", px4_custom_mode(7), Behaviour.LEVEL, True, _PX4_MANUAL_FLAGS),
)

_AP_BASE = MAV_MODE_FLAG_STABILIZE_ENABLED | MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_AP_GUIDED = _AP_BASE | MAV_MODE_FLAG_GUIDED_ENABLED

ARDUPILOT_MODES: tuple[ModeSpec, ...] = (
    ModeSpec("STABILIZE", 0, Behaviour.LEVEL, True, _AP_BASE),
    # ACRO with centred sticks holds zero rates (level here); AUTO without a mission is entered only while
    # disarmed and refuses arming (sitl.ardupilot_rules)
    ModeSpec("ACRO", 1, Behaviour.LEVEL, True, _AP_BASE),
    ModeSpec("AUTO", 3, Behaviour.POS_HOLD, False, _AP_GUIDED),
    ModeSpec("ALT_HOLD", 2, Behaviour.ALT_HOLD, True, _AP_BASE),
    ModeSpec("GUIDED", 4, Behaviour.EXTERNAL, True, _AP_GUIDED, idle_behaviour=Behaviour.POS_HOLD),
    ModeSpec("LOITER", 5, Behaviour.POS_HOLD, True, _AP_GUIDED),
    ModeSpec("RTL", 6, Behaviour.RTL, False, _AP_GUIDED),
    ModeSpec("LAND", 9, Behaviour.LAND, False, _AP_BASE),
    ModeSpec("POSHOLD", 16, Behaviour.POS_HOLD, True, _AP_GUIDED),      # sticks centred: holds position
    ModeSpec("BRAKE", 17, Behaviour.POS_HOLD, False, _AP_GUIDED),       # stops and holds; does not arm
    ModeSpec("GUIDED_NOGPS", 20, Behaviour.EXTERNAL, True, _AP_BASE, idle_behaviour=Behaviour.ALT_HOLD),
)

#: PX4 COM_OBL_RC_ACT value -> the mode it asks for (None: 6 Terminate and 7 Disarm stop the motors); without manual
#: control 0, 1 and 2 end in AUTO.RTL (sitl.px4_rules.offboard_loss_mode).
PX4_FAILSAFE_MODES: dict[int, str | None] = {
    0: "POSCTL", 1: "ALTCTL", 2: "STABILIZED", 3: "AUTO.RTL", 4: "AUTO.LAND", 5: "AUTO.LOITER", 6: None, 7: None,
}


def mode_table(personality: Personality) -> tuple[ModeSpec, ...]:
    """The emulated modes of a personality."""
    return PX4_MODES if personality is Personality.PX4 else ARDUPILOT_MODES


def find_mode(personality: Personality, name: str | None = None, custom_mode: int | None = None) -> ModeSpec | None:
    """Look a mode up by name or by HEARTBEAT custom_mode; ``None`` if the personality does not emulate it."""
    for spec in mode_table(personality):
        if (name is not None and spec.name == name) or (custom_mode is not None and spec.custom_mode == custom_mode):
            return spec
    return None


def px4_mode_from_command(main_mode: float, sub_mode: float) -> ModeSpec | None:
    """The PX4 mode that DO_SET_MODE (param2 = main, param3 = sub) selects, or ``None`` if not emulated.

    The sub mode matters only for AUTO (main mode 4); PX4 ignores it otherwise.
    """
    try:
        main, sub = int(main_mode), int(sub_mode)
    except (ValueError, OverflowError):  # NaN or infinite parameters
        return None
    if main != 4:
        sub = 0
    return find_mode(Personality.PX4, custom_mode=px4_custom_mode(main, sub))
