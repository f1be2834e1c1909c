"""Test-wide fixtures."""

import pytest


@pytest.fixture(autouse=True)
def _flights_in_tmp(tmp_path_factory, monkeypatch):
    """Flights that record by default (no --record) write under a temporary directory, not the checkout
    (subprocesses inherit the variable)."""
    monkeypatch.setenv("FLIGHTCTL_FLIGHTS_DIR", str(tmp_path_factory.mktemp("flights")))


# The session's one ArduCopter SITL, shared by the conformance probe, the flights and identify
# (tests/firmware/shared.py): its fixtures, and the hook that stops it after its last user.
from tests.firmware.shared import (arducopter, arducopter_pool, arducopter_pty,  # noqa: E402,F401
                                   pytest_runtest_teardown)
