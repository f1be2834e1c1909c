"""Mission profiles as functions of time: timed segments from params/mission.yaml (MODEL.md §9).

Segments:
* ``goto``: from the previous reference point to ``target_ned_m`` along the smooth 7th-order
  transition of ``smooth_s`` seconds (0 = the paper's step), then hold until ``end_s``.
* ``land``: from the previous point descend at ``descent_rate_m_s`` to the ground (the start
  point's down coordinate) and
  stay there; the controller idles the motors once the vehicle is below ``idle_below_m``.

The reference also carries the roll/pitch that its acceleration implies (attitude feed-forward,
MODEL.md §13) and their first two time derivatives, by central differences of the exact
inversion (:func:`flightctl.control.tilt.tilt_from_accel`) of the analytic reference acceleration.
"""

from __future__ import annotations

import math

from flightctl.control.tilt import tilt_from_accel
from flightctl.guidance.trajectory import smooth_step
from flightctl.types import Reference

_FF_STEP_S = 2e-3


class MissionReference:
    """Reference generator for one mission profile.

    Parameters
    ----------
    profile : MissionProfile config (heading_deg, start_ned_m, duration_s, segments).
    vehicle : VehicleConfig of the controller's (nominal) model, for the drag and gravity used in
        the attitude feed-forward.
    """

    def __init__(self, profile, vehicle) -> None:
        self.profile = profile
        self.yaw_rad = math.radians(profile.heading_deg)
        self.g = vehicle.gravity_m_s2
        self.drag_per_kg = tuple(d / vehicle.mass_kg for d in vehicle.linear_drag_n_s_per_m)
        self.start = tuple(profile.start_ned_m)
        self._segments = []
        self._rest_tilt: dict = {}
        #: (rest segment, position, velocity) of the last reference at rest, and that Reference: a hold
        #: or a finished landing has the same reference on every tick (and a Reference is immutable)
        self._rest_key = None
        self._rest_ref = None
        t0 = 0.0
        p0 = self.start
        for seg in profile.segments:
            if seg.kind == "goto":
                p1 = tuple(seg.target_ned_m)
            else:
                p1 = (p0[0], p0[1], self.start[2])   # the ground is where the mission started
            self._segments.append((t0, seg, p0, p1))
            t0, p0 = seg.end_s, p1
        #: the segments' numbers as the per-tick lookups use them:
        #: (t0 [s], end [s], goto?, land?, smooth [s], descent rate [m/s], p0, p1 [m, NED])
        self._rows = tuple((t0, seg.end_s, seg.kind == "goto", seg.kind == "land", seg.smooth_s,
                            seg.descent_rate_m_s, p0, p1) for t0, seg, p0, p1 in self._segments)
        #: the rest segment after the last one ends (a landing stays at rest), else None
        self._rest_after = len(self._rows) - 1 if self._rows and self._rows[-1][3] else None

    @property
    def final_goto_target_ned_m(self) -> tuple:
        """Target of the first goto segment [m, NED]: the step the paper's metrics judge."""
        for _, seg, _, p1 in self._segments:
            if seg.kind == "goto":
                return p1
        return self.start

    def _kinematics(self, t_s: float):
        """(pos, vel, acc) NED, phase, landing flag at t_s."""
        row = self._rows[-1]
        for item in self._rows:
            if t_s < item[1]:
                row = item
                break
        seg_t0, _, goto, _, smooth_s, descent, p0, p1 = row
        tau = t_s - seg_t0
        if goto:
            s, ds, dds = smooth_step(tau, smooth_s)
            dn, de, dd = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
            return ((p0[0] + s * dn, p0[1] + s * de, p0[2] + s * dd), (ds * dn, ds * de, ds * dd),
                    (dds * dn, dds * de, dds * dd), "goto", False)
        ground = p1[2]
        d = min(ground, p0[2] + descent * max(tau, 0.0))
        vd = descent if d < ground else 0.0
        return (p0[0], p0[1], d), (0.0, 0.0, vd), (0.0, 0.0, 0.0), "land", True

    def _rest_segment(self, t_s: float):
        """Index of the segment whose reference has no acceleration at t_s (a goto after its
        transition, or a landing: vertical motion at constant rate), else None."""
        i = 0
        for seg_t0, end_s, _, land, smooth_s, _, _, _ in self._rows:
            if t_s < end_s:
                if land or t_s - seg_t0 >= smooth_s:
                    return i
                return None
            i += 1
        return self._rest_after

    def _tilt_ff(self, t_s: float) -> tuple:
        return self._tilt_of(*self._kinematics(t_s)[1:3])

    def _tilt_of(self, vel: tuple, acc: tuple) -> tuple:
        """The (roll, pitch) [rad] that the reference velocity and acceleration imply (NED [m/s, m/s^2])."""
        drag = self.drag_per_kg
        a_n = acc[0] + drag[0] * vel[0]
        a_e = acc[1] + drag[1] * vel[1]
        a_up = self.g - acc[2] - drag[2] * vel[2]
        return tilt_from_accel(a_n, a_e, a_up, self.yaw_rad)

    def reference(self, t_s: float) -> Reference:
        """Reference at mission time t_s [s] (see module docstring)."""
        pos, vel, acc, phase, landing = self._kinematics(t_s)
        h = _FF_STEP_S
        rest = self._rest_segment(t_s)
        if rest is not None and rest == self._rest_segment(t_s - h) == self._rest_segment(t_s + h):
            # No reference acceleration around t (and, landing, no horizontal motion): the implied
            # tilt is constant over the segment, so compute it once and feed no tilt rates.
            key = (rest, pos, vel)
            if key == self._rest_key:
                # equal floats here are equal bits: within one segment the signs of the zeros never change
                return self._rest_ref
            tilt = self._rest_tilt.get(rest)
            if tilt is None:
                tilt = self._rest_tilt[rest] = self._tilt_of(vel, acc)
            r0, p0 = rm, pm = rp, pp = tilt
        else:
            key = None
            r0, p0 = self._tilt_of(vel, acc)
            rm, pm = self._tilt_ff(t_s - h)
            rp, pp = self._tilt_ff(t_s + h)
        ref = Reference(
            pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, yaw_rad=self.yaw_rad,
            tilt_ff_rad=(r0, p0),
            tilt_rate_ff_rad_s=((rp - rm) / (2 * h), (pp - pm) / (2 * h)),
            tilt_accel_ff_rad_s2=((rp - 2 * r0 + rm) / (h * h), (pp - 2 * p0 + pm) / (h * h)),
            phase=phase, landing=landing,
        )
        if key is not None:
            self._rest_key, self._rest_ref = key, ref
        return ref
