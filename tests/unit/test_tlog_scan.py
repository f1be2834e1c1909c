"""scan_tlog: every unreadable part of a .tlog is reported with its byte offset, and the rest is kept.

The damaged files are made from a golden flight (tests/data/golden/nominal/flight.tlog)."""

from __future__ import annotations

import random
import re
import struct
from pathlib import Path

import pytest
from pymavlink.dialects.v10 import ardupilotmega as mavlink1

from flightctl.io.tlog import scan_tlog

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden" / "nominal" / "flight.tlog"


@pytest.fixture(scope="module")
def good():
    data = GOLDEN.read_bytes()
    scan = scan_tlog(data)
    return data, scan


def _offsets(records):
    return [r.offset for r in records]


def test_clean_file_has_no_warnings(good):
    data, scan = good
    assert scan.clean and scan.warnings == []
    assert len(scan.records) > 10_000
    # records tile the file exactly
    end = scan.records[-1].offset + 8 + len(scan.records[-1].packet)
    assert end == len(data)
    assert all(b.offset == a.offset + 8 + len(a.packet) for a, b in zip(scan.records, scan.records[1:]))


def test_truncated_file_keeps_every_whole_record(good):
    data, scan = good
    cut_rec = scan.records[len(scan.records) * 6 // 10]
    cut = cut_rec.offset + 8 + 5                       # inside a record's packet
    s = scan_tlog(data[:cut])
    assert _offsets(s.records) == [r.offset for r in scan.records if r.offset < cut_rec.offset]
    assert s.truncated_bytes == 13
    assert any(f"at byte {cut_rec.offset}" in w and "truncated" in w for w in s.warnings), s.warnings


def test_inserted_garbage_is_skipped_and_located(good):
    data, scan = good
    at_rec = scan.records[len(scan.records) * 4 // 10]
    junk = bytes(random.Random(7).getrandbits(8) for _ in range(500))
    bad = data[:at_rec.offset] + junk + data[at_rec.offset:]
    s = scan_tlog(bad)
    # every original record is recovered (shifted by the junk after the insertion point)
    assert len(s.records) == len(scan.records)
    assert s.garbage_bytes == 500 and s.garbage_regions == 1
    w = [w for w in s.warnings if "unreadable" in w]
    assert w and f"bytes {at_rec.offset}..{at_rec.offset + 499}" in w[0], s.warnings


def test_bad_crc_record_is_dropped_and_named(good):
    data, scan = good
    victim = scan.records[1234]
    b = bytearray(data)
    b[victim.offset + 8 + 11] ^= 0xFF                  # a payload byte (v2 header is 10 bytes)
    s = scan_tlog(bytes(b))
    assert s.bad_crc == 1
    assert len(s.records) == len(scan.records) - 1
    assert victim.offset not in _offsets(s.records)
    assert any(f"record at byte {victim.offset}: bad CRC" in w for w in s.warnings), s.warnings


def test_time_going_backwards_is_kept_and_counted(good):
    data, scan = good
    b = bytearray(data)
    r = scan.records[500]
    t_back = scan.records[400].t_us
    b[r.offset:r.offset + 8] = t_back.to_bytes(8, "big")
    s = scan_tlog(bytes(b))
    assert len(s.records) == len(scan.records)
    assert s.non_monotonic == 1
    assert any(f"record at byte {r.offset}: time goes back" in w for w in s.warnings)


@pytest.mark.parametrize("blob", [b"", b"hello world\n" * 50, bytes(random.Random(3).getrandbits(8) for _ in range(4000))])
def test_not_a_tlog_has_no_records(blob):
    s = scan_tlog(blob)
    assert s.records == []
    if blob:
        assert s.garbage_bytes == len(blob)
        assert re.search(r"bytes 0\.\.\d+", s.warnings[0])


def test_packets_close_tolerates_only_float_rounding():
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from flightctl.replay.driver import packets_close

    mav = mavlink2.MAVLink(None, 245, 191)

    def sp(thrust, t_ms=100):
        return mav.set_attitude_target_encode(t_ms, 1, 1, 128, (1, 0, 0, 0), 0.1, -0.2, 0.3, thrust).pack(mav)

    assert packets_close(sp(0.5), sp(0.5 + 1e-7))
    assert not packets_close(sp(0.5), sp(0.51))
    assert not packets_close(sp(0.5), sp(0.5, t_ms=101))          # an integer field differs
    assert not packets_close(sp(0.5), mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav))


def _variants(data: bytes, records: list) -> list:
    """The golden tlog whole, cut, with garbage inserted, a bad CRC, a time going back, a time jump, a
    MAVLink 1 frame, a frame of an id without CRC_EXTRA and a signed frame spliced in."""
    from pymavlink.dialects.v10 import ardupilotmega as mavlink1

    rng = random.Random(5)
    out = [data, data[:records[9000].offset + 13]]
    at = records[4000].offset
    out.append(data[:at] + bytes(rng.getrandbits(8) for _ in range(300)) + data[at:])
    b = bytearray(data)
    b[records[1234].offset + 8 + 11] ^= 0xFF
    out.append(bytes(b))
    b = bytearray(data)
    b[records[500].offset:records[500].offset + 8] = records[400].t_us.to_bytes(8, "big")
    b[records[7000].offset:records[7000].offset + 8] = (records[7000].t_us + 2 * 86_400_000_000).to_bytes(8, "big")
    out.append(bytes(b))
    v1 = mavlink1.MAVLink(None, 1, 1).heartbeat_encode(2, 12, 0, 0, 4).pack(mavlink1.MAVLink(None, 1, 1))
    unknown = bytearray(records[2000].packet)
    unknown[7:10] = (60001).to_bytes(3, "little")            # an id outside the dialect: no CRC check
    signed = bytearray(records[2100].packet)
    signed[2] |= 1                                            # incompat flag: 13 signature bytes follow
    signed += bytes(13)
    t = records[3000].t_us
    extra = b"".join(t.to_bytes(8, "big") + p for p in (v1, bytes(unknown), bytes(signed)))
    at = records[3000].offset
    out.append(data[:at] + extra + data[at:])
    return out


def test_fast_scan_gives_the_python_scan(good, monkeypatch):
    """scan_tlog's compiled run over valid records finds exactly the records, warnings and counters its
    record-by-record Python checks find."""
    from flightctl.io import tlog
    from flightctl.jit import JIT

    if not JIT:
        pytest.skip("numba is not compiling: the scan is the Python loop only")
    data, scan = good

    def key(s):
        return ([(r.offset, r.t_us, r.packet, r.msgid, r.sysid, r.compid) for r in s.records],
                {k: v for k, v in vars(s).items() if k != "records"})

    for img in _variants(data, scan.records):
        fast = key(tlog.scan_tlog(img))
        with monkeypatch.context() as m:
            m.setattr(tlog, "JIT", False)
            slow = key(tlog.scan_tlog(img))
        assert fast == slow


def test_bad_crc_in_a_long_run_of_v1_and_v2_records_is_named_and_the_rest_kept(good):
    """A CRC broken inside a long run of good records, in a v2 frame's CRC byte and in a v1 frame's payload:
    both are reported with their byte offsets and dropped, every other record is kept."""
    data, scan = good
    v1 = mavlink1.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = v1.heartbeat_encode(2, 12, 0, 0, 4).pack(v1)
    rec_v1 = struct.pack(">Q", scan.records[5000].t_us) + frame
    at = scan.records[5001].offset
    mixed = data[:at] + rec_v1 + data[at:]
    s = scan_tlog(mixed)
    assert s.clean and len(s.records) == len(scan.records) + 1 and s.records[5001].packet == frame
    victim = scan.records[3000]
    b = bytearray(mixed)
    b[victim.offset + 8 + 10 + data[victim.offset + 9]] ^= 0x01           # the v2 frame's first CRC byte
    b[at + 8 + 6] ^= 0x10                                                  # the v1 frame's first payload byte
    s = scan_tlog(bytes(b))
    assert s.bad_crc == 2 and len(s.records) == len(scan.records) - 1
    assert [w for w in s.warnings if "bad CRC" in w] == [
        f"record at byte {victim.offset}: bad CRC (message id {victim.msgid}): dropped",
        f"record at byte {at}: bad CRC (message id 0): dropped"]
