"""The messages real PX4 main sends that pymavlink 2.4.50's dialect does not define (codec.EXTRA_MESSAGES):
CRC-checked and skipped whole by their length, counted by name, EVENT decoded; never garbage."""

import struct

import pytest

from flightctl.mavlink.codec import EXTRA_MESSAGES, Codec
from flightctl.mavlink.events import AutopilotEvent
from flightctl.mavlink.wire import frame_crc

#: frames captured from PX4 SITL (SIH, main 02e73e3) on its onboard link (system 1, component 1)
CAPTURED = {
    436: "fd0800009b0101b401000000040300000403ff78",
    8: "fd150000a90101080000a053480000000000a05e000000000000a905000001c5da",
    380: "fd140000ab01017c010000000000ffffffffffffffffffffffffffffffff4f7d",
    411: "fd0100005401019b010005b5c1",
}


def _frame(msgid: int, payload: bytes, seq: int = 0) -> bytes:
    body = bytes([0xFD, len(payload), 0, 0, seq, 1, 1, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16]) + payload
    crc = frame_crc(body, EXTRA_MESSAGES[msgid][1])
    return body + bytes([crc & 0xFF, crc >> 8])


def _event_frame(event_id=0x12345678, t_ms=1000, seq=7, levels=0x36) -> bytes:
    return _frame(410, struct.pack("<IIHBBB40B", event_id, t_ms, seq, 0, 0, levels, *range(40)))


@pytest.mark.parametrize("datagram", [True, False])
def test_captured_px4_frames_are_counted_not_garbage(datagram):
    c = Codec(target_system=1)
    frames = [bytes.fromhex(h) for h in CAPTURED.values()]
    if datagram:
        for f in frames:
            assert c.feed(f, datagram=True) == []
    else:
        assert c.feed(b"".join(frames)) == []
    st = c.stats
    assert st.rx_garbage_bytes == 0 and st.rx_unknown == 0 and st.rx_bad_crc == 0
    assert st.rx_by_type == {EXTRA_MESSAGES[m][0]: 1 for m in CAPTURED}
    assert st.rx_messages == len(CAPTURED)


@pytest.mark.parametrize("datagram", [True, False])
def test_event_is_decoded(datagram):
    c = Codec(target_system=1)
    evs = c.feed(_event_frame(), datagram=datagram)
    assert evs == [AutopilotEvent(0x12345678, 1000, 7, 6, bytes(range(40)))]
    assert c.stats.rx_by_type == {"EVENT": 1}


@pytest.mark.parametrize("datagram", [True, False])
def test_bad_crc_is_still_rejected(datagram):
    c = Codec(target_system=1)
    bad = bytearray(bytes.fromhex(CAPTURED[380]))
    bad[-1] ^= 0xFF
    assert c.feed(bytes(bad), datagram=datagram) == []
    assert c.stats.rx_messages == 0


def test_a_valid_frame_after_extra_frames_in_one_stream_chunk_is_decoded():
    """A stream (serial) chunk: an unknown-to-pymavlink frame no longer swallows the byte-by-byte rescan of
    what follows it; the HEARTBEAT after it is decoded."""
    from pymavlink.dialects.v20 import ardupilotmega as m

    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mav.heartbeat_encode(2, 12, 81, 0, 3).pack(mav)
    c = Codec(target_system=1)
    evs = c.feed(bytes.fromhex(CAPTURED[8]) + _event_frame() + hb)
    kinds = [type(e).__name__ for e in evs]
    assert kinds == ["AutopilotEvent", "Heartbeat"]
    assert c.stats.rx_garbage_bytes == 0
