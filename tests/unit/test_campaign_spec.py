"""Campaign files and the one-line form (flightctl.campaign.spec): validated like the params, one line each."""

import math
from pathlib import Path

import pytest

from flightctl.campaign.spec import (CampaignError, campaign_from_options, expand, load_campaign, run_key,
                                     wind_overrides)
from flightctl.config import load_config, with_overrides

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "params" / "campaigns").glob("*.yaml"))


def _write(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_the_examples_load_and_their_overrides_are_valid_params(path):
    c = load_campaign(path)
    cfg = load_config()
    runs = expand(c)
    assert len(runs) == c.n_runs > 0
    from flightctl.campaign.runner import _overrides

    for spec in {(r["config"], r["wind"], r["noise_scale"]): r for r in runs}.values():
        with_overrides(cfg, list(_overrides(spec)))


def test_the_examples_are_package_data():
    assert '"campaigns/*.yaml"' in (ROOT / "setup.py").read_text()


@pytest.mark.parametrize("text,key,expected", [
    ("kind: study\n", "campaign.seeds", "missing"),
    ("kind: race\nseeds: 1-2\n", "campaign.kind", "expected one of 'study', 'flight', 'firmware', got 'race'"),
    ("kind: study\nseeds: 8-1\n", "campaign.seeds", "ends before it starts"),
    ("kind: study\nseeds: 1-2\nwind: [none, gale]\n", "campaign.wind[1]", "expected none, constant[:SPEED]"),
    ("kind: study\nseeds: 1-2\nwind: 'gust:fast'\n", "campaign.wind", "gust[:SPEED]"),
    ("kind: study\nseeds: 1-2\nmass_scale: [1.0, heavy]\n", "campaign.mass_scale[1]", "got 'heavy' (str)"),
    ("kind: study\nseeds: 1-2\nmass_scale: 0\n", "campaign.mass_scale", "within [0.1, 10.0]"),
    ("kind: study\nseeds: 1-2\nconfigs: [kf_fast]\n", "campaign.configs[0]", "expected one of raw_sign"),
    ("kind: flight\nseeds: 1-2\nconfigs: [raw_sat]\n", "campaign.configs[0]", "a flight's estimator"),
    ("kind: flight\nseeds: 1-2\nmass_scale: [1.2]\n", "campaign.mass_scale", "no mass mismatch"),
    ("kind: study\nseeds: 1-2\nspeed: 3\n", "campaign.speed", "unknown key"),
    ("kind: study\nseeds: 1-2\nbatch: 0\n", "campaign.batch", "within [1, 10000]"),
    ("kind: study\nseeds: 1-2\nduration_s: -1\n", "campaign.duration_s", "within (0, 600]"),
    ("kind: flight\nseeds: 1-2\nduration_s: 5\n", "campaign.duration_s", "whole mission"),
    ("- 1\n- 2\n", "campaign", "expected a mapping"),
])
def test_a_bad_file_names_the_file_the_key_and_what_was_expected(tmp_path, text, key, expected):
    p = _write(tmp_path, text)
    with pytest.raises(CampaignError) as exc:
        load_campaign(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}: key '{key}': ")
    assert expected in msg
    assert "\n" not in msg


def test_yaml_syntax_and_missing_file(tmp_path):
    with pytest.raises(CampaignError, match=r"c\.yaml:\d+:\d+: key 'campaign': YAML syntax error"):
        load_campaign(_write(tmp_path, "kind: study\nseeds: [1, 2\n"))
    with pytest.raises(CampaignError, match="campaign file not found"):
        load_campaign(tmp_path / "nope.yaml")


def test_the_one_line_form_is_the_matrix_of_its_lists():
    c = campaign_from_options("study", "1-10", wind="gust:4", mass_scale="0.8,1.0,1.2")
    runs = expand(c)
    assert c.n_runs == len(runs) == 30
    assert {r["mass_scale"] for r in runs} == {0.8, 1.0, 1.2}
    assert {r["wind"] for r in runs} == {"gust:4"}
    assert sorted({r["seed"] for r in runs}) == list(range(1, 11))
    with pytest.raises(CampaignError, match=r"^--mass-scale 'heavy': expected comma-separated numbers"):
        campaign_from_options("study", "1-10", mass_scale="heavy")
    with pytest.raises(CampaignError, match=r"^option '--wind\[0\]'"):
        campaign_from_options("study", "1-10", wind="gale")


def test_wind_entries_become_params_overrides():
    assert wind_overrides("none") == ["sim.wind.kind=none"]
    assert wind_overrides("gust") == ["sim.wind.kind=gust"]         # the params' own gust
    kind, peak = wind_overrides("gust:4")
    assert kind == "sim.wind.kind=gust"
    cfg = with_overrides(load_config(), wind_overrides("gust:4"))
    assert math.hypot(*cfg.sim.wind.gust_peak_ned_m_s) == pytest.approx(4.0)
    assert with_overrides(load_config(), wind_overrides("turbulence:1.5")).sim.wind.turbulence_intensity_m_s == 1.5
    assert math.hypot(*with_overrides(load_config(), wind_overrides("constant:3")).sim.wind.mean_ned_m_s) == \
        pytest.approx(3.0)


def test_a_run_key_changes_with_the_spec_the_params_and_the_code():
    spec = expand(campaign_from_options("study", "1"))[0]
    k = run_key(spec, "p", "c")
    assert k == run_key(dict(spec), "p", "c")
    assert k != run_key({**spec, "seed": 2}, "p", "c")
    assert k != run_key(spec, "p2", "c")
    assert k != run_key(spec, "p", "c2")


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    from flightctl.cli import main

    bad = _write(tmp_path, "kind: study\nseeds: 1-2\nwind: gale\n")
    for argv, expected in (([str(bad)], f"{bad}: key 'campaign.wind'"),
                           ([], "give a campaign file, or at least --seeds"),
                           ([str(bad), "--wind", "none"], "not both"),
                           ([str(ROOT / "params/campaigns/smoke.yaml"), "--seeds", "3-1"], "ends before it starts"),
                           (["--seeds", "1-2", "--workers", "-1"], "--workers -1"),
                           (["--seeds", "1-2", "--set", "sim.wind.kind=gale"], "sim.wind.kind")):
        code = main(["campaign", *argv, "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == 2, (argv, err)
        assert expected in err
        assert len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "o" / "runs.parquet").exists()
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "runs.parquet").write_text("not parquet")
    assert main(["campaign", "--seeds", "1", "--workers", "0", "--out", str(tmp_path / "junk")]) == 2
    err = capsys.readouterr().err
    assert "cannot read the results table" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "file").write_text("")
    assert main(["campaign", "--seeds", "1", "--out", str(tmp_path / "file")]) == 2
    assert "is a file" in capsys.readouterr().err


