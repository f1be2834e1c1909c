"""Crash and flip detection from the autopilot's own telemetry (pure and clock-free).

A crashed vehicle often ends looking like a landed one: an autopilot (and the bundled SITL) stops the
motors, disarms, and reports it on the ground. Taken at face value that is "landed and disarmed", and a
crash would be reported as a completed mission. So the companion watches for the signs of a crash itself,
each from what the autopilot reports (not from its own estimate, which a crash may have diverged):

=============================  ==============================================  ======================================
sign                           condition                                       cause (example)
=============================  ==============================================  ======================================
flip / excessive tilt          ATTITUDE tilt > ``max_tilt_deg``                "crash: tilt 97 deg > 80 deg"
impact                         descending faster than ``impact_speed_m_s``     "crash: impact at 3.1 m/s descent"
                               within ``impact_height_m`` of home
autopilot says so              STATUSTEXT containing "crash" (PX4, ArduPilot,  "crash: autopilot: Crash detected,
                               bundled SITL)                                   motors stopped"
disarmed in the air            armed -> disarmed while the vehicle was not     "crash: disarmed in the air (2.3 m
                               on the ground, with no disarm asked by us and   above home)"
                               no telemetry gap before it
=============================  ==============================================  ======================================

The first sign seen is kept (:attr:`CrashDetector.reason`); it feeds the failsafe's crash row
(:mod:`flightctl.safety.failsafe`) and makes the flight's summary ``crashed: true``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["CrashConfig", "CrashDetector", "tilt_deg"]


@dataclass(frozen=True, slots=True)
class CrashConfig:
    """Crash thresholds.

    Attributes
    ----------
    max_tilt_deg : float
        Tilt (angle between body down and world down) beyond which the vehicle counts as flipped [deg].
    impact_speed_m_s : float
        Descent speed (NED v_d, down positive) that is an impact near the ground [m/s].
    impact_height_m : float
        Height above home within which a fast descent is an impact [m].
    air_height_m : float
        Height above home beyond which the vehicle is in the air (for the disarm-in-the-air sign) [m].
    """

    max_tilt_deg: float = 80.0
    impact_speed_m_s: float = 2.0
    impact_height_m: float = 0.3
    air_height_m: float = 0.3


def tilt_deg(roll_rad: float, pitch_rad: float) -> float:
    """Tilt of ZYX Euler roll and pitch [rad]: the angle between body z and world z [deg] (180 = upside down)."""
    c = math.cos(roll_rad) * math.cos(pitch_rad)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


class CrashDetector:
    """The crash signs of the module docstring, fed as the telemetry arrives; ``reason`` is the first one seen.

    Parameters
    ----------
    cfg : CrashConfig
    """

    def __init__(self, cfg: CrashConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else CrashConfig()
        self.reason: str | None = None
        self.t_us: int | None = None          # autopilot time of the sign [us] (None: not known)
        self.height_m: float | None = None    # newest height above home [m]
        self.peak_tilt_deg: float | None = None   # largest tilt reported so far [deg] (flightctl.safety.limits)
        self._armed: bool | None = None

    @property
    def crashed(self) -> bool:
        """A crash sign has been seen."""
        return self.reason is not None

    def _set(self, reason: str, t_us: int | None = None) -> None:
        if self.reason is None:
            self.reason, self.t_us = f"crash: {reason}", t_us

    def on_attitude(self, t_us: int, roll_rad: float, pitch_rad: float) -> None:
        """An ATTITUDE sample (ZYX roll, pitch [rad]) at autopilot time t_us [us]."""
        tilt = tilt_deg(roll_rad, pitch_rad)
        if self.peak_tilt_deg is None or tilt > self.peak_tilt_deg:
            self.peak_tilt_deg = tilt
        if tilt > self.cfg.max_tilt_deg:
            self._set(f"tilt {tilt:.0f} deg > {self.cfg.max_tilt_deg:.0f} deg", t_us)

    def on_position(self, t_us: int, height_m: float, vd_m_s: float) -> None:
        """A LOCAL_POSITION_NED: height above home (up) [m] and the NED down velocity [m/s], at t_us [us]."""
        self.height_m = height_m
        if vd_m_s > self.cfg.impact_speed_m_s and height_m < self.cfg.impact_height_m:
            self._set(f"impact at {vd_m_s:.1f} m/s descent", t_us)

    def on_statustext(self, text: str) -> None:
        """A STATUSTEXT from the autopilot."""
        if "crash" in text.lower():
            self._set(f"autopilot: {text}")

    def on_armed(self, armed: bool, on_ground: bool, disarm_requested: bool, fresh: bool = True) -> None:
        """The armed flag of a HEARTBEAT; on_ground: the autopilot's landed state says on the ground (or the
        height above home is under ``air_height_m``); disarm_requested: the companion asked for a disarm;
        fresh: the heartbeat before it and the position are recent (after a telemetry gap the vehicle may have
        landed unseen: a disarm then proves nothing)."""
        was = self._armed
        self._armed = armed
        if was and not armed and fresh and not on_ground and not disarm_requested:
            h = self.height_m
            where = f" ({h:.1f} m above home)" if h is not None else ""
            self._set(f"disarmed in the air{where}")
