"""flightctl campaign on Dask: the same spec gives the same metrics serially, on an embedded LocalCluster of
2 workers, and on a real `dask scheduler` with two `dask worker` processes (127.0.0.1); a killed worker
loses only its task; a rerun skips the finished runs; an interrupt keeps them."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightctl.campaign import engine
from flightctl.campaign.runner import metric_columns
from flightctl.campaign.spec import campaign_from_options
from flightctl.campaign.table import ResultsTable, read_table
from flightctl.config import load_config

ROOT = Path(__file__).resolve().parents[2]
# 2 s of mission: short runs, still past lift-off and the climb (the metrics are deterministic, not nominal)
CAMPAIGN = campaign_from_options("study", "1-4", configs="kf_sat,kf_sta", wind="none,gust:4", duration_s=2.0,
                                 batch=1)


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _metrics(path):
    df = read_table(path)
    cols = sorted(metric_columns(df.columns))
    out = {}
    for r in df.to_dict("records"):
        assert r["error"] is None, r["error"]
        out[r["key"]] = {c: (list(r[c]) if hasattr(r[c], "__len__") and not isinstance(r[c], str) else r[c])
                         for c in cols}
    return out


def _same(a, b):
    assert a.keys() == b.keys() and len(a) == CAMPAIGN.n_runs
    for k in a:
        for c, v in a[k].items():
            w = b[k][c]
            if isinstance(v, float) and v != v:
                assert w != w, (k, c)
            else:
                assert v == w, (k, c, v, w)        # bit for bit


@pytest.fixture(scope="module")
def serial(cfg, tmp_path_factory):
    path = tmp_path_factory.mktemp("serial") / "runs.parquet"
    res = engine.run_campaign(CAMPAIGN, cfg, ResultsTable(path), workers=0)
    assert res.done == CAMPAIGN.n_runs and res.errors == 0
    return _metrics(path)


def two_local_workers():
    """A client of an embedded cluster of 2 single-threaded worker processes, closed with the generator (a
    fixture's body: this module's and tests/integration/test_campaign_realtime.py's)."""
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


@pytest.fixture(scope="module")
def local_client():
    yield from two_local_workers()


def test_tune_trials_run_in_parallel_on_the_cluster_with_the_serial_costs(cfg, local_client, tmp_path):
    from flightctl.campaign.tune import tune

    kw = dict(study_name="s", robust=False, duration_s=2.0, say=lambda line: None)
    serial = tune(cfg, "kf_sat", [1], [2], 2, tmp_path / "a.db", tmp_path / "a", **kw)
    on_dask = tune(cfg, "kf_sat", [1], [2], 2, tmp_path / "b.db", tmp_path / "b", client=local_client, parallel=2,
                   **kw)
    assert on_dask.default_cost == serial.default_cost          # trial 0, the defaults: the same runs, same cost
    assert on_dask.trials == 2
    # every worker warmed its kernels once (runner.warm keeps its time), before its first run
    from flightctl.campaign import runner

    warm = local_client.run(lambda: dict(runner._WARM))
    assert len(warm) == 2 and all("s" in w for w in warm.values())


def test_two_local_workers_give_the_serial_metrics_and_survive_a_killed_worker(cfg, serial, local_client, tmp_path):
    path = tmp_path / "runs.parquet"
    client = local_client
    killed = []
    pids = client.run(os.getpid)

    def kill_one(rows):            # after the first task, kill -9 a worker (the other task is running)
        if not killed:
            addr, pid = next(iter(pids.items()))
            os.kill(pid, signal.SIGKILL)
            killed.append(addr)

    res = engine.run_campaign(CAMPAIGN, cfg, ResultsTable(path), client=client, on_rows=kill_one,
                              dashboard=False)
    assert killed and res.lost == 0 and res.done == CAMPAIGN.n_runs
    assert killed[0] not in client.scheduler_info()["workers"]     # that worker is gone (a new one took over)
    _same(serial, _metrics(path))
    # a rerun finds every run in the table and runs none
    again = engine.run_campaign(CAMPAIGN, cfg, ResultsTable(path), workers=0)
    assert (again.skipped, again.done) == (CAMPAIGN.n_runs, 0)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_real_scheduler_and_two_workers_give_the_serial_metrics(cfg, serial, tmp_path):
    from dask.distributed import Client

    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    procs = []
    logs = [open(tmp_path / f"dask{i}.log", "w") for i in range(3)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port",
                                       str(port), "--no-dashboard"], env=env, stdout=logs[0], stderr=logs[0]))
        for i in (1, 2):
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", addr, "--nthreads", "1",
                                           "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                          env=env, stdout=logs[i], stderr=logs[i]))
        with Client(addr, timeout=60) as client:
            client.wait_for_workers(2, timeout=90)
        path = tmp_path / "runs.parquet"
        res = engine.run_campaign(CAMPAIGN, cfg, ResultsTable(path), scheduler=addr, dashboard=False)
        assert res.workers == 2 and res.done == CAMPAIGN.n_runs and res.lost == 0
        _same(serial, _metrics(path))
    finally:
        for p in reversed(procs):
            p.kill()
        for p in procs:
            p.wait(timeout=30)
        for f in logs:
            f.close()


