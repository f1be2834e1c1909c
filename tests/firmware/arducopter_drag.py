"""The linear drag of a flown vehicle, from flight recordings: ``python -m tests.firmware.arducopter_drag REC...``.

For each recording (a ``--record`` folder, or the series' flight folder holding ``rec/``), the vehicle's own
velocity (LOCAL_POSITION_NED) and attitude (ATTITUDE), on the autopilot's timestamps: the horizontal
acceleration the thrust gives (its magnitude from the vertical balance, f = (g - a_down) / (cos roll cos pitch),
along the body's -z axis) is taken from the measured one, and what remains is fitted per axis as -c v
(airborne samples, above 0.5 m, |v| > 0.05 m/s). The vehicle file's ``linear_drag_n_s_per_m`` is c times the
mass. Prints c [1/s] per axis and recording.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

G_M_S2 = 9.81


def drag_per_s(tlog: Path) -> tuple:
    """(c_north, c_east) [1/s]: the fitted linear drag per unit mass of one flight's .tlog."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(tlog))
    pos, att = [], []
    try:
        while (msg := m.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE"])) is not None:
            if msg.get_srcSystem() == 245:
                continue
            if msg.get_type() == "LOCAL_POSITION_NED":
                pos.append((msg.time_boot_ms * 1e-3, msg.vx, msg.vy, msg.vz, msg.z))
            else:
                att.append((msg.time_boot_ms * 1e-3, msg.roll, msg.pitch, msg.yaw))
    finally:
        m.close()
    p, a = np.array(pos), np.array(att)
    t = p[:, 0]
    acc = [np.gradient(p[:, k], t) for k in (1, 2, 3)]
    i = np.clip(np.searchsorted(a[:, 0], t), 0, len(a) - 1)
    r, th, y = a[i, 1], a[i, 2], a[i, 3]
    zx = np.cos(r) * np.sin(th) * np.cos(y) + np.sin(r) * np.sin(y)      # body z axis in NED
    zy = np.cos(r) * np.sin(th) * np.sin(y) - np.sin(r) * np.cos(y)
    f = (G_M_S2 - acc[2]) / (np.cos(r) * np.cos(th))                   # specific thrust [m/s^2]
    out = []
    for k, z in ((0, zx), (1, zy)):
        v = p[:, 1 + k]
        rest = acc[k] + f * z
        use = (p[:, 4] < -0.5) & (np.abs(v) > 0.05)
        out.append(-float(np.polyfit(v[use], rest[use], 1)[0]))
    return tuple(out)


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print("usage: python -m tests.firmware.arducopter_drag REC_DIR...", file=sys.stderr)
        return 2
    for d in map(Path, args):
        tlog = next((q for q in (d / "flight.tlog", d / "rec" / "flight.tlog") if q.is_file()), None)
        if tlog is None:
            print(f"{d}: no flight.tlog", file=sys.stderr)
            return 2
        cn, ce = drag_per_s(tlog)
        print(f"{d}: linear drag per unit mass north {cn:.3f} /s, east {ce:.3f} /s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
