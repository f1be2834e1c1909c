"""CI sample of the damaged-log campaign (tests/campaign/damaged_logs.py): every damage kind on every
log format, seeded, a few copies each. Each damaged copy must replay without a traceback, exit as
documented (0 with warnings, 2 when nothing is usable), within the CPU limit and at most twice the
undamaged replay's peak memory."""

from __future__ import annotations

import json
import random

import pytest

from tests.campaign import damaged_logs as dl


def test_damage_is_seeded_and_each_kind_damages():
    data = bytes(range(256)) * 400
    for kind in dl.KINDS:
        a = dl.damage(data, random.Random(7), kind)
        assert a == dl.damage(data, random.Random(7), kind)          # reproducible
        assert a[0] != data and a[1].startswith(kind)
    with pytest.raises(ValueError):
        dl.damage(data, random.Random(1), "nosuch")


def test_a_seeded_sample_of_damaged_logs_ends_as_documented(tmp_path):
    logs = dl.default_logs()
    assert {p.suffix for p in logs} >= {".ulg", ".bin", ".tlog"}
    dl.warm_up(logs)
    res = dl.campaign(logs, len(dl.KINDS), seed=17, work=tmp_path, progress=None, cycle=True, jobs=2)
    summ = dl.summarise(res)
    problems = []
    for name, s in summ.items():
        assert s["baseline_rc"] == 0, name
        for r in res[name]["runs"]:
            if r["traceback"] or r["rc"] not in dl.ALLOWED_RC or r["cpu_s"] > dl.CPU_LIMIT_S:
                problems.append(r)
        if s["memory_ratio_max"] > 2.0:
            problems.append((name, "memory", s["memory_ratio_max"]))
    assert problems == []
    assert sum(s["copies"] for s in summ.values()) == len(logs) * len(dl.KINDS)
    for r in res.values():                                         # every copy once, in order
        assert [x["copy"] for x in r["runs"]] == list(range(len(dl.KINDS)))
        assert [x["damage"].split()[0] for x in r["runs"]] == list(dl.KINDS)


def test_resume_replays_only_the_missing_copies_and_they_are_the_same_copies(tmp_path, monkeypatch):
    """A run continued with ``previous`` draws every copy's damage again (seeded) but replays only those the
    earlier run does not hold; the result is the whole run's."""
    import os

    replayed = tmp_path / "replayed.txt"

    def fake_child(path, out_dir, cpu_limit_s, mem_limit_bytes):      # a replay that says what it was given
        size = path.stat().st_size
        (out_dir / "output.txt").write_text(f"{path.name} {size} bytes\n")
        with open(replayed, "a") as f:
            f.write(f"{size}\n")
        os._exit(0)

    monkeypatch.setattr(dl, "_child", fake_child)
    log = tmp_path / "x.tlog"
    log.write_bytes(bytes(range(256)) * 200)
    full = dl.campaign([log], 6, seed=3, work=tmp_path / "a", progress=None)
    part = {"x.tlog": {"baseline": full["x.tlog"]["baseline"], "runs": full["x.tlog"]["runs"][:2]}}
    replayed.unlink()
    res = dl.campaign([log], 6, seed=3, work=tmp_path / "b", progress=None, previous=part)
    assert len(replayed.read_text().splitlines()) == 4          # copies 2-5 only, no baseline
    same = lambda runs: [(r["copy"], r["damage"], r["last_line"]) for r in runs]     # noqa: E731
    assert same(res["x.tlog"]["runs"]) == same(full["x.tlog"]["runs"])


def test_resume_refuses_a_file_of_another_seed_other_code_or_other_logs(tmp_path):
    import json

    f = tmp_path / "d.json"
    f.write_text(json.dumps({"seed": 1, "code": "abc", "results": {"x.tlog": {"runs": []}}}))
    logs = [tmp_path / "x.tlog"]
    assert dl.previous_results(f, 1, logs, "abc") == {"x.tlog": {"runs": []}}
    for seed, code, lg, what in ((2, "abc", logs, "seed 1"), (1, "abd", logs, "other code"),
                                 (1, "abc", [tmp_path / "y.tlog"], "logs")):
        with pytest.raises(dl.ResumeError, match=what):
            dl.previous_results(f, seed, lg, code)
    with pytest.raises(dl.ResumeError, match="cannot read"):
        dl.previous_results(tmp_path / "none.json", 1, logs, "abc")
    d = dl.code_digest()
    assert d == dl.code_digest() and len(d) == 16


