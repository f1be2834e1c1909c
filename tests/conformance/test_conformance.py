"""Conformance of the bundled imitation to real firmware: one probe (tests/conformance/probe.py), run
unchanged against ``python -m sitl`` and against PX4 SIH / ArduCopter SITL, and its facts compared.

The test fails on a difference that is not in ``accepted/<personality>.yaml``, on a listed difference whose
values changed, and on a listed difference that is gone (a stale entry: delete it). Without a firmware
build the firmware comparison skips with the harness's reason; the probe of the imitation still runs
(a probe that breaks on the imitation fails here).

Per personality: the firmware is started first (PX4 SIH afresh; ArduCopter is the session's shared instance,
tests/firmware/shared.py, which needs about 40 s before it can arm the first time: it is started when PX4's probe
starts, so that it boots meanwhile), and the imitation is probed in a subprocess while the firmware boots and is
probed. Each probe takes about a minute of real time.
"""

from __future__ import annotations

import time

import pytest

from tests.conformance import diff, targets
from tests.conformance.probe import band, probe, rate_band

PERSONALITIES = ("px4", "ardupilot")


# ---- the comparison logic (pure, fast) ---------------------------------------------------------------
IMIT = {"stream.ALTITUDE.at_50hz.ack": "ACCEPTED", "heartbeat.type": "QUADROTOR", "param.X.type": "INT32"}
FW = {"stream.ALTITUDE.at_50hz.ack": "DENIED", "heartbeat.type": "QUADROTOR", "param.X.type": "INT16"}
ACC = {"param.X.type": {"imitation": "INT32", "firmware": "INT16", "reason": "r"},
       "stream.ALTITUDE.at_50hz.ack": {"imitation": "ACCEPTED", "firmware": "DENIED", "reason": "r"}}


def test_accepted_differences_pass():
    assert diff.check(IMIT, FW, ACC) == []


def test_a_new_difference_fails():
    fw = dict(FW, **{"heartbeat.type": "HEXAROTOR"})
    problems = diff.check(IMIT, fw, ACC)
    assert len(problems) == 1 and problems[0].startswith("new difference heartbeat.type:"), problems
    assert "'QUADROTOR'" in problems[0] and "'HEXAROTOR'" in problems[0]


def test_a_fact_missing_on_one_side_is_a_difference():
    imit = dict(IMIT, **{"default_stream.ODOMETRY": "25-40Hz"})
    problems = diff.check(imit, FW, ACC)
    assert problems == ["new difference default_stream.ODOMETRY: imitation '25-40Hz', firmware 'absent' "
                        "(fix the imitation, or add it to the accepted list with a reason)"]


def test_a_fixed_difference_makes_its_entry_stale():
    imit = dict(IMIT, **{"param.X.type": "INT16"})
    problems = diff.check(imit, FW, ACC)
    assert problems == ["stale entry param.X.type: both give 'INT16' now; remove it from the accepted list"]


def test_a_changed_difference_fails():
    imit = dict(IMIT, **{"param.X.type": "REAL32"})
    problems = diff.check(imit, FW, ACC)
    assert len(problems) == 1 and problems[0].startswith("changed difference param.X.type"), problems


def test_an_entry_needs_a_reason():
    acc = dict(ACC, **{"param.X.type": {"imitation": "INT32", "firmware": "INT16", "reason": " "}})
    assert diff.check(IMIT, FW, acc) == ["entry param.X.type has no reason"]


def test_bands():
    assert rate_band(0, 0.0) == "absent" and rate_band(3, 2.0) == "slow"
    assert rate_band(301, 2.4) == "110-160Hz"           # 125 Hz
    assert rate_band(401, 2.0) == "160-260Hz"           # 200 Hz
    assert rate_band(11, 10.0) == "0.7-1.5Hz"
    assert band(None, (1, 2), "s") == "none" and band(0.5, (1, 2), "s") == "<1s" and band(3, (1, 2), "s") == ">2s"


@pytest.mark.parametrize("personality", PERSONALITIES)
def test_accepted_file_is_well_formed_and_sorted(personality):
    path = diff.ACCEPTED_DIR / f"{personality}.yaml"
    acc = diff.load_accepted(path)
    assert list(acc) == sorted(acc), f"{path}: keep the entries sorted by key"
    for key, entry in acc.items():
        assert set(entry) == {"imitation", "firmware", "reason"}, (key, entry)
        assert str(entry["reason"]).strip() and entry["reason"] != "TODO", key
        assert entry["imitation"] != entry["firmware"], key


