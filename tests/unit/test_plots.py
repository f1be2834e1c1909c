"""Tests of flightctl.plots: every figure is written as a real PNG, quickly, with nothing left open."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from flightctl.plots import STUDY_FIGURES, plot_flight, plot_study  # noqa: E402
from flightctl.records import RunRecord  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MIN_BYTES = 8_000  # a blank 110-dpi figure with axes is already larger than a stub


def synthetic_run(seed: int, chatter: float, crashed: bool = False) -> RunRecord:
    """A plausible 16 s flight at 50 Hz: step to (1, 1, -1) m, hover, land; noise of size `chatter`."""
    rng = np.random.default_rng(seed)
    dt = 0.02
    t = np.arange(800) * dt
    n = t.size
    target = np.array([1.0, 1.0, -1.0])
    resp = 1.0 - np.exp(-t / 0.8)
    land = np.clip((t - 10.0) * 0.25, 0.0, 1.0)
    pos = np.column_stack([resp, resp, -(resp - land)]) + 0.01 * chatter * rng.standard_normal((n, 3))
    ref = np.tile(target, (n, 1))
    ref[:, 2] = -np.clip(1.0 - land, 0.0, 1.0)
    heading = math.pi / 2
    euler = np.column_stack([0.05 * np.exp(-t) * np.sin(3 * t), -0.05 * np.exp(-t) * np.sin(3 * t),
                             np.full(n, heading)]) + 0.005 * chatter * rng.standard_normal((n, 3))
    u = np.column_stack([14.7 + chatter * rng.standard_normal(n), 0.1 * chatter * rng.standard_normal((n, 3))])
    if crashed:
        pos[600:] = np.nan
        euler[600:] = np.nan
    return RunRecord(
        t_s=t, pos_ned_m=pos, vel_ned_m_s=np.gradient(pos, t, axis=0), euler_rad=euler,
        rates_frd_rad_s=np.zeros((n, 3)), ref_pos_ned_m=ref, ref_euler_rad=np.column_stack(
            [np.zeros(n), np.zeros(n), np.full(n, heading)]),
        est_pos_ned_m=pos + 0.005 * rng.standard_normal((n, 3)), est_euler_rad=euler.copy(),
        u_cmd=u * 1.05, u_applied=u, rotor_sat=rng.random((n, 4)) < 0.05 * chatter,
        yaw_desat=np.zeros(n, dtype=bool), start_ned_m=np.zeros(3), target_ned_m=target,
        heading_ref_rad=heading, control_rate_hz=50.0, crashed=crashed, meta={"name": f"run{seed}"},
    )


def assert_png(path: Path) -> None:
    assert path.is_file(), path
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    assert len(data) > MIN_BYTES, (path, len(data))


def test_plot_study_writes_all_paper_figures(tmp_path: Path) -> None:
    results = {"raw_sign": synthetic_run(1, 1.0), "kf_sign": synthetic_run(2, 0.3), "kf_sat": synthetic_run(3, 0.05)}
    out = tmp_path / "study"
    written = plot_study(results, out)
    assert [p.name for p in written] == list(STUDY_FIGURES)
    assert {p.name for p in out.iterdir()} == set(STUDY_FIGURES)
    expected = {f"fig{n:02d}" for n in range(2, 13)}
    assert {p.name[:5] for p in written} == expected
    for p in written:
        assert p.parent == out
        assert_png(p)
    assert plt.get_fignums() == []  # nothing registered with pyplot, nothing left open


def test_plot_study_single_config_and_crashed_run(tmp_path: Path) -> None:
    written = plot_study({"kf_sat_crash": synthetic_run(4, 0.5, crashed=True)}, tmp_path)
    assert len(written) == len(STUDY_FIGURES)
    for p in written:
        assert_png(p)
    with pytest.raises(ValueError):
        plot_study({}, tmp_path)


def test_plot_flight_writes_single_run_figures(tmp_path: Path) -> None:
    written = plot_flight(synthetic_run(5, 1.0), tmp_path / "flight")
    assert [p.name for p in written] == ["flight_position.png", "flight_controls.png", "flight_attitude.png"]
    for p in written:
        assert_png(p)
    other = plot_flight(synthetic_run(6, 0.1), tmp_path, prefix="seed6")
    assert all(p.name.startswith("seed6_") for p in other)
    assert plt.get_fignums() == []
