"""Regression tests of the SITL's robustness findings: dispatch on the message id proper (F1), a handler error
costs one message (F1), ArduPilot mode changes while flying on SET_ATTITUDE_TARGET (F2), fractional message ids
and mismatched parameter types."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavcommon

from sitl.inprocess import start_in_process
from sitl.modes import Personality, find_mode
from sitl.vehicle import SimVehicle
from tests.campaign.frames import encode
from tests.sitl.helpers import MavPeer, NULL_SETPOINT_MASK, config
from tests.sitl.test_endpoint import Harness, of

AP = Personality.ARDUPILOT
HANDLED = (0, 4, 11, 20, 21, 23, 43, 66, 75, 76, 82, 111, 139)
ID_FIELD_MESSAGES = sorted(cls.msgname for cls in mavcommon.mavlink_map.values() if "id" in cls.fieldnames)


def zero_values(cls) -> dict:
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    out = {}
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths[name]
        if ftype == "char":
            out[name] = b""
        else:
            zero = 0.0 if ftype in ("float", "double") else 0
            out[name] = [zero] * n if n else zero
    return out


def frame_with_id(name: str, value: int) -> bytes:
    cls = next(c for c in mavcommon.mavlink_map.values() if c.msgname == name)
    vals = zero_values(cls)
    vals["id"] = value
    return encode(cls, vals)


def px4_int(v: int) -> float:
    return struct.unpack("<f", struct.pack("<i", v))[0]


# ------------------------------------------------------------------------------------------------ F1
def test_there_are_17_common_messages_with_an_id_field():
    assert len(ID_FIELD_MESSAGES) == 17 and "DISTANCE_SENSOR" in ID_FIELD_MESSAGES


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
@pytest.mark.parametrize("name", ID_FIELD_MESSAGES)
def test_a_payload_field_named_id_selects_no_handler(name, personality):
    cls = next(c for c in mavcommon.mavlink_map.values() if c.msgname == name)
    ftype = cls.fieldtypes[cls.fieldnames.index("id")]
    top = {"uint8_t": 255, "int8_t": 127}.get(ftype, 65535)
    h = Harness(f"sitl.autopilot={personality}")
    for value in (v for v in HANDLED if v <= top):
        events, out = h.feed(frame_with_id(name, value))
        assert events == [] and out == []
    c = h.ep.counters
    n = sum(1 for v in HANDLED if v <= top)
    assert c.handler_errors == 0 and c.frames_in == n
    assert h.ep.unsupported_ids[cls.id] == n  # counted under the message's own id


def test_distance_sensor_id_4_is_not_a_ping():
    h = Harness()
    events, out = h.feed(frame_with_id("DISTANCE_SENSOR", 4))
    assert events == [] and of(out, "PING") == [] and h.ep.counters.handler_errors == 0


def test_a_handler_that_raises_costs_that_message_only(monkeypatch, caplog):
    h = Harness()

    def broken(msg, now_us):
        raise RuntimeError("handler bug")

    h.ep._handlers[4] = broken
    h.peer.mav.ping_send(1, 2, 0, 0)
    h.peer.mav.ping_send(1, 3, 0, 0)
    h.peer.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    with caplog.at_level("ERROR", logger="sitl"):
        events, out = h.feed()
    assert [e.command for e in events] == [400] and of(out, "COMMAND_ACK")[0].result == 0
    assert h.ep.counters.handler_errors == 2 and h.ep.handler_error_ids[4] == 2
    assert sum("handling PING failed" in r.getMessage() for r in caplog.records) == 1  # logged once


def test_lockstep_advances_on_setpoints_not_on_a_payload_id_of_82():
    link = start_in_process(config())
    try:
        srv = link.server
        t0 = srv.vehicle.t_us
        link.send(frame_with_id("DISTANCE_SENSOR", 82))
        link.send(frame_with_id("DISTANCE_SENSOR", 139))
        assert srv.vehicle.t_us == t0
        peer = MavPeer()
        peer.mav.set_attitude_target_send(0, 1, 1, NULL_SETPOINT_MASK, [1, 0, 0, 0], 0, 0, 0, 0)
        link.send(peer.take())
        assert srv.vehicle.t_us == t0 + srv.vehicle.control_period_us
        assert srv.links[0].endpoint.counters.handler_errors == 0
    finally:
        link.close()


# ------------------------------------------------------------------------------------------------ F2
def run(v: SimVehicle, periods: int, thrust: float | None = None, stop=None) -> None:
    for _ in range(periods):
        if thrust is not None:
            v.autopilot.attitude_target(v.t_us, 7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), thrust)
        v.step_period()
        if stop is not None and stop(v):
            return


def flying_guided_nogps(rates: bool = False) -> SimVehicle:
    """ArduPilot climbing in GUIDED_NOGPS on SET_ATTITUDE_TARGET (attitude, or body rates with ``rates``)."""
    v = SimVehicle(config("sitl.autopilot=ardupilot"))
    ap = v.autopilot
    assert ap.set_mode(find_mode(AP, "GUIDED_NOGPS"), v.t_us).accepted
    assert ap.arm(v.t_us).accepted
    # ArduPilot holds the motors 2 s after arming and spools up over 0.5 s: then 1.5 s climbing (thrust 0.75 =
    # climb-rate demand), then level out
    for _ in range(900):
        mask = 128 if rates else 7
        ap.attitude_target(v.t_us, mask, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.75 if v.t_us < 4_000_000 else 0.5)
        v.step_period()
    assert -v.dyn.x[2] > 1.5 and not ap.landed and ap._source == ("rate" if rates else "att")
    return v


@pytest.mark.parametrize("rates", [False, True])
@pytest.mark.parametrize("offset", [0, 1, 2, 3])  # control periods after a position-loop tick
def test_ardupilot_land_while_flying_on_attitude_targets_lands(offset, rates):
    v = flying_guided_nogps(rates)
    run(v, offset, 0.5)
    ap = v.autopilot
    assert ap.set_mode(find_mode(AP, "LAND"), v.t_us).accepted
    run(v, 3000, stop=lambda v: not v.autopilot.armed)
    assert not ap.armed and ap.landed and -v.dyn.x[2] < 0.1 and ap.crashes == 0
    assert all(map(math.isfinite, v.dyn.x))


@pytest.mark.parametrize("mode", ["LOITER", "ALT_HOLD", "STABILIZE", "RTL", "GUIDED"])
@pytest.mark.parametrize("offset", [1, 3])
def test_ardupilot_any_mode_change_while_flying_on_attitude_targets_survives(mode, offset):
    v = flying_guided_nogps()
    run(v, offset, 0.5)
    ap = v.autopilot
    alt = -v.dyn.x[2]
    assert ap.set_mode(find_mode(AP, mode), v.t_us).accepted
    run(v, 200)
    assert ap.armed and ap.crashes == 0 and all(map(math.isfinite, v.dyn.x))
    if mode in ("LOITER", "ALT_HOLD", "GUIDED"):
        assert abs(-v.dyn.x[2] - alt) < 0.5  # holds its altitude
    assert ap.land(v.t_us).accepted
    run(v, 3000, stop=lambda v: not v.autopilot.armed)
    assert not ap.armed and ap.landed


@pytest.mark.parametrize("mode", [9, 5])  # LAND; LOITER (held 2 s, then LAND)
def test_ardupilot_mode_change_over_mavlink_in_lockstep_lands_the_vehicle(mode):
    """The flight of F2 end to end: GUIDED_NOGPS on SET_ATTITUDE_TARGET through the in-process lockstep SITL, then
    DO_SET_MODE LAND or LOITER between two position-loop ticks; the SITL must fly on and land the vehicle."""
    link = start_in_process(config("sitl.autopilot=ardupilot"))
    peer = MavPeer()
    try:
        srv = link.server
        v = srv.vehicle

        def send(build) -> None:
            build(peer.mav)
            link.send(peer.take())

        send(lambda m: m.command_long_send(1, 1, 176, 0, 1, 20, 0, 0, 0, 0, 0))
        send(lambda m: m.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert v.autopilot.armed and v.autopilot.mode.name == "GUIDED_NOGPS"
        # odd count: the LAND arrives between position-loop ticks; the first 2.5 s are ArduPilot's arming delay
        # and spool-up
        for k in range(901):
            thrust = 0.75 if k < 800 else 0.5
            send(lambda m: m.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, thrust))
        assert -v.dyn.x[2] > 1.5
        send(lambda m: m.command_long_send(1, 1, 176, 0, 1, mode, 0, 0, 0, 0, 0))
        null = lambda m: m.set_attitude_target_send(0, 1, 1, NULL_SETPOINT_MASK, [1, 0, 0, 0], 0, 0, 0, 0)
        if mode == 5:
            alt = -v.dyn.x[2]
            for _ in range(400):
                send(null)
            assert v.autopilot.mode.name == "LOITER" and v.autopilot.armed and abs(-v.dyn.x[2] - alt) < 0.5
            send(lambda m: m.command_long_send(1, 1, 176, 0, 1, 9, 0, 0, 0, 0, 0))
        for _ in range(3000):
            send(lambda m: m.set_attitude_target_send(0, 1, 1, NULL_SETPOINT_MASK, [1, 0, 0, 0], 0, 0, 0, 0))
            if not v.autopilot.armed:
                break
        assert v.autopilot.mode.name == "LAND" and not v.autopilot.armed and v.autopilot.landed
        assert v.autopilot.crashes == 0 and srv.links[0].endpoint.counters.handler_errors == 0
    finally:
        link.close()


# ------------------------------------------------------------------------------------------------ lesser findings
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
@pytest.mark.parametrize("msg_id", [0.5, 1e-45, 30.25, -0.5])
def test_fractional_message_ids_are_denied(msg_id, personality):
    h = Harness(f"sitl.autopilot={personality}")
    before = h.ep.interval_us(0)
    assert of(h.command(511, msg_id, -1)[1], "COMMAND_ACK")[0].result == 2  # SET_MESSAGE_INTERVAL
    assert of(h.command(511, msg_id, 0)[1], "COMMAND_ACK")[0].result == 2
    _, out = h.command(512, msg_id)                                          # REQUEST_MESSAGE
    assert of(out, "COMMAND_ACK")[0].result == 2 and of(out, "HEARTBEAT") == []
    _, out = h.command(510, msg_id)                                          # GET_MESSAGE_INTERVAL
    assert of(out, "COMMAND_ACK")[0].result == 2 and of(out, "MESSAGE_INTERVAL") == []
    assert h.ep.interval_us(0) == before
    msgs = h.step(2.0)
    assert len(of(msgs, "HEARTBEAT")) >= 2  # the heartbeat goes on


def test_whole_message_ids_are_still_accepted():
    h = Harness()
    assert of(h.command(511, 30.0, 100_000)[1], "COMMAND_ACK")[0].result == 0
    assert h.ep.interval_us(30) == 100_000
    ap = Harness("sitl.autopilot=ardupilot")
    assert of(ap.command(511, 0.0, -1)[1], "COMMAND_ACK")[0].result == 0  # a valid command may stop the heartbeat
    assert ap.ep.interval_us(0) == 0


@pytest.mark.parametrize("name, value, ptype", [
    (b"COM_OBL_RC_ACT", 5.0, 9),            # integer parameter sent as REAL32
    (b"COM_OBL_RC_ACT", px4_int(5), 1),     # integer parameter sent as UINT8 (PX4 parameters are INT32)
    (b"COM_OF_LOSS_T", px4_int(2), 6),      # float parameter sent as INT32
    (b"COM_OF_LOSS_T", 0.5, 0),             # not a MAV_PARAM_TYPE
    (b"COM_OF_LOSS_T", 0.5, 200),
])
def test_px4_refuses_a_param_set_of_the_wrong_type(name, value, ptype):
    h = Harness()
    h.gcs_heartbeat()  # PX4 sends STATUSTEXT only to a ground station's link
    before = dict(h.v.params.values)
    h.peer.mav.param_set_send(1, 1, name, value, ptype)
    events, out = h.feed()
    assert len(events) == 1 and not events[0].accepted and "mismatch" in events[0].reason
    assert h.v.params.values == before and h.ep.counters.rejected_param_sets == 1
    assert of(out, "PARAM_VALUE") == [] and of(out, "STATUSTEXT") == []  # PX4 answers nothing (real PX4 main)


def test_px4_accepts_the_declared_types():
    h = Harness()
    h.peer.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", px4_int(5), 6)
    h.peer.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, 9)
    events, _ = h.feed()
    assert all(e.accepted for e in events) and h.v.params["of_loss_action"] == 5
    assert h.v.params["of_loss_timeout_s"] == 0.5


@pytest.mark.parametrize("ptype", [6, 9, 2])
def test_ardupilot_converts_the_value_whatever_param_type_says(ptype):
    """ArduPilot ignores PARAM_SET.param_type and converts the value to the parameter's own type."""
    h = Harness("sitl.autopilot=ardupilot")
    h.peer.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8.0, ptype)
    events, _ = h.feed()
    assert events[0].accepted and h.v.params["guid_options"] == 8
