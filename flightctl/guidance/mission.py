"""Mission profiles as functions of time: timed segments from params/mission.yaml (docs/model.md §9).

Segments:
* ``goto``: from the previous reference point to ``target_ned_m`` along the smooth 7th-order
  transition of ``smooth_s`` seconds (0 = the paper's step), then hold until ``end_s``.
* ``land``: from the previous point descend at ``descent_rate_m_s`` to the ground (the start
  point's down coordinate) and
  stay there; the controller idles the motors once the vehicle is below ``idle_below_m``.

The reference also carries the roll/pitch that its acceleration implies (attitude feed-forward,
docs/model.md §13) and their first two time derivatives, by central differences of the exact
inversion (:func:`flightctl.frames.tilt_from_accel`) of the analytic reference acceleration.
The arithmetic is in :mod:`flightctl.guidance.segments` (pure functions of a segment table, compiled).
"""

from __future__ import annotations

import math

import numpy as np

from flightctl.frames import wrap_pi
from flightctl.frozen import maker
from flightctl.guidance.segments import HOLD, compiled_reference_values, segment_table
from flightctl.guidance.trajectory import duration_for_accel
from flightctl.jit import JIT
from flightctl.types import Reference

_make_reference = maker(Reference)    # Reference(...), positional, at half the cost (flightctl.frozen)
_FF_STEP_S = 2e-3
#: share of the yaw authority U4_max / J_z [rad/s^2] a heading turn may ask for: the rest is the yaw law's
#: margin, and the mixer gives yaw up first when the rotors saturate (a 90 deg turn in the paper's 2.4 s
#: asked for 60 % and the yaw then ran 35 deg past psi_d)
YAW_ACCEL_SHARE = 0.1


class MissionReference:
    """Reference generator for one mission profile.

    Parameters
    ----------
    profile : MissionProfile config (heading_deg, start_ned_m, duration_s, segments).
    vehicle : VehicleConfig of the controller's (nominal) model, for the drag and gravity used in
        the attitude feed-forward.
    yaw0_rad : the vehicle's heading at mission time 0 [rad] (None: the profile's). When it differs from
        the profile's heading, psi_d turns from it to the profile's the shorter way along the smooth step,
        over the first goto's smoothing time or longer: long enough that the turn's yaw acceleration stays
        within :data:`YAW_ACCEL_SHARE` of the vehicle's yaw authority U4_max / J_z. The reference then
        carries the turn's rate and acceleration (the yaw feed-forward of the yaw law; in attitude output
        the yaw-rate feed-forward of SET_ATTITUDE_TARGET).
    """

    def __init__(self, profile, vehicle, yaw0_rad: float | None = None) -> None:
        self.profile = profile
        #: the profile's heading psi_d [rad], where the reference ends up
        self.yaw_rad = math.radians(profile.heading_deg)
        if yaw0_rad is None:
            self._heading = (self.yaw_rad, 0.0, 0.0)
        else:
            turn = wrap_pi(self.yaw_rad - float(yaw0_rad))
            first = profile.segments[0] if profile.segments else None
            turn_s = float(first.smooth_s or 0.0) if first is not None and first.kind == "goto" else 0.0
            if turn != 0.0:
                authority = vehicle.u4_max_nm / vehicle.inertia_kg_m2[2]
                turn_s = max(turn_s, duration_for_accel(turn, YAW_ACCEL_SHARE * authority))
            self._heading = (float(yaw0_rad), turn, turn_s)
        self.g = vehicle.gravity_m_s2
        self.drag_per_kg = tuple(d / vehicle.mass_kg for d in vehicle.linear_drag_n_s_per_m)
        self.start = tuple(profile.start_ned_m)
        self._segments = []
        #: (rest segment, position, velocity) of the last reference at rest, and that Reference: a hold
        #: or a finished landing has the same reference on every tick (and a Reference is immutable)
        self._rest_key = None
        self._rest_ref = None
        if not profile.segments:
            raise ValueError("a mission profile needs at least one segment")
        t0 = 0.0
        p0 = self.start
        for seg in profile.segments:
            if seg.kind == "goto":
                p1 = tuple(seg.target_ned_m)
            else:
                p1 = (p0[0], p0[1], self.start[2])   # the ground is where the mission started
            self._segments.append((t0, seg, p0, p1))
            t0, p0 = seg.end_s, p1
        #: the segments as the reference's pure functions take them (flightctl.guidance.segments)
        self._table = segment_table(self._segments)
        #: per segment: (known, roll, pitch) of the tilt at rest, taken the first time it is at rest
        self._rest_tilt = np.zeros((len(self._segments), 3))

    @property
    def final_goto_target_ned_m(self) -> tuple:
        """Target of the first goto segment [m, NED]: the step the paper's metrics judge."""
        for _, seg, _, p1 in self._segments:
            if seg.kind == "goto":
                return p1
        return self.start

    def _first_goto(self) -> int | None:
        for i, (_, seg, _, _) in enumerate(self._segments):
            if seg.kind == "goto":
                return i
        return None

    def hold_horizontal(self) -> None:
        """The first goto's north/east motion waits at its start point (its climb does not) until
        :meth:`release_horizontal`: a vehicle still on the pad cannot move sideways, and a reference that ran
        ahead meanwhile would be caught up at the tilt clamp once it lifts off."""
        i = self._first_goto()
        if i is not None:
            self._table[i, HOLD] = math.inf

    def release_horizontal(self, t_s: float) -> None:
        """The first goto's north/east motion starts at mission time t_s [s] (after :meth:`hold_horizontal`),
        along the same smooth step as it would have from the segment's start."""
        i = self._first_goto()
        if i is not None and math.isinf(self._table[i, HOLD]):
            self._table[i, HOLD] = max(0.0, float(t_s) - self._segments[i][0])

    @property
    def horizontal_held(self) -> bool:
        """The first goto's north/east motion is waiting (:meth:`hold_horizontal`)."""
        i = self._first_goto()
        return i is not None and math.isinf(self._table[i, HOLD])

    @property
    def waypoints_ned_m(self) -> tuple:
        """The start and the end point of each segment, in order [m, NED]. Each segment moves monotonically
        from its start to its end (a smooth step, or a descent to the ground), so the box of these points holds
        the whole reference path."""
        return (self.start, *(p1 for _, _, _, p1 in self._segments))

    def reference(self, t_s: float) -> Reference:
        """Reference at mission time t_s [s] (see module docstring)."""
        pos, vel, acc, landing, rest, tilt, rate, accel, yaw = compiled_reference_values(
            self._table, t_s, _FF_STEP_S, self.drag_per_kg, self.g, self._heading, self._rest_tilt)
        if not JIT:                 # the functions run by CPython read numpy scalars: plain floats
            pos, vel, acc, tilt, rate, accel, yaw = (tuple(map(float, v))
                                                     for v in (pos, vel, acc, tilt, rate, accel, yaw))
            landing, rest = bool(landing), int(rest)
        key = None
        if rest >= 0:
            # a hold or a finished landing: the same reference on every tick
            key = (rest, pos, vel)
            if key == self._rest_key:
                # equal floats here are equal bits: within one segment the signs of the zeros never change
                return self._rest_ref
        # in field order (pos, vel, acc, yaw, tilt, tilt rate, tilt accel, phase, landing, yaw rate, yaw accel)
        ref = _make_reference(pos, vel, acc, yaw[0], tilt, rate, accel, "land" if landing else "goto", landing,
                              yaw[1], yaw[2])
        if key is not None:
            self._rest_key, self._rest_ref = key, ref
        return ref
