"""The mission's limits: was a flight flown within them? (pure and clock-free).

A flight that landed and disarmed without a crash sign may still not have flown its mission: a vehicle that
swung metres past its target, or tilted far beyond anything the controller commands, and then came down in one
piece did not fly the profile. ``completed: true`` means the mission was flown within its limits, so the
companion checks them once the vehicle is down, over the whole flight:

=========================  =============================================================  ======================
limit                      breached when                                                  message (example)
=========================  =============================================================  ======================
excursion                  the position leaves the box spanned by the reference path,     "left the mission's box
                           widened by ``max_excursion_m`` on every side (NED)             by 1.62 m (limit 0.50)"
tilt                       the autopilot's tilt exceeds ``max_tilt_deg``                  "tilt 52 deg > 45 deg"
hold point                 while the reference holds still in the air (a goto's target),  "never came within
                           the vehicle never comes within ``max_miss_m`` of that point    0.25 m of the hold
                                                                                          point (1.00, 1.00,
                                                                                          -1.00) m: closest
                                                                                          1.41 m"
=========================  =============================================================  ======================

Only the ticks where the reference is in the air count (more than ``GROUND_M`` above its lowest point): on
the pad before lift-off and after touchdown the vehicle is on the ground, where an estimate may wander
(the raw-sensor estimator's altitude drifts after touchdown) without anything having flown off.

The box, not the distance to the moving reference: a vehicle lags its reference while it climbs off the pad
(0.5-0.7 m on real ArduCopter in flights that meet every target), and that lag is the settling metric's
business; leaving the region the mission flies through is not. 0.5 m is ten times the 5 % band of a 1 m step.
The tilt limit is 15 deg above the controller's default tilt clamp (30 deg): a vehicle that far beyond what
was ever commanded was not under control. The box alone would pass a vehicle that took off and never moved
towards its target (the start is a corner of the box), so each point where the reference holds still in the
air for at least ``HOLD_TICKS`` ticks must be reached: 0.25 m is a quarter of the paper's 1 m steps and five
times their 5 % band, and the paper's profile holds its target for 7.6 s, long enough for a lagging vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MissionLimits", "limits_breach", "box_excursion", "GROUND_M"]

#: a reference less than this above its lowest point is on the ground [m]
GROUND_M = 0.05
#: a reference still for at least this many consecutive ticks in the air is a hold point
HOLD_TICKS = 20


@dataclass(frozen=True, slots=True)
class MissionLimits:
    """The limits of the module docstring.

    Attributes
    ----------
    max_excursion_m : float
        How far the position may leave the reference path's box, per axis [m].
    max_tilt_deg : float
        Largest tilt the autopilot may report [deg].
    max_miss_m : float
        How close the vehicle must come to each hold point of the reference, while it holds there [m].
    """

    max_excursion_m: float = 0.5
    max_tilt_deg: float = 45.0
    max_miss_m: float = 0.25

    def __post_init__(self) -> None:
        for name in ("max_excursion_m", "max_tilt_deg", "max_miss_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")


def limits_breach(pos_ned_m, ref_ned_m, peak_tilt_deg: float | None,
                  limits: MissionLimits = MissionLimits()) -> str | None:
    """The first limit the flight breached, as one line; None when it stayed within them.

    Parameters
    ----------
    pos_ned_m : array (n, 3)
        The vehicle's position over the flight, NED [m] (non-finite rows are ignored).
    ref_ned_m : array (n, 3)
        The mission's reference position at the same ticks, NED [m]; only the ticks where it is in the air
        count (module docstring).
    peak_tilt_deg : float or None
        The largest tilt the autopilot reported [deg]; None = no attitude seen (no tilt check).
    limits : MissionLimits
    """
    if peak_tilt_deg is not None and peak_tilt_deg > limits.max_tilt_deg:
        return f"tilt {peak_tilt_deg:.0f} deg > {limits.max_tilt_deg:.0f} deg"
    pos = np.asarray(pos_ned_m, dtype=float).reshape(-1, 3)
    ref = np.asarray(ref_ned_m, dtype=float).reshape(-1, 3)
    n = min(len(pos), len(ref))                            # (the same ticks; a record cut short is cut to both)
    pos, ref = pos[:n], ref[:n]
    ok = np.isfinite(pos).all(axis=1) & np.isfinite(ref).all(axis=1)
    pos, ref = pos[ok], ref[ok]
    if not len(ref):
        return None
    airborne = ref[:, 2] < ref[:, 2].max() - GROUND_M       # NED down: the ground is the largest down
    pos, ref = pos[airborne], ref[airborne]
    if not len(ref):
        return None
    lo, hi = ref.min(axis=0), ref.max(axis=0)
    out = np.maximum(lo - pos, pos - hi).max(axis=0)       # per axis: how far outside the box [m]
    axis = int(np.argmax(out))
    if out[axis] > limits.max_excursion_m:
        return _left_box(float(out[axis]), axis, limits.max_excursion_m)
    for start, stop in _holds(ref):
        point = ref[start]
        closest = float(np.linalg.norm(pos[start:stop] - point, axis=1).min())
        if closest > limits.max_miss_m:
            where = ", ".join(f"{v:.2f}" for v in point)
            return (f"never came within {limits.max_miss_m:.2f} m of the hold point ({where}) m: "
                    f"closest {closest:.2f} m")
    return None


def _left_box(out_m: float, axis: int, limit_m: float) -> str:
    return f"left the mission's box by {out_m:.2f} m ({('north', 'east', 'down')[axis]}; limit {limit_m:.2f} m)"


def box_excursion(pos_ned_m, lo_ned_m, hi_ned_m, limits: MissionLimits = MissionLimits()) -> str | None:
    """The excursion limit checked at one tick of the flight (the in-flight form of :func:`limits_breach`'s
    first row), as its one line; None when the position is within ``max_excursion_m`` of the box.

    Parameters
    ----------
    pos_ned_m : 3 floats
        The vehicle's position, NED [m] (a non-finite one is not judged here: None).
    lo_ned_m, hi_ned_m : 3 floats each
        The box's corners, NED [m]: the smallest and largest value of each axis over the mission's path.
    limits : MissionLimits

    The caller judges only ticks where the reference is in the air, as :func:`limits_breach` does; with a box
    that holds the whole path (the corners of its segments' end points: each segment moves monotonically between
    them), a flight this trips would also fail :func:`limits_breach` at its end, so no flight that would end
    completed is stopped by it.
    """
    worst, axis = 0.0, 0
    for i in range(3):
        p = pos_ned_m[i]
        out = max(lo_ned_m[i] - p, p - hi_ned_m[i])
        if out > worst:                    # (False for NaN: a non-finite estimate is another row's business)
            worst, axis = out, i
    if worst > limits.max_excursion_m:
        return _left_box(worst, axis, limits.max_excursion_m)
    return None


def _holds(ref: np.ndarray) -> list:
    """[start, stop) index ranges where ``ref`` (n, 3) stays exactly still for at least HOLD_TICKS rows."""
    if len(ref) < HOLD_TICKS:
        return []
    still = np.concatenate(([False], (np.abs(np.diff(ref, axis=0)) <= 1e-9).all(axis=1)))
    out, start = [], None
    for i, s in enumerate(still):
        if s and start is None:
            start = i - 1
        elif not s and start is not None:
            if i - start >= HOLD_TICKS:
                out.append((start, i))
            start = None
    if start is not None and len(ref) - start >= HOLD_TICKS:
        out.append((start, len(ref)))
    return out
