"""The identify refit tool's attitude mode (tests/firmware/identify_refit.py) on synthetic records: it finds the
response it was given, and a disturbance before the doublets shows in the window flightctl fits and not in the
later ones."""

from __future__ import annotations

import numpy as np
import pytest

from flightctl.identify import fit
from tests.firmware import identify_refit


def _records(path, disturbance=0.0):
    ct = np.arange(0.0, 8.0, 0.01)
    seg = np.where((ct >= 2.0) & (ct < 6.4), "roll_att", "yaw").astype(object)
    # two doublets of 0.07 rad (0.5 s each way, 1.2 s rest), from 2.0 s and 4.2 s
    u = np.zeros_like(ct)
    for t0 in (2.0, 4.2):
        u[(ct >= t0) & (ct < t0 + 0.5)] = 0.07
        u[(ct >= t0 + 0.5) & (ct < t0 + 1.0)] = -0.07
    at = np.arange(0.0, 8.0, 0.008)
    roll = fit.fopdt_response(ct, u, at, gain=1.0, tau_s=0.15, delay_s=0.09)
    roll = roll + disturbance * np.exp(-((at - 1.8) / 0.15) ** 2)     # a swing just before the first doublet
    cmd = np.zeros((ct.size, 8))
    cmd[:, 0] = ct * 1e6
    att = np.column_stack([at * 1e6, roll, np.zeros_like(at), np.zeros_like(at)])
    att_cmd = np.column_stack([ct * 1e6, u, np.zeros_like(ct)])
    np.savez(path, cmd=cmd, cmd_segment=seg, att=att, att_cmd=att_cmd)
    return path


def test_the_attitude_refit_finds_the_response_in_every_window(tmp_path):
    rows = identify_refit.attitude_refits(_records(tmp_path / "r.npz"), "roll")
    assert [label for label, _ in rows] == ["as flightctl fits it (window from 0.3 s before)",
                                            "window from the first doublet", "doublet 1 alone", "doublet 2 alone"]
    for label, f in rows:
        assert f.gain == pytest.approx(1.0, abs=0.02) and f.tau_s == pytest.approx(0.15, abs=0.01), label
        assert f.delay_s == pytest.approx(0.09, abs=0.01) and f.r2 > 0.99, label


def test_a_swing_before_the_doublets_spoils_only_the_window_that_holds_it(tmp_path):
    rows = dict(identify_refit.attitude_refits(_records(tmp_path / "r.npz", disturbance=0.05), "roll"))
    assert rows["as flightctl fits it (window from 0.3 s before)"].r2 < 0.95
    for label in ("window from the first doublet", "doublet 2 alone"):
        assert rows[label].gain == pytest.approx(1.0, abs=0.05) and rows[label].r2 > 0.95, label


def test_the_command_line_refuses_yaw_attitude_and_a_missing_file(tmp_path, capsys):
    assert identify_refit.main([str(tmp_path / "r.npz"), "--axis", "yaw", "--attitude"]) == 2
    assert identify_refit.main([str(tmp_path / "missing.npz"), "--attitude"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("identify_refit: ") for line in err)
    assert identify_refit.main([str(_records(tmp_path / "r.npz")), "--attitude"]) == 0
    assert "| roll attitude, records |" in capsys.readouterr().out
