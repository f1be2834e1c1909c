"""Flight table: write, read back as a RunRecord, plot it from the CLI; bad files are clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightctl.cli import main
from flightctl.io.flightlog import FlightTableWriter, read_flight_table
from flightctl.types import ControlOutput, Estimate, Reference


def _write(path, n=400):
    with FlightTableWriter(path) as w:
        for k in range(n):
            t = k * 0.005
            h = min(1.0, t)
            est = Estimate(int(t * 1e6), (0.5 * h, 0.4 * h, -h), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                           (0.01, -0.02, math.pi / 2), (0.0, 0.0, 0.0))
            ref = Reference((1.0, 1.0, -1.0), (0, 0, 0), (0, 0, 0), math.pi / 2, (0, 0), (0, 0), (0, 0),
                            "goto" if k < 300 else "land", k >= 300)
            out = ControlOutput(14.7 + 0.01 * k, 0.1, -0.1, 0.01, (0.0, 0.0, math.pi / 2), (0, 0, 0), False)
            w.write(t, est, ref, out, 0.5, ref.phase)


def test_round_trip(tmp_path):
    p = tmp_path / "flight.csv"
    _write(p)
    rec = read_flight_table(p)
    assert rec.t_s.shape == (400,)
    np.testing.assert_allclose(rec.pos_ned_m[-1], (0.5, 0.4, -1.0))
    np.testing.assert_allclose(rec.u_applied[10], (14.8, 0.1, -0.1, 0.01))
    np.testing.assert_allclose(rec.target_ned_m, (1.0, 1.0, -1.0))
    assert rec.control_rate_hz == pytest.approx(200.0)
    assert rec.heading_ref_rad == pytest.approx(math.pi / 2)


def test_plot_command(tmp_path, capsys):
    p = tmp_path / "f1.csv"
    _write(p)
    assert main(["plot", str(p), "--out", str(tmp_path / "figs")]) == 0
    files = sorted((tmp_path / "figs").glob("*.png"))
    assert [f.name for f in files] == ["f1_attitude.png", "f1_controls.png", "f1_position.png", "f1_rates.png",
                                       "f1_thrust.png"]
    assert all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in files)


def test_bad_tables_are_clear_errors(tmp_path, capsys):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    other = tmp_path / "other.csv"
    other.write_text("a,b,c\n1,2,3\n")
    for p in (empty, other):
        with pytest.raises(ValueError, match="not a flightctl flight table"):
            read_flight_table(p)
        assert main(["plot", str(p)]) == 2
        assert "not a flightctl flight table" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "missing.csv")]) == 2
