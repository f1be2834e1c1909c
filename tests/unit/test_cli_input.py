"""Bad input on the command line: one line on stderr, exit code 2, no traceback, and nothing run first.

Each case runs ``flightctl.cli.main`` with the work itself (the study's simulation, the flight's connection,
the replay) replaced by a function that fails the test if it is called, so a check that came after the work
would be caught.
"""

from __future__ import annotations

import pytest

from flightctl import api, cli
from flightctl.cli import main


@pytest.fixture
def no_work(monkeypatch):
    """The study, the flight and the replay must not start."""
    def forbidden(*a, **k):
        raise AssertionError("the work started before the input was checked")

    import flightctl.replay.run as replay_run
    import flightctl.study as study

    monkeypatch.setattr(study, "simulate", forbidden)
    monkeypatch.setattr(api, "connect", forbidden)
    monkeypatch.setattr(replay_run, "replay_file", forbidden)


def _one_line_rc2(capsys, argv, *needles):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("argv, needles", [
    (["study", "--configs", "kf_sat,bogus"], ("unknown configuration 'bogus'", "kf_sat")),
    (["study", "--seeds", "8-1"], ("8-1", "ends before it starts", "1-8")),
    (["study", "--seeds", "abc"], ("'abc'", "not a seed")),
    (["study", "--seeds", "1-x"], ("not a seed",)),
    (["study", "--seed", "-3"], ("--seed -3", ">= 0")),
    (["--rate", "0"], ("--rate 0", "> 0")),
    (["--rate", "-5"], ("--rate -5", "> 0")),
    (["--rate", "100000"], ("--rate 100000", "physics rate", "1000 Hz")),
    (["--rate", "300"], ("--rate 300", "whole number")),
    (["--rate", "nan"], ("--rate nan",)),
    (["--profile", "nosuch"], ("unknown mission profile 'nosuch'", "'paper'")),
    (["--in-process", "--dry-run"], ("--dry-run",)),
    (["--geofence-alt", "-1"], ("geofence",)),
])
def test_bad_option_is_one_line_exit_2_before_any_work(no_work, capsys, argv, needles):
    _one_line_rc2(capsys, argv, *needles)


def test_output_paths_are_checked_before_the_work(no_work, capsys, tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    a_dir = tmp_path / "a_dir"
    a_dir.mkdir()
    _one_line_rc2(capsys, ["study", "--out", str(a_file)], "--out", "is a file")
    _one_line_rc2(capsys, ["study", "--json", str(a_dir)], "--json", "is a directory")
    _one_line_rc2(capsys, ["study", "--json", str(a_file / "x.json")], "--json", "is a file, not a directory")
    _one_line_rc2(capsys, ["--json", str(a_dir)], "--json", "is a directory")
    _one_line_rc2(capsys, ["--record", str(a_file)], "--record", "is a file")
    _one_line_rc2(capsys, ["replay", str(a_file), "--json", str(a_dir)], "--json", "is a directory")
    _one_line_rc2(capsys, ["replay", str(a_file), "--out", str(a_file)], "--out", "is a file")
    _one_line_rc2(capsys, ["replay", str(tmp_path / "missing.tlog")], "no such file")
    _one_line_rc2(capsys, ["replay", str(a_file), "--rate", "0"], "--rate 0")
    _one_line_rc2(capsys, ["replay", str(a_file), "--profile", "nosuch"], "unknown mission profile")
    _one_line_rc2(capsys, ["plot", str(a_file), "--out", str(a_file)], "--out", "is a file")


def test_bad_params_are_one_line_exit_2(no_work, capsys):
    _one_line_rc2(capsys, ["--set", "vehicle.mass_kg=heavy"], "parameter error", "vehicle.mass_kg")
    _one_line_rc2(capsys, ["study", "--set", "vehicle.mass_kg=heavy"], "parameter error")
    _one_line_rc2(capsys, ["params", "--set", "nosection.x=1"], "parameter error")


def test_unknown_subcommand_says_invalid_choice_and_suggests(capsys):
    assert main(["stduy"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'stduy'" in err and "did you mean 'study'?" in err
    assert "unrecognized arguments" not in err and "Traceback" not in err
    assert main(["zzzz"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'zzzz'" in err and "did you mean" not in err


def test_top_level_help_lists_every_command_and_the_exit_codes(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in ("study", "replay", "plot", "sitl", "params"):
        assert f"flightctl {name}" in out, name
    for opt in ("--version", "-v, --verbose", "-q, --quiet", "--params DIR", "--params-file", "--set KEY=VALUE",
                "FLIGHTCTL_PARAMS"):
        assert opt in out, opt
    assert "130 interrupted" in out


def test_version(capsys):
    import flightctl

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"flightctl {flightctl.__version__}"


def test_verbose_and_quiet_exclude_each_other(capsys):
    with pytest.raises(SystemExit) as e:
        main(["-v", "-q"])
    assert e.value.code == 2


def test_params_command_prints_values_units_ranges_and_sources(capsys):
    assert main(["params", "vehicle", "--set", "vehicle.mass_kg=1.7"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("vehicle.mass_kg "))
    assert line.split()[:3] == ["vehicle.mass_kg", "1.7", "kg"] and "within [0.05, 100]" in line
    assert "total mass" in line
    assert out.splitlines()[0].startswith("# ") and out.splitlines()[0].endswith("vehicle.yaml")
    assert not any(ln.startswith("controller.") for ln in out.splitlines())
    assert main(["params", "controller.switching"]) == 0
    out = capsys.readouterr().out
    assert "one of 'sign', 'sat', 'super_twisting'" in out
    assert main(["params", "nosuch"]) == 2


def test_params_command_covers_every_leaf():
    from flightctl.config import describe_params, load_config, to_dict

    cfg = load_config()
    rows = describe_params(cfg)

    def leaves(d, key):
        if isinstance(d, dict):
            for k, v in d.items():
                yield from leaves(v, f"{key}.{k}" if key else k)
        elif isinstance(d, list) and d and isinstance(d[0], dict):
            for i, v in enumerate(d):
                yield from leaves(v, f"{key}[{i}]")
        else:
            yield key

    assert [r.key for r in rows] == list(leaves(to_dict(cfg), ""))
    assert all(r.doc for r in rows)


def test_rate_is_one_value(tmp_path):
    """--rate becomes sim.control_rate_hz: the params the companion and the controller read."""
    p = api.load_params(rate_hz=100)
    assert p.cfg.sim.control_rate_hz == 100.0 and p.overrides[-1] == "sim.control_rate_hz=100.0"
    assert api.load_params().cfg.sim.control_rate_hz == 200.0
    with pytest.raises(api.UsageError):
        api.load_params(rate_hz=333)


def test_the_cli_flies_through_the_api():
    """No second copy of the flight logic: cli builds no Companion itself."""
    import inspect

    src = inspect.getsource(cli)
    assert "Companion(" not in src and "CompanionOptions(" not in src and "start_in_process" not in src
    assert "api.connect(" in src and ".flight(" in src
