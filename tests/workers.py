"""How the whole suite is spread over two pytest-xdist workers (used by tests/conftest.py).

The suite is two kinds of work: flights of real firmware (tests/firmware/, tests/conformance/), which run in real
time and mostly wait on the firmware's clock, and everything else, which mostly computes. Run one after the
other they take about 20 minutes on two cores; side by side, the computing fills the time the flights spend
waiting. So ``python -m pytest`` with no paths (the README's and CI's command) runs on two workers:

- **worker one** takes every firmware test, in collection order, as one unit (they share the session's
  ArduCopter SITL, tests/firmware/shared.py, and fly one at a time) and, after them, whatever is left;
- **worker two** takes the other test modules, one module at a time (a module's fixtures are set up once);
  the long-running directories first, so that the end of the run is short tests that balance the two workers;
- a worker lowers its own CPU priority (by :data:`COMPUTE_NICE`) before its first test in :data:`NICE_DIRS`
  (tests/unit/: pure computation, no wall clock), so that the flights, which cannot wait, get the CPU first when
  both want it. Those modules are handed out last, so a worker never runs a firmware test or a wall-clock test
  (a real-time SITL in tests/sitl/, tests/integration/) after it lowered its priority: a process can lower its
  priority but not raise it again, and a lowered wall-clock test starves beside other work at normal priority
  (on a shared machine: the SITL server's real-time tests failed so at nice 10 beside a load of 9).

A run given paths (``python -m pytest tests/unit/test_x.py``) stays in one process, and ``-n 0`` (or
``-p no:xdist``) runs the whole suite in one process as before; an explicit ``-n N`` keeps this scheduler.
"""

from __future__ import annotations

import os

import pytest

#: the directories whose tests fly real firmware in real time (one worker, un-niced, in collection order)
FIRMWARE_DIRS = ("tests/firmware/", "tests/conformance/")
#: the name of their work unit
FIRMWARE_UNIT = "firmware"
#: the other directories, longest-running first (a module of real-time SITL flights before a module of
#: sub-second unit tests): the last units handed out are short, so neither worker is left with a long tail;
#: :data:`NICE_DIRS` last
ORDER = ("tests/integration/", "tests/campaign/", "tests/sitl/", "tests/unit/")
#: the directories whose tests only compute: a worker lowers its priority before the first of them
NICE_DIRS = ("tests/unit/",)
#: the niceness of a worker once it runs tests that compute (the firmware flights keep theirs);
#: ``FLIGHTCTL_TEST_NICE=0`` keeps it (to time the suite beside other work at normal priority)
COMPUTE_NICE = int(os.environ.get("FLIGHTCTL_TEST_NICE", "10"))
#: workers when the whole suite runs
WORKERS = 2


def is_firmware(nodeid: str) -> bool:
    """Whether the test ``nodeid`` flies real firmware (see :data:`FIRMWARE_DIRS`)."""
    return nodeid.startswith(FIRMWARE_DIRS)


def unit_of(nodeid: str) -> str:
    """The work unit of a test: :data:`FIRMWARE_UNIT` for a firmware test, else its module's path."""
    return FIRMWARE_UNIT if is_firmware(nodeid) else nodeid.split("::", 1)[0]


def unit_rank(unit: str, size: int) -> tuple:
    """Sort key of a work unit: the firmware unit first, then by :data:`ORDER`, then larger modules first."""
    if unit == FIRMWARE_UNIT:
        return (-1, 0, unit)
    rank = next((i for i, d in enumerate(ORDER) if unit.startswith(d)), len(ORDER))
    return (rank, -size, unit)


def choose_workers(config: pytest.Config) -> None:
    """Run the whole suite on :data:`WORKERS` workers: only when pytest-xdist is installed, no paths were given
    (the run collects the configured testpaths), the user chose no ``-n``/``--dist``/``--tx`` of their own, no
    ``--pdb``, and the machine has at least two CPUs. Called from ``pytest_cmdline_main`` (before xdist reads
    its options); does nothing in a worker."""
    opt = config.option
    if not hasattr(opt, "numprocesses") or hasattr(config, "workerinput"):
        return
    if opt.numprocesses is not None or opt.dist != "no" or getattr(opt, "tx", None):
        return
    if config.args_source != pytest.Config.ArgsSource.TESTPATHS:
        return
    if opt.usepdb or opt.collectonly or (os.cpu_count() or 1) < 2:
        return
    opt.numprocesses = WORKERS


def lower_priority_for(item: pytest.Item) -> None:
    """In an xdist worker, before its first test in :data:`NICE_DIRS`: lower this process's CPU priority by
    :data:`COMPUTE_NICE` (once; the processes its tests start inherit it)."""
    if not hasattr(item.config, "workerinput") or not item.nodeid.startswith(NICE_DIRS) \
            or getattr(item.config, "_flightctl_niced", False):
        return
    item.config._flightctl_niced = True
    if COMPUTE_NICE > 0:
        os.nice(COMPUTE_NICE)


try:
    from xdist.scheduler import LoadScopeScheduling
except ImportError:          # pytest-xdist not installed: the suite runs in one process
    LoadScopeScheduling = None
else:
    class FirmwareFirstScheduling(LoadScopeScheduling):
        """xdist's per-scope scheduling with this suite's units (:func:`unit_of`) in :func:`unit_rank`'s order:
        the first worker to ask for work gets the firmware unit."""

        _ordered = False

        def _split_scope(self, nodeid: str) -> str:
            return unit_of(nodeid)

        def _assign_work_unit(self, node) -> None:
            if not self._ordered:
                units = sorted(self.workqueue.items(), key=lambda kv: unit_rank(kv[0], len(kv[1])))
                self.workqueue.clear()
                self.workqueue.update(units)
                self._ordered = True
            super()._assign_work_unit(node)
