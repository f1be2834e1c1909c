"""CI sample of the damaged-log campaign (tests/campaign/damaged_logs.py): every damage kind on every
log format, seeded, a few copies each. Each damaged copy must replay without a traceback, exit as
documented (0 with warnings, 2 when nothing is usable), within the CPU limit and at most twice the
undamaged replay's peak memory."""

from __future__ import annotations

import random

import pytest

from tests.campaign import damaged_logs as dl


def test_damage_is_seeded_and_each_kind_damages():
    data = bytes(range(256)) * 400
    for kind in dl.KINDS:
        a = dl.damage(data, random.Random(7), kind)
        assert a == dl.damage(data, random.Random(7), kind)          # reproducible
        assert a[0] != data and a[1].startswith(kind)
    with pytest.raises(ValueError):
        dl.damage(data, random.Random(1), "nosuch")


def test_a_seeded_sample_of_damaged_logs_ends_as_documented(tmp_path):
    logs = dl.default_logs()
    assert {p.suffix for p in logs} >= {".ulg", ".bin", ".tlog"}
    dl.warm_up(logs)
    res = dl.campaign(logs, len(dl.KINDS), seed=17, work=tmp_path, progress=None, cycle=True, jobs=2)
    summ = dl.summarise(res)
    problems = []
    for name, s in summ.items():
        assert s["baseline_rc"] == 0, name
        for r in res[name]["runs"]:
            if r["traceback"] or r["rc"] not in dl.ALLOWED_RC or r["cpu_s"] > dl.CPU_LIMIT_S:
                problems.append(r)
        if s["memory_ratio_max"] > 2.0:
            problems.append((name, "memory", s["memory_ratio_max"]))
    assert problems == []
    assert sum(s["copies"] for s in summ.values()) == len(logs) * len(dl.KINDS)
    for r in res.values():                                         # every copy once, in order
        assert [x["copy"] for x in r["runs"]] == list(range(len(dl.KINDS)))
        assert [x["damage"].split()[0] for x in r["runs"]] == list(dl.KINDS)