# ---- the probes --------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=PERSONALITIES)
def probed(request, tmp_path_factory, arducopter_pool):
    """(personality, imitation facts, firmware facts or None with the skip reason). The firmware is
    started before the imitation's probe, so that it boots while the imitation is probed: PX4 SIH afresh
    (about 5 s), ArduCopter as the session's shared instance (tests/firmware/shared.py: about 40 s to boot;
    lent disarmed on the pad, in its boot mode, with its boot parameters and SERIAL0's boot streams)."""
    personality = request.param
    tmp = tmp_path_factory.mktemp(f"conformance-{personality}")
    shared = arducopter_pool if personality == "ardupilot" else None
    build = targets.find_build(personality) if personality == "px4" else None
    fw = None
    if arducopter_pool is not None and personality == "px4" and _arducopter_leased_later(request.session):
        # the shared ArduCopter boots (about 40 s to armable) while PX4 is probed, not after
        arducopter_pool.start()
    try:
        if shared is not None:
            shared.start()
        elif build is not None:
            fw = targets.start_firmware(personality, build, tmp / "firmware")
            started = time.monotonic()
        with targets.imitation(personality, tmp / "sitl.log") as sim:
            # the imitation's probe runs in its own process meanwhile (the two sessions are independent)
            background = targets.BackgroundProbe(sim.url, personality, tmp / "imitation.json", tmp / "imitation.log")
            try:
                firmware_facts, reason = None, harness_reason(personality)
                if shared is not None:
                    firmware_facts = probe(shared.lease().url, personality)
                elif fw is not None:
                    targets.wait_ready(fw, started)
                    firmware_facts = probe(fw.url, personality)
                imitation_facts = background.result()
            finally:
                background.stop()
        yield personality, imitation_facts, firmware_facts, reason
    finally:
        if fw is not None:
            fw.stop()
            assert not fw.alive()


def _arducopter_leased_later(session) -> bool:
    """Whether a selected test leases the shared ArduCopter: the ArduPilot probe, or a test with the
    ``arducopter`` fixture."""
    for item in session.items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        if params.get("probed") == "ardupilot" or "arducopter" in getattr(item, "fixturenames", ()):
            return True
    return False


def harness_reason(personality: str) -> str:
    from tests.firmware import harness

    return harness.missing_reason(targets.KINDS[personality])


def test_imitation_probe_runs_to_the_end(probed):
    """The probe flew the whole session on the imitation (a broken step would leave its facts out)."""
    personality, imit, _, _ = probed
    for key in ("arming.ack", "takeoff.ack", "land.ack", "land.landed_states", "statustext.gcs_link",
                "setpoint.SET_ATTITUDE_TARGET.type_mask_128"):
        assert key in imit, (key, sorted(imit))
    assert imit["arming.ack"] == "ACCEPTED" and imit["land.landed_states"].endswith("ON_GROUND")


def test_imitation_conforms_to_firmware(probed):
    personality, imit, fw, reason = probed
    if fw is None:
        pytest.skip(reason)
    accepted = diff.load_accepted(diff.ACCEPTED_DIR / f"{personality}.yaml")
    problems = diff.check(imit, fw, accepted)
    assert problems == [], (f"{personality}: {len(problems)} problem(s) against "
                            f"tests/conformance/accepted/{personality}.yaml:\n" + "\n".join(problems))


# ---- the probe's command line ------------------------------------------------------------------------
def _cli(*args, timeout_s=30):
    import subprocess
    import sys

    from tests.firmware import harness

    return subprocess.run([sys.executable, "-m", "tests.conformance.probe", *args], capture_output=True, text=True,
                          timeout=timeout_s, cwd=harness.REPO)


def test_cli_refuses_an_unwritable_output_path_before_connecting(tmp_path):
    r = _cli("--connect", "udpin:127.0.0.1:9", "--autopilot", "px4", "--json", str(tmp_path / "no" / "x.json"))
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "cannot write" in r.stderr and "Traceback" not in r.stderr


def test_cli_without_an_autopilot_says_so_in_one_line(tmp_path):
    port = targets.free_port()
    r = _cli("--connect", f"udpin:127.0.0.1:{port}", "--autopilot", "ardupilot", "--timeout", "1",
             "--json", str(tmp_path / "x.json"))
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip() == f"probe: no autopilot heartbeat on udpin:127.0.0.1:{port} within 1 s"
    assert not (tmp_path / "x.json").exists()


def test_cli_usage_error_is_exit_2():
    r = _cli("--connect", "udpin:127.0.0.1:9", "--autopilot", "betaflight")
    assert r.returncode == 2 and "invalid choice" in r.stderr
