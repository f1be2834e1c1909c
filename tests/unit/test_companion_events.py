"""FlightSession.on_event: what each decoded event does to the companion's state (its type-dispatch table),
subclasses of the event types taken as their base types, and events no branch uses left alone."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.companion import Companion, CompanionOptions
from flightctl.session.flight import FlightSession
from flightctl.config import load_config
from flightctl.mavlink import events as ev
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample

CFG = load_config()


def _companion(tick_source: str = "wall") -> tuple:
    lines: list = []
    comp = FlightSession(CFG, CompanionOptions(tick_source=tick_source), log=lines.append)
    comp.now_us = 4000
    return comp, lines


def _state(comp) -> tuple:
    return (comp.pos_ned, comp.origin, comp.hb, dict(comp.acks), list(comp.statustext), dict(comp.params),
            comp.landed_state, comp.autopilot.prearm_ok, comp.marker_us, comp.marker_pending, list(comp.pending),
            dict(comp.last_t_us), comp.ap_clock)


HB_PX4 = ev.Heartbeat(1, 1, "PX4", 12, 2, 129, 6 << 16, 4, True, "OFFBOARD")
HB_GCS = ev.Heartbeat(255, 190, "none", 8, 6, 0, 0, 4, False, "UNKNOWN")
ACK = ev.CommandAck(1, 1, 400, 0, "ACCEPTED", 0, 0, 245, 191)
TEXT = ev.StatusText(1, 1, 6, "INFO", "ready")
PARAM = ev.ParamValue("MPC_THR_HOVER", 0.5, 9, 10, 3, b"\x00\x00\x00?")
ESS = ev.ExtendedSysState(1, "ON_GROUND", 0)
SYS = ev.SysStatus(1, 1, 1, 0, True, 10.0, 12.0, 90, 0.0)
LPOS = ev.LocalPosition(5000, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0))


def test_each_event_type_changes_what_it_should():
    comp, lines = _companion()
    comp.on_event(HB_GCS)
    assert comp.hb is None                        # not an autopilot
    comp.on_event(HB_PX4)
    comp.on_event(ACK)
    comp.on_event(TEXT)
    comp.on_event(PARAM)
    comp.on_event(ESS)
    comp.on_event(SYS)
    comp.on_event(LPOS)
    comp.on_event(replace(LPOS, pos_ned_m=(5.0, 5.0, -5.0)))
    assert comp.hb is HB_PX4 and comp.acks == {400: ACK} and list(comp.statustext) == ["ready"]
    assert lines == ["autopilot: ready"]
    assert comp.params == {"MPC_THR_HOVER": PARAM} and comp.landed_state == 1 and comp.autopilot.prearm_ok is True
    assert comp.pos_ned == (5.0, 5.0, -5.0) and comp.origin == (1.0, 2.0, -3.0)   # the first one is the origin
    before = _state(comp)
    comp.on_event(ev.Timesync(7, 123))           # a TIMESYNC on a live link: the driver's (autopilot_clock)
    comp.on_event(ev.Timesync(0, 123))           # (no period marker on a live link)
    assert _state(comp) == before and comp.marker_us is None
    samples = [ImuSample(9000, (0.0,) * 3, (0.0, 0.0, -9.8)), MagSample(9000, (0.2, 0.0, 0.4)),
               AttitudeSample(8000, (0.0, 0.0, 0.1)), PositionSample(7000, 1.0, 2.0), BaroSample(9500, 3.0)]
    for s in samples:
        comp.on_event(s)
    assert comp.pending == samples
    assert comp.last_t_us == {type(s).__name__: (s.t_us, 4000) for s in samples}
    assert comp.ap_clock == (9500, 4000)          # the newest sample's time, never going back


def test_lockstep_marker_and_body_rates():
    comp, _ = _companion("telemetry")
    before = _state(comp)
    comp.on_event(ev.BodyRates(5000, (0.1, 0.2, 0.3)))    # used by no branch
    comp.on_event(ev.Timesync(5, 77_000))                  # a reply: no marker in lockstep
    assert _state(comp) == before
    comp.on_event(ev.Timesync(0, 25_000_000))
    assert comp.marker_us == 25_000 and comp.marker_pending


class _Param2(ev.ParamValue):
    __slots__ = ()


class _Imu2(ImuSample):
    __slots__ = ()


class _Other:
    t_us = 1


@pytest.mark.parametrize("repeat", [1, 2])       # the second time from the cached lookup
def test_subclasses_are_taken_as_their_base_type_and_unknown_events_ignored(repeat):
    comp, _ = _companion()
    for _ in range(repeat):
        p = _Param2("X", 1.0, 9, 1, 0, b"\x00\x00\x80?")
        comp.on_event(p)
        assert comp.params["X"] is p
        s = _Imu2(100, (0.0,) * 3, (0.0,) * 3)
        comp.on_event(s)
        assert comp.pending[-1] is s and comp.last_t_us["_Imu2"] == (100, 4000)   # the type's own name
        before = _state(comp)
        comp.on_event(_Other())
        assert _state(comp) == before


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(st.integers(0, 60_000), max_size=6), min_size=1, max_size=12),
       st.sampled_from([0.0, 0.004, 0.025]))
def test_released_samples_are_those_older_than_the_newest_by_the_horizon(batches, reorder_s):
    """FlightSession._release_samples, tick after tick, over samples arriving in any order (in time order, the
    usual case, it takes the due ones as a prefix): each tick releases exactly the pending samples no newer
    than the newest received minus the fusion horizon, in arrival order, and keeps the rest in arrival
    order; with no horizon (or in lockstep) everything pending."""
    comp = FlightSession(CFG, CompanionOptions(tick_source="wall", reorder_s=reorder_s))
    horizon_us = int(reorder_s * 1e6)
    model: list = []
    for batch in batches:
        for t in batch:
            s = BaroSample(t, 0.0)
            comp.on_event(s)
            model.append(s)
        if not model:
            assert comp._release_samples() == []
            continue
        newest = max(s.t_us for s in model)
        want = model if horizon_us <= 0 else [s for s in model if s.t_us <= newest - horizon_us]
        got = comp._release_samples()
        assert [id(s) for s in got] == [id(s) for s in want]
        model = [s for s in model if all(s is not w for w in want)]
        assert [id(s) for s in comp.pending] == [id(s) for s in model]


def test_the_kf_estimators_kernels_are_compiled_before_the_heartbeat_wait(monkeypatch):
    """A live companion builds its estimator at the first tick with telemetry; numba compiles the estimator's
    kernels the first time after an install (about 17 s), so the companion has them compiled (or loaded)
    before it starts waiting for the autopilot, not in that tick."""
    from flightctl.estimation import kalman
    from flightctl.replay.driver import TimedReplay

    order: list = []
    monkeypatch.setattr(kalman, "warm_up", lambda est_cfg, vehicle: order.append(
        ("warm_up", est_cfg is CFG.estimator, vehicle is CFG.vehicle)))
    comp = TimedReplay(CFG, CompanionOptions(estimator="kf", heartbeat_timeout_s=0.01), [], events=True,
                       log=order.append)
    summary = comp.run()
    assert order[0] == ("warm_up", True, True)
    assert any(isinstance(x, str) and x.startswith("waiting for an autopilot heartbeat") for x in order[1:])
    assert "no autopilot heartbeat" in summary.message


def test_a_slow_first_compile_does_not_use_up_the_heartbeat_timeout(monkeypatch):
    """The first run after an install compiles the kernels (about 17 s, more than the 10 s heartbeat timeout)
    before the heartbeat wait: the wait's 10 s count from its own start, so a heartbeat 2 s into the wait is
    taken (before the fix the wait counted from the clock snapshot taken before the compile and ended at once)."""
    from flightctl.estimation import kalman
    from flightctl.replay.driver import TimedReplay

    hb = ev.Heartbeat(1, 1, "PX4", 12, 2, 129, 6 << 16, 4, False, "AUTO.LOITER")
    lines: list = []
    comp = TimedReplay(CFG, CompanionOptions(estimator="kf", heartbeat_timeout_s=10.0, telemetry_timeout_s=0.5,
                                             dry_run=True),
                       [(20_000_000, hb)], events=True, log=lines.append, start_us=1_000_000)

    def compile_17_s(est_cfg, vehicle):
        comp.t_us += 17_000_000         # the replay's time: the compile's 17 s pass before the wait
    monkeypatch.setattr(kalman, "warm_up", compile_17_s)
    summary = comp.run()
    assert comp.hb == hb, lines
    assert "autopilot: PX4 (system 1), mode AUTO.LOITER, disarmed" in lines
    assert "no autopilot heartbeat" not in summary.message


@pytest.mark.parametrize("estimator, reads_mag", [("kf", False), ("measured", False), ("sensor_ekf", True)])
def test_the_codec_reads_the_magnetometer_only_for_the_estimator_that_fuses_it(estimator, reads_mag):
    """The raw-sensor EKF fuses MagSample; for the others the codec does not build it (a fifth of the events)."""
    comp = FlightSession(CFG, CompanionOptions(estimator=estimator), log=lambda s: None)
    assert comp.codec.mag is reads_mag and comp.codec.body_rates is False
