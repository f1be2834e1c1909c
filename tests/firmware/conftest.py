"""Fixtures for tests against real autopilot firmware (see harness.py for where it is found).

Tests here skip, with the reason, when no build is found; CI has one, so CI runs them.
"""

from __future__ import annotations

import pytest

from tests.firmware import harness


@pytest.fixture(scope="session")
def px4_build():
    """The PX4 SITL (SIH) build, or skip."""
    build = harness.find_px4()
    if build is None:
        pytest.skip(harness.missing_reason("px4"))
    return build


@pytest.fixture(scope="session")
def arducopter_build():
    """The ArduCopter SITL build, or skip."""
    build = harness.find_arducopter()
    if build is None:
        pytest.skip(harness.missing_reason("arducopter"))
    return build
