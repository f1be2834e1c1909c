"""The estimators are named by what they estimate from ('measured', 'sensor_ekf'); the old names ('none',
'raw') are still accepted everywhere as deprecated aliases: with one warning line on the command line, a
FutureWarning in the API, and silently in a recording's meta file (which must still replay)."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest

from flightctl.cli import build_fly_parser, build_parser
from flightctl.config import load_config
from flightctl.core import FlightCore
from flightctl.estimation import names
from flightctl.estimation.measured import MeasuredEstimator
from flightctl.estimation.sensor_ekf import SensorEstimator
from flightctl.session.options import CompanionOptions

CFG = load_config()
GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden" / "nominal"


@pytest.mark.parametrize("name", names.ESTIMATORS)
def test_a_name_is_itself_without_a_warning(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert names.canonical(name) == name


@pytest.mark.parametrize("old, new", [("none", "measured"), ("raw", "sensor_ekf")])
def test_an_old_name_is_its_new_name_with_a_future_warning(old, new):
    with pytest.warns(FutureWarning, match=f"'{old}' is deprecated: it is '{new}'"):
        assert names.canonical(old) == new
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert names.canonical(old, warn=False) == new


def test_an_unknown_name_is_refused():
    with pytest.raises(ValueError, match="one of kf, measured, sensor_ekf"):
        names.canonical("ekf")


def test_old_names_build_the_same_estimators():
    with pytest.warns(FutureWarning):
        assert isinstance(FlightCore(CFG, "none").estimator, MeasuredEstimator)
    with pytest.warns(FutureWarning):
        assert isinstance(FlightCore(CFG, "raw").estimator, SensorEstimator)
    assert isinstance(FlightCore(CFG, "measured").estimator, MeasuredEstimator)
    assert not FlightCore(CFG, "measured").controller.use_dist      # the raw measurements: no w
    with pytest.warns(FutureWarning):
        assert CompanionOptions(estimator="raw").estimator == "sensor_ekf"


@pytest.mark.parametrize("argv", [["replay", "x.tlog", "--estimator"], ["--estimator"]])
def test_the_cli_takes_the_old_name_with_one_warning_line(argv, capsys):
    parser = build_fly_parser() if argv[0] == "--estimator" else build_parser()
    assert parser.parse_args(argv + ["raw"]).estimator == "sensor_ekf"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--estimator raw" in err and "'sensor_ekf'" in err
    assert parser.parse_args(argv + ["sensor_ekf"]).estimator == "sensor_ekf"
    assert capsys.readouterr().err == ""
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(argv + ["none"])      # 'measured' is not offered there, so neither is its old name
    assert exc.value.code == 2


def test_a_recording_with_an_old_name_in_its_meta_replays_without_a_warning(tmp_path):
    from flightctl.replay.run import ReplayOptions, replay_file

    for f in ("flight.tlog", "flight.meta.json"):
        shutil.copy(GOLDEN / f, tmp_path / f)
    meta = json.loads((tmp_path / "flight.meta.json").read_text())
    assert meta["options"]["estimator"] == "kf"
    meta["options"]["estimator"] = "none"
    (tmp_path / "flight.meta.json").write_text(json.dumps(meta))
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        res = replay_file(tmp_path / "flight.tlog", lambda extra: load_config(None, overrides=list(extra)),
                          ReplayOptions(out_dir=tmp_path / "out"))
    assert res.info["estimator"] == "measured"
