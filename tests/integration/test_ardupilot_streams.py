"""ArduPilot streams only what was asked for (the SITL's ArduPilot personality too): a SET_MESSAGE_INTERVAL lost on
the link must be sent again, or its message never comes and the flight stops at 'telemetry incomplete'."""

from __future__ import annotations

from flightctl.autopilots import ardupilot as apm
from tests.campaign.harness import fly
from tests.integration.test_companion import _decoded


def test_streams_to_request_again_skips_received_and_refused():
    req = {105: 5000, 30: 5000, 32: 20000, 141: 20000, 245: 50000}
    again = apm.streams_to_request_again(req, {"ATTITUDE", "HIGHRES_IMU"}, {141})
    assert again == {32: 20000, 245: 50000}


def test_a_lost_stream_request_is_sent_again_and_the_flight_completes():
    lost = []

    def first_local_position_request(datagram: bytes) -> bool:
        for m in _decoded([datagram]):
            if (not lost and m is not None and m.get_type() == "COMMAND_LONG" and m.command == 511
                    and int(m.param1) == 32):
                lost.append(datagram)
                return True
        return False

    r = fly(autopilot="ardupilot", profile="short", uplink_drop=first_local_position_request)
    s = r.summary
    assert lost, "the LOCAL_POSITION_NED request was never sent"
    assert r.exit_code == 0 and s.completed and s.failsafe is None, s.message
    sent = [m for m in _decoded(r.link.sent) if m is not None and m.get_type() == "COMMAND_LONG" and m.command == 511
            and int(m.param1) == 32]
    assert len(sent) >= 2      # the lost one, and the one sent again