def _record_ends(data: bytes) -> list:
    """The byte offsets at which the .tlog records of ``data`` end (each an 8-byte time and one MAVLink 1 or 2
    frame, signed or not)."""
    i, ends = 0, []
    while i + 10 < len(data):
        magic, n = data[i + 8], data[i + 9]
        i += 8 + (10 + n + 2 + (13 if data[i + 10] & 1 else 0) if magic == 0xFD else 6 + n + 2)
        ends.append(i)
    return ends


def _golden_damaged(kind: str, tmp_path):
    """The golden .tlog damaged as copies of the campaign's runs damaged it, with its meta file, in tmp_path:
    ``splice`` the block of copy 284 of the run of 2026-12-24 (on the golden of then) moved (bytes 329535+19940
    to 41136); ``cut`` cut at the first record boundary from byte 312697 on (that run's copy 275 fell on one);
    ``cut 438190`` copy 3 of run 12 (2026-12-25), cut at the record boundary at byte 438190."""
    log = dl.GOLDEN / "nominal" / "flight.tlog"
    data = bytearray(log.read_bytes())
    if kind == "splice":
        chunk = data[329535:329535 + 19940]
        del data[329535:329535 + 19940]
        data[41136:41136] = chunk
    elif kind == "cut 438190":
        assert 438190 in _record_ends(bytes(data))
        del data[438190:]
    else:
        del data[next(e for e in _record_ends(bytes(data)) if e >= 312697):]
    (tmp_path / log.name).write_bytes(bytes(data))
    (tmp_path / "flight.meta.json").write_bytes((log.parent / "flight.meta.json").read_bytes())
    return tmp_path / log.name


@pytest.mark.parametrize("kind,line", [
    # the campaign's run on the night's final code found both (copies 284 and 275 of the golden .tlog)
    ("splice", "departs from the recorded setpoints"),              # was a traceback: empty metrics window
    ("cut", "the recording ends before the flight does"),           # was exit 1
    # run 12's copy 3: the cut recording's next setpoint went out before the replay waited on the end, and
    # counted as sent but not recorded (exit 1, "does not reproduce")
    ("cut 438190", "the recording ends before the flight does"),
])
def test_damaged_golden_copies_the_campaign_found_replay_as_documented(tmp_path, kind, line):
    """A splice that dated the records before the metrics window raised out of the flight's metrics (a
    traceback, exit 1); a cut exactly at a record boundary (so the file reads clean) made the replay's one
    packet after the recording's end count as a difference (exit 1, "does not reproduce"). Both are damage:
    warnings and exit 0 (docs/replay.md)."""
    import subprocess
    import sys

    path = _golden_damaged(kind, tmp_path)
    p = subprocess.run([sys.executable, "-m", "flightctl", "replay", str(path), "--quiet", "--out", str(tmp_path / "o")],
                       cwd=dl.ROOT, capture_output=True, text=True, timeout=300)
    assert "Traceback" not in p.stderr and p.returncode == 0, p.stderr[-2000:]
    assert line in p.stderr


def _real_damaged(kind: str, tmp_path):
    """A real log damaged as a copy of the campaign's 1,000-copy run damaged it (issue 17), in tmp_path:
    ``duplicate`` log171.bin's copy 840 ("duplicate 2241263+43": 43 bytes duplicated in place, exactly one IMU
    record's length, so the records still frame and one IMU record carries another record's bytes as its
    accelerometer, -6.8e6 m/s^2); ``bitflip`` sample.ulg's copy 897 ("bitflip 1010552:7,681513:7": the second
    flip makes one sensor_combined.baro_timestamp_relative 0x7FFFFFFF read -1, a barometer reading valid in a
    log without one; the first falls in sensor_preflight, a topic the reader does not use)."""
    if kind == "duplicate":
        log, at, k = dl.LOGS / "ardupilot_copter33_pixhawk_dkla_log171.bin", 2241263, 43
        data = bytearray(log.read_bytes())
        data[at + k:at + k] = data[at:at + k]
    else:
        log = dl.LOGS / "px4_auavx21_handheld_pyulog_sample.ulg"
        data = bytearray(log.read_bytes())
        for at, bit in ((1010552, 7), (681513, 7)):
            data[at] ^= 1 << bit
    path = tmp_path / log.name
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("kind,line", [
    ("duplicate", "IMU: dropped 1 sample(s) beyond any IMU's measuring range"),
    ("bitflip", "sensor_combined.baro_timestamp_relative: ignored 1 valid reading(s)"),
])
def test_damaged_real_log_copies_the_campaign_found_replay_as_documented(tmp_path, kind, line):
    """Both copies ended with exit 1, "the estimate failed on this log", an altitude FAULT (peaks 7335.4 m and
    11.7 m), and were not flagged as damaged: the IMU sample beyond any IMU's range, and the one barometer
    reading of a log without a barometer, reached the estimator. The reader now drops them as damage (a
    warning), so the replay exits 0, as the campaign runs it (docs/replay.md)."""
    import subprocess
    import sys

    path = _real_damaged(kind, tmp_path)
    p = subprocess.run([sys.executable, "-m", "flightctl", "replay", str(path), "--quiet", "--estimator", "sensor_ekf",
                        "--compare", "--out", str(tmp_path / "o"), "--json", str(tmp_path / "s.json")],
                       cwd=dl.ROOT, capture_output=True, text=True, timeout=600)
    assert "Traceback" not in p.stderr and p.returncode == 0, p.stderr[-2000:]
    assert line in p.stderr
    assert any(w.startswith(line) for w in json.loads((tmp_path / "s.json").read_text())["warnings"])


