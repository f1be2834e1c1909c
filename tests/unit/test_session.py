"""FlightSession driven directly, with events and times: no socket, no clock, no .tlog.

A scripted PX4 (:class:`_Px4`) answers the session's commands with events, and a loop of a dozen lines runs
the session's sequence as a lockstep driver does (:class:`_Run`: a Wait looks at its condition on entry and
after each 5 ms tick of simulated time). Each test is one branch of the sequence: a lost ACK, a refused mode,
heartbeats that stop, an operator stop in each phase (waiting for the autopilot, reading a parameter, streaming
before arming, arming, in flight, landing after a failure, a dry run).
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightctl.config import load_config
from flightctl.mavlink import events as ev
from flightctl.mavlink.codec import px4_mode_from_name
from flightctl.session.flight import FlightSession
from flightctl.session.options import CompanionOptions, CompanionError, Send, Wait
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample

CFG = load_config()
PERIOD_US = 5_000
_DECODER = mavlink2.MAVLink(None)
_MODES = {px4_mode_from_name(n): n for n in ("OFFBOARD", "AUTO.LAND", "AUTO.LOITER", "POSCTL")}


class _Px4:
    """A PX4 on the pad, as events: telemetry every tick, a heartbeat a second, a period marker per tick; it
    arms, switches mode and lands when told, unless a test says otherwise.

    ``lose_acks``: command ids whose COMMAND_ACK is lost (the command still takes effect unless refused);
    ``refuse``: command id (or PX4 mode name) -> MAV_RESULT; ``ignore``: commands heard and neither answered nor obeyed;
    ``heartbeat_until_us``: no heartbeat after this time. The vehicle never leaves the pad (the session
    flies the profile on it all the same: mission time 0 comes 4.51 s in, its end 10 s later)."""

    def __init__(self, lose_acks=(), refuse=None, heartbeat_until_us=None, ignore=()):
        self.lose_acks, self.refuse, self.ignore = set(lose_acks), dict(refuse or {}), set(ignore)
        self.heartbeat_until_us = heartbeat_until_us
        self.armed, self.mode, self.landed = False, "AUTO.LOITER", True
        self.land_at_us = None
        self.commands: list = []          # (t_us, command, mode name or None) of every COMMAND_LONG heard
        self.out: list = []               # events for the session's next pump

    def heartbeat(self) -> ev.Heartbeat:
        return ev.Heartbeat(1, 1, "PX4", 12, 2, 129 if self.armed else 1, 0, 4, self.armed, self.mode)

    def hear(self, data: bytes, t_us: int) -> None:
        m = _DECODER.decode(bytearray(data))
        if m.get_type() == "PARAM_SET":              # (COM_OF_LOSS_T, set and read back before flying)
            self.out.append(ev.ParamValue(m.param_id, float(m.param_value), m.param_type, 1, 0, b""))
            return
        if m.get_type() != "COMMAND_LONG":
            return
        mode = _MODES.get((int(m.param2), int(m.param3))) if m.command == 176 else None
        self.commands.append((t_us, m.command, mode if m.command == 176 else m.param1))
        if m.command in self.ignore:
            return
        result = self.refuse.get(mode if m.command == 176 else m.command, 0)
        if result == 0 and m.command == 400:
            self.armed = m.param1 == 1.0
        elif result == 0 and m.command == 176:
            self.mode = mode
            if mode == "AUTO.LAND":
                self.land_at_us = t_us + 1_000_000
        if m.command not in self.lose_acks:
            name = {0: "ACCEPTED", 2: "DENIED", 4: "FAILED"}[result]
            self.out.append(ev.CommandAck(1, 1, m.command, result, name, 0, 0, 245, 191))
        if m.command in (400, 176):
            self.out.append(self.heartbeat())        # the new state at once

    def step(self, t_us: int) -> list:
        if self.land_at_us is not None and t_us >= self.land_at_us:
            self.armed, self.land_at_us = False, None
            self.out.append(ev.ExtendedSysState(t_us, "ON_GROUND", 1))
        out, self.out = self.out, []
        out += [ImuSample(t_us, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81)), AttitudeSample(t_us, (0.0, 0.0, 0.0)),
                PositionSample(t_us, 0.0, 0.0), ev.LocalPosition(t_us, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                BaroSample(t_us, 0.0)]
        if t_us % 1_000_000 == 0 and (self.heartbeat_until_us is None or t_us <= self.heartbeat_until_us):
            out.append(self.heartbeat())
        out.append(ev.Timesync(0, t_us * 1000))      # the lockstep end-of-period marker
        return out


class _Run:
    """The session's flight, driven in lockstep against ``ap``; ``stop_at_us``: operator stops at these times
    (what the signal handler counts), handed to the session at its next step."""

    def __init__(self, ap: _Px4, stop_at_us=(), **opts):
        self.ap, self.stop_at_us, self.lines = ap, list(stop_at_us), []
        opts = {"tick_source": "telemetry", "estimator": "measured", "profile": "paper", **opts}
        self.s = FlightSession(CFG, CompanionOptions(**opts), log=self.lines.append)
        self.t_us = 0

    def send(self, packets) -> None:
        for data in packets:
            self.ap.hear(data, self.t_us)

    def wait(self, w: Wait) -> bool:
        s, start = self.s, self.t_us
        while True:
            s.take_stops(sum(1 for t in self.stop_at_us if t <= self.t_us))
            stop = s.stop_check(w.what) if s.stops_seen else None
            if stop is not None:
                raise stop
            if w.until is not None and w.until():
                return True
            self.send(s.take_outbox())
            if self.t_us - start >= w.timeout_s * 1e6:
                return False
            self.t_us += PERIOD_US
            s.now_us = self.t_us              # (our clock: the autopilot's, here)
            for e in self.ap.step(self.t_us):
                s.on_event(e)
            packets, _ = s.tick(self.t_us, s.lockstep_time_us())
            self.send(packets)

    def fly(self):
        steps, result, thrown = self.s.flight(), None, None
        while True:
            try:
                step = steps.send(result) if thrown is None else steps.throw(thrown)
            except StopIteration:
                break
            result = thrown = None
            self.send(self.s.take_outbox())
            if isinstance(step, Send):
                self.send([step.data])
                continue
            try:
                result = self.wait(step)
            except CompanionError as exc:
                thrown = exc
        self.send(self.s.take_outbox())
        self.s.finish()
        return self.s.summary

    def sent(self, command: int, arg=None) -> list:
        """The (t_us, command, mode or param1) of the COMMAND_LONGs the autopilot heard (with ``arg``: those)."""
        return [c for c in self.ap.commands if c[1] == command and (arg is None or c[2] == arg)]


def test_an_arm_neither_acked_nor_in_effect_is_retried_then_refused():
    run = _Run(_Px4(ignore={400}))
    summary = run.fly()
    assert len(run.sent(400, 1.0)) == 24 and "arming: no COMMAND_ACK and not in effect" in summary.message
    assert not summary.completed and run.sent(176) == []          # never asked for offboard


def test_an_ack_lost_while_the_command_took_effect_is_not_an_error():
    run = _Run(_Px4(lose_acks={400}), stop_at_us=[8_000_000])
    summary = run.fly()
    assert len(run.sent(400, 1.0)) == 1                            # the heartbeat showed it armed: no resend
    assert run.sent(176)[0][2] == "OFFBOARD" and run.s.mission_started
    assert summary.failsafe == "operator stop: landing"


def test_a_refused_offboard_says_so_and_lands_the_vehicle_it_armed():
    run = _Run(_Px4(refuse={"OFFBOARD": 2}))
    summary = run.fly()
    assert summary.message.startswith("offboard rejected: offboard denied: DENIED")
    assert [c[2] for c in run.sent(176)] == ["OFFBOARD", "AUTO.LAND"]   # one try (a refusal ends it), then land
    assert not run.ap.armed and not summary.completed


def test_heartbeats_that_stop_in_flight_land_the_vehicle():
    # (wall-clock ticks: in lockstep the simulator's period markers are the link's life sign, not heartbeats)
    run = _Run(_Px4(heartbeat_until_us=6_000_000), tick_source="wall")
    summary = run.fly()
    assert summary.failsafe.startswith("heartbeat stale") and run.s.mission_started
    assert run.sent(176)[-1][2] == "AUTO.LAND" and not run.ap.armed
    # (with no heartbeat the disarm on the ground is never seen: said as it is)
    assert summary.message == f"failsafe: {summary.failsafe}; still armed after the land timeout"


def test_no_heartbeat_at_all_ends_the_wait_with_its_reason():
    run = _Run(_Px4(heartbeat_until_us=-1), heartbeat_timeout_s=2.0)
    summary = run.fly()
    assert summary.message.startswith("no autopilot heartbeat within 2 s") and run.ap.commands == []


@pytest.mark.parametrize("t_s, what", [(0.5, "waiting for a heartbeat"), (3.5, "waiting for telemetry"),
                                       (5.0, "streaming setpoints")])
def test_a_stop_before_arming_ends_the_flight_and_sends_nothing(t_s, what):
    run = _Run(_Px4(), stop_at_us=[int(t_s * 1e6)], telemetry_timeout_s=10.0, stream_before_offboard_s=3.0)
    if what == "waiting for telemetry":
        run.ap.step = _without_position(run.ap.step)           # telemetry never complete: still waiting
    summary = run.fly()
    assert summary.message == f"stopped by the operator while {what}"
    assert run.sent(400) == [] and run.sent(176) == [] and not summary.completed


def test_a_stop_in_flight_lands_and_ends_when_landed_and_disarmed():
    run = _Run(_Px4(), stop_at_us=[8_000_000])
    summary = run.fly()
    assert summary.failsafe == "operator stop: landing"
    assert run.sent(176)[-1][2] == "AUTO.LAND" and not run.ap.armed
    assert summary.message == "failsafe: operator stop: landing; landed and disarmed"


def test_a_second_stop_in_flight_commands_land_and_exits_at_once():
    ap = _Px4(ignore={176})                             # the land mode never shows (nor does the landing)
    run = _Run(ap, stop_at_us=[8_000_000, 8_200_000])
    ap.ignore = set()
    summary = run.fly()
    assert run.sent(176, "AUTO.LAND")[0][0] >= 8_000_000
    assert summary.message == "operator stop twice: land commanded, exited at once"
    assert run.t_us < 8_400_000                          # it did not wait for the landing


def test_a_stop_while_arming_lands_what_it_armed_instead_of_asking_for_offboard_again():
    ap = _Px4(ignore={176})                            # offboard never shows: the sequence retries it
    run = _Run(ap, stop_at_us=[6_000_000])
    offboard_before = None

    def obey_land(data, t_us, hear=ap.hear):
        nonlocal offboard_before
        if offboard_before is None and t_us >= 6_000_000:
            offboard_before = len(run.sent(176, "OFFBOARD"))
            ap.ignore = set()                          # from the stop on it obeys (and lands)
        hear(data, t_us)
    ap.hear = obey_land
    summary = run.fly()
    assert summary.message == "stopped by the operator while offboard: landing"
    assert len(run.sent(176, "OFFBOARD")) == offboard_before      # no offboard request after the stop
    assert run.sent(176)[-1][2] == "AUTO.LAND" and not ap.armed and not run.s.mission_started


def test_a_second_stop_while_arming_exits_at_once_with_the_land_commanded():
    ap = _Px4(ignore={176})
    run = _Run(ap, stop_at_us=[6_000_000, 6_100_000])
    summary = run.fly()
    assert summary.message == "operator stop twice: land commanded, exited at once"
    assert run.sent(176)[-1][2] == "AUTO.LAND" and run.t_us < 6_200_000 and not run.s.mission_started


def test_a_stop_while_reading_the_hover_thrust_ends_the_flight_unarmed():
    # (the scripted PX4 never answers PARAM_REQUEST_READ: the read waits its 2 s, from 1 s to 3 s)
    run = _Run(_Px4(), stop_at_us=[2_000_000])
    summary = run.fly()
    assert summary.message == "stopped by the operator while reading MPC_THR_HOVER"
    assert run.sent(400) == [] and run.sent(176) == [] and run.t_us < 2_100_000


def test_a_first_stop_does_not_end_the_landing_after_a_failure():
    # offboard refused at 4.51 s: the session lands what it armed and waits for the disarm (1 s later here)
    run = _Run(_Px4(refuse={"OFFBOARD": 2}), stop_at_us=[5_000_000])
    summary = run.fly()
    assert summary.message.startswith("offboard rejected") and not run.ap.armed
    assert [c[2] for c in run.sent(176)] == ["OFFBOARD", "AUTO.LAND"] and run.t_us >= 5_500_000


def test_a_second_stop_during_the_landing_after_a_failure_exits_at_once():
    run = _Run(_Px4(refuse={"OFFBOARD": 2}), stop_at_us=[5_000_000, 5_100_000])
    run.ap.land_at_us = None
    run.ap.hear = _never_lands(run.ap.hear, run.ap)
    summary = run.fly()
    assert summary.message == "operator stop twice: land commanded, exited at once"
    assert [c[2] for c in run.sent(176)] == ["OFFBOARD", "AUTO.LAND"]     # the land already pending: not again
    assert run.ap.armed and run.t_us < 5_200_000


def test_a_stop_ends_a_dry_run_that_sent_only_telemetry_requests():
    run = _Run(_Px4(), stop_at_us=[7_000_000], dry_run=True)
    summary = run.fly()
    assert summary.message == "dry run: nothing was sent but the telemetry requests"
    assert {c[1] for c in run.ap.commands} == {511}                  # SET_MESSAGE_INTERVAL only
    assert 7_000_000 <= run.t_us < 7_100_000 and not run.ap.armed


def _never_lands(hear, ap):
    """The autopilot takes AUTO.LAND but never touches down (the landing wait runs to its timeout)."""
    def heard(data, t_us):
        hear(data, t_us)
        ap.land_at_us = None
    return heard


@pytest.mark.parametrize("second_rtt_ms, refused", [(2.0, False), (150.0, True)])
def test_the_link_delay_check_judges_two_round_trips_not_one_slow_first(second_rtt_ms, refused):
    """Real ArduCopter once answered its first TIMESYNC in 154 ms on loopback (busy with the stream requests):
    the pre-arm check then refused a fast link on that one exchange. It now waits for the second round trip
    (the delay is half the quicker of the last two) and judges on both: a quick second one arms, two slow
    ones refuse with the line. (The driver sets these from its TIMESYNC answers; here they are scripted.)"""
    run = _Run(_Px4(), tick_source="wall", stop_at_us=[9_000_000])
    step, s = run.ap.step, run.s

    def step_with_timesync(t_us):
        if t_us == 1_000_000:
            s.link_delay_us, s.link_round_trips = 77_000, 1                      # 154 ms
        elif t_us == 5_000_000:
            s.link_delay_us, s.link_round_trips = int(min(154.0, second_rtt_ms) * 500), 2
        return step(t_us)
    run.ap.step = step_with_timesync
    summary = run.fly()
    if refused:
        assert summary.message.startswith("refusing to arm: link too slow: one-way delay 0.075 s > 0.060 s")
        assert run.sent(400) == [] and run.t_us >= 5_000_000
    else:
        assert run.sent(400, 1.0)[0][0] > 5_000_000 and "link too slow" not in summary.message


def test_nothing_is_sent_from_outside_a_step():
    """Ctrl-C as a request: counting a stop changes nothing until the session's next step takes it."""
    s = FlightSession(CFG, CompanionOptions(tick_source="telemetry", estimator="measured"), log=lambda _: None)
    assert s.take_stops(0) is False and s.outbox == []
    assert s.take_stops(1) is True and s.outbox == [] and s.stop_check("waiting") is not None


def _without_position(step):
    def stepped(t_us):
        return [e for e in step(t_us) if not isinstance(e, (PositionSample, ev.LocalPosition))]
    return stepped


def test_one_rate_sets_the_tick_and_the_controllers_step():
    """``flightctl --rate 100`` sets sim.control_rate_hz (api.load_params); the session's tick period and the
    controller's time step both come from it, and the options cannot give a second one (before this, the
    options' rate_hz set the tick while the params' set the controller's dt: 200 Hz ticks with a 100 Hz dt)."""
    from flightctl import api
    from flightctl.session.flight import flight_core

    cfg = api.load_params(rate_hz=100).cfg
    s = FlightSession(cfg, CompanionOptions(tick_source="telemetry"), log=lambda _: None)
    core = flight_core(cfg, "kf", None, "rates", [], (0.0, 0.0, 0.0), 0)
    assert s.period_us == 10_000 and s.period_s == core.dt_s == 0.01
    assert s.mapper.rate_map[4] == 0.01      # the rate mapping's dt
    with pytest.raises(TypeError, match="rate_hz"):
        CompanionOptions(rate_hz=200.0)
