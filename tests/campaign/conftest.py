"""Campaign-wide fixtures."""

import logging

import pytest


@pytest.fixture(autouse=True)
def _quiet_sitl():
    """The SITL logs every dropped hostile frame: keep only errors while a campaign runs."""
    logger = logging.getLogger("sitl")
    level = logger.level
    logger.setLevel(logging.ERROR)
    yield
    logger.setLevel(level)
