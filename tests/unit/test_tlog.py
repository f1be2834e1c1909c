"""Unit tests of flightctl.io.tlog: pymavlink reads back exactly what was written; rotation caps the size."""

from __future__ import annotations

import os

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightctl.io.tlog import MAX_RECORD_BYTES, TlogWriter, iter_tlog_records, rotated_path
from flightctl.mavlink import Codec

T0_US = 1_700_000_000_000_000


class _Sink:
    def __init__(self) -> None:
        self.last = b""

    def write(self, buf) -> None:
        self.last = bytes(buf)


@pytest.fixture
def isolated_mavutil(monkeypatch):
    """Reading a MAVLink 2 tlog flips mavutil's global dialect and MAVLINK20; undo that after the test."""
    monkeypatch.setattr(mavutil, "mavlink", mavutil.mavlink)
    monkeypatch.setattr(mavutil, "current_dialect", mavutil.current_dialect)
    monkeypatch.setenv("MAVLINK20", "1")
    mavutil.set_dialect("ardupilotmega")
    return mavutil


def _packets() -> list:
    """A mix of received (vehicle) and sent (companion) packets."""
    sink = _Sink()
    v = mavlink2.MAVLink(sink, srcSystem=1, srcComponent=1)
    c = Codec(target_system=1, target_component=1)
    out = []
    for i in range(20):
        v.send(v.attitude_encode(i * 5, 0.01 * i, -0.02 * i, 1.5, 0.1, 0.2, 0.3))
        out.append(("ATTITUDE", sink.last))
        out.append(("SET_ATTITUDE_TARGET", c.set_attitude_target(i * 5, 128, (1, 0, 0, 0), (0.1 * i, 0, 0), 0.5)))
    v.send(v.statustext_encode(6, b"landed"))
    out.append(("STATUSTEXT", sink.last))
    out.append(("HEARTBEAT", c.heartbeat()))
    return out


def test_pymavlink_reads_back_exactly_the_messages_written(tmp_path, isolated_mavutil):
    path = tmp_path / "flight.tlog"
    packets = _packets()
    with TlogWriter(path, max_bytes=1_000_000, keep=2) as w:
        for k, (_, pkt) in enumerate(packets):
            w.write(pkt, T0_US + 1000 * k)
    log = isolated_mavutil.mavlink_connection(str(path))
    got = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        got.append(m)
    log.close()
    assert [m.get_type() for m in got] == [t for t, _ in packets]
    assert [bytes(m.get_msgbuf()) for m in got] == [p for _, p in packets]
    assert [round(m._timestamp * 1e6) for m in got] == pytest.approx([T0_US + 1000 * k for k in range(len(got))],
                                                                       abs=1)
    assert got[0].roll == pytest.approx(0.0) and got[2].roll == pytest.approx(0.01)
    assert got[-2].text == "landed" and got[-1].type == 18


def test_records_split_back_into_packets(tmp_path):
    path = tmp_path / "f.tlog"
    packets = [p for _, p in _packets()]
    with TlogWriter(path, max_bytes=100_000) as w:
        for k, p in enumerate(packets):
            w.write(p, T0_US + 7 + 1000 * k, link_id=1)
    recs = list(iter_tlog_records(path.read_bytes()))
    assert [p for _, p in recs] == packets
    assert [t for t, _ in recs] == [((T0_US + 7 + 1000 * k) & ~3) | 1 for k in range(len(packets))]
    assert os.path.getsize(path) == sum(8 + len(p) for p in packets) == w.total_bytes


def test_rotation_caps_every_file_and_keeps_the_newest(tmp_path, isolated_mavutil):
    path = tmp_path / "flight.tlog"
    packets = [p for _, p in _packets()] * 10
    cap, keep = 1000, 2
    with TlogWriter(path, max_bytes=cap, keep=keep) as w:
        for k, p in enumerate(packets):
            w.write(p, T0_US + k)
            assert w.bytes_in_file <= cap
        files = w.files()
    assert w.rotations > keep
    assert files == [rotated_path(path, 2), rotated_path(path, 1), path]
    assert not rotated_path(path, 3).exists()
    assert all(os.path.getsize(f) <= cap for f in files)
    assert sum(os.path.getsize(f) for f in files) <= (keep + 1) * cap
    # the retained files hold the newest records, contiguous and in order, and each is readable
    recs = [r for f in files for r in iter_tlog_records(f.read_bytes())]
    n = len(recs)
    assert [p for _, p in recs] == packets[-n:]
    assert [t for t, _ in recs] == [(T0_US + k) & ~3 for k in range(len(packets) - n, len(packets))]
    for f in files:
        log = isolated_mavutil.mavlink_connection(str(f))
        count = 0
        while log.recv_match() is not None:
            count += 1
        log.close()
        assert count == len(list(iter_tlog_records(f.read_bytes())))


def test_keep_zero_restarts_the_file(tmp_path):
    path = tmp_path / "f.tlog"
    with TlogWriter(path, max_bytes=MAX_RECORD_BYTES, keep=0) as w:
        for k, (_, p) in enumerate(_packets()[:5]):
            w.write(p, T0_US + k)
    assert list(tmp_path.iterdir()) == [path]
    assert os.path.getsize(path) <= MAX_RECORD_BYTES


def test_invalid_use_fails_loudly(tmp_path):
    with pytest.raises(ValueError, match="max_bytes"):
        TlogWriter(tmp_path / "a.tlog", max_bytes=100)
    w = TlogWriter(tmp_path / "b.tlog", max_bytes=10_000)
    with pytest.raises(ValueError, match="packet"):
        w.write(b"", T0_US)
    with pytest.raises(ValueError, match="link_id"):
        w.write(b"\xfd" + bytes(20), T0_US, link_id=4)
    w.close()
    w.close()
    with pytest.raises(ValueError, match="closed"):
        w.write(b"\xfd" + bytes(20), T0_US)
    with pytest.raises(ValueError, match="start marker"):
        list(iter_tlog_records(bytes(8) + b"\x00\x05" + bytes(20)))
