"""Damage in a recording is reported as damage (a warning, exit 0), never as a regression (exit 1),
and never makes a replay run away: a flipped bit in a message id, a record whose time jumps ahead."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

from flightctl.cli import main
from flightctl.io.tlog import scan_tlog

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden" / "nominal"


def _copy(tmp_path: Path) -> tuple:
    d = tmp_path / "rec"
    d.mkdir()
    shutil.copy(GOLDEN / "flight.meta.json", d / "flight.meta.json")
    data = bytearray((GOLDEN / "flight.tlog").read_bytes())
    return d / "flight.tlog", data, scan_tlog(bytes(data)).records


def test_f9_a_flipped_bit_in_a_setpoints_message_id_is_damage_exit_0(tmp_path, capsys):
    path, data, records = _copy(tmp_path)
    r = [r for r in records if r.msgid == 82 and r.sysid == 245][10]
    assert data[r.offset + 8] == 0xFD
    data[r.offset + 8 + 8] |= 0x40                  # message id 82 -> 16466 (bit 14)
    path.write_bytes(bytes(data))
    rc = main(["replay", str(path), "--quiet", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert f"record at byte {r.offset}: message id 16466 is in no known MAVLink dialect" in err
    assert "does not reproduce" not in err and "departs from the recorded setpoints" in err
    assert rc == 0


def test_a_record_whose_time_jumps_12_h_ahead_is_dropped_and_the_replay_stays_bounded(tmp_path, capsys):
    path, data, records = _copy(tmp_path)
    r = records[len(records) // 2]
    (t,) = struct.unpack_from(">Q", data, r.offset)
    struct.pack_into(">Q", data, r.offset, t + 12 * 3600 * 1_000_000)     # still "within a day": scanned
    path.write_bytes(bytes(data))
    rc = main(["replay", str(path), "--quiet", "--out", str(tmp_path / "out"), "--json", str(tmp_path / "s.json")])
    err = capsys.readouterr().err
    assert f"1 record(s) isolated by a time jump (damage), dropped: at byte {r.offset}" in err
    assert rc == 0
    import json

    s = json.loads((tmp_path / "s.json").read_text())
    # the jumped record (a received one) no longer moves the replay clock 12 h ahead: without the fix every
    # timeout fired there and the mission was "not finished within 60 s"
    assert s["completed"] is True and s["ticks"] < 4000
