"""A firmware campaign's runs fly with the process's heap frozen (flightctl.campaign.engine.freeze_heap): on each
Dask worker while the campaign runs, and in this process when it runs serially; undone afterwards, and not done
for other kinds. No PX4 is needed: without a build each firmware run is a row with its error, and what is
checked is the state of the worker it ran on."""

from __future__ import annotations

import gc

import pytest

from flightctl.campaign import engine
from flightctl.campaign.spec import campaign_from_options
from flightctl.campaign.table import ResultsTable
from flightctl.config import load_config
from tests.integration.test_campaign_dask import two_local_workers

FIRMWARE = campaign_from_options("firmware", "1-2")
STUDY = campaign_from_options("study", "1-2", configs="kf_sat", duration_s=0.5, batch=1)


def _heap(dask_worker=None) -> tuple[int, int]:
    """(objects frozen, objects a full collection walks) in the process it runs in."""
    return gc.get_freeze_count(), len(gc.get_objects())


@pytest.fixture
def no_px4(monkeypatch):
    # no build: the runs end at once, with their error (set before any worker is spawned: they inherit it)
    for name in ("FLIGHTCTL_PX4_BIN", "FLIGHTCTL_PX4_ETC", "FLIGHTCTL_FIRMWARE_DIR"):
        monkeypatch.delenv(name, raising=False)


@pytest.fixture
def client(no_px4):
    yield from two_local_workers()


def test_firmware_runs_on_dask_workers_see_a_frozen_heap_which_is_thawed_after(client, tmp_path):
    cfg = load_config()
    during = []
    res = engine.run_campaign(FIRMWARE, cfg, ResultsTable(tmp_path / "fw.parquet"), client=client, dashboard=False,
                              on_rows=lambda rows: during.append(client.run(_heap)))
    assert res.done == 2 and res.errors == 2           # no PX4 here: the rows carry the error
    assert during and all(len(d) == 2 for d in during)
    for heap in during:
        for frozen, walked in heap.values():
            # the worker's Dask, numba and flight modules frozen: a full pass walks a small part of them
            assert frozen > 50_000 and walked < frozen / 4, (frozen, walked)
    assert all(frozen == 0 for frozen, _ in client.run(_heap).values())   # someone else's workers: thawed


def test_study_runs_on_dask_workers_leave_the_heap_alone(client, tmp_path):
    during = []
    engine.run_campaign(STUDY, load_config(), ResultsTable(tmp_path / "st.parquet"), client=client, dashboard=False,
                        on_rows=lambda rows: during.append(client.run(_heap)))
    assert during and all(frozen == 0 for heap in during for frozen, _ in heap.values())


def test_serial_firmware_runs_freeze_this_process_and_thaw_it_after(no_px4, tmp_path):
    before = gc.get_freeze_count()
    during = []
    res = engine.run_campaign(FIRMWARE, load_config(), ResultsTable(tmp_path / "fw.parquet"), workers=0,
                              on_rows=lambda rows: during.append(_heap()))
    assert res.done == 2 and res.errors == 2
    assert len(during) == 2 and all(frozen > before + 50_000 for frozen, _ in during), during
    assert gc.get_freeze_count() == before
