"""flightctl identify against the bundled SITL in lockstep: it must recover the rate-loop time constant
and the hover thrust the SITL was given (not the defaults, and not the hover parameter it starts from)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from flightctl.cli import main
from flightctl.config import load_config


def test_identify_recovers_the_sitl_vehicle(tmp_path):
    """The SITL flies a vehicle with thrust-to-weight 2.5 (hover thrust 0.40) and a first-order rate loop
    of tau 0.12 s (the PX4 personality's first-order option); identify starts its hold from a wrong hover thrust (0.5) and must measure both."""
    out, js = tmp_path / "vehicle.yaml", tmp_path / "identify.json"
    rc = main(["identify", "--out", str(out), "--json", str(js), "--record", str(tmp_path / "rec"),
               "--hover-prior", "0.5", "--seed", "2",
               "--set", "vehicle.thrust_to_weight=2.5", "--set", "sitl.inner_loops.rate_time_constant_s=0.12",
               "--set", "sitl.px4.rate_model=first_order"])
    s = json.loads(js.read_text())
    assert rc == 0, s
    r = s["result"]
    assert r["completed"] and r["abort"] is None
    assert r["hover_thrust"] == pytest.approx(0.40, abs=0.01)
    assert r["hover_thrust_fit"] == pytest.approx(0.40, abs=0.015)
    assert r["thrust_fit"]["gain"] == pytest.approx(9.81 / 0.40, rel=0.08)      # linear thrust: g / hover
    for axis in ("roll", "pitch"):
        f = r["rate_fits"][axis]
        assert f["tau_s"] == pytest.approx(0.12, rel=0.15), axis
        assert f["delay_s"] < 0.02 and f["gain"] == pytest.approx(1.0, abs=0.08) and f["r2"] > 0.95, axis
    # attitude setpoints: the SITL's attitude loop (MC_ROLL_P K, PX4's default, on the 0.12 s rate loop) is
    # second order, damping 1 / (2 sqrt(K tau)) < 1: its mean response time is 1 / K, and a first-order fit of
    # its overshooting step takes a little longer (tau + delay) with a gain above 1
    k = load_config().sitl.px4.mc_att_p_per_s[0]
    for axis in ("roll", "pitch"):
        f = r["attitude_fits"][axis]
        assert 1.0 / k <= f["tau_s"] + f["delay_s"] <= 1.6 / k, (axis, k, f)
        assert 1.0 <= f["gain"] <= 1.25 and f["r2"] > 0.9, (axis, f)
    assert r["max_tilt_deg"] <= 10.0
    assert 1.0 <= r["alt_range_m"][0] and r["alt_range_m"][1] <= 2.0
    # the file loads as the vehicle section of a later flight, and says what it is
    cfg = load_config(files={"vehicle": out}, overrides=["vehicle.thrust_to_weight=2.5"])
    ident = cfg.vehicle.identification
    assert ident.autopilot == "PX4" and ident.firmware.startswith("bundled SITL")
    assert ident.hover_thrust == pytest.approx(0.40, abs=0.01)
    assert ident.rate_tau_s[0] == pytest.approx(0.12, rel=0.15)
    assert yaml.safe_load(out.read_text())["mass_kg"] == cfg.vehicle.mass_kg
    assert (tmp_path / "rec" / "identify.npz").exists()


def test_identify_refuses_bad_output_paths(tmp_path, capsys):
    assert main(["identify", "--out", str(tmp_path / "nodir" / "v.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["identify", "--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert main(["identify", "--out", str(tmp_path / "v.yaml"), "--max-tilt", "50"]) == 2
    assert "max_tilt_deg" in capsys.readouterr().err


def test_a_flight_says_when_its_vehicle_is_not_identified(tmp_path, capsys):
    """On a live link with the default (paper) vehicle file, one line says the model was not identified
    (here nothing answers, so the flight then fails on the heartbeat wait)."""
    rc = main(["--connect", "udpin:127.0.0.1:0", "--no-record"])
    out = capsys.readouterr().out
    assert rc != 0
    lines = [ln for ln in out.splitlines() if "vehicle model not identified" in ln]
    assert len(lines) == 1 and "vehicle.yaml" in lines[0] and "flightctl identify" in lines[0]


def test_a_limit_aborts_to_the_autopilots_land_and_writes_nothing(tmp_path, capsys):
    """With a 3 deg tilt limit the first roll doublet (about 5 deg) crosses it: identify commands the
    autopilot's land mode, waits for the disarm, exits 3 and writes no vehicle file."""
    out, js = tmp_path / "vehicle.yaml", tmp_path / "identify.json"
    rc = main(["identify", "--out", str(out), "--json", str(js), "--record", str(tmp_path / "rec"), "--max-tilt", "3"])
    s = json.loads(js.read_text())
    assert rc == 3, s
    assert "tilt" in s["result"]["abort"] and not s["result"]["completed"]
    assert not out.exists()
    text = capsys.readouterr().out
    # landed and disarmed as the autopilot's state says (its status texts go to ground-station links only, as
    # on real PX4)
    assert "identify: limit: tilt" in text and "landed and disarmed" in s["flight"]
    # the thrust doublets before the first roll doublet were flown and fitted; the pitch doublets never came
    assert s["result"]["thrust_fit"] is not None and "pitch" not in s["result"]["rate_fits"]


def test_a_flight_takes_the_identified_hover_thrust(tmp_path):
    """A flight with an identified vehicle file uses its measured hover thrust, not the parameter."""
    repo = Path(__file__).resolve().parents[2]
    src = yaml.safe_load((repo / "params" / "vehicles" / "px4-sih-quadx.yaml").read_text())
    src["identification"]["autopilot"] = "PX4"
    src["identification"]["hover_thrust"] = 0.47
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(src))
    out = tmp_path / "summary.json"
    # (with that vehicle's controller: the default law is refused on the rate loop its file says PX4 has, below)
    rc = main(["--params-file", f"vehicle={p}", "--params-file",
               f"controller={repo / 'params' / 'vehicles' / 'px4-sih-quadx-controller.yaml'}", "--no-record",
               "--json", str(out)])
    s = json.loads(out.read_text())
    assert rc == 0, s["message"]
    assert s["thrust_calibration"] == "hover thrust 0.470 (measured in hover)"


def test_rates_output_whose_law_is_unstable_on_the_identified_loop_is_refused_before_arming(tmp_path, capsys):
    """The PX4 SIH vehicle file (its rate loop identified on PX4: 56 ms + 33 ms) flown with the paper vehicle's
    roll law set explicitly (--set wins over the gains flightctl flies PX4's rate loop with): that law is
    unstable on that loop (flightctl.control.loop_margin; real PX4 SIH flipped with it), so the flight is
    refused before arming with one line naming the axis, the law and the loop, exit 2; with attitude output,
    which the mapping does not touch, the same file flies, and so do rates with PX4's rate-loop gains."""
    repo = Path(__file__).resolve().parents[2]
    vehicle = f"vehicle={repo / 'params' / 'vehicles' / 'px4-sih-quadx.yaml'}"
    out = tmp_path / "summary.json"
    paper_roll = ["--set", "controller.axes.roll.lambda_per_s=16", "--set", "controller.axes.roll.k=20",
                  "--set", "controller.axes.roll.boundary_layer=0.3"]
    rc = main(["--params-file", vehicle, *paper_roll, "--no-record", "--json", str(out)])
    s = json.loads(out.read_text())
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if ln.startswith("flightctl: --output rates refused")]
    assert rc == 2 and len(lines) == 1, (rc, text)
    assert "roll law (lambda 16 /s, k 20, Phi 0.3" in lines[0] and "identified on PX4 (56 ms + 33 ms" in lines[0]
    assert not s["completed"] and s["refused"] and s["setpoints_sent"] == 0
    rc = main(["--params-file", vehicle, *paper_roll, "--output", "attitude", "--no-record", "--json", str(out)])
    assert rc == 0, json.loads(out.read_text())["message"]
    rc = main(["--params-file", vehicle, "--no-record", "--json", str(out)])
    assert rc == 0, json.loads(out.read_text())["message"]


def test_a_vehicle_identified_on_another_autopilot_is_not_used(tmp_path, capsys):
    """The PX4-identified file flown on the ArduPilot personality: one line says so, and the hover thrust
    comes from the autopilot's parameter."""
    repo = Path(__file__).resolve().parents[2]
    out = tmp_path / "summary.json"
    # the default vehicle with the PX4 SIH file's identification block (that file's rigid body is SIH's, not
    # the vehicle the bundled SITL simulates)
    import yaml

    ident = yaml.safe_load((repo / "params/vehicles/px4-sih-quadx.yaml").read_text())["identification"]
    veh = dict(yaml.safe_load((repo / "params/vehicle.yaml").read_text()), identification=ident)
    (tmp_path / "vehicle.yaml").write_text(yaml.safe_dump(veh))
    rc = main(["--autopilot", "ardupilot", "--params-file", f"vehicle={tmp_path / 'vehicle.yaml'}",
               "--no-record", "--json", str(out)])
    s = json.loads(out.read_text())
    assert rc == 0, s["message"]
    assert "MOT_THST_HOVER param" in s["thrust_calibration"]
    assert "vehicle identified on PX4, not on this ArduPilot" in capsys.readouterr().out
