"""CI part of the SITL fuzz campaign: bounded, seeded (the long run is ``python -m tests.campaign.fuzz_sitl``)."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sitl.endpoint import VehicleEndpoint
from sitl.vehicle import SimVehicle
from tests.campaign.frames import HypothesisSource, gen_datagram
from tests.campaign.sitl_fuzz import HEARTBEAT_LIMIT_S, frame_ids, fuzz_sans_io, fuzz_udp
from tests.sitl.helpers import config

PERSONALITIES = ["px4", "ardupilot"]


_CFG = {p: config(f"sitl.autopilot={p}") for p in PERSONALITIES}


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), personality=st.sampled_from(PERSONALITIES))
def test_hypothesis_datagrams_never_hurt_the_sitl(data, personality):
    """Any datagram of the campaign's generator (shrunk by hypothesis on failure): nothing raises, no handler
    fails, and the physics stays finite over the next 50 ms."""
    cfg = _CFG[personality]
    v = SimVehicle(cfg)
    ep = VehicleEndpoint(v, cfg.sitl.streams.onboard)
    src = HypothesisSource(data.draw)
    for _ in range(3):
        _, dgram = gen_datagram(src)
        ep.receive(dgram, v.t_us)
        ep.receive(dgram, v.t_us, stream=True)
    for _ in range(10):
        v.step_period()
        ep.poll(v.t_us)
    ep.data_to_send()
    assert ep.counters.handler_errors == 0
    assert all(map(math.isfinite, v.dyn.x))


@pytest.mark.parametrize("lockstep", [False, True], ids=["sans-io", "lockstep"])
@pytest.mark.parametrize("personality", PERSONALITIES)
def test_seeded_fuzz_run(personality, lockstep):
    r = fuzz_sans_io(personality, 6000, seed=17, lockstep=lockstep, episode_frames=1500)
    assert r.deaths == 0, r.first_death + "\nframe: " + r.first_death_frame
    assert r.handler_errors == 0 and r.nan_to_physics == 0
    assert r.heartbeat_violations == 0 and r.max_heartbeat_gap_s <= HEARTBEAT_LIMIT_S
    # the run reached the handlers and flew: a fuzzer that only says "bad CRC" would pass for nothing
    c = r.counters
    assert c["commands"] > 100 and c["frames_in"] > 2000 and c["unsupported_msg"] > 500
    assert c["bad_crc"] > 100 and c["truncated"] > 100
    assert r.armed_s > 5.0 and r.max_alt_m > 1.0


@pytest.mark.parametrize("personality", PERSONALITIES)
def test_udp_fuzz_against_python_m_sitl(personality):
    """A smaller run over loopback UDP against the real process: it stays up, prints no traceback and keeps its
    heartbeat (counted, not timed: the wall-clock 1.5 s limit belongs to the long run on an idle machine)."""
    import os

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    r = fuzz_udp(personality, 1200, seed=5, rate_hz=400.0, timeout_s=60.0, cwd=root)
    assert r.deaths == 0, r.first_death
    assert r.handler_errors == 0, r.first_death
    assert r.frames == 1200
    assert r.max_heartbeat_gap_s > 0.0  # heartbeats arrived (the gap is measured between two of them)


def test_frame_ids_reads_the_sitls_datagrams():
    cfg = _CFG["px4"]
    v = SimVehicle(cfg)
    ep = VehicleEndpoint(v, cfg.sitl.streams.onboard)
    ep.poll(0)
    ids = [i for d in ep.data_to_send() for i in frame_ids(d)]
    assert ids[0] == 0 and len(ids) > 3


def test_the_nan_guard_sees_a_non_finite_state():
    from tests.campaign.sitl_fuzz import FuzzReport, _SansIoTarget

    report = FuzzReport("px4", "sans-io", 0)
    target = _SansIoTarget(_CFG["px4"], 0, False, report)
    target.feed(b"")
    assert report.nan_to_physics == 0
    x = list(target.vehicle.dyn.x)
    x[3] = math.nan
    target.vehicle.dyn.x = x
    target.feed(b"")
    assert report.nan_to_physics > 0


def test_the_heartbeat_watch_counts_silence_unless_a_command_asked_for_it():
    from tests.campaign.sitl_fuzz import _HeartbeatWatch

    w = _HeartbeatWatch(1_000_000)
    w.reset(0)
    for t in range(0, 3_000_001, 5_000):   # heartbeats at 0 and 1 s, then silence until 3 s
        w.update(t, t in (0, 1_000_000), 1_000_000)
    assert w.violations == 1 and w.max_gap_us > 1_500_000
    w = _HeartbeatWatch(1_000_000)
    w.reset(0)
    for t in range(0, 10_000_001, 5_000):  # stopped (interval -1 -> 0) by a valid command at 0.5 s
        w.update(t, t == 0, 1_000_000 if t < 500_000 else 0)
    assert w.violations == 0
