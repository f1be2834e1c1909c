"""Refit an identify flight's body-rate responses from its records, as recorded and with the records
degraded (command stamps late, samples dropped, stamps jittered), to see what a fit's figures are sensitive
to (docs/real-drone.md §9: how the roll attitude fit on PX4 was traced to the first doublet after the switch):

    python -m tests.firmware.identify_refit REC/identify.npz [--axis roll] [--attitude]

``REC`` is the ``--record`` folder of ``flightctl identify`` (the firmware identify test keeps it in its
tmp_path as ``rec/``). Each row is :func:`flightctl.identify.fit.fit_fopdt` from the commanded body rate to
the gyro over that axis's doublets, as ``flightctl identify`` fits it.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from flightctl.identify import fit
from flightctl.identify.plan import IdentifyPlan


def refits(npz_path, axis: str = "roll", seed: int = 1) -> list:
    """(label, FopdtFit) rows: as recorded, then each degradation of the records."""
    z = np.load(npz_path, allow_pickle=True)
    cmd, seg, imu = z["cmd"], z["cmd_segment"], z["imu"]
    k = ("roll", "pitch", "yaw").index(axis)
    ct, it = cmd[:, 0] * 1e-6, imu[:, 0] * 1e-6
    idx = np.flatnonzero(seg == axis)
    if not idx.size:
        raise ValueError(f"no {axis} doublet in {npz_path}")
    lo, hi = ct[idx[0]] - 0.3, ct[idx[-1]] + 0.3
    w, wi = (ct >= lo) & (ct <= hi), (it >= lo) & (it <= hi)
    tc, u, ti, y = ct[w], cmd[w, 1 + k], it[wi], imu[wi, 1 + k]
    rng = np.random.default_rng(seed)
    cases = [("as recorded", tc, u, ti, y)]
    cases += [(f"command stamps {ms} ms late", tc + ms * 1e-3, u, ti, y) for ms in (20, 40, 60)]
    cases += [(f"every {n}th gyro sample", tc, u, ti[::n], y[::n]) for n in (2, 4, 8)]
    cases += [(f"every {n}th command", tc[::n], u[::n], ti, y) for n in (2, 4, 8)]
    cases += [(f"gyro stamps jittered 0-{ms} ms", tc, u, ti + rng.uniform(0, ms * 1e-3, ti.size), y) for ms in (30, 60)]
    cases += [(f"command stamps jittered 0-{ms} ms", tc + rng.uniform(0, ms * 1e-3, tc.size), u, ti, y)
              for ms in (30, 60)]
    return [(label, fit.fit_fopdt(a, b, c, d)) for label, a, b, c, d in cases]


def attitude_refits(npz_path, axis: str = "roll") -> list:
    """(label, FopdtFit) rows for the attitude response (desired angle sent -> attitude), as ``flightctl identify``
    fits it (its window opens 0.3 s before the first doublet), then with the window opening at the first doublet,
    and each doublet on its own: to see whether the fit depends on what precedes the doublets."""
    z = np.load(npz_path, allow_pickle=True)
    cmd, seg, att, att_cmd = z["cmd"], z["cmd_segment"], z["att"], z["att_cmd"]
    k = ("roll", "pitch").index(axis)
    ct, at = cmd[:, 0] * 1e-6, att[:, 0] * 1e-6
    idx = np.flatnonzero(seg == f"{axis}_att")
    if not idx.size:
        raise ValueError(f"no {axis} attitude doublet in {npz_path}")
    # the doublets follow each other in one run of the segment's name, each as long as the next (the plan's)
    n = IdentifyPlan().attitude_count
    t_first, t_end = ct[idx[0]], ct[idx[-1]]
    step = (t_end - t_first) / n

    def one(lo, hi):
        w, wa = (ct >= lo) & (ct <= hi), (at >= lo) & (at <= hi)
        return fit.fit_fopdt(ct[w], att_cmd[w, 1 + k], at[wa], att[wa, 1 + k], tau_bounds_s=(0.01, 1.0),
                             delay_bounds_s=(0.0, 0.3))

    # (a window opens 20 ms before its doublet: the model starts at rest on its first input)
    rows = [("as flightctl fits it (window from 0.3 s before)", one(ct[idx[0]] - 0.3, ct[idx[-1]] + 0.3)),
            ("window from the first doublet", one(ct[idx[0]] - 0.02, ct[idx[-1]] + 0.3))]
    rows += [(f"doublet {i + 1} alone", one(t_first + i * step - 0.02, t_first + (i + 1) * step)) for i in range(n)]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("npz")
    ap.add_argument("--axis", default="roll", choices=("roll", "pitch", "yaw"))
    ap.add_argument("--attitude", action="store_true", help="refit the attitude response (roll or pitch)")
    a = ap.parse_args(argv)
    if a.attitude and a.axis == "yaw":
        print("identify_refit: --attitude fits roll or pitch", file=sys.stderr)
        return 2
    try:
        rows = attitude_refits(a.npz, a.axis) if a.attitude else refits(a.npz, a.axis)
    except (OSError, KeyError, ValueError) as exc:
        print(f"identify_refit: {exc}", file=sys.stderr)
        return 2
    what = "attitude" if a.attitude else "rate"
    print(f"| {a.axis} {what}, records | gain | tau [ms] | delay [ms] | R^2 |\n|---|---|---|---|---|")
    for label, f in rows:
        print(f"| {label} | {f.gain:.2f} | {f.tau_s * 1e3:.0f} | {f.delay_s * 1e3:.0f} | {f.r2:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