def test_an_interrupt_keeps_the_finished_runs_and_a_rerun_does_the_rest(cfg, serial, tmp_path):
    path = tmp_path / "runs.parquet"
    seen = []

    def stop_after_three(rows):
        seen.extend(rows)
        if len(seen) == 3:
            raise KeyboardInterrupt

    res = engine.run_campaign(CAMPAIGN, cfg, ResultsTable(path, flush_every_s=1e9), workers=0,
                              on_rows=stop_after_three)
    assert res.interrupted and res.done == 3
    assert len(read_table(path)) == 3                   # flushed on the interrupt
    rest = engine.run_campaign(CAMPAIGN, cfg, ResultsTable(path), workers=0)
    assert (rest.skipped, rest.done) == (3, CAMPAIGN.n_runs - 3)
    _same(serial, _metrics(path))


def test_the_cli_writes_the_table_summary_and_figures(tmp_path, capsys):
    from flightctl.cli import main

    out = tmp_path / "c"
    # the smoke file (seeds 1-4, no wind and a 4 m/s gust, 10 s) on seeds 1-2 only
    code = main(["campaign", str(ROOT / "params" / "campaigns" / "smoke.yaml"), "--seeds", "1-2", "--workers", "0",
                 "--out", str(out), "-q"])
    stdout = capsys.readouterr().out
    assert code == 0
    assert "kf_sat wind=gust:4: 2 runs" in stdout and "95% interval" in stdout
    assert len(read_table(out / "runs.parquet")) == 4
    assert (out / "summary.json").is_file()
    assert sorted(f.name for f in (out / "figures").iterdir()) == [
        "campaign_boxplots.png", "campaign_efficiency.png", "campaign_pass_rates.png", "campaign_settling_cdf.png"]


def test_a_flight_run_is_a_lockstep_companion_flight_and_deterministic(cfg, tmp_path):
    c = campaign_from_options("flight", "3")
    rows = []
    for i in range(2):
        path = tmp_path / f"f{i}.parquet"
        res = engine.run_campaign(c, cfg, ResultsTable(path), workers=0)
        assert res.done == 1 and res.errors == 0
        rows.append(read_table(path).to_dict("records")[0])
    r = rows[0]
    assert r["completed"] and r["failsafe"] is None and r["message"].startswith("mission completed")
    assert r["spec.kind"] == "flight" and r["truth"] == "estimate"       # a flight's metrics are on its estimate
    assert r["settle_5pct_s.alt"] < 3.0
    for col in metric_columns(r):
        a, b = r[col], rows[1][col]
        if hasattr(a, "__len__") and not isinstance(a, str):
            assert list(a) == list(b), col
        else:
            assert a == b or (a != a and b != b), col
