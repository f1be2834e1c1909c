"""Per-tick records of a run, as column arrays (one row per control tick).

The in-process study, the live companion and replay all produce a :class:`RunRecord`, so that the
metrics (:mod:`flightctl.metrics`) and the figures (:mod:`flightctl.plots`) are computed one way.
Units are SI; positions NED [m]; angles ZYX Euler [rad]; U1 [N], U2..U4 FRD torques [N m].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import chain

import numpy as np


def rows_array(rows, width: int, dtype=float) -> np.ndarray:
    """The (N, width) array of a list of N rows of ``width`` numbers each (tuples), the values of
    ``np.asarray(rows, dtype=dtype)``, also for N = 0. Built by ``np.fromiter`` over the flattened rows: for
    the per-tick rows of a run (thousands of 3- or 4-tuples) about 2.5 times faster than ``np.asarray``,
    which first discovers the nesting of every row. The rows are not checked one by one: a total count
    of numbers other than N x width raises ValueError, rows of other lengths that add up to it do not."""
    n = len(rows)
    flat = np.fromiter(chain.from_iterable(rows), dtype=dtype, count=n * width)
    return flat.reshape(n, width)


@dataclass
class RunRecord:
    """Column arrays of one run; N = number of control ticks.

    Attributes
    ----------
    t_s : (N,) control tick times since the mission start [s].
    pos_ned_m : (N, 3) true position, NED [m] (altitude h = -pos_ned_m[:, 2]).
    vel_ned_m_s : (N, 3) true velocity, NED [m/s].
    euler_rad : (N, 3) true roll, pitch, yaw (ZYX, FRD->NED) [rad].
    rates_frd_rad_s : (N, 3) true body rates p, q, r (FRD) [rad/s].
    ref_pos_ned_m : (N, 3) reference being tracked at each tick (smooth or step), NED [m].
    ref_euler_rad : (N, 3) desired roll, pitch, yaw from the position loop [rad].
    est_pos_ned_m : (N, 3) position the controller used (estimate or raw sample), NED [m].
    est_euler_rad : (N, 3) attitude the controller used [rad].
    u_cmd : (N, 4) U1..U4 computed by the controller, before the mixer [N, N m, N m, N m].
    u_applied : (N, 4) U1..U4 actually produced by the rotors after saturation [N, N m, N m, N m].
    rotor_sat : (N, 4) bool, rotor i at omega_min or omega_max (mixer clipped it) this tick.
    yaw_desat : (N,) bool, the mixer scaled the yaw torque down (alpha < 1) this tick.
    start_ned_m : (3,) start position, NED [m].
    target_ned_m : (3,) final target of the step the metrics judge against, NED [m].
    heading_ref_rad : commanded heading psi_d [rad].
    control_rate_hz : control tick rate [Hz].
    crashed : the run ended in a crash (tilt beyond 90 deg, ground impact too fast, or NaN state).
    meta : free-form description (configuration name, seed, options).
    """

    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    euler_rad: np.ndarray
    rates_frd_rad_s: np.ndarray
    ref_pos_ned_m: np.ndarray
    ref_euler_rad: np.ndarray
    est_pos_ned_m: np.ndarray
    est_euler_rad: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    rotor_sat: np.ndarray
    yaw_desat: np.ndarray
    start_ned_m: np.ndarray
    target_ned_m: np.ndarray
    heading_ref_rad: float
    control_rate_hz: float
    crashed: bool = False
    meta: dict = field(default_factory=dict)
