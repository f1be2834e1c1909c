"""The campaign's summary (pass rates with Wilson intervals, percentiles, efficiency) and results table."""

import math

import pandas as pd
import pytest

from flightctl.campaign.summary import format_summary, summarise, wilson_interval
from flightctl.campaign.table import ResultsTable, read_table


@pytest.mark.parametrize("k,n,lo,hi", [(0, 10, 0.0, 0.2775), (10, 10, 0.7225, 1.0), (5, 10, 0.2366, 0.7634),
                                       (57, 60, 0.8630, 0.9829), (1000, 1000, 0.99617, 1.0)])
def test_wilson_interval_matches_reference_values(k, n, lo, hi):
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=5e-4)
    assert b == pytest.approx(hi, abs=5e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


@pytest.mark.parametrize("n,lo,hi", [(10, 3.247, 20.483), (40, 24.433, 59.342), (100, 74.222, 129.561)])
def test_chi_square_quantiles_are_close_to_the_tables(n, lo, hi):
    from flightctl.campaign.summary import chi2_quantile

    assert chi2_quantile(-1.959963984540054, n) == pytest.approx(lo, rel=0.01)
    assert chi2_quantile(1.959963984540054, n) == pytest.approx(hi, rel=0.01)


def _row(seed, settle2, err3=None, wind="none", error=None):
    r = {"spec.kind": "study", "spec.config": "kf_sat", "spec.seed": seed, "spec.wind": wind, "spec.mass_scale": 1.0,
         "spec.noise_scale": 1.0, "spec.duration_s": None, "spec.profile": None, "spec.set": "[]", "key": f"k{seed}{wind}",
         "error": error, "crashed": False, "sat_frac": 0.0, "rotor_sat_frac": [0.0] * 4, "tv_rate.U1": 8.0}
    for ax in ("north", "east", "alt"):
        r[f"settle_2pct_s.{ax}"] = settle2
        r[f"settle_5pct_s.{ax}"] = 1.9
        r[f"overshoot_pct.{ax}"] = 1.0
        r[f"rms_ss_m.{ax}"] = 0.005
    r["estimation_floor.alt_err_m.3s"] = err3
    r["estimation_floor.alt_bound_m.3s"] = 0.01
    return r


def test_summary_counts_targets_percentiles_and_efficiency():
    rows = [_row(s, 2.0 if s <= 7 else None, err3=0.02 if s % 2 else -0.02) for s in range(1, 11)]
    rows.append(_row(11, 2.0, wind="gust:4"))
    rows.append(_row(12, None, wind="gust:4", error="RuntimeError: boom"))
    s = summarise(pd.DataFrame(rows))
    nominal, gust = s["kf_sat"], s["kf_sat wind=gust:4"]
    t = nominal["targets"]["settle_2pct<=3s north"]
    assert (t["k"], t["n"]) == (7, 10)
    assert (t["lo"], t["hi"]) == pytest.approx(wilson_interval(7, 10))
    assert nominal["targets"]["U1_tv<=10N/s"]["k"] == 10
    assert "completed" not in nominal["targets"]               # a study has no 'completed'
    p = nominal["percentiles"]["settle_2pct_s (worst axis)"]
    assert p["p50"] == 2.0 and p["p95"] is None                  # 3 of 10 never settled: p95 is 'not settled'
    e = nominal["efficiency"]["3s"]
    assert e["efficiency"] == pytest.approx(0.25)                 # bound 10 mm, error RMS 20 mm
    assert e["error_rms_mm"] == pytest.approx(20.0)
    assert e["lo"] < 0.25 < e["hi"] and e["n"] == 10
    assert gust["errors"] == 1 and gust["targets"]["not_crashed"]["k"] == 1   # the failed run fails everything
    text = format_summary(s)
    assert "7/10" in text and "kf_sat wind=gust:4: 2 runs, 1 failed" in text


def test_results_table_keeps_its_rows_and_knows_their_keys(tmp_path):
    path = tmp_path / "runs.parquet"
    t = ResultsTable(path, flush_every_s=1e9)
    t.add([_row(1, 2.0), _row(2, None)])
    assert not path.exists()                     # not yet written
    t.flush()
    t2 = ResultsTable(path)
    assert t2.keys() == {"k1none", "k2none"}
    t2.add([_row(3, 2.1)])
    t2.flush()
    df = read_table(path)
    assert list(df["spec.seed"]) == [1, 2, 3]
    assert df["settle_2pct_s.north"].isna().tolist() == [False, True, False]
    assert list(df["rotor_sat_frac"].iloc[0]) == [0.0] * 4
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())


def test_the_code_version_covers_the_runs_code_not_the_summary():
    from flightctl.campaign import runner

    assert "campaign/summary.py" in runner._NOT_RUN_CODE and "campaign/runner.py" not in runner._NOT_RUN_CODE
    assert runner.code_version().startswith(__import__("flightctl").__version__ + "+")


def test_an_unreachable_scheduler_is_one_line():
    from flightctl.campaign import engine

    with pytest.raises(engine.EngineError, match=r"^--scheduler tcp://127.0.0.1:1: cannot reach the Dask scheduler"):
        engine.start_client("tcp://127.0.0.1:1", timeout_s=1)