def test_a_bare_name_is_an_installed_example(tmp_path, monkeypatch):
    from flightctl.campaign.cli import resolve_campaign_file

    monkeypatch.chdir(tmp_path)
    assert resolve_campaign_file(Path("smoke")).read_text() == (ROOT / "params/campaigns/smoke.yaml").read_text()
    assert resolve_campaign_file(Path("nominal.yaml")).name == "nominal.yaml"
    assert resolve_campaign_file(Path("nope")) == Path("nope")              # missing: its own error follows
    (tmp_path / "smoke").write_text("kind: study\nseeds: 1\n")            # a file of that name wins
    assert resolve_campaign_file(Path("smoke")) == Path("smoke")


def test_link_entries_are_canonical_and_become_the_sitls_fault_overrides(tmp_path):
    from flightctl.campaign.spec import link_has_outage, link_overrides, parse_link

    text = parse_link({"loss": 0.1, "jitter_s": 0.01, "latency_s": 0.02})
    assert text == parse_link("latency_s=0.02,jitter_s=0.01,loss=0.1") == "latency_s=0.02,jitter_s=0.01,loss=0.1"
    # 20 ms +- 10 ms: the SITL delays by latency_s + U(0, jitter_s), so 10 ms + U(0, 20 ms)
    assert link_overrides(text) == ["sitl.faults.latency_s=0.01", "sitl.faults.jitter_s=0.02",
                                    "sitl.faults.uplink_loss=0.1", "sitl.faults.downlink_loss=0.1"]
    out = parse_link({"outage": [8, 1.5]})
    assert out == parse_link("outage=8:1.5") == "outage=8.0:1.5"
    assert link_overrides(out) == ["sitl.faults.blackout_start_s=8.0", "sitl.faults.blackout_duration_s=1.5"]
    assert link_has_outage(out) and not link_has_outage(text) and not link_has_outage("none")
    assert link_overrides("none") == link_overrides("virtual") == []
    for bad in ("gale", {"loss": 1.5}, {"latency_s": 0.01, "jitter_s": 0.02}, {"outage": [1]}, "loss=x", {}):
        with pytest.raises(ValueError, match="expected none, virtual"):
            parse_link(bad)
    c = load_campaign(_write(tmp_path, "kind: flight\nseeds: 1-3\nlink: [none, {latency_s: 0.02, loss: 0.1}]\n"))
    assert c.link == ("none", "latency_s=0.02,loss=0.1") and c.n_runs == 6
    assert [r["link"] for r in expand(c)] == ["none"] * 3 + ["latency_s=0.02,loss=0.1"] * 3
    with pytest.raises(CampaignError, match=r"key 'campaign.link': link faults apply to flights"):
        load_campaign(_write(tmp_path, "kind: study\nseeds: 1\nlink: {loss: 0.1}\n"))
    with pytest.raises(CampaignError, match=r"key 'campaign.link\[1\]': expected none, virtual"):
        load_campaign(_write(tmp_path, "kind: flight\nseeds: 1\nlink: [none, {loss: 2}]\n"))
    one = campaign_from_options("flight", "1", link="virtual;latency_s=0.02,jitter_s=0.01,loss=0.1")
    assert one.link == ("virtual", "latency_s=0.02,jitter_s=0.01,loss=0.1")


