"""Test-wide fixtures."""

import pytest


@pytest.fixture(autouse=True)
def _flights_in_tmp(tmp_path_factory, monkeypatch):
    """Flights that record by default (no --record) write under a temporary directory, not the checkout
    (subprocesses inherit the variable)."""
    monkeypatch.setenv("FLIGHTCTL_FLIGHTS_DIR", str(tmp_path_factory.mktemp("flights")))
