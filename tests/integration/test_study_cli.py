"""`flightctl study` end to end: JSON keys, JSON agrees with the printed table, figures written."""

from __future__ import annotations

import json

import pytest

from flightctl.cli import main
from flightctl.metrics import TABLE_ROWS, parse_table, table_values

REQUIRED_AXES = {"north", "east", "alt"}
REQUIRED_U = {"U1", "U2", "U3", "U4"}


@pytest.fixture(scope="module")
def study_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    json_path = out / "m.json"
    import contextlib
    import io

    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        rc = main(["study", "--configs", "raw_sign,kf_sat", "--duration", "10",
                   "--json", str(json_path), "--out", str(out / "figs")])
    _STDERR["study"] = err.getvalue()
    return rc, buf.getvalue(), json.loads(json_path.read_text()), out / "figs"


_STDERR: dict = {}


def test_progress_lines_when_not_a_terminal(study_run):
    """Off a terminal (here a StringIO) the study's runs and its figures are reported in plain lines."""
    from flightctl.plots import STUDY_FIGURES

    lines = [ln.split(" [")[0] for ln in _STDERR["study"].splitlines()]
    assert lines[:2] == ["study: 1/2 runs (raw_sign)", "study: 2/2 runs (kf_sat)"]
    n = len(STUDY_FIGURES)
    assert [ln for ln in lines if ln.startswith("figures:")] == [
        f"figures: {k}/{n} figures ({name})" for k, name in enumerate(STUDY_FIGURES, 1)]


def test_exit_code_and_configs(study_run):
    rc, _, data, _ = study_run
    assert rc == 0
    assert set(data) == {"raw_sign", "kf_sat"}


def test_json_has_interface_keys(study_run):
    _, _, data, _ = study_run
    for name, m in data.items():
        for key in ("settle_2pct_s", "settle_5pct_s", "overshoot_pct", "rms_ss_m"):
            assert set(m[key]) >= REQUIRED_AXES, (name, key)
        for key in ("tv_rate", "hf_frac"):
            assert set(m[key]) >= REQUIRED_U, (name, key)
        assert 0.0 <= m["sat_frac"] <= 1.0
        assert isinstance(m["crashed"], bool)
        assert m["peak_tilt_deg"] >= 0.0


def test_table_agrees_with_json(study_run):
    _, stdout, data, _ = study_run
    table = stdout.split("\n\n")[0]
    parsed = parse_table(table)
    assert set(parsed) == set(data)
    for name, m in data.items():
        want = table_values(m)
        for row in TABLE_ROWS:
            got = parsed[name][row.label]
            if want[row.label] is None:
                assert got is None, (name, row.label)
            else:
                assert got == pytest.approx(want[row.label], abs=row.tolerance + 1e-12), (name, row.label)


def test_kf_beats_raw_on_chattering(study_run):
    """The Kalman-filtered boundary-layer configuration chatters far less than the paper's raw sign law."""
    _, _, data, _ = study_run
    assert data["raw_sign"]["tv_rate"]["U1"] > 20 * data["kf_sat"]["tv_rate"]["U1"]


def test_figures_written(study_run):
    figs = sorted(p.name for p in study_run[3].glob("*.png"))
    assert len(figs) == 11 and figs[0].startswith("fig02") and figs[-1].startswith("fig12")