def test_a_firmware_campaign_without_firmware_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    from flightctl.cli import main

    for var in ("FLIGHTCTL_PX4_BIN", "FLIGHTCTL_PX4_ETC", "FLIGHTCTL_FIRMWARE_DIR"):
        monkeypatch.delenv(var, raising=False)
    code = main(["campaign", "--kind", "firmware", "--seeds", "1-2", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "no build was found: set FLIGHTCTL_FIRMWARE_DIR" in err
    assert not (tmp_path / "o").exists()
    monkeypatch.setenv("FLIGHTCTL_FIRMWARE_DIR", str(tmp_path))          # a folder without px4-sih
    assert main(["campaign", "--kind", "firmware", "--seeds", "1", "--out", str(tmp_path / "o")]) == 2
    assert "no build was found" in capsys.readouterr().err


@pytest.mark.parametrize("text,key,expected", [
    ("kind: firmware\nseeds: 1\nwind: gust:4\n", "campaign.wind", "PX4 SIH's own vehicle"),
    ("kind: firmware\nseeds: 1\nmass_scale: 1.2\n", "campaign.mass_scale", "expected 1.0"),
    ("kind: firmware\nseeds: 1\nlink: {loss: 0.1}\n", "campaign.link", "over a clean link"),
    ("kind: firmware\nseeds: 1\nconfigs: raw_sat\n", "campaign.configs", "a flight's estimator"),
    ("kind: firmware\nseeds: 1\nduration_s: 5\n", "campaign.duration_s", "whole mission"),
])
def test_a_firmware_campaign_flies_px4_sihs_own_vehicle(tmp_path, text, key, expected):
    p = _write(tmp_path, text)
    with pytest.raises(CampaignError) as exc:
        load_campaign(p)
    assert str(exc.value).startswith(f"{p}: key '{key}': ") and expected in str(exc.value)
    assert load_campaign(_write(tmp_path, "kind: firmware\nseeds: 1-2\nconfigs: [kf_sat, kf_sta]\n")).n_runs == 4
