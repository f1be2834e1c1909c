"""Test-wide fixtures, and how the whole suite is spread over two workers (tests/workers.py)."""

import pytest

from tests import workers


@pytest.fixture(autouse=True)
def _flights_in_tmp(tmp_path_factory, monkeypatch):
    """Flights that record by default (no --record) write under a temporary directory, not the checkout
    (subprocesses inherit the variable)."""
    monkeypatch.setenv("FLIGHTCTL_FLIGHTS_DIR", str(tmp_path_factory.mktemp("flights")))


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """The whole suite (no paths given) on two workers when pytest-xdist is installed (tests/workers.py)."""
    workers.choose_workers(config)


@pytest.hookimpl(tryfirst=True, optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """The firmware tests as one unit for one worker, the other modules spread (tests/workers.py)."""
    if config.getvalue("dist") != "each" and workers.LoadScopeScheduling is not None:
        return workers.FirmwareFirstScheduling(config, log)
    return None


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """In a worker, tests that compute run at a lower CPU priority than the firmware flights."""
    workers.lower_priority_for(item)


# The session's one ArduCopter SITL, shared by the conformance probe, the flights and identify
# (tests/firmware/shared.py): its fixtures, and the hook that stops it after its last user.
from tests.firmware.shared import (arducopter, arducopter_pool, arducopter_pty,  # noqa: E402,F401
                                   pytest_runtest_teardown)
