"""How the whole suite is spread over two workers (tests/workers.py): which tests form the firmware unit, the
order the units are handed out, when two workers are chosen, and the scheduler on fake workers."""

from __future__ import annotations

import types

import pytest

from tests import workers

FW = ["tests/conformance/test_conformance.py::test_imitation_probe_runs_to_the_end[px4]",
      "tests/firmware/test_px4_sih.py::test_px4_flight_completes_safely[rates]",
      "tests/firmware/test_identify.py::test_identify_arducopter"]
OTHER = ["tests/unit/test_mixer.py::test_a", "tests/unit/test_mixer.py::test_b[x::y]",
         "tests/unit/test_mixer.py::test_b[z]", "tests/unit/test_mixer.py::test_b[w]",
         "tests/unit/test_config.py::TestX::test_c", "tests/integration/test_companion.py::test_d",
         "tests/campaign/damaged_logs_test.py::test_e", "tests/sitl/test_autopilot.py::test_f"]


def test_firmware_tests_are_one_unit_and_the_others_go_by_module():
    assert {workers.unit_of(n) for n in FW} == {workers.FIRMWARE_UNIT}
    assert [workers.unit_of(n) for n in OTHER] == [
        "tests/unit/test_mixer.py"] * 4 + ["tests/unit/test_config.py",
        "tests/integration/test_companion.py", "tests/campaign/damaged_logs_test.py", "tests/sitl/test_autopilot.py"]
    assert not workers.is_firmware("tests/unit/test_firmware_words.py::test_x")


def test_units_are_ranked_firmware_first_then_long_directories_then_larger_modules():
    units = [("tests/unit/test_small.py", 2), ("tests/unit/test_big.py", 70), ("tests/sitl/test_s.py", 5),
             (workers.FIRMWARE_UNIT, 46), ("tests/integration/test_i.py", 3), ("tests/campaign/test_c.py", 9),
             ("tests/other/test_o.py", 1)]
    ranked = [u for u, n in sorted(units, key=lambda un: workers.unit_rank(*un))]
    assert ranked == [workers.FIRMWARE_UNIT, "tests/integration/test_i.py", "tests/campaign/test_c.py",
                      "tests/sitl/test_s.py", "tests/unit/test_big.py", "tests/unit/test_small.py",
                      "tests/other/test_o.py"]


def _config(**over):
    opt = dict(numprocesses=None, dist="no", tx=[], usepdb=False, collectonly=False)
    opt.update(over)
    return types.SimpleNamespace(option=types.SimpleNamespace(**opt), args_source=pytest.Config.ArgsSource.TESTPATHS)


def test_two_workers_only_for_the_whole_suite_with_nothing_chosen_by_the_user(monkeypatch):
    monkeypatch.setattr(workers.os, "cpu_count", lambda: 2)
    cfg = _config()
    workers.choose_workers(cfg)
    assert cfg.option.numprocesses == workers.WORKERS == 2
    for over in ({"numprocesses": 0}, {"numprocesses": 3}, {"dist": "load"}, {"tx": ["popen"]},
                 {"usepdb": True}, {"collectonly": True}):
        cfg = _config(**over)
        workers.choose_workers(cfg)
        assert cfg.option.numprocesses == over.get("numprocesses"), over
    paths = _config()
    paths.args_source = pytest.Config.ArgsSource.ARGS          # python -m pytest tests/unit/test_x.py
    workers.choose_workers(paths)
    assert paths.option.numprocesses is None
    worker = _config()
    worker.workerinput = {"workerid": "gw0"}                    # a worker keeps what the controller chose
    workers.choose_workers(worker)
    assert worker.option.numprocesses is None
    no_xdist = types.SimpleNamespace(option=types.SimpleNamespace(dist="no"),
                                     args_source=pytest.Config.ArgsSource.TESTPATHS)
    workers.choose_workers(no_xdist)                             # -p no:xdist: no -n option at all
    assert not hasattr(no_xdist.option, "numprocesses")
    monkeypatch.setattr(workers.os, "cpu_count", lambda: 1)
    one = _config()
    workers.choose_workers(one)
    assert one.option.numprocesses is None


class _Node:
    """A fake xdist worker: records the tests it is sent, in one log shared by all."""

    def __init__(self, name, log):
        self.name, self.log, self.shutting_down = name, log, False
        self.gateway = types.SimpleNamespace(id=name)

    def send_runtest_some(self, indices):
        self.log.append((self.name, list(indices)))

    def shutdown(self):
        self.shutting_down = True


@pytest.mark.skipif(workers.LoadScopeScheduling is None, reason="pytest-xdist is not installed")
def test_the_first_worker_gets_every_firmware_test_in_order_and_the_units_go_out_in_rank_order():
    # (the mixer module is the largest: xdist's own order would hand it out first)
    collection = [OTHER[6], FW[0], *OTHER[:4], FW[1], OTHER[4], OTHER[5], OTHER[7], FW[2]]
    cfg = types.SimpleNamespace(getvalue=lambda name: ["2*popen"] if name == "tx" else None,
                                option=types.SimpleNamespace(loadscopereorder=True))
    sched = workers.FirmwareFirstScheduling(cfg)
    log = []
    a, b = _Node("gw0", log), _Node("gw1", log)
    for n in (a, b):
        sched.add_node(n)
        sched.add_node_collection(n, collection)
    sched.schedule()
    # the rest goes out as the workers finish tests
    while sched.workqueue:
        name, batch = next((nm, bt) for nm, bt in reversed(log) if nm == "gw1")
        for i in batch:
            sched.mark_test_complete(b, i)
    sent = [(name, [collection[i] for i in batch]) for name, batch in log]
    assert sent[0] == ("gw0", FW)                          # the whole firmware unit, in collection order, first
    assert all(not workers.is_firmware(n) for _, batch in sent[1:] for n in batch)
    units = [workers.unit_of(batch[0]) for _, batch in sent[1:]]
    assert units == ["tests/integration/test_companion.py", "tests/campaign/damaged_logs_test.py",
                     "tests/sitl/test_autopilot.py", "tests/unit/test_mixer.py", "tests/unit/test_config.py"]
    assert sent[4][1] == OTHER[:4]                         # a module's tests go out together
    assert not sched.tests_finished                        # the firmware unit is still running


def test_a_worker_lowers_its_priority_once_before_its_first_unit_test(monkeypatch):
    calls = []
    monkeypatch.setattr(workers.os, "nice", lambda inc: calls.append(inc))
    monkeypatch.setattr(workers, "COMPUTE_NICE", 10)
    cfg = types.SimpleNamespace(workerinput={"workerid": "gw0"})
    item = lambda nodeid: types.SimpleNamespace(config=cfg, nodeid=nodeid)  # noqa: E731
    for nodeid in FW + OTHER[5:]:
        workers.lower_priority_for(item(nodeid))
    assert calls == []                         # firmware flights and wall-clock modules keep the priority
    workers.lower_priority_for(item(OTHER[0]))
    workers.lower_priority_for(item(OTHER[4]))
    assert calls == [10]                       # before the first unit test, once
    serial = types.SimpleNamespace()           # not a worker: never
    workers.lower_priority_for(types.SimpleNamespace(config=serial, nodeid=OTHER[0]))
    assert calls == [10]


def test_the_directories_that_lower_the_priority_go_out_last():
    last = max(workers.unit_rank(d + "test_x.py", 1) for d in workers.ORDER if not d.startswith(workers.NICE_DIRS))
    assert all(workers.unit_rank(d + "test_x.py", 1000) > last for d in workers.NICE_DIRS)
