"""An implausible attitude or local position is damage on the link, not a flip or an impact: the codec drops and
counts ATTITUDE angles outside
MAVLink's ranges, body rates past any gyro's, and non-unit ATTITUDE_QUATERNIONs; a real flip (in range) still
reaches the crash detector. Each receive path (byte stream, datagram fast path, one packet) is checked."""

from __future__ import annotations

import math

import pytest

from flightctl.frames import euler_to_quaternion
from flightctl.mavlink import BodyRates, Codec
from flightctl.safety.crash import CrashDetector
from flightctl.types import AttitudeSample
from tests.unit.test_codec import Peer

PATHS = {
    "stream": lambda c, f: c.feed(f),
    "datagram": lambda c, f: c.feed(f, datagram=True),
    "packet": lambda c, f: c.feed_packet(f),
}


def _attitude(rpy, pqr=(0.0, 0.0, 0.0)) -> bytes:
    v = Peer()
    return v.pack(v.mav.attitude_encode(1000, *rpy, *pqr))


def _quaternion(q, pqr=(0.0, 0.0, 0.0)) -> bytes:
    v = Peer()
    return v.pack(v.mav.attitude_quaternion_encode(1000, *q, *pqr))


def _decode(path, frame):
    c = Codec(target_system=1, target_component=1)
    ev = PATHS[path](c, frame)
    return [e for e in ev if isinstance(e, AttitudeSample)], [e for e in ev if isinstance(e, BodyRates)], c.stats


def _crash_seen(samples) -> bool:
    d = CrashDetector()
    for s in samples:
        d.on_attitude(s.t_us, s.euler_rad[0], s.euler_rad[1])
    return d.crashed


DAMAGED = [
    ("huge roll", _attitude((1e30, 0.0, 0.0))),
    ("huge negative pitch", _attitude((0.0, -3.4e38, 0.0))),
    ("pitch past 90 deg", _attitude((0.0, 1.6, 0.0))),
    ("roll past 180 deg", _attitude((3.2, 0.0, 0.0))),
    ("huge yaw", _attitude((0.0, 0.0, 1e30))),
    ("huge body rate", _attitude((0.1, 0.0, 0.0), (0.0, -1e30, 0.0))),
    ("quaternion of 1e30", _quaternion((1.0, 1e30, 0.0, 0.0))),
    ("quaternion half length", _quaternion((0.5, 0.0, 0.0, 0.0))),
    ("quaternion 20 % long", _quaternion((1.2, 0.0, 0.0, 0.0))),
    ("quaternion huge rate", _quaternion((1.0, 0.0, 0.0, 0.0), (3.4e38, 0.0, 0.0))),
]


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("what,frame", DAMAGED, ids=[d[0] for d in DAMAGED])
def test_an_implausible_attitude_is_dropped_and_counted_not_a_flip(what, frame, path):
    samples, rates, stats = _decode(path, frame)
    assert samples == [] and rates == []
    assert stats.rx_invalid == 1 and ("range" in stats.last_error or "quaternion" in stats.last_error)
    assert not _crash_seen(samples)


FLIPS = [
    ("upside down", _attitude((math.pi - 0.01, 0.0, 0.3), (4.0, 0.0, 0.0))),
    ("rolled 100 deg", _attitude((math.radians(-100.0), 0.05, -2.0))),
    ("pitched 85 deg", _attitude((0.0, math.radians(85.0), 0.0))),
    ("quaternion upside down", _quaternion(euler_to_quaternion(math.pi - 0.02, 0.1, 1.0), (0.0, 30.0, 0.0))),
]


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("what,frame", FLIPS, ids=[f[0] for f in FLIPS])
def test_a_real_flip_is_passed_on_and_detected(what, frame, path):
    samples, rates, stats = _decode(path, frame)
    assert len(samples) == 1 and len(rates) == 1 and stats.rx_invalid == 0
    assert _crash_seen(samples)


def test_the_range_edges_pass():
    """Values an autopilot does send: +-pi roll and yaw, +-pi/2 pitch (float32), a 2000 deg/s gyro."""
    for rpy, pqr in [((math.pi, math.pi / 2, -math.pi), (34.9, -34.9, 34.9)), ((-math.pi, -math.pi / 2, math.pi),
                                                                                (0.0, 0.0, 0.0))]:
        samples, _, stats = _decode("stream", _attitude(rpy, pqr))
        assert len(samples) == 1 and stats.rx_invalid == 0


def _local_position(vals) -> bytes:
    v = Peer()
    return v.pack(v.mav.local_position_ned_encode(1000, *vals))


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("vals", [(1e30, 0, -5, 0, 0, 0), (0, 0, -5, 0, 0, 1e30), (0, -3.4e38, 0, 0, 0, 0),
                                  (0, 0, -5, 0, 2e3, 0)])
def test_an_implausible_local_position_is_dropped_and_counted_not_an_impact(vals, path):
    from flightctl.mavlink import LocalPosition

    c = Codec(target_system=1, target_component=1)
    ev = PATHS[path](c, _local_position(vals))
    assert not [e for e in ev if isinstance(e, LocalPosition)] and c.stats.rx_invalid == 1
    assert "out of range" in c.stats.last_error


@pytest.mark.parametrize("path", PATHS)
def test_a_real_impact_is_passed_on_and_detected(path):
    from flightctl.mavlink import LocalPosition

    c = Codec(target_system=1, target_component=1)
    (e,) = [e for e in PATHS[path](c, _local_position((1.0, 2.0, -0.1, 0.0, 0.0, 4.5))) if isinstance(e, LocalPosition)]
    d = CrashDetector()
    d.on_position(e.t_us, -e.pos_ned_m[2], e.vel_ned_m_s[2])
    assert d.crashed and "impact at 4.5" in d.reason and c.stats.rx_invalid == 0
