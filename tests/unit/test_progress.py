"""Progress (flightctl.io.progress): plain lines off a terminal, a tqdm bar on one, and the notice before numba's
first compile."""

from __future__ import annotations

import io

from flightctl.io.progress import NOTICE, Poller, Progress, compile_notice


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_when_not_a_terminal():
    s = io.StringIO()
    with Progress(3, "study", "runs", stream=s) as p:
        for name in ("raw_sign", "kf_sat", "kf_sta"):
            p.update(1, name)
    lines = s.getvalue().splitlines()
    assert [ln.split(" [")[0] for ln in lines] == ["study: 1/3 runs (raw_sign)", "study: 2/3 runs (kf_sat)",
                                                  "study: 3/3 runs (kf_sta)"]
    assert "\r" not in s.getvalue()


def test_plain_lines_are_throttled_but_the_last_is_written():
    s = io.StringIO()
    p = Progress(100, "replay", "items", stream=s, min_interval_s=3600.0)
    for k in range(1, 101):
        p.set(k)
    lines = s.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("replay: 1/100") and lines[-1].startswith("replay: 100/100")


def test_short_work_stays_silent_with_a_delay():
    s = io.StringIO()
    p = Progress(10, "replay", stream=s, delay_s=3600.0)
    for k in range(11):
        p.set(k)
    assert s.getvalue() == ""


def test_quiet_writes_nothing():
    s = _Tty()
    with Progress(2, "study", stream=s, quiet=True) as p:
        p.update(2)
    assert s.getvalue() == ""


def test_a_bar_on_a_terminal():
    s = _Tty()
    with Progress(4, "figures", "figures", stream=s) as p:
        for _ in range(4):
            p.update(1, "fig")
    out = s.getvalue()
    assert "\r" in out and "figures" in out and "4/4" in out and "100%" in out


def test_poller_calls_until_stopped():
    import threading

    hit = threading.Event()
    p = Poller(hit.set, 0.01)
    assert hit.wait(5.0)
    p.stop()


def test_compile_notice_once_before_a_compile_and_not_on_a_cached_kernel():
    from numba import njit

    @njit(cache=False)
    def fresh(x):
        return x + 1

    said = []
    with compile_notice(said.append):
        assert fresh(1) == 2          # compiles now
        assert fresh(1.5) == 2.5      # a second compile: still one notice
    assert said == [NOTICE]
    said.clear()
    with compile_notice(said.append):
        assert fresh(2) == 3          # already compiled: no notice
    assert said == []
    assert "about" in NOTICE and " s " in NOTICE


def test_no_notice_outside_the_block():
    from numba import njit

    said = []
    with compile_notice(said.append):
        pass

    @njit(cache=False)
    def later(x):
        return x * 2

    assert later(2) == 4 and said == []
