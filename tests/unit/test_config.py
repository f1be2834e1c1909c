"""Tests of flightctl.config: the default params, derived quantities, every error case, overrides."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.config import (SECTIONS, AxisGains, Config, ConfigError, MissionProfile, SensorConfig,
                              VehicleConfig, default_params_dir, load_config, parse_file_override, to_dict,
                              with_overrides)

PARAMS = Path(__file__).resolve().parents[2] / "params"


def sig3(x: float) -> float:
    """x rounded to 3 significant figures."""
    return float(f"{x:.3g}")


@pytest.fixture
def params(tmp_path: Path) -> Path:
    """A private copy of params/ that a test may edit."""
    dst = tmp_path / "params"
    shutil.copytree(PARAMS, dst)
    return dst


def edit(params_dir: Path, dotted: str, value=None, delete: bool = False) -> Path:
    """Set (or delete) one key of a copied section file; list indices are ints in the dotted path."""
    section, *keys = dotted.split(".")
    path = params_dir / f"{section}.yaml"
    data = yaml.safe_load(path.read_text())
    node = data
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    if delete:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def load_error(params_dir: Path, **kw) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(params_dir, **kw)
    return str(info.value)


# ------------------------------------------------------------------------------------------ happy path
def test_default_params_load_with_yaml_names():
    cfg = load_config()
    assert isinstance(cfg, Config) and isinstance(cfg.vehicle, VehicleConfig)
    assert cfg.vehicle.mass_kg == 1.5 and isinstance(cfg.vehicle.mass_kg, float)
    assert cfg.vehicle.inertia_kg_m2 == (0.04989, 0.04989, 0.24057)
    # Tuned values are whatever the YAML says: compare with the files themselves, not constants.
    ctrl = yaml.safe_load((PARAMS / "controller.yaml").read_text())
    est = yaml.safe_load((PARAMS / "estimator.yaml").read_text())
    roll = ctrl["axes"]["roll"]
    assert cfg.controller.axes.roll == AxisGains(*(float(roll[k]) for k in
                                                   ("lambda_per_s", "k", "boundary_layer", "sta_k1", "sta_k2")))
    assert cfg.controller.axes.altitude.lambda_per_s == float(ctrl["axes"]["altitude"]["lambda_per_s"])
    assert cfg.controller.switching == ctrl["switching"]
    assert cfg.sensors.gyro.noise_std == 0.02 and isinstance(cfg.sensors.barometer, SensorConfig)
    assert cfg.sensors.barometer.bias == (0.0,) and cfg.sensors.position.bias == (0.0, 0.0)
    assert cfg.estimator.translational.initial_std == tuple(float(v) for v in est["translational"]["initial_std"])
    assert isinstance(cfg.estimator.translational.initial_std, tuple)
    assert cfg.estimator.gate_sigma == float(est["gate_sigma"])
    assert cfg.sim.wind.kind == "none" and cfg.sim.seed == 1 and cfg.sim.physics_substeps == 5
    paper = cfg.mission.profiles["paper"]
    assert isinstance(paper, MissionProfile) and cfg.mission.default_profile is paper
    assert paper.segments[0].target_ned_m == (1.0, 1.0, -1.0) and paper.segments[0].smooth_s > 0
    assert paper.segments[1].kind == "land" and paper.segments[1].target_ned_m is None
    assert paper.metrics_window_s == (0.0, 10.0)
    assert set(cfg.sources) == set(SECTIONS)
    assert cfg.sources["vehicle"] == (PARAMS / "vehicle.yaml").absolute()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.vehicle.mass_kg = 2.0  # type: ignore[misc]


def test_vehicle_derived_quantities_match_published_numbers():
    v = load_config().vehicle
    assert sig3(v.hover_speed_rad_s) == 392.0  # 392.3 rad/s
    assert sig3(v.max_speed_rad_s) == 555.0  # 554.8 rad/s
    assert sig3(v.min_speed_rad_s) == sig3(0.15 * 554.84)
    assert sig3(v.u1_max_n) == 29.4  # 29.43 N = T/W * m g
    assert sig3(v.u1_min_n) == 0.662  # 0.66 N
    assert sig3(v.u2_max_nm) == 4.12 and v.u3_max_nm == v.u2_max_nm
    assert sig3(v.u4_max_nm) == 0.817  # ~0.82 N m
    assert v.u1_max_n == pytest.approx(v.thrust_to_weight * v.mass_kg * v.gravity_m_s2, rel=1e-12)


def test_every_field_declares_metadata():
    def walk(cls):
        for f in dataclasses.fields(cls):
            assert f.metadata.get("doc"), f"{cls.__name__}.{f.name} has no doc"
            assert "unit" in f.metadata and "min" in f.metadata and "max" in f.metadata
            if dataclasses.is_dataclass(f.type):
                walk(f.type)
    cfg = load_config()
    for s in SECTIONS:
        walk(type(getattr(cfg, s)))
    walk(type(cfg.mission.profiles["paper"]))
    walk(type(cfg.mission.profiles["paper"].segments[0]))


def test_env_var_selects_params_dir(params, monkeypatch):
    edit(params, "vehicle.mass_kg", 2.0)
    monkeypatch.setenv("FLIGHTCTL_PARAMS", str(params))
    assert default_params_dir() == params
    assert load_config().vehicle.mass_kg == 2.0


def test_int_accepted_where_float_expected(params):
    edit(params, "vehicle.mass_kg", 2)
    m = load_config(params).vehicle.mass_kg
    assert m == 2.0 and type(m) is float


def test_to_dict_round_trips_and_is_json_able(params, tmp_path):
    cfg = load_config()
    data = to_dict(cfg)
    json.dumps(data)
    out = tmp_path / "out"
    out.mkdir()
    for s in SECTIONS:
        (out / f"{s}.yaml").write_text(yaml.safe_dump(data[s]))
    again = load_config(out)
    assert all(getattr(again, s) == getattr(cfg, s) for s in SECTIONS)


# ------------------------------------------------------------------------------------------- error cases
BAD_VALUES = [
    # dotted key to edit, value, substrings the message must contain (besides the file path)
    ("vehicle.mass_kg", "heavy", ["key 'vehicle.mass_kg'", "expected a number in kg within [0.05, 100]",
                                  "got 'heavy' (str)"]),
    ("vehicle.mass_kg", True, ["key 'vehicle.mass_kg'", "within [0.05, 100]", "(bool)"]),
    ("vehicle.mass_kg", 500, ["key 'vehicle.mass_kg'", "within [0.05, 100]", "got 500"]),
    ("vehicle.gravity_m_s2", 0.81, ["key 'vehicle.gravity_m_s2'", "in m/s^2 within [1, 20]"]),
    ("vehicle.thrust_to_weight", 1.0, ["key 'vehicle.thrust_to_weight'", "within [1.05, 10]"]),
    ("vehicle.thrust_coeff_n_s2_per_rad2", 0.0, ["key 'vehicle.thrust_coeff_n_s2_per_rad2'", "> 0"]),
    ("vehicle.front_rear_spin_cw", "yes please", ["key 'vehicle.front_rear_spin_cw'", "true or false"]),
    ("vehicle.inertia_kg_m2", [0.05, 0.05], ["key 'vehicle.inertia_kg_m2'", "a list of 3 numbers in kg m^2"]),
    ("vehicle.inertia_kg_m2", [0.05, 0.0, 0.2], ["key 'vehicle.inertia_kg_m2[1]'", "> 0", "got 0.0"]),
    ("vehicle.linear_drag_n_s_per_m", [0.3, -0.1, 0.0], ["key 'vehicle.linear_drag_n_s_per_m[1]'", ">= 0"]),
    ("controller.switching", "bang_bang", ["key 'controller.switching'", "'sign', 'sat', 'super_twisting'"]),
    ("controller.max_tilt_deg", 90.0, ["key 'controller.max_tilt_deg'", "in deg within (0, 80]"]),
    ("controller.axes.roll.lambda_per_s", 0, ["key 'controller.axes.roll.lambda_per_s'", "in 1/s > 0"]),
    ("controller.axes.yaw.k", -1.0, ["key 'controller.axes.yaw.k'", ">= 0"]),
    ("controller.axes.pitch.boundary_layer", "0.5", ["key 'controller.axes.pitch.boundary_layer'", "> 0",
                                                     "(str)"]),
    ("estimator.gate_sigma", 0, ["key 'estimator.gate_sigma'", "> 0"]),
    ("estimator.attitude.initial_std", [0.01, 0.0], ["key 'estimator.attitude.initial_std[1]'", "> 0"]),
    ("estimator.translational.initial_std", [1, 1], ["key 'estimator.translational.initial_std'",
                                                     "a list of 3 numbers"]),
    ("sensors.gyro.noise_std", -0.1, ["key 'sensors.gyro.noise_std'", "in rad/s >= 0"]),
    ("sensors.barometer.bias", [0.0, 0.0], ["key 'sensors.barometer.bias'", "a list of 1 number in m"]),
    ("sensors.position.bias", [0.0, 0.0, 0.0], ["key 'sensors.position.bias'", "a list of 2 numbers"]),
    ("sensors.accelerometer.rate_hz", 0.5, ["key 'sensors.accelerometer.rate_hz'", "in Hz within [1, 100000]"]),
    ("sim.wind.kind", "hurricane", ["key 'sim.wind.kind'", "'none', 'constant', 'gust', 'turbulence'"]),
    ("sim.seed", 1.5, ["key 'sim.seed'", "an integer >= 0"]),
    ("sim.seed", -3, ["key 'sim.seed'", "an integer >= 0"]),
    ("sim.wind.mean_ned_m_s", "calm", ["key 'sim.wind.mean_ned_m_s'", "a list of 3 numbers in m/s"]),
    ("sim.wind", 3, ["key 'sim.wind'", "expected a mapping with keys kind, mean_ned_m_s"]),
    ("mission.default", "nope", ["key 'mission.default'", "'paper'", "got 'nope'"]),
    ("mission.profiles.paper.metrics_window_s", [10.0, 2.0],
     ["key 'mission.profiles.paper.metrics_window_s'", "2 increasing numbers"]),
    ("mission.profiles.paper.metrics_window_s", [0.0, 1.0, 2.0],
     ["key 'mission.profiles.paper.metrics_window_s'", "a list of 2 numbers in s"]),
    ("mission.profiles.paper.segments.0.kind", "hover",
     ["key 'mission.profiles.paper.segments[0].kind'", "one of 'goto', 'land'"]),
    ("mission.profiles.paper.segments.0.target_ned_m", [1.0, 1.0],
     ["key 'mission.profiles.paper.segments[0].target_ned_m'", "a list of 3 numbers in m"]),
    ("mission.profiles.paper.segments.0.smooth_s", -1.0,
     ["key 'mission.profiles.paper.segments[0].smooth_s'", "in s >= 0"]),
    ("mission.profiles.paper.segments.1.descent_rate_m_s", 0.0,
     ["key 'mission.profiles.paper.segments[1].descent_rate_m_s'", "in m/s > 0"]),
    ("mission.profiles.paper.segments.1.idle_below_m", -0.1,
     ["key 'mission.profiles.paper.segments[1].idle_below_m'", "in m >= 0"]),
    ("mission.profiles.paper.segments.1.end_s", 8.0,
     ["key 'mission.profiles.paper.segments[1].end_s'", "within (10, 16]"]),
    ("mission.profiles.paper.segments.1.end_s", 20.0,
     ["key 'mission.profiles.paper.segments[1].end_s'", "within (10, 16]", "duration_s"]),
    ("mission.profiles.paper.segments.0.foo", 1,
     ["key 'mission.profiles.paper.segments[0].foo'", "unknown key", "allowed keys: kind, end_s, target_ned_m"]),
    ("mission.profiles.paper.segments.1.target_ned_m", [0.0, 0.0, 0.0],
     ["key 'mission.profiles.paper.segments[1].target_ned_m'", "unknown key for a 'land' segment",
      "descent_rate_m_s"]),
    ("vehicle.mass_lb", 3.3, ["key 'vehicle.mass_lb'", "unknown key", "allowed keys: mass_kg, arm_length_m"]),
    ("controller.axes.rol", {"k": 1}, ["key 'controller.axes.rol'", "unknown key",
                                       "north, east, altitude, roll, pitch, yaw"]),
]


@pytest.mark.parametrize("dotted, value, expected", BAD_VALUES, ids=[f"{k}={v!r}" for k, v, _ in BAD_VALUES])
def test_bad_value_names_file_key_and_expectation(params, dotted, value, expected):
    path = edit(params, dotted, value)
    msg = load_error(params)
    assert msg.startswith(str(path) + ": "), msg
    for part in expected:
        assert part in msg, f"{part!r} not in {msg!r}"


MISSING_KEYS = [
    ("vehicle.gravity_m_s2", ["key 'vehicle.gravity_m_s2'", "missing", "a number in m/s^2 within [1, 20]"]),
    ("controller.axes.yaw", ["key 'controller.axes.yaw'", "missing", "lambda_per_s, k, boundary_layer"]),
    ("sensors.gyro.bias", ["key 'sensors.gyro.bias'", "missing", "a list of 3 numbers in rad/s"]),
    ("mission.profiles.paper.segments.0.target_ned_m",
     ["key 'mission.profiles.paper.segments[0].target_ned_m'", "missing for a 'goto' segment", "3 numbers"]),
    ("mission.profiles.paper.segments.1.descent_rate_m_s",
     ["key 'mission.profiles.paper.segments[1].descent_rate_m_s'", "missing", "in m/s > 0"]),
    ("mission.profiles.paper.segments.0.kind", ["key 'mission.profiles.paper.segments[0].kind'", "missing",
                                                "'goto', 'land'"]),
]


@pytest.mark.parametrize("dotted, expected", MISSING_KEYS, ids=[k for k, _ in MISSING_KEYS])
def test_missing_key_names_file_key_and_expectation(params, dotted, expected):
    path = edit(params, dotted, delete=True)
    msg = load_error(params)
    assert msg.startswith(str(path) + ": "), msg
    for part in expected:
        assert part in msg, f"{part!r} not in {msg!r}"


def test_physics_rate_not_multiple_of_control_rate_names_both_keys(params):
    path = edit(params, "sim.control_rate_hz", 300.0)
    msg = load_error(params)
    assert str(path) in msg
    assert "sim.physics_rate_hz" in msg and "sim.control_rate_hz" in msg and "whole multiple" in msg


def test_sensor_faster_than_physics_names_both_keys(params):
    path = edit(params, "sensors.gyro.rate_hz", 2000.0)
    msg = load_error(params)
    assert str(path) in msg and "sensors.gyro.rate_hz" in msg and "sim.physics_rate_hz" in msg and "<=" in msg


def test_yaml_syntax_error_reports_line(params):
    path = params / "controller.yaml"
    lines = path.read_text().splitlines()
    lines[5] = "max_tilt_deg: [30.0"  # line 6: unclosed flow sequence
    path.write_text("\n".join(lines) + "\n")
    msg = load_error(params)
    assert str(path) in msg and "YAML syntax error" in msg and "key 'controller'" in msg
    assert "line 7" in msg, msg  # yaml detects the unclosed "[" on the following line


def test_duplicate_key_is_an_error_with_line(params):
    path = params / "vehicle.yaml"
    path.write_text(path.read_text() + "mass_kg: 3.0\n")
    msg = load_error(params)
    assert str(path) in msg and "duplicate key 'mass_kg'" in msg and "line 4" in msg


def test_missing_file(params):
    (params / "sensors.yaml").unlink()
    msg = load_error(params)
    assert str(params / "sensors.yaml") in msg and "not found" in msg and "key 'sensors'" in msg


def test_top_level_not_a_mapping(params):
    (params / "estimator.yaml").write_text("- 1\n- 2\n")
    msg = load_error(params)
    assert str(params / "estimator.yaml") in msg and "key 'estimator'" in msg and "expected a mapping" in msg


# -------------------------------------------------------------------------------------------- overrides
def test_single_key_override():
    base = load_config()
    cfg = load_config(overrides=["vehicle.mass_kg=1.8", "sim.wind.kind=gust", "sensors.gyro.bias=[0.01,0,0]",
                                 "controller.axes.roll.k=12", "mission.profiles.paper.segments[0].end_s=9",
                                 "vehicle.thrust_coeff_n_s2_per_rad2=2.5e-5"])
    assert cfg.vehicle.mass_kg == 1.8 and cfg.sim.wind.kind == "gust"
    assert cfg.sensors.gyro.bias == (0.01, 0.0, 0.0) and cfg.controller.axes.roll.k == 12.0
    assert cfg.mission.profiles["paper"].segments[0].end_s == 9.0
    assert cfg.vehicle.thrust_coeff_n_s2_per_rad2 == 2.5e-5
    assert cfg.controller.axes.pitch == base.controller.axes.pitch and cfg.estimator == base.estimator
    assert cfg.vehicle.hover_speed_rad_s > base.vehicle.hover_speed_rad_s


@pytest.mark.parametrize("override, expected", [
    ("vehicle.mass_kg=heavy", ["key 'vehicle.mass_kg'", "within [0.05, 100]", "got 'heavy' (str)"]),
    ("sim.wind.kind=storm", ["key 'sim.wind.kind'", "'none', 'constant', 'gust', 'turbulence'"]),
    ("sensors.gyro.bias=[0.01,0]", ["key 'sensors.gyro.bias'", "a list of 3 numbers"]),
    ("vehicle.mas_kg=1.8", ["key 'vehicle.mas_kg'", "unknown key", "mass_kg"]),
    ("sim.control_rate_hz=300", ["sim.physics_rate_hz", "sim.control_rate_hz", "whole multiple"]),
    ("mission.profiles.paper.segments.5.end_s=1", ["segments[5]", "index out of range"]),
    ("physics.rate=1", ["unknown section 'physics'", "vehicle, controller"]),
    ("vehicle.mass_kg", ["expected 'section.key=value'"]),
])
def test_override_is_validated_and_named(override, expected):
    with pytest.raises(ConfigError) as info:
        load_config(overrides=[override])
    msg = str(info.value)
    assert msg.startswith(f"command-line override '{override}': "), msg
    for part in expected:
        assert part in msg, f"{part!r} not in {msg!r}"


def test_file_error_not_blamed_on_unrelated_override(params):
    path = edit(params, "vehicle.mass_kg", "heavy")
    msg = load_error(params, overrides=["sim.seed=2"])
    assert msg.startswith(str(path)), msg


def test_with_overrides_returns_new_validated_config():
    cfg = load_config()
    new = with_overrides(cfg, ["controller.switching=super_twisting"])
    assert new.controller.switching == "super_twisting" and cfg.controller.switching == "sat"
    assert new.sources == cfg.sources and new.vehicle == cfg.vehicle
    with pytest.raises(ConfigError, match=r"key 'controller.max_tilt_deg'.*\(0, 80\]"):
        with_overrides(cfg, ["controller.max_tilt_deg=85"])


def test_file_override(params, tmp_path):
    heavy = tmp_path / "heavy.yaml"
    shutil.copy(params / "vehicle.yaml", heavy)
    data = yaml.safe_load(heavy.read_text())
    data["mass_kg"] = 3.0
    heavy.write_text(yaml.safe_dump(data))
    cfg = load_config(files={"vehicle": heavy})
    assert cfg.vehicle.mass_kg == 3.0 and cfg.sources["vehicle"] == heavy
    assert cfg.sources["sim"] == (PARAMS / "sim.yaml").absolute()
    data["mass_kg"] = "lots"
    heavy.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=rf"^{heavy}: key 'vehicle.mass_kg'"):
        load_config(files={"vehicle": str(heavy)})
    with pytest.raises(ConfigError, match="unknown config section"):
        load_config(files={"vehicel": heavy})


def test_parse_file_override():
    assert parse_file_override("vehicle=/tmp/heavy.yaml") == ("vehicle", Path("/tmp/heavy.yaml"))
    assert parse_file_override(" sim = a/b.yaml ") == ("sim", Path("a/b.yaml"))
    with pytest.raises(ConfigError, match="unknown section"):
        parse_file_override("vehicel=x.yaml")
    with pytest.raises(ConfigError, match="section=path.yaml"):
        parse_file_override("vehicle")


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.dictionaries(st.from_regex(r"[a-z][a-z_]{0,8}", fullmatch=True),
                       st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=False, allow_infinity=False),
                                 st.booleans(), st.none(), st.text("abc xyz-_.", max_size=8),
                                 st.lists(st.floats(-1e3, 1e3, allow_nan=False), max_size=4)), max_size=8))
def test_libyaml_loader_reads_what_the_python_loader_reads(mapping):
    """The params are read by libyaml's parser when PyYAML has it (config._CLoader, with the same resolver
    and constructors): every params file, and random mappings in flow and block style (floats written as
    1e-05 too), load to the same values of the same types as with the pure-Python loader (config._Loader)."""
    from flightctl import config as C

    if C._CLoader is None:
        pytest.skip("PyYAML without libyaml")
    texts = [p.read_text() for p in sorted(PARAMS.glob("*.yaml"))]
    texts += [yaml.safe_dump(mapping, default_flow_style=style) for style in (False, True)]
    texts += ["\n".join(f"{k}: {v!r}" for k, v in mapping.items() if isinstance(v, float))]
    for text in texts:
        want = yaml.load(text, Loader=C._Loader)
        got = yaml.load(text, Loader=C._CLoader)
        assert repr(got) == repr(want)


def test_yaml_errors_are_reported_by_the_python_parser(tmp_path):
    """A params file libyaml rejects (a duplicated key, a syntax error) is reported with the pure-Python
    parser's message and position, whether or not libyaml is in use."""
    from flightctl import config as C

    p = tmp_path / "vehicle.yaml"
    for text, words in (("mass_kg: 1.0\nmass_kg: 2.0\n", "duplicate key 'mass_kg' (first on line 1)"),
                        ("mass_kg: [1.0\n", "YAML syntax error on line 2, column 1")):
        p.write_text(text)
        with pytest.raises(ConfigError) as exc:
            C._read_yaml(p, "vehicle")
        assert words in str(exc.value), str(exc.value)
        saved, C._CLoader = C._CLoader, None
        try:
            with pytest.raises(ConfigError) as exc2:
                C._read_yaml(p, "vehicle")
        finally:
            C._CLoader = saved
        assert str(exc2.value) == str(exc.value)
