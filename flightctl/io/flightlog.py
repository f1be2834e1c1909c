"""The compact per-tick flight table: estimates, references and U1..U4, one CSV row per control tick.

Written by every way of flying (live companion, SITL runs) and read back by ``flightctl plot``.
Columns carry their units in their names; frames are NED / FRD; angles in rad. When the truth is
unknown (a real flight) the estimate columns stand in for it in the :class:`RunRecord` read back.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from flightctl.frames import euler_rates_to_body_rates
from flightctl.records import RunRecord

COLUMNS = (
    "t_s",
    "est_north_m", "est_east_m", "est_down_m",
    "est_vn_m_s", "est_ve_m_s", "est_vd_m_s",
    "est_roll_rad", "est_pitch_rad", "est_yaw_rad",
    "ref_north_m", "ref_east_m", "ref_down_m",
    "des_roll_rad", "des_pitch_rad", "des_yaw_rad",
    "u1_n", "u2_nm", "u3_nm", "u4_nm",
    "thrust_norm", "phase", "failsafe",
    # the setpoint sent (empty where its kind has no such field) and the tick's autopilot time
    "sp_rate_p_rad_s", "sp_rate_q_rad_s", "sp_rate_r_rad_s",
    "sp_att_qw", "sp_att_qx", "sp_att_qy", "sp_att_qz",
    "sp_ctrl_roll", "sp_ctrl_pitch", "sp_ctrl_yaw", "sp_ctrl_thrust",
    "t_autopilot_us",
    # the estimated body rates (FRD), from the estimate's Euler angles and rates: what the rate setpoints act on
    "est_p_rad_s", "est_q_rad_s", "est_r_rad_s",
)
_BASE = 23   # columns up to "failsafe" (read back by read_flight_table)
#: columns that hold text (the rest are numbers; an empty cell is "not applicable")
TEXT_COLUMNS = ("phase", "failsafe")


def _setpoint_cells(sp) -> tuple:
    """The 11 setpoint cells of a row (empty strings for absent fields)."""
    if sp is None:
        return ("",) * 11
    # (each setpoint type has only its own kind's fields)
    rates = getattr(sp, "body_rates_frd_rad_s", None) or ("", "", "")
    q = getattr(sp, "q_wxyz", None) or ("", "", "", "")
    controls = getattr(sp, "controls", None)
    c = tuple(controls[:4]) if controls else ("", "", "", "")
    return (*rates, *q, *c)


class FlightTableWriter:
    """Append-only CSV writer of :data:`COLUMNS` (flushes every ``flush_every`` rows)."""

    def __init__(self, path: str | Path, flush_every: int = 200) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(COLUMNS)
        self._n = 0
        self._flush_every = flush_every

    def write(self, t_s: float, est, ref, out, thrust_norm: float, phase: str, failsafe: str = "", sp=None,
              t_autopilot_us: int | None = None) -> None:
        """One row: mission time [s], Estimate, Reference, ControlOutput, normalised thrust sent, the
        phase and failsafe state, the Setpoint sent (mapping.Setpoint or None) and the tick's time on
        the autopilot's clock [us]."""
        roll, pitch = est.euler_rad[0], est.euler_rad[1]
        self._w.writerow((
            f"{t_s:.6f}", *est.pos_ned_m, *est.vel_ned_m_s, *est.euler_rad, *ref.pos_ned_m,
            *out.euler_des_rad, out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm, thrust_norm, phase, failsafe,
            *_setpoint_cells(sp), "" if t_autopilot_us is None else int(t_autopilot_us),
            *euler_rates_to_body_rates(roll, pitch, *est.euler_rates_rad_s)))
        self._n += 1
        if self._n % self._flush_every == 0:
            self._f.flush()

    def close(self) -> None:
        """Flush and close the file."""
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _read_rows(path: Path) -> list:
    """The data rows of a flight table (lists of str); ValueError for a file that is not one, or has no rows."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(header[:_BASE]) != COLUMNS[:_BASE]:
            raise ValueError(f"{path}: not a flightctl flight table (expected header {','.join(COLUMNS[:4])},...)")
        rows = [r for r in reader if r]
    if not rows:
        raise ValueError(f"{path}: the flight table has no rows")
    return rows


def read_flight_columns(path: str | Path) -> dict:
    """Every column of a flight table by name: numbers as float arrays (NaN where a cell is empty, e.g. the
    rate setpoint of an attitude-output flight, or a column an older table does not have), and the text
    columns (:data:`TEXT_COLUMNS`) as lists of str. Raises ValueError for a file that is not a flight table."""
    rows = _read_rows(Path(path))
    out: dict = {}
    for j, name in enumerate(COLUMNS):
        cells = [r[j] if j < len(r) else "" for r in rows]
        if name in TEXT_COLUMNS:
            out[name] = cells
        else:
            out[name] = np.array([float(c) if c != "" else np.nan for c in cells])
    return out


def read_flight_table(path: str | Path, target_ned_m=None, heading_rad: float | None = None,
                      control_rate_hz: float | None = None) -> RunRecord:
    """Read a flight table back as a RunRecord (estimates stand in for the unknown truth).

    The target defaults to the last goto reference in the table (its value at the last tick
    before any landing phase); the heading to the last desired yaw.
    """
    path = Path(path)
    rows = _read_rows(path)
    num = np.array([[float(v) for v in r[:20]] for r in rows])
    phase = [r[21] for r in rows]
    t = num[:, 0]
    est_pos, est_vel, est_eul = num[:, 1:4], num[:, 4:7], num[:, 7:10]
    ref_pos, des_eul, u = num[:, 10:13], num[:, 13:16], num[:, 16:20]
    if target_ned_m is None:
        hold = [i for i, p in enumerate(phase) if p != "land"]
        target_ned_m = ref_pos[hold[-1] if hold else -1]
    n = len(t)
    rate = control_rate_hz or (1.0 / np.median(np.diff(t)) if n > 1 else 1.0)
    return RunRecord(
        t_s=t, pos_ned_m=est_pos, vel_ned_m_s=est_vel, euler_rad=est_eul,
        rates_frd_rad_s=np.zeros((n, 3)), ref_pos_ned_m=ref_pos, ref_euler_rad=des_eul,
        est_pos_ned_m=est_pos, est_euler_rad=est_eul, u_cmd=u, u_applied=u,
        rotor_sat=np.zeros((n, 4), dtype=bool), yaw_desat=np.zeros(n, dtype=bool),
        start_ned_m=est_pos[0].copy(), target_ned_m=np.asarray(target_ned_m, dtype=float),
        heading_ref_rad=float(des_eul[-1, 2] if heading_rad is None else heading_rad),
        control_rate_hz=float(rate), crashed=False,
        meta={"name": path.stem, "source": str(path), "truth": "estimate"},
    )
