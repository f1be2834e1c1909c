"""Campaign flights with link faults: a ``link:`` entry flies the companion against the paced SITL on a
virtual clock (sitl.virtual_time), so latency, jitter, loss and outages reach the link, seeded: the same spec
gives the same metrics serially and on 2 Dask workers, and the faults show in the row (datagrams lost)."""

import pytest

from flightctl.campaign import engine
from flightctl.campaign.runner import metric_columns
from flightctl.campaign.spec import campaign_from_options
from flightctl.campaign.summary import summarise
from flightctl.campaign.table import ResultsTable, read_table
from flightctl.config import load_config

FAULTS = "latency_s=0.02,jitter_s=0.01,loss=0.1"
# the paper's profile (its targets are the ones checked below; on PX4's rate loop the short hop's north/east,
# flown with PX4's rate-loop gains, settle in 3.1-4.1 s even on a clean link): about 5 s of CPU a flight
CAMPAIGN = campaign_from_options("flight", "1-2", link=f"virtual;{FAULTS}", batch=1)


def _rows(path):
    rows = read_table(path).to_dict("records")
    for r in rows:
        assert r["error"] is None, r["error"]
    return {r["key"]: r for r in rows}


def _value(v):
    return list(v) if hasattr(v, "__len__") and not isinstance(v, str) else v


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    path = tmp_path_factory.mktemp("serial") / "runs.parquet"
    res = engine.run_campaign(CAMPAIGN, load_config(), ResultsTable(path), workers=0)
    assert res.done == CAMPAIGN.n_runs == 4 and res.errors == 0
    return _rows(path)


def test_link_faults_reach_the_link_and_change_the_flight(serial):
    by = {(r["spec.link"], r["spec.seed"]): r for r in serial.values()}
    for seed in (1, 2):
        clean, faulty = by[("virtual", seed)], by[(FAULTS, seed)]
        assert clean["link_faults.lost_uplink"] == clean["link_faults.lost_downlink"] == 0
        # 10 % of the companion's datagrams lost on the way (binomial on ~3,000: within 7-13 %)
        frac = faulty["link_faults.lost_uplink"] / faulty["link_faults.sent_uplink"]
        assert 0.07 < frac < 0.13, frac
        assert faulty["link_faults.lost_downlink"] > 100
        assert faulty["rms_ss_m.north"] != clean["rms_ss_m.north"]
        assert clean["completed"] and clean["failsafe"] is None and clean["spec.kind"] == "flight"


def test_link_fault_flights_are_the_same_serially_and_on_two_workers(serial, tmp_path):
    path = tmp_path / "runs.parquet"
    res = engine.run_campaign(CAMPAIGN, load_config(), ResultsTable(path), workers=2)
    assert res.done == 4 and res.errors == 0
    par = _rows(path)
    assert par.keys() == serial.keys()
    for k, r in serial.items():
        for c in metric_columns(r):
            a, b = _value(r[c]), _value(par[k][c])
            assert a == b or (a != a and b != b), (c, a, b)        # bit for bit


def test_an_outage_calls_for_its_failsafe_and_the_target_says_so():
    rows = [{"spec.kind": "flight", "spec.config": "kf_sat", "spec.link": link, "spec.wind": "none",
             "spec.mass_scale": 1.0, "spec.noise_scale": 1.0, "completed": completed, "failsafe": fs,
             "message": msg, "crashed": False, "error": None}
            for link, completed, fs, msg in [
                ("outage=6.0:1.5", False, "telemetry stale: altitude 0.50 s old > 0.50 s",
                 "failsafe: telemetry stale: altitude 0.50 s old > 0.50 s; landed and disarmed"),
                ("outage=6.0:1.5", False, "geofence: altitude 10.4 m > 10.0 m", "failsafe: geofence"),
                (FAULTS, False, "telemetry stale: altitude 0.50 s old > 0.50 s", "failsafe: telemetry stale"),
                (FAULTS, True, None, "mission completed: landed and disarmed")]]
    s = summarise(rows)
    out = s["flight kf_sat link=outage=6.0:1.5"]["targets"]
    assert (out["failsafe_as_called"]["k"], out["no_failsafe"]["k"]) == (1, 0)
    lossy = s[f"flight kf_sat link={FAULTS}"]["targets"]
    assert (lossy["failsafe_as_called"]["k"], lossy["no_failsafe"]["k"]) == (1, 1)


def test_a_setpoint_acts_on_the_estimate_for_its_arrival_so_20_ms_of_latency_settles(serial):
    # the companion controls the estimate for when this tick's setpoint arrives (the uplink's delay, from
    # TIMESYNC) and dates its input there: with 20 ms +- 10 ms each way and 10 % loss the flights settle in the
    # 5 % band by 3 s, as on a clean link (before, north and east never settled: overshoot 16-21 %)
    by = {(r["spec.link"], r["spec.seed"]): r for r in serial.values()}
    for seed in (1, 2):
        r = by[(FAULTS, seed)]
        assert r["completed"] and r["failsafe"] is None
        settle = [r[f"settle_5pct_s.{a}"] for a in ("north", "east", "alt")]
        assert all(s is not None and s == s and s <= 3.0 for s in settle), settle
