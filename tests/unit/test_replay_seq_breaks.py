"""own_sequence_breaks: records missing from (or moved within) a flightctl .tlog are found by the companion's
own sequence numbers, which no link loss can break; the autopilot's, which a lossy link breaks, are not used.

The files are cut from the golden flights (tests/data/golden) at record boundaries, so that they read clean."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightctl.io.tlog import scan_tlog
from flightctl.replay.driver import (MAX_SEQ_BREAKS_LISTED, marker_kind, own_sequence_breaks, packet_seq,
                                     sequence_break_warnings)
from flightctl.replay.run import ReplayOptions, _is_ours, _tlog_source

DATA = Path(__file__).resolve().parents[1] / "data"
GOLDEN = DATA / "golden"


@pytest.fixture(scope="module")
def nominal():
    data = (GOLDEN / "nominal" / "flight.tlog").read_bytes()
    return data, scan_tlog(data).records


def _without(data: bytes, records: list, drop) -> tuple:
    """``data`` without the records at the indices ``drop`` (whole records: the file reads clean), and where
    each kept record now starts."""
    drop = set(drop)
    out, where = bytearray(), {}
    for i, r in enumerate(records):
        if i not in drop:
            where[i] = len(out)
            out += data[r.offset:r.offset + 8 + len(r.packet)]
    return bytes(out), where


def _breaks(data: bytes, clean: bool = True) -> list:
    scan = scan_tlog(data)
    assert scan.clean == clean, scan.warnings
    return own_sequence_breaks(scan.records, _is_ours)


@pytest.mark.parametrize("name", ["nominal", "gust", "geofence", "loss"])
def test_no_break_in_an_undamaged_golden_recording(name):
    """Lockstep and wall-clock (``loss``: 20 % loss each way, so the autopilot's sequence has gaps) alike; the
    companion's sequence wraps from 255 to 0 many times in each."""
    records = scan_tlog((GOLDEN / name / "flight.tlog").read_bytes()).records
    assert sum(map(_is_ours, records)) > 512
    assert own_sequence_breaks(records, _is_ours) == []


def test_the_loss_golden_has_autopilot_gaps_which_are_no_damage():
    records = scan_tlog((GOLDEN / "loss" / "flight.tlog").read_bytes()).records
    theirs = [packet_seq(r.packet) for r in records if not _is_ours(r)]
    assert any((b - a) & 0xFF != 1 for a, b in zip(theirs, theirs[1:]))     # the link lost some
    assert own_sequence_breaks(records, _is_ours) == []


def test_another_programs_tlog_has_none_of_ours_and_no_break():
    for p in sorted((DATA / "logs").glob("*.tlog")):
        records = scan_tlog(p.read_bytes()).records
        assert records and not any(map(_is_ours, records))
        assert own_sequence_breaks(records, _is_ours) == []


@pytest.mark.parametrize("n_ours", [1, 7, 250])
def test_records_cut_out_of_the_middle_are_a_break_at_the_next_record_of_ours(nominal, n_ours):
    data, records = nominal
    ours = [i for i, r in enumerate(records) if _is_ours(r)]
    first = ours[1000]
    last = ours[1000 + n_ours - 1]
    cut, where = _without(data, records, range(first - 3, last + 2))     # its own records and theirs about them
    prev = max(i for i in ours if i < first - 3)
    nxt = min(i for i in ours if i >= last + 2)
    assert _breaks(cut) == [(where[nxt], packet_seq(records[prev].packet),
                             packet_seq(records[nxt].packet), "sent")]


def test_a_cut_of_256_of_ours_is_not_seen(nominal):
    """The documented limit: the sequence is 8 bits."""
    data, records = nominal
    ours = [i for i, r in enumerate(records) if _is_ours(r)]
    cut, _ = _without(data, records, range(ours[1000], ours[1256]))
    assert _breaks(cut) == []


def test_the_autopilots_records_missing_are_not_a_break(nominal):
    """What a lossy downlink leaves in a wall-clock recording looks the same: not file damage by this check."""
    data, records = nominal
    cut, _ = _without(data, records, [i for i in range(2000, 2400) if not _is_ours(records[i])])
    assert _breaks(cut) == []


def test_a_block_of_records_moved_is_a_break_where_it_left_and_where_it_landed(nominal):
    data, records = nominal
    ours = [i for i, r in enumerate(records) if _is_ours(r)]
    a, b, dst = ours[800], ours[820], ours[300]      # records a..b-1 moved before record dst
    blk = lambda i, j: b"".join(data[r.offset:r.offset + 8 + len(r.packet)] for r in records[i:j])   # noqa: E731
    moved = blk(0, dst) + blk(a, b) + blk(dst, a) + blk(b, len(records))
    got = _breaks(moved, clean=False)          # (its times go back too: the scan says so)
    assert len(got) == 3 and {k for *_, k in got} == {"sent"}      # into the block, out of it, over the hole


def test_a_duplicated_record_of_ours_is_a_break(nominal):
    data, records = nominal
    i = [i for i, r in enumerate(records) if _is_ours(r)][500]
    r = records[i]
    rec = data[r.offset:r.offset + 8 + len(r.packet)]
    dup = data[:r.offset] + rec + data[r.offset:]
    assert [(o, a, b) for o, a, b, _ in _breaks(dup)] == [(r.offset + len(rec), packet_seq(r.packet),
                                                           packet_seq(r.packet))]


def test_the_markers_are_a_sequence_of_their_own():
    """A wall-clock recording's tick markers are encoded by another MAVLink object: their sequence is checked
    apart from the sent packets' (mixed, each would break the other's at every marker)."""
    data = (GOLDEN / "loss" / "flight.tlog").read_bytes()
    records = scan_tlog(data).records
    markers = [i for i, r in enumerate(records) if _is_ours(r) and marker_kind(r.packet) is not None]
    assert len(markers) > 256
    cut, where = _without(data, records, [markers[400]])
    assert _breaks(cut) == [(where[markers[401]], packet_seq(records[markers[399]].packet),
                             packet_seq(records[markers[401]].packet), "marker")]


def test_a_break_across_unreadable_bytes_is_left_to_the_scans_warning(nominal):
    """A record of ours dropped for a bad CRC is already reported there; not a second time as a break."""
    data, records = nominal
    r = records[[i for i, r in enumerate(records) if _is_ours(r)][600]]
    bad = bytearray(data)
    bad[r.offset + 8 + len(r.packet) - 1] ^= 0xFF         # its CRC's last byte
    scan = scan_tlog(bytes(bad))
    assert scan.bad_crc == 1 and len(scan.records) == len(records) - 1
    assert own_sequence_breaks(scan.records, _is_ours) == []


def test_warnings_name_the_byte_and_are_capped():
    w = sequence_break_warnings([(262028, 176, 170, "sent"), (9, 255, 3, "marker")])
    assert w[0].startswith("record at byte 262028: a packet the companion sent has sequence number 170 after 176 "
                           "(177 expected") and "damage" in w[0]
    assert "marker record" in w[1] and "(0 expected" in w[1]
    many = sequence_break_warnings([(i, 0, 5, "sent") for i in range(MAX_SEQ_BREAKS_LISTED + 5)])
    assert len(many) == MAX_SEQ_BREAKS_LISTED + 1 and many[-1].startswith(f"{MAX_SEQ_BREAKS_LISTED + 5} breaks")


def test_the_replays_source_calls_a_cut_recording_damaged_and_an_undamaged_one_not(tmp_path, nominal):
    data, records = nominal
    (tmp_path / "flight.meta.json").write_bytes((GOLDEN / "nominal" / "flight.meta.json").read_bytes())
    path = tmp_path / "flight.tlog"
    src = _tlog_source(path, data, ReplayOptions(), log=lambda line: None)
    assert not src.damaged and src.warnings == []
    ours = [i for i, r in enumerate(records) if _is_ours(r)]
    cut, where = _without(data, records, range(ours[1000], ours[1010]))
    src = _tlog_source(path, cut, ReplayOptions(), log=lambda line: None)
    assert src.damaged and src.mode == "lockstep"
    assert [w for w in src.warnings if "sequence number" in w] == [w for w in src.warnings]
    assert src.warnings[0].startswith(f"record at byte {where[ours[1010]]}:")
