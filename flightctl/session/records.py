"""What a flight session keeps of its flight, and the summary's figures at its end.

A mixin of :class:`flightctl.session.flight.FlightSession`: the mission's per-tick records in memory (the
per-tick table itself is the driver's: ``tick`` returns each row), the highest climb, the loop's timing and
the study's position metrics on the estimates (the driver adds its clock's TIMESYNC figures).
"""

from __future__ import annotations

import numpy as np

from flightctl.safety.limits import limits_breach
from flightctl.session.options import CompanionError


class FlightRecords:
    """The records and the summary of a :class:`~flightctl.session.flight.FlightSession` (module docstring)."""

    def _record(self, tick) -> None:
        r = self.records
        r["t"].append(tick.t_s)
        r["pos"].append(tick.est.pos_ned_m)
        r["ref"].append(tick.ref.pos_ned_m)
        r["eul"].append(tick.est.euler_rad)
        r["des"].append(tick.out.euler_des_rad)
        r["u"].append((tick.out.u1_n, tick.out.u2_nm, tick.out.u3_nm, tick.out.u4_nm))

    def finish(self) -> None:
        """The summary's figures once the flight has ended (a crash is never a completed mission, however it
        ended: flightctl.safety.crash); the driver adds its link's own (forwarding) after this."""
        s = self.summary
        if self.crash.crashed:
            s.crashed, s.completed = True, False
            s.failsafe = s.failsafe or self.crash.reason
        t = np.diff(np.asarray(self.tick_times)) if len(self.tick_times) > 2 else np.zeros(0)
        if t.size:
            s.loop_rate_hz = float(1.0 / t.mean())
            s.tick_jitter_ms = {"p50": float(np.percentile(np.abs(t - self.period_s), 50) * 1e3),
                                "p99": float(np.percentile(np.abs(t - self.period_s), 99) * 1e3),
                                "max": float(np.abs(t - self.period_s).max() * 1e3)}
        st = self.codec.stats
        s.link = {"rx_messages": st.rx_messages, "rx_dropped": st.rx_dropped, "rx_wrong_system": st.rx_wrong_system,
                  "rx_bad_crc": st.rx_bad_crc, "rx_garbage_bytes": st.rx_garbage_bytes}
        if self.core is not None:
            s.estimator_rejected = dict(self.core.estimator.rejected)
            s.estimator_rejected["late"] = self.core.estimator.late
            s.estimator_rejected["duplicate"] = getattr(self.core.estimator, "duplicates", 0)
        s.metrics = self._metrics()

    def _metrics(self) -> dict:
        """The study's position metrics on the estimates (the truth is unknown in flight)."""
        r = self.records
        if len(r["t"]) < 10 or self.core is None:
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
            start_ned_m=np.asarray(self.core.profile.start_ned_m), target_ned_m=np.asarray(self.core.mission.final_goto_target_ned_m),
            heading_ref_rad=self.core.mission.yaw_rad, control_rate_hz=self.rate_hz)
        window = tuple(self.core.profile.metrics_window_s)
        if rec.t_s[-1] < window[1]:
            window = (window[0], float(rec.t_s[-1]))
        if not (window[1] > window[0] and np.any((rec.t_s >= window[0]) & (rec.t_s <= window[1]))):
            return {}         # the records end before the metrics window opens (a damaged recording's clock)
        m = compute_metrics(rec, window_s=window)
        m.pop("sat_frac", None)      # unknown: the autopilot's mixer is not reported here
        m["truth"] = "estimate"
        return m

    def _check_flown(self) -> None:
        """Raise CompanionError unless the mission was flown: the vehicle took off, and stayed within the
        mission's limits (flightctl.safety.limits). A setpoint source (identify) judges its own flight."""
        if self.opts.setpoints is not None:
            return
        climbed_m, wanted_m = self._climb_m()
        if climbed_m < 0.5 * wanted_m:
            raise CompanionError(f"mission not flown: the vehicle climbed {climbed_m:.2f} m of the profile's "
                                 f"{wanted_m:.2f} m")
        breach = limits_breach(self.records["pos"], self.records["ref"], self.crash.peak_tilt_deg,
                               self.opts.mission_limits)
        if breach:
            raise CompanionError(f"mission not flown within its limits: {breach}")

    def _climb_m(self) -> tuple:
        """(highest estimated height above the start, highest reference height above it) over the mission
        [m]: a mission counts as flown only if the vehicle took off."""
        r = self.records
        if not r["pos"] or self.origin is None:
            return 0.0, 0.0
        z0 = self.origin[2]
        return (max(z0 - p[2] for p in r["pos"]), max(z0 - p[2] for p in r["ref"]))
