"""Real flight logs recorded by others (tests/data/logs, see SOURCES.md there) replayed through the
companion with the raw-sensor estimator, compared with the autopilot's own estimate in the same log;
and damaged logs, which replay as far as they are readable."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from flightctl.cli import main
from flightctl.config import load_config
from flightctl.replay.run import ReplayError, ReplayOptions, compare_result, replay_file

LOGS = Path(__file__).resolve().parents[1] / "data" / "logs"
ULG = LOGS / "px4_auavx21_handheld_pyulog_sample.ulg"
BIN = LOGS / "ardupilot_copter33_pixhawk_dkla_log171.bin"
SMALL_ULG = LOGS / "px4_cubeorange_vtol_hop_pyulog_sample_log_small.ulg"
GOLDEN_TLOG = Path(__file__).resolve().parents[1] / "data" / "golden" / "nominal" / "flight.tlog"


def _loader(extra):
    return load_config(None, overrides=list(extra))


@pytest.fixture(scope="module")
def runs():
    cache = {}

    def get(path, estimator="sensor_ekf"):
        key = (path, estimator)
        if key not in cache:
            res = replay_file(path, _loader, ReplayOptions(estimator=estimator))
            cache[key] = (res, compare_result(res))
        return cache[key]
    return get


def test_px4_handheld_roll_pitch_within_2_deg(runs):
    res, c = runs(ULG)
    assert res.fmt == "ulog" and res.mode == "dry-run"
    assert c["window"] == "whole log" and c["samples"] > 5000      # never armed: the whole log
    assert c["roll_deg"]["rms"] <= 2.0 and c["pitch_deg"]["rms"] <= 2.0, c
    assert c["faults"] == []
    assert res.summary.setpoints_sent == 0                          # a dry run sends nothing
    assert any("no barometer" in w for w in res.warnings)


def test_ardupilot_flight_roll_pitch_within_3_deg_and_altitude_within_half_a_metre(runs):
    res, c = runs(BIN)
    assert res.fmt == "dataflash"
    assert c["window"].startswith("flight")
    assert 80.0 < c["takeoff_s"] < 95.0
    lo, hi = c["window_s"]
    assert hi - lo > 120.0                                          # most of the flight, up to the crash
    assert c["roll_deg"]["rms"] <= 3.0 and c["pitch_deg"]["rms"] <= 3.0, c
    assert c["alt_m"]["rms"] <= 0.5, c["alt_m"]


def test_the_crash_at_the_end_of_log171_is_reported_as_a_fault(runs):
    res, c = runs(BIN)
    kinds = [f["kind"] for f in c["faults"]]
    assert "attitude beyond limits" in kinds
    crash = next(f for f in c["faults"] if f["kind"] == "attitude beyond limits")
    assert 230.0 < crash["t_us"] * 1e-6 < 245.0
    assert c["window_s"][1] <= crash["t_us"] * 1e-6 - 2.0          # the error window stops before it


def test_replay_of_a_log_is_bit_identical_twice(tmp_path):
    outs = []
    for k in range(2):
        d = tmp_path / f"r{k}"
        assert main(["replay", str(SMALL_ULG), "--estimator", "sensor_ekf", "--out", str(d), "--json",
                     str(d / "r.json"), "--quiet"]) == 0
        outs.append(((d / "replay.csv").read_bytes(), (d / "r.json").read_bytes()))
    assert outs[0] == outs[1] and len(outs[0][0]) > 10_000


def test_replay_cli_compare_json_and_plots(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["replay", str(SMALL_ULG), "--estimator", "sensor_ekf", "--compare", "--out", str(out),
               "--json", str(tmp_path / "s.json"), "--plot", str(tmp_path / "fig"), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "roll  RMS" in text and "pitch RMS" in text
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["file_format"] == "ulog" and d["compare"]["roll_deg"]["rms"] < 2.0
    # a dry run flew no mission: its own figures on the log's clock, none with the mission's reference
    for name in ("replay_attitude.png", "replay_altitude.png", "replay_compare.png"):
        assert (tmp_path / "fig" / name).stat().st_size > 10_000
    assert not (tmp_path / "fig" / "replay_position.png").exists()
    assert not any(k in d for k in ("settle_5pct_s", "overshoot_pct", "rms_ss_m"))


# ------------------------------------------------------------------------------------------ bad input
def _damaged(tmp_path, src: Path, how: str) -> Path:
    data = src.read_bytes()
    rng = random.Random(11)
    if how == "truncated":
        out = data[: len(data) * 6 // 10 + 3]
    elif how == "garbage":
        k = len(data) * 4 // 10
        out = data[:k] + bytes(rng.getrandbits(8) for _ in range(500)) + data[k:]
    else:
        raise ValueError(how)
    p = tmp_path / f"{how}{src.suffix}"
    p.write_bytes(out)
    return p


@pytest.mark.parametrize("src", [GOLDEN_TLOG, SMALL_ULG], ids=["tlog", "ulog"])
@pytest.mark.parametrize("how", ["truncated", "garbage"])
def test_damaged_file_replays_the_readable_part_and_exits_0_with_warnings(tmp_path, capsys, src, how):
    bad = _damaged(tmp_path, src, how)
    rc = main(["replay", str(bad), "--out", str(tmp_path / "o"), "--json", str(tmp_path / "s.json"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "warning:" in err and "byte" in err                      # located by byte offset
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["ticks"] > 100 and d["warnings"]


def test_damaged_dataflash_replays_the_readable_part(tmp_path, capsys):
    bad = _damaged(tmp_path, BIN, "garbage")
    rc = main(["replay", str(bad), "--estimator", "sensor_ekf", "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 0
    assert "skipped" in err and "byte offset" in err


def test_bad_crc_in_a_recording_is_named_and_the_replay_goes_on(tmp_path, capsys):
    from flightctl.io.tlog import scan_tlog

    data = bytearray(GOLDEN_TLOG.read_bytes())
    victim = [r for r in scan_tlog(bytes(data)).records if r.sysid == 1][3000]
    data[victim.offset + 8 + 12] ^= 0x55
    p = tmp_path / "crc.tlog"
    p.write_bytes(bytes(data))
    rc = main(["replay", str(p), "--out", str(tmp_path / "o"), "--quiet"])
    captured = capsys.readouterr()
    assert f"record at byte {victim.offset}: bad CRC" in captured.err
    # the replay still flies the whole recorded sequence (it may depart from the recorded setpoints: warned)
    assert rc == 0
    assert "replayed as lockstep" in captured.out


def test_time_going_backwards_in_a_recording_is_warned_and_replayed(tmp_path, capsys):
    from flightctl.io.tlog import scan_tlog

    data = bytearray(GOLDEN_TLOG.read_bytes())
    recs = scan_tlog(bytes(data)).records
    r = recs[5000]
    data[r.offset:r.offset + 8] = recs[4000].t_us.to_bytes(8, "big")
    p = tmp_path / "back.tlog"
    p.write_bytes(bytes(data))
    rc = main(["replay", str(p), "--out", str(tmp_path / "o"), "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0
    assert f"record at byte {r.offset}: time goes back" in captured.err


@pytest.mark.parametrize("blob", [b"", b"this is not a flight log\n" * 40, bytes(random.Random(5).getrandbits(8)
                                                                                 for _ in range(3000))],
                         ids=["empty", "text", "random"])
def test_nothing_usable_exits_2_with_a_message(tmp_path, capsys, blob):
    p = tmp_path / "bad.tlog"
    p.write_bytes(blob)
    assert main(["replay", str(p), "--quiet"]) == 2
    assert "flightctl replay:" in capsys.readouterr().err


def test_missing_message_type_is_reported(tmp_path):
    """A tlog without ATTITUDE/ATTITUDE_QUATERNION: the Kalman filter of the paper cannot start, and the
    replay says which message types were missing."""
    from flightctl.io.tlog import scan_tlog

    data = GOLDEN_TLOG.read_bytes()
    keep = [r for r in scan_tlog(data).records if r.msgid not in (30, 31)]
    p = tmp_path / "noatt.tlog"
    p.write_bytes(b"".join(data[r.offset:r.offset + 8 + len(r.packet)] for r in keep))
    res = replay_file(p, _loader, ReplayOptions(out_dir=tmp_path / "o"))
    assert any("missing message types" in w and "AttitudeSample" in w for w in res.warnings), res.warnings
    assert not res.summary.completed


def test_wrong_format_raises_replay_error(tmp_path):
    p = tmp_path / "x.ulg"
    p.write_bytes(b"\x00" * 100)
    with pytest.raises(ReplayError):
        replay_file(p, _loader, ReplayOptions())


def test_compare_alone_writes_the_plot_of_both_next_to_the_table(tmp_path):
    out = tmp_path / "o"
    assert main(["replay", str(SMALL_ULG), "--estimator", "sensor_ekf", "--compare", "--out", str(out), "--quiet"]) == 0
    assert (out / "replay_compare.png").stat().st_size > 10_000


def test_log_replay_ticks_at_the_control_rate_on_the_log_clock(runs):
    """The replay's control ticks fall every 5 ms of log time (within the 4 us clock-snapshot rounding),
    as they would in flight: the time base is the log's, carried through the companion's snapshots."""
    import numpy as np

    res, _ = runs(SMALL_ULG)
    d = np.diff(res.ticks["t_us"])
    assert d.size > 1000
    assert np.mean(np.abs(d - 5000) <= 4) > 0.99, np.unique(d)[:20]


@pytest.mark.parametrize("path", [ULG, BIN])
def test_arming_time_of_a_log_found_afterwards_is_the_event_taps(path, monkeypatch):
    """A ULog / DataFlash replay runs without the per-event tap; the autopilot clock at the first armed
    heartbeat, found in the delivered events afterwards, is what the tap of a .tlog replay takes as the
    events arrive (log171 arms; the handheld log never does)."""
    from flightctl.replay import run as R

    plain = replay_file(path, _loader, ReplayOptions(estimator="sensor_ekf"))
    monkeypatch.setattr(R, "_ReplayCompanion", R._TlogReplayCompanion)     # the tapping companion for all
    monkeypatch.setattr(R, "_first_armed_ap_clock_us", lambda events: pytest.fail("not the tap's figure"))
    tapped = R.replay_file(path, _loader, ReplayOptions(estimator="sensor_ekf"))
    assert plain.info["t_armed_us"] == tapped.info["t_armed_us"]
    assert (plain.info["t_armed_us"] is None) == (path == ULG)
    assert (plain.ticks["t_us"] == tapped.ticks["t_us"]).all()


@pytest.mark.parametrize("path,late_heartbeat", [(ULG, False), (BIN, False), (ULG, True)])
def test_pumping_a_logs_times_in_one_call_is_the_loops_pumps_one_by_one(path, late_heartbeat, monkeypatch,
                                                                        tmp_path):
    """TimedReplay._pump_times (every recorded time up to the next tick in one call) against one pump per
    turn of _run_for's loop, as before it: the same ticks at the same times, the same table and summary.
    With the log's first heartbeat moved after its first samples, between two ticks, the wait for it
    ends at that item (its until() holds there), not at the next tick."""
    import dataclasses

    import numpy as np

    import flightctl.logs
    from flightctl.companion import summary_dict
    from flightctl.replay.driver import TimedReplay

    if late_heartbeat:
        read = flightctl.logs.read_log

        def read_late(*a, **k):
            d = read(*a, **k)
            ev, t = list(d.events), d.event_t_us.tolist()
            i = next(i for i, e in enumerate(ev) if type(e).__name__ == "Heartbeat")
            hb = ev.pop(i)
            t.pop(i)
            t_hb = t[i + 40] + 1                       # 41 items later, off the tick schedule
            ev.insert(i + 41, hb)
            t.insert(i + 41, t_hb)
            return dataclasses.replace(d, events=ev, event_t_us=np.asarray(t, dtype=np.int64))
        monkeypatch.setattr(flightctl.logs, "read_log", read_late)

    def replay(out):
        res = replay_file(path, _loader, ReplayOptions(estimator="sensor_ekf", out_dir=out))
        return res, (out / "replay.csv").read_bytes()

    batched, table_b = replay(tmp_path / "b")

    def one_pump(self, target_us, now_us, until):
        self._pump(max(0, target_us - now_us) * 1e-6)
        return False                                   # back to the loop after every pump

    monkeypatch.setattr(TimedReplay, "_pump_times", one_pump)
    single, table_s = replay(tmp_path / "s")
    assert (batched.ticks["t_us"] == single.ticks["t_us"]).all()
    assert (batched.ticks["euler_rad"] == single.ticks["euler_rad"]).all()
    assert table_b == table_s
    assert summary_dict(batched.summary) == summary_dict(single.summary)
