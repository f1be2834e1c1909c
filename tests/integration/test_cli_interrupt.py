"""Ctrl-C in ``flightctl study`` and ``flightctl replay``: a clean stop with exit code 130, what is complete
kept, what is partial marked as such, no traceback.

The in-process cases raise KeyboardInterrupt at a chosen point of the work (where Ctrl-C would land), so they
are deterministic; one case sends a real SIGINT to a study in a subprocess.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightctl.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _interrupt_on_call(monkeypatch, owner, name, n, before=None):
    """Make ``owner.name`` raise KeyboardInterrupt on its n-th call (the earlier calls run as usual)."""
    real = getattr(owner, name)
    calls = []

    def wrapped(*a, **k):
        calls.append(1)
        if len(calls) == n:
            if before is not None:
                before(*a, **k)
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(owner, name, wrapped)
    return calls


def test_study_interrupted_keeps_the_complete_configurations(monkeypatch, capsys, tmp_path):
    import flightctl.study as study

    _interrupt_on_call(monkeypatch, study, "simulate", 3)
    out = tmp_path / "m.json"
    rc = main(["study", "--configs", "raw_sign,kf_sat,kf_sta", "--duration", "10", "--json", str(out)])
    cap = capsys.readouterr()
    assert rc == 130
    assert "Traceback" not in cap.err and "interrupted after 2 of 3 runs" in cap.err
    assert not out.exists()                                   # the requested file would claim a whole study
    part = json.loads((tmp_path / "m.partial.json").read_text())
    assert part["partial"] is True and part["configs_requested"] == ["raw_sign", "kf_sat", "kf_sta"]
    assert sorted(part["results"]) == ["kf_sat", "raw_sign"]
    assert part["results"]["kf_sat"]["rms_ss_m"]["alt"] is not None
    assert "m.partial.json (marked partial)" in cap.err
    assert "kf_sat" in cap.out and "kf_sta" not in cap.out    # the table of what completed


def test_study_interrupted_while_writing_figures_keeps_the_complete_ones(monkeypatch, capsys, tmp_path):
    import flightctl.plots as plots

    def truncated(results, path, *a, **k):
        path.write_bytes(b"\x89PNG")                            # what an interrupted write leaves

    _interrupt_on_call(monkeypatch, plots, "_study_timeseries", 3, before=truncated)
    out = tmp_path / "figs"
    rc = main(["study", "--configs", "raw_sign,kf_sat", "--duration", "10", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 130 and "Traceback" not in cap.err
    assert sorted(p.name for p in out.iterdir()) == list(plots.STUDY_FIGURES[:3])
    assert f"3 of {len(plots.STUDY_FIGURES)} figures written to {out} (complete)" in cap.err
    for p in out.iterdir():                                     # each kept figure is a whole PNG
        assert p.read_bytes()[-8:] == b"IEND\xaeB`\x82"


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A short lockstep flight's records (flight.tlog, flight.meta.json)."""
    rec = tmp_path_factory.mktemp("rec")
    assert main(["--in-process", "--profile", "short", "--record", str(rec), "-q"]) == 0
    return rec


def test_replay_progress_lines_when_not_a_terminal(monkeypatch, capsys, recording, tmp_path):
    import flightctl.cli as cli

    monkeypatch.setattr(cli, "REPLAY_PROGRESS_DELAY_S", 0.0)
    assert main(["replay", str(recording / "flight.tlog"), "--out", str(tmp_path / "o")]) == 0
    cap = capsys.readouterr()
    last = [ln for ln in cap.err.splitlines() if ln.startswith("replay: ")][-1]
    done, total = last.split()[1].split("/")
    assert done == total and int(total) > 1000 and "items" in last
    assert f"replayed as lockstep ({total} items" in cap.out


def test_replay_interrupted_marks_its_table_partial(monkeypatch, capsys, recording, tmp_path):
    rec = recording
    capsys.readouterr()
    from flightctl.session.records import FlightRecord

    # the 200th mission tick's record raises: its row is never written, the 199 before it are
    _interrupt_on_call(monkeypatch, FlightRecord, "add", 200)
    out = tmp_path / "replay"
    rc = main(["replay", str(rec / "flight.tlog"), "--out", str(out), "--json", str(tmp_path / "r.json")])
    cap = capsys.readouterr()
    assert rc == 130 and "Traceback" not in cap.err
    assert not (out / "replay.csv").exists()
    part = out / "replay.partial.csv"
    rows = part.read_text().splitlines()
    assert len(rows) - 1 == 199                                  # the ticks before the interrupt, header first
    assert f"(199 ticks) is in {part} (partial" in cap.err
    assert not (tmp_path / "r.json").exists()


def _signal_after(args, cwd, marker, sig, wait_s=180.0, settle_s=0.0):
    """Run ``python -m flightctl ARGS`` in ``cwd``, send it ``sig`` once a line of its output contains ``marker``
    (and ``settle_s`` later); return (exit code, its whole output, stdout and stderr together). Killed at the
    end if still running.

    A shell starts a background job (`pytest … &`) with SIGINT ignored, and a Python child then keeps it
    ignored, as a background job should: these tests are about Ctrl-C, so the child starts with the default
    disposition whatever the suite inherited."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "flightctl", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + wait_s
        seen = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            seen.append(line)
            if marker in line or not line:
                break
        assert marker in seen[-1], "".join(seen)
        time.sleep(settle_s)
        proc.send_signal(sig)
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, "".join(seen) + rest


def test_sigint_stops_a_study_cleanly(tmp_path):
    out = tmp_path / "m.json"
    rc, text = _signal_after(["study", "--json", str(out)], tmp_path, "study: 1/5 runs", signal.SIGINT)
    assert rc == 130, text
    assert "Traceback" not in text and "interrupted after" in text
    part = json.loads((tmp_path / "m.partial.json").read_text())
    assert part["partial"] is True and 1 <= len(part["results"]) < 5
    assert not out.exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_a_serial_flight_campaign_and_keeps_only_finished_runs(tmp_path, sig):
    """Ctrl-C (or SIGTERM) during a serial campaign's lockstep flight stops the campaign (exit 130). The flight
    it cut short is not a result: it is not in the table (before the fix it went in, "operator stop: landing",
    and the campaign flew on to the next seed); the runs that finished are."""
    from flightctl.campaign.table import read_table

    out = tmp_path / "c"
    # (1 s after the first run: into the second flight, a lockstep flight taking a few seconds)
    rc, text = _signal_after(["campaign", "--kind", "flight", "--seeds", "1-4", "--workers", "0", "--out", str(out),
                              "--no-figures"], tmp_path, "1/4 runs", sig, wait_s=240.0, settle_s=1.0)
    assert rc == 130, text[-3000:]
    assert "Traceback" not in text and "interrupted" in text
    rows = read_table(out / "runs.parquet").to_dict("records")
    assert 1 <= len(rows) < 4, text[-3000:]
    for r in rows:                       # only flights that finished: none cut short by the signal
        assert r["completed"] and "operator stop" not in str(r["message"]), (r["spec.seed"], r["message"])
