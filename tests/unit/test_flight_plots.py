"""Flight figures say what they plot: a flight has an estimate, not a truth, and the U it commanded, not an
applied U; they show the body-rate setpoints against the estimated rates, the normalised thrust, and the
mission phase and failsafe states as background bands."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from flightctl import plots  # noqa: E402
from flightctl.types import AttitudeSetpoint, RatesSetpoint  # noqa: E402
from flightctl.frames import euler_rates_to_body_rates  # noqa: E402
from flightctl.io.flightlog import FlightTableWriter, read_flight_columns  # noqa: E402
from flightctl.types import ControlOutput, Estimate, Reference  # noqa: E402

N = 400


def _write(path, output: str = "rates"):
    """A 2 s flight table: goto then land, a LAND failsafe over the last 50 ticks; rate or attitude setpoints."""
    with FlightTableWriter(path) as w:
        for k in range(N):
            t = k * 0.005
            h = min(1.0, t)
            euler = (0.05 * math.sin(3 * t), -0.04 * math.sin(2 * t), math.pi / 2)
            euler_rates = (0.15 * math.cos(3 * t), -0.08 * math.cos(2 * t), 0.01)
            est = Estimate(int(t * 1e6), (0.5 * h, 0.4 * h, -h), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), euler,
                           euler_rates)
            ref = Reference((1.0, 1.0, -1.0), (0, 0, 0), (0, 0, 0), math.pi / 2, (0, 0), (0, 0), (0, 0),
                            "goto" if k < 300 else "land", False)
            out = ControlOutput(14.7 + 0.01 * k, 0.1, -0.1, 0.01, (0.0, 0.0, math.pi / 2), (0, 0, 0), False)
            thrust = 0.5 + 0.1 * math.sin(t)
            if output == "rates":
                sp = RatesSetpoint(int(t * 1e6), (0.2 * math.sin(t), -0.1, 0.05), thrust)
            else:
                sp = AttitudeSetpoint(int(t * 1e6), (1.0, 0.0, 0.0, 0.0), thrust)
            w.write(t, est, ref, out, thrust, ref.phase, "LAND" if k >= 350 else "", sp=sp,
                    t_autopilot_us=int(t * 1e6) + 7)


@pytest.fixture
def captured(monkeypatch):
    """Every figure's axes (labels, lines, bands) as it is saved."""
    figs: dict = {}
    save = plots._save

    def spy(fig, path):
        axes = []
        for ax in fig.axes:
            lines = {ln.get_label(): np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines()}
            legend = ax.get_legend()
            axes.append({"lines": lines, "legend": [t.get_text() for t in legend.get_texts()] if legend else [],
                         "bands": len(ax.patches), "ylabel": ax.get_ylabel()})
        figs[path.name] = {"axes": axes, "title": fig.get_suptitle()}
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    return figs


def _all_labels(fig) -> list:
    return [label for ax in fig["axes"] for label in list(ax["lines"]) + ax["legend"]]


def test_flight_figures_label_the_estimate_and_the_commanded_u(tmp_path, captured):
    p = tmp_path / "flight.csv"
    _write(p)
    written = plots.plot_flight_table(p, tmp_path / "figs")
    assert [w.name for w in written] == ["flight_position.png", "flight_controls.png", "flight_attitude.png",
                                         "flight_rates.png", "flight_thrust.png"]
    for name, fig in captured.items():
        labels = " | ".join(_all_labels(fig)).lower()
        assert "true" not in labels and "applied" not in labels, (name, labels)
        assert "true" not in fig["title"].lower(), fig["title"]
    pos = captured["flight_position.png"]["axes"][0]
    assert {"estimate", "reference"} <= set(pos["lines"])
    for ax in captured["flight_controls.png"]["axes"]:
        assert list(ax["lines"]) == ["commanded (SMC output)"]          # one line per U: no twin 'applied'
    att = captured["flight_attitude.png"]["axes"][0]
    assert set(att["lines"]) == {"desired (SMC)", "estimate"}


def test_rate_setpoints_against_estimated_rates_and_thrust(tmp_path, captured):
    p = tmp_path / "flight.csv"
    _write(p)
    plots.plot_flight_table(p, tmp_path)
    cols = read_flight_columns(p)
    rates = captured["flight_rates.png"]["axes"]
    assert [ax["ylabel"] for ax in rates] == ["roll rate p [deg/s]", "pitch rate q [deg/s]", "yaw rate r [deg/s]"]
    t = cols["t_s"]
    expect_sp = np.degrees(np.column_stack([0.2 * np.sin(t), np.full(N, -0.1), np.full(N, 0.05)]))
    for k, ax in enumerate(rates):
        np.testing.assert_allclose(ax["lines"]["setpoint sent"], expect_sp[:, k], atol=1e-9)
    # the estimated body rates: the estimate's Euler rates turned into FRD body rates
    k = 200
    tk = k * 0.005
    pqr = euler_rates_to_body_rates(0.05 * math.sin(3 * tk), -0.04 * math.sin(2 * tk), 0.15 * math.cos(3 * tk),
                                    -0.08 * math.cos(2 * tk), 0.01)
    for j, ax in enumerate(rates):
        assert ax["lines"]["estimated body rate"][k] == pytest.approx(math.degrees(pqr[j]), abs=1e-9)
    thrust = captured["flight_thrust.png"]["axes"][0]["lines"]["normalised thrust sent"]
    np.testing.assert_allclose(thrust, 0.5 + 0.1 * np.sin(t), atol=1e-12)


def test_attitude_output_flight_says_it_has_no_rate_setpoints(tmp_path, captured):
    p = tmp_path / "att.csv"
    _write(p, output="attitude")
    plots.plot_flight_table(p, tmp_path)
    ax = captured["att_rates.png"]["axes"][0]
    assert "setpoint sent" not in ax["lines"]
    assert "no rate setpoints (attitude or actuator output)" in ax["legend"]
    assert "estimated body rate" in ax["lines"]


def test_phase_and_failsafe_bands(tmp_path, captured):
    p = tmp_path / "flight.csv"
    _write(p)
    plots.plot_flight_table(p, tmp_path)
    for name, fig in captured.items():
        first = fig["axes"][0]
        assert {"phase goto", "phase land", "failsafe LAND"} <= set(first["legend"]), (name, first["legend"])
        assert all(ax["bands"] >= 3 for ax in fig["axes"]), name     # goto, land and the failsafe on every panel


def test_runs_of_labels():
    assert plots._runs(["a", "a", "b", "", "", "b"]) == [(0, 1, "a"), (2, 2, "b"), (3, 4, ""), (5, 5, "b")]
    assert plots._runs([]) == []


def test_a_simulated_run_still_shows_truth_and_applied(tmp_path, captured):
    from tests.unit.test_plots import synthetic_run

    plots.plot_flight(synthetic_run(5, 1.0), tmp_path)
    labels = " | ".join(_all_labels(captured["flight_controls.png"]))
    assert "applied" in labels and "commanded" in labels
    assert "true" in " | ".join(_all_labels(captured["flight_position.png"]))
