"""flightctl campaign, kind firmware: real-time companion flights against real PX4 SIH, one fresh instance per
run, on 2 Dask workers at once, each on its own instance number (skipped, with the reason, without a PX4
build). Real time: run it un-niced; beside other work it relies on the campaign's frozen worker heaps
(flightctl.campaign.engine.RealTimeHeap, docs/real-drone.md §13).

What this checks is the campaign's side: each run is a real flight of the whole profile against its own PX4
instance, both at the same time, landed and disarmed, never crashed. Whether PX4 SIH's flights stay within the
mission's limits and meet the targets is tests/firmware/test_px4_sih.py's subject (and the campaign's figures:
the row's ``completed``)."""

from __future__ import annotations

from flightctl.campaign.table import read_table
from flightctl.cli import main


def test_two_firmware_runs_on_two_workers_fly_px4_sih_on_distinct_instances(px4_build, tmp_path, monkeypatch,
                                                                            capsys):
    # the campaign finds PX4 through the environment (the Dask workers inherit it)
    monkeypatch.delenv("FLIGHTCTL_FIRMWARE_DIR", raising=False)
    monkeypatch.setenv("FLIGHTCTL_PX4_BIN", str(px4_build.bin))
    monkeypatch.setenv("FLIGHTCTL_PX4_ETC", str(px4_build.etc))
    out = tmp_path / "c"
    code = main(["campaign", "--kind", "firmware", "--seeds", "1-2", "--workers", "2", "--out", str(out), "-q",
                 "--no-figures"])
    text = capsys.readouterr()
    assert code == 0, text
    assert "firmware kf_sat: 2 runs" in text.out
    rows = read_table(out / "runs.parquet").to_dict("records")
    assert len(rows) == 2, text
    for r in rows:
        assert r["error"] is None, r["error"]
        log = r["firmware.log"]
        assert r["spec.kind"] == "firmware" and r["autopilot"].startswith("PX4"), log
        assert "offboard: flying profile 'paper'" in log, log
        # the whole profile flown (to its landing, handed to PX4's AUTO.LAND), landed and disarmed, no failsafe
        assert "landing: below" in log and r["setpoints_sent"] > 0, log
        # (the loop's rate and its longest tick against 5 ms: a stall past PX4's COM_OF_LOSS_T, 0.3 s, is its
        # offboard-loss failsafe; engine.RealTimeHeap removed the garbage collector's share of them)
        timing = (r.get("loop_rate_hz"), r.get("tick_jitter_ms.max"))
        assert "landed and disarmed" in r["message"] and not r["crashed"] and r["failsafe"] is None, \
            (r["message"], timing, log)
    # one instance per worker, flown at the same time: distinct instance numbers (distinct ports)
    assert rows[0]["firmware.instance"] != rows[1]["firmware.instance"]
    (a0, a1), (b0, b1) = rows[0]["firmware.flight_unix_s"], rows[1]["firmware.flight_unix_s"]
    assert a0 < b1 and b0 < a1, (a0, a1, b0, b1)
