"""Fixtures for tests against real autopilot firmware (see harness.py for where it is found).

Tests here skip, with the reason, when no build is found; CI has one, so CI runs them.
"""

from __future__ import annotations

import pytest

from tests.firmware import harness


@pytest.fixture(scope="session")
def compiled_kernels():
    """Compile flightctl's numerical kernels into numba's disk cache before any real-time flight.

    The companions these tests start are separate processes that load the kernels from that cache. On a fresh
    checkout the first one would otherwise compile them during its flight (about 40 s on idle cores, minutes
    on a loaded machine), late for a firmware that does not wait."""
    from flightctl.config import load_config
    from flightctl.session.samples import warm_up

    cfg = load_config(None)
    for estimator in ("kf", "sensor_ekf"):
        warm_up(cfg, estimator)


@pytest.fixture(scope="session")
def px4_build(compiled_kernels):
    """The PX4 SITL (SIH) build, or skip."""
    build = harness.find_px4()
    if build is None:
        pytest.skip(harness.missing_reason("px4"))
    return build


@pytest.fixture(scope="session")
def arducopter_build(compiled_kernels):
    """The ArduCopter SITL build, or skip."""
    build = harness.find_arducopter()
    if build is None:
        pytest.skip(harness.missing_reason("arducopter"))
    return build
