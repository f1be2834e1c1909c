"""What a flight session keeps of its flight, and the summary's figures at its end.

:class:`FlightRecord` owns the mission's per-tick rows in memory (the per-tick table itself is the driver's:
``FlightSession.tick`` returns each row) and the ticks' times; from them it gives the loop's timing, the highest
climb, whether the mission was flown within its limits and the study's position metrics on the estimates. It
reads nothing of the session: what it needs (the start point, the core, the limits) is passed in.
"""

from __future__ import annotations

import numpy as np

from flightctl.safety.limits import limits_breach
from flightctl.session.options import CompanionError

#: the per-tick row's columns (:attr:`FlightRecord.rows`)
COLUMNS = ("t", "pos", "ref", "eul", "des", "u")


class FlightRecord:
    """The mission's rows and the loop's tick times of one flight (module docstring)."""

    def __init__(self) -> None:
        #: column -> list: mission time [s], estimated and reference position NED [m], estimated and desired
        #: Euler angles [rad], U (N, N m)
        self.rows: dict = {k: [] for k in COLUMNS}
        #: each control tick's time [s] (simulation time in lockstep, the driver's clock on a live link)
        self.tick_times: list = []

    def add(self, tick) -> None:
        """One mission tick's row (a flightctl.core Tick)."""
        r = self.rows
        r["t"].append(tick.t_s)
        r["pos"].append(tick.est.pos_ned_m)
        r["ref"].append(tick.ref.pos_ned_m)
        r["eul"].append(tick.est.euler_rad)
        r["des"].append(tick.out.euler_des_rad)
        r["u"].append((tick.out.u1_n, tick.out.u2_nm, tick.out.u3_nm, tick.out.u4_nm))

    def timing(self, period_s: float) -> tuple:
        """(mean loop rate [Hz], {p50, p99, max} of |tick interval - period_s| [ms]); (None, None) with
        fewer than three ticks."""
        if len(self.tick_times) <= 2:
            return None, None
        t = np.diff(np.asarray(self.tick_times))
        err = np.abs(t - period_s)
        return float(1.0 / t.mean()), {"p50": float(np.percentile(err, 50) * 1e3),
                                       "p99": float(np.percentile(err, 99) * 1e3), "max": float(err.max() * 1e3)}

    def climb_m(self, origin_ned_m) -> tuple:
        """(highest estimated height above the start ``origin_ned_m`` (NED [m]), highest reference height above
        it) over the mission [m]: a mission counts as flown only if the vehicle took off."""
        r = self.rows
        if not r["pos"] or origin_ned_m is None:
            return 0.0, 0.0
        z0 = origin_ned_m[2]
        return (max(z0 - p[2] for p in r["pos"]), max(z0 - p[2] for p in r["ref"]))

    def check_flown(self, origin_ned_m, peak_tilt_deg: float, mission_limits) -> None:
        """Raise CompanionError unless the mission was flown: the vehicle climbed half the profile's height
        at least, and stayed within the mission's limits (flightctl.safety.limits)."""
        climbed_m, wanted_m = self.climb_m(origin_ned_m)
        if climbed_m < 0.5 * wanted_m:
            raise CompanionError(f"mission not flown: the vehicle climbed {climbed_m:.2f} m of the profile's "
                                 f"{wanted_m:.2f} m")
        breach = limits_breach(self.rows["pos"], self.rows["ref"], peak_tilt_deg, mission_limits)
        if breach:
            raise CompanionError(f"mission not flown within its limits: {breach}")

    def metrics(self, core, rate_hz: float) -> dict:
        """The study's position metrics on the estimates (the truth is unknown in flight); {} with fewer than
        ten rows, no core, or rows that end before the profile's metrics window opens."""
        r = self.rows
        if len(r["t"]) < 10 or core is None:
            return {}
        from flightctl.metrics import compute_metrics
        from flightctl.records import RunRecord, rows_array

        n = len(r["t"])
        pos, u, eul = rows_array(r["pos"], 3), rows_array(r["u"], 4), rows_array(r["eul"], 3)
        rec = RunRecord(
            t_s=np.asarray(r["t"]), pos_ned_m=pos, vel_ned_m_s=np.zeros((n, 3)), euler_rad=eul,
            rates_frd_rad_s=np.zeros((n, 3)), ref_pos_ned_m=rows_array(r["ref"], 3),
            ref_euler_rad=rows_array(r["des"], 3), est_pos_ned_m=pos, est_euler_rad=eul, u_cmd=u, u_applied=u,
            rotor_sat=np.zeros((n, 4), dtype=bool), yaw_desat=np.zeros(n, dtype=bool),
            start_ned_m=np.asarray(core.profile.start_ned_m), target_ned_m=np.asarray(core.mission.final_goto_target_ned_m),
            heading_ref_rad=core.mission.yaw_rad, control_rate_hz=rate_hz)
        window = tuple(core.profile.metrics_window_s)
        if rec.t_s[-1] < window[1]:
            window = (window[0], float(rec.t_s[-1]))
        if not (window[1] > window[0] and np.any((rec.t_s >= window[0]) & (rec.t_s <= window[1]))):
            return {}         # the records end before the metrics window opens (a damaged recording's clock)
        m = compute_metrics(rec, window_s=window)
        m.pop("sat_frac", None)      # unknown: the autopilot's mixer is not reported here
        m["truth"] = "estimate"
        return m