def test_the_plausibility_rules_drop_nothing_of_an_undamaged_log_and_the_damage_of_a_copy():
    """The rules behind the two copies above (an IMU value beyond any IMU's range; a sensor_combined reading valid
    in too few messages to be a sensor) must leave every undamaged real log whole, and drop exactly the damaged
    sample of each copy (by its time)."""
    import numpy as np

    from flightctl.logs import read_log
    from flightctl.logs.common import imu_out_of_range
    from flightctl.logs.ulog import _isolated_valid

    for log in dl.default_logs():
        if log.suffix in (".ulg", ".bin"):
            d = read_log(log)
            assert d.info["dropped_implausible"] == {}, log.name
    assert imu_out_of_range(np.array([[35.3, 0, 0], [0, 0, 101.0]]), np.array([[105.0, 0, 0], [0, 0, 0]])).tolist() \
        == [False, True]
    assert imu_out_of_range(np.zeros((1, 3)), np.array([[0, -6841249.5, 0]])).tolist() == [True]
    ok = np.zeros(17070, dtype=bool)
    ok[2741] = True
    assert _isolated_valid(ok) and not _isolated_valid(ok[:999])
    ok[::25] = True                                                  # a 10 Hz sensor in a 250 Hz log
    assert not _isolated_valid(ok)


def test_a_checkpoint_cut_short_leaves_the_last_whole_one(tmp_path, monkeypatch):
    """The run's JSON is rewritten every few rounds; a write that dies half-way (the machine shut down) must
    leave the previous checkpoint whole, or ``--resume`` has nothing to continue."""
    from pathlib import Path

    path = tmp_path / "run.json"
    dl.write_checkpoint(path, {"round": 1})
    real = Path.write_text

    def dies_half_way(self, text, *a, **kw):        # what a kill mid-write leaves: half a file
        real(self, text[: len(text) // 2], *a, **kw)
        raise KeyboardInterrupt

    monkeypatch.setattr(Path, "write_text", dies_half_way)
    with pytest.raises(KeyboardInterrupt):
        dl.write_checkpoint(path, {"round": 2, "more": list(range(100))})
    monkeypatch.setattr(Path, "write_text", real)
    assert json.loads(path.read_text()) == {"round": 1}
    dl.write_checkpoint(path, {"round": 3})
    assert json.loads(path.read_text()) == {"round": 3}


def test_golden_copy_822_with_records_cut_out_of_its_middle_is_damage(tmp_path):
    """Run 14's copy 822 of the golden .tlog (docs/reliability.md): bytes 261999..404364 cut out and the ends
    joined. The cut falls inside two timestamps with the same upper bytes, so the file reads clean, about 2.5 s
    of the flight missing; the replay called it a regression (exit 1, "does not reproduce", no warning). The
    companion's own sequence numbers jump there (every packet it sent is recorded): damage, a warning naming
    the byte, exit 0 (docs/replay.md)."""
    import subprocess
    import sys

    log = dl.GOLDEN / "nominal" / "flight.tlog"
    data = log.read_bytes()
    path = tmp_path / log.name
    path.write_bytes(data[:261999] + data[404364:])
    (tmp_path / "flight.meta.json").write_bytes((log.parent / "flight.meta.json").read_bytes())
    p = subprocess.run([sys.executable, "-m", "flightctl", "replay", str(path), "--quiet", "--compare",
                        "--out", str(tmp_path / "o")], cwd=dl.ROOT, capture_output=True, text=True, timeout=300)
    assert "Traceback" not in p.stderr and p.returncode == 0, p.stderr[-2000:]
    assert "record at byte 262028: a packet the companion sent has sequence number 170 after 176" in p.stderr
    assert "records are missing here" in p.stderr
    assert "the replay departs from the recorded setpoints (expected after the warnings above)" in p.stderr
