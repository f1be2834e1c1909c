"""Golden SITL flights (tests/data/golden, recorded by tests/data/golden/record.sh) replayed through the
companion: lockstep recordings reproduce every sent packet byte for byte, failsafe reasons are those
recorded, no setpoint leaves the clamps, and two replays give identical outputs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightctl.cli import main
from flightctl.config import load_config
from flightctl.control.mapping import SetpointLimits
from flightctl.io.tlog import scan_tlog
from flightctl.replay.run import COMPANION_COMPID, COMPANION_SYSID, ReplayOptions, replay_file

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"
LOCKSTEP = ("nominal", "gust", "geofence")


def _loader(extra):
    return load_config(None, overrides=list(extra))


def _recorded(name):
    return json.loads((GOLDEN / name / "summary.json").read_text())


@pytest.fixture(scope="module")
def replays(tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            out = tmp_path_factory.mktemp(f"replay_{name}")
            cache[name] = replay_file(GOLDEN / name / "flight.tlog", _loader, ReplayOptions(out_dir=out))
        return cache[name]
    return get


def test_golden_files_are_small():
    for d in GOLDEN.iterdir():
        if d.is_dir():
            assert (d / "flight.tlog").stat().st_size < 1_000_000, d


@pytest.mark.parametrize("name", LOCKSTEP)
def test_lockstep_recording_is_reproduced_bit_for_bit(replays, name):
    res = replays(name)
    assert res.mode == "lockstep"
    recorded_tx = [r for r in scan_tlog((GOLDEN / name / "flight.tlog").read_bytes()).records
                   if r.sysid == COMPANION_SYSID and r.compid == COMPANION_COMPID]
    sp = res.setpoints
    assert sp["recorded"] == len(recorded_tx) > 1000
    # every packet identical, or equal within float tolerance where another CPU rounds a last bit otherwise
    assert (sp["matched"] + sp["close"], sp["mismatched"], sp["missed"], sp["extra"], sp["after_end"]) == (len(recorded_tx), 0, 0, 0, 0), sp
    assert len(res.sent) == len(recorded_tx)


@pytest.mark.parametrize("name", LOCKSTEP + ("loss",))
def test_outcome_and_failsafe_as_recorded(replays, name):
    res, rec = replays(name), _recorded(name)
    assert res.summary.completed == rec["completed"]
    assert res.summary.failsafe == rec["failsafe"]
    assert res.summary.setpoints_sent == rec["setpoints_sent"]
    if name == "geofence":
        assert res.summary.failsafe.startswith("geofence")


def _setpoints(packets):
    mav = mavlink2.MAVLink(None)
    out = []
    for p in packets:
        m = mav.decode(bytearray(p))
        if m.get_msgId() == 82 and m.type_mask != 0xC7:
            out.append(m)
    return out


@pytest.mark.parametrize("name", LOCKSTEP + ("loss",))
def test_no_setpoint_outside_the_clamps(replays, name):
    lim = SetpointLimits()
    sps = _setpoints(replays(name).sent)
    assert len(sps) > 500
    for m in sps:
        assert lim.thrust_min_norm <= m.thrust <= lim.thrust_max_norm
        rates = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)
        assert all(abs(r) <= rmax + 1e-6 for r, rmax in zip(rates, lim.rate_max_rad_s))
        w, x, y, z = m.q
        if m.type_mask in (3, 7):          # an attitude setpoint: its tilt is clamped
            tilt = math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))
            assert tilt <= lim.max_tilt_rad + 1e-6


def test_realtime_recording_is_reproduced_bit_for_bit(replays):
    """A flight ticked by the wall clock, with 20 % loss each way and 20 ms jitter: the recorded tick and
    timeout markers let the replay take every clock decision where the live companion took it, so every
    sent packet and every tick comes out identical (docs/replay.md)."""
    res = replays("loss")
    assert res.mode == "timed"
    sp = res.setpoints
    assert sp["recorded"] > 1000
    assert (sp["matched"] + sp["close"], sp["mismatched"], sp["missed"], sp["extra"], sp["after_end"]) == (sp["recorded"], 0, 0, 0, 0), sp
    assert sp["ticks_matched"] > 2000 and sp["ticks_mismatched"] == 0


def test_two_replays_are_bit_identical(tmp_path):
    outs = []
    for k in range(2):
        d = tmp_path / f"r{k}"
        rc = main(["replay", str(GOLDEN / "gust" / "flight.tlog"), "--out", str(d), "--json", str(d / "r.json"),
                   "--quiet"])
        assert rc == 0
        outs.append(((d / "replay.csv").read_bytes(), (d / "r.json").read_bytes()))
    assert outs[0] == outs[1]
    assert len(outs[0][0]) > 100_000


def test_a_recording_without_its_meta_file_is_warned_and_the_meta_file_restores_it(tmp_path, capsys):
    """flight.tlog copied without flight.meta.json: replayed on the default options (the golden flight flew the
    short profile, so its setpoints depart), with a warning that names the missing file, exit 0; with the meta
    file copied too, every setpoint is reproduced and nothing is warned."""
    import re
    import shutil

    alone, both = tmp_path / "alone", tmp_path / "both"
    alone.mkdir()
    both.mkdir()
    shutil.copy(GOLDEN / "nominal" / "flight.tlog", alone / "flight.tlog")
    for f in ("flight.tlog", "flight.meta.json"):
        shutil.copy(GOLDEN / "nominal" / f, both / f)
    rc = main(["replay", str(alone / "flight.tlog"), "--out", str(tmp_path / "o1"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 0
    assert "warning: no flight.meta.json next to flight.tlog" in err
    assert "departs from the recorded setpoints (expected after the warnings above)" in err
    rc = main(["replay", str(both / "flight.tlog"), "--out", str(tmp_path / "o2"), "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0 and "warning" not in captured.err, captured.err
    matched, recorded = map(int, re.search(r"setpoints vs the recording: (\d+)/(\d+) identical", captured.out).groups())
    assert matched == recorded > 2000


def test_live_dry_run_replays_to_the_same_table(tmp_path):
    """A live (wall-clock) dry run against the paced SITL, recorded and replayed: the replay's per-tick table
    (estimates, references, U1-U4, would-be setpoints) is byte-identical to the one written live. The flight
    runs on the virtual clock of tests/campaign/harness.py (the companion on its wall clock, as with
    --realtime, but a simulated one): at a load average of 10-15 a real-time 2 s dry run ticked only 253
    times; what is tested is the replay's equality, not the machine's scheduling."""
    from tests.campaign.harness import fly

    rec = tmp_path / "dry"
    r = fly(profile=None, opts_kw={"dry_run": True, "dry_run_duration_s": 2.0, "record_dir": rec})
    assert r.exit_code == 0 and r.summary.completed, r.summary.message
    out = tmp_path / "replay"
    assert main(["replay", str(rec / "flight.tlog"), "--out", str(out), "--quiet"]) == 0
    live, replayed = (rec / "flight.csv").read_bytes(), (out / "replay.csv").read_bytes()
    assert live.count(b"\n") > 300
    assert replayed == live


@pytest.mark.parametrize("stop_in", ["wait", "send"])
def test_flight_stopped_by_sigint_replays_identically(tmp_path, stop_in):
    """Ctrl-C mid-flight (on the companion's wall clock): the companion lands and disarms; it recorded where it
    saw the stop (a stop marker), so the replay stops at the same tick and every packet comes out the same.
    On the virtual clock of tests/campaign/harness.py, which does what the SIGINT handler does 3 s after
    arming (mid-mission: the short profile flies ~9 s), while the companion waits for a datagram or in the
    middle of its sending (where an asynchronous signal can land): what is tested is the recording and the
    replay of the stop, not the machine's scheduling (a real SIGINT to a real process:
    tests/integration/test_companion.py::test_sigint_mid_flight_lands_and_disarms)."""
    from tests.campaign.harness import fly

    rec = tmp_path / "sig"
    r = fly(profile="short", stop_s=3.0, stop_in=stop_in, opts_kw={"record_dir": rec})
    live = r.summary
    assert r.link.stop_at_us is not None
    assert r.exit_code == 3, live.message
    assert live.failsafe.startswith("operator stop"), live.failsafe
    assert "landed and disarmed" in live.message
    assert not r.truth.final_armed and r.truth.final_alt_m < 0.1 and r.truth.max_alt_m > 0.5   # stopped in the air
    res = replay_file(rec / "flight.tlog", _loader, ReplayOptions(out_dir=tmp_path / "o"))
    assert res.mode == "timed"
    sp = res.setpoints
    assert sp["recorded"] > 500, sp
    assert (sp["matched"] + sp["close"], sp["mismatched"], sp["missed"], sp["extra"], sp["after_end"]) == (sp["recorded"], 0, 0, 0, 0), sp
    assert sp["ticks_mismatched"] == 0, sp
    assert res.summary.failsafe == live.failsafe
