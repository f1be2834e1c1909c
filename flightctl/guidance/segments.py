"""The mission reference as pure functions of a segment table, compiled (docs/architecture.md, "Tick kernels").

:class:`flightctl.guidance.mission.MissionReference` keeps its profile as a table (one row per
segment, :func:`segment_table`) and evaluates the reference with :func:`reference_values`, the one
implementation of the segments' kinematics and of the attitude feed-forward. It is compiled by numba
(:func:`flightctl.jit.jit_calling`, with the compiled ``smooth_step`` and ``tilt_from_accel``): a
reference during a transition takes three tilt inversions (the feed-forward's central differences),
about 8 us in CPython and one call compiled. numba compiles without fast-math and calls the same libm,
so the values are CPython's bit for bit (``tests/unit/test_tick_kernels.py``).

Table columns: 0 t0 (segment start) [s], 1 end [s], 2 landing (1.0) or goto (0.0), 3 smoothing time
of a goto [s], 4 descent rate of a landing [m/s], 5-7 the segment's start point p0 and 8-10 its end
point p1, NED [m], 11 the delay of a goto's north/east motion after its start [s] (0: none; inf: it waits
until told, :meth:`flightctl.guidance.mission.MissionReference.hold_horizontal`); a field the kind does not
use is NaN. Mission time t [s].

The heading is ``heading = (yaw0 [rad], turn [rad], turn time [s])``: psi_d(t) = yaw0 + turn * s(t / T)
with the same smooth step, wrapped to (-pi, pi] (:func:`heading_at`); turn = 0 is a constant heading.
"""

from __future__ import annotations

import math

import numpy as np

from flightctl import compiled, frames
from flightctl.guidance import trajectory
from flightctl.jit import jit, jit_calling

T0, END, LAND, SMOOTH, DESCENT, P0, P1, HOLD = 0, 1, 2, 3, 4, 5, 8, 11
COLUMNS = 12


def segment_table(rows) -> np.ndarray:
    """The table of ``rows`` = (t0 [s], segment, p0, p1 [m, NED]) (MissionSegment ``kind``, ``end_s``,
    ``smooth_s``, ``descent_rate_m_s``); an unused field is NaN."""
    def num(x):
        return math.nan if x is None else float(x)
    table = np.full((len(rows), COLUMNS), math.nan)
    for i, (t0, seg, p0, p1) in enumerate(rows):
        table[i, :5] = (t0, seg.end_s, 1.0 if seg.kind == "land" else 0.0, num(seg.smooth_s),
                        num(seg.descent_rate_m_s))
        table[i, P0:P0 + 3] = p0
        table[i, P1:P1 + 3] = p1
        table[i, HOLD] = 0.0
    return table


def kinematics(table, t_s):
    """Reference position, velocity and acceleration, NED [m, m/s, m/s^2], and the landing flag at t_s:
    a goto follows the smooth step from p0 to p1 (:func:`flightctl.guidance.trajectory.smooth_step`), north
    and east delayed by its HOLD column (inf: they stay at p0), a landing descends from p0 at its rate down to p1's down coordinate (the ground) and stays there. After
    the last segment its end state holds."""
    n = table.shape[0]
    i = n - 1
    for k in range(n):
        if t_s < table[k, END]:
            i = k
            break
    tau = t_s - table[i, T0]
    p0 = (table[i, P0], table[i, P0 + 1], table[i, P0 + 2])
    p1 = (table[i, P1], table[i, P1 + 1], table[i, P1 + 2])
    if table[i, LAND] == 0.0:
        s, ds, dds = smooth_step(tau, table[i, SMOOTH])
        dn, de, dd = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
        sh, dsh, ddsh = s, ds, dds
        if table[i, HOLD] != 0.0:
            sh, dsh, ddsh = smooth_step(tau - table[i, HOLD], table[i, SMOOTH])
        return ((p0[0] + sh * dn, p0[1] + sh * de, p0[2] + s * dd), (dsh * dn, dsh * de, ds * dd),
                (ddsh * dn, ddsh * de, dds * dd), False)
    ground = p1[2]
    descent = table[i, DESCENT]
    d = min(ground, p0[2] + descent * max(tau, 0.0))
    vd = descent if d < ground else 0.0
    return (p0[0], p0[1], d), (0.0, 0.0, vd), (0.0, 0.0, 0.0), True


def rest_segment(table, t_s):
    """Index of the segment whose reference has no acceleration at t_s (a goto after its transition, its
    north/east one too unless they still wait, or a landing: vertical motion at constant rate; after the end, a
    final landing), else -1."""
    n = table.shape[0]
    for k in range(n):
        if t_s < table[k, END]:
            tau = t_s - table[k, T0]
            hold = table[k, HOLD]
            if table[k, LAND] != 0.0 or (tau >= table[k, SMOOTH]
                                         and (hold == 0.0 or math.isinf(hold) or tau - hold >= table[k, SMOOTH])):
                return k
            return -1
    return n - 1 if n > 0 and table[n - 1, LAND] != 0.0 else -1


def heading_at(heading, t_s):
    """(psi_d [rad], its rate [rad/s], its acceleration [rad/s^2]) at mission time t_s [s] of the heading
    reference ``heading`` = (yaw0 [rad], turn [rad], turn time T [s]): psi_d = yaw0 + turn * s(t / T) along
    the smooth step (:func:`flightctl.guidance.trajectory.smooth_step`), wrapped to (-pi, pi] only when it
    leaves that range (a constant heading, turn = 0, is yaw0 itself, bit for bit)."""
    yaw0, turn, duration = heading[0], heading[1], heading[2]
    if turn == 0.0:
        return yaw0, 0.0, 0.0
    s, ds, dds = smooth_step(t_s, duration)
    psi = yaw0 + turn * s
    if psi > math.pi:
        psi -= 2.0 * math.pi
    elif psi <= -math.pi:
        psi += 2.0 * math.pi
    return psi, turn * ds, turn * dds


def turning(heading, t_s):
    """The heading reference is still turning at t_s [s] (its transition has not ended)."""
    return heading[1] != 0.0 and t_s < heading[2]


def tilt_of(vel, acc, drag_per_kg, g, yaw_rad):
    """The (roll, pitch) [rad] that a reference velocity [m/s] and acceleration [m/s^2] (NED) imply with
    linear drag per unit mass ``drag_per_kg`` [1/s] and gravity g [m/s^2], at heading yaw_rad
    (:func:`flightctl.frames.tilt_from_accel`)."""
    a_n = acc[0] + drag_per_kg[0] * vel[0]
    a_e = acc[1] + drag_per_kg[1] * vel[1]
    a_up = g - acc[2] - drag_per_kg[2] * vel[2]
    return tilt_from_accel(a_n, a_e, a_up, yaw_rad)


def tilt_at(table, t_s, drag_per_kg, g, heading):
    """:func:`tilt_of` the reference at t_s [s], at the heading reference's psi_d then (:func:`heading_at`)."""
    _, vel, acc, _ = kinematics(table, t_s)
    return tilt_of(vel, acc, drag_per_kg, g, heading_at(heading, t_s)[0])


def reference_values(table, t_s, h_s, drag_per_kg, g, heading, rest_tilt):
    """The reference at mission time t_s [s]: (pos, vel, acc, landing, rest, tilt, tilt rate, tilt accel,
    (psi_d, psi_d rate, psi_d accel)).

    pos, vel, acc, landing: :func:`kinematics`. tilt (roll, pitch) [rad]: the tilt the reference implies
    (:func:`tilt_of`), with its first and second time derivatives [rad/s, rad/s^2] by central differences
    over +-h_s [s]. While the reference has no acceleration around t (the same rest segment at t - h, t and
    t + h) and the heading is not turning, the tilt is constant: it is taken once per segment and kept in
    ``rest_tilt`` (row = segment: known flag, roll, pitch; updated in place), and ``rest`` is that segment
    (else -1). ``heading``: the heading reference (yaw0 [rad], turn [rad], turn time [s]), :func:`heading_at`.
    """
    pos, vel, acc, landing = kinematics(table, t_s)
    yaw = heading_at(heading, t_s)
    rest = rest_segment(table, t_s)
    if (rest >= 0 and rest == rest_segment(table, t_s - h_s) and rest == rest_segment(table, t_s + h_s)
            and not turning(heading, t_s - h_s)):
        if rest_tilt[rest, 0] == 0.0:
            r, p = tilt_of(vel, acc, drag_per_kg, g, yaw[0])
            rest_tilt[rest, 0], rest_tilt[rest, 1], rest_tilt[rest, 2] = 1.0, r, p
        r0 = rm = rp = rest_tilt[rest, 1]
        p0 = pm = pp = rest_tilt[rest, 2]
    else:
        rest = -1
        r0, p0 = tilt_of(vel, acc, drag_per_kg, g, yaw[0])
        rm, pm = tilt_at(table, t_s - h_s, drag_per_kg, g, heading)
        rp, pp = tilt_at(table, t_s + h_s, drag_per_kg, g, heading)
    return (pos, vel, acc, landing, rest, (r0, p0), ((rp - rm) / (2 * h_s), (pp - pm) / (2 * h_s)),
            ((rp - 2 * r0 + rm) / (h_s * h_s), (pp - 2 * p0 + pm) / (h_s * h_s)), yaw)


smooth_step = trajectory.smooth_step
tilt_from_accel = frames.tilt_from_accel

# compiled, from the functions above and the ones they call (the smooth step is guidance's own helper,
# so it is compiled here; compiled.py holds only the shared ones below guidance)
_smooth_step = jit(trajectory.smooth_step)
_kinematics = jit_calling(kinematics, smooth_step=_smooth_step)
_tilt_of = jit_calling(tilt_of, tilt_from_accel=compiled.tilt_from_accel)
_heading_at = jit_calling(heading_at, smooth_step=_smooth_step)
_tilt_at = jit_calling(tilt_at, kinematics=_kinematics, tilt_of=_tilt_of, heading_at=_heading_at)
compiled_reference_values = jit_calling(reference_values, kinematics=_kinematics, rest_segment=jit(rest_segment),
                                        tilt_of=_tilt_of, tilt_at=_tilt_at, heading_at=_heading_at,
                                        turning=jit(turning))


def warm_up() -> None:
    """Compile :func:`compiled_reference_values` (or load it from numba's disk cache)."""
    table = np.zeros((1, COLUMNS))
    table[0, END] = 1.0
    compiled_reference_values(table, 0.5, 2e-3, (0.1, 0.1, 0.1), 9.81, (0.0, 0.0, 0.0), np.zeros((1, 3)))
