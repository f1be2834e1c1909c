"""The vehicle file's optional ``identification`` block (flightctl.config.IdentifiedVehicle) and what a
flight takes from it."""

from __future__ import annotations

import pytest
import yaml

from flightctl.config import ConfigError, load_config, to_dict
from flightctl.identify.runner import IdentifyResult, identified_block, rate_tau_for_mapping

FITS = {"gain": 1.0, "tau_s": 0.1, "delay_s": 0.02, "offset": 0.0, "r2": 0.9, "rmse": 0.1, "n": 100}


def _result():
    r = IdentifyResult(completed=True, hover_thrust=0.41, hover_thrust_fit=0.415,
                       thrust_fit={**FITS, "gain": 23.0, "tau_s": 0.01, "delay_s": 0.0},
                       rate_fits={"roll": {**FITS, "tau_s": 0.08}, "pitch": {**FITS, "tau_s": 0.12}, "yaw": FITS},
                       attitude_fits={"roll": {**FITS, "tau_s": 0.15, "delay_s": 0.045},
                                      "pitch": {**FITS, "tau_s": 0.16, "delay_s": 0.04}},
                       telemetry_hz={"ATTITUDE": 124.0, "ATTITUDE_QUATERNION": 50.0, "HIGHRES_IMU": 124.0,
                                     "LOCAL_POSITION_NED": 50.0}, clock_lag_ms={"p10": 1.0, "p50": 47.0, "p90": 90.0})
    return r


def _write(tmp_path, block):
    v = to_dict(load_config().vehicle)
    if block is not None:
        v["identification"] = block
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(v))
    return p


def test_the_default_vehicle_is_not_identified():
    assert load_config().vehicle.identification is None


def test_an_identified_block_loads_and_gives_the_flight_its_figures(tmp_path):
    cfg = load_config(files={"vehicle": _write(tmp_path, identified_block(_result(), "PX4", "1.17.0 alpha"))})
    i = cfg.vehicle.identification
    assert i.autopilot == "PX4" and i.hover_thrust == 0.41 and i.rate_tau_s == (0.08, 0.12, 0.1)
    assert i.attitude_tau_s == (0.15, 0.16) and i.attitude_delay_s == (0.045, 0.04)
    assert i.attitude_hz == 174.0 and i.clock_lag_ms_p50 == 47.0
    assert rate_tau_for_mapping(i) == pytest.approx(0.10 + 0.02)     # tau + delay, roll and pitch
    assert i.date_utc.endswith("Z")


@pytest.mark.parametrize("key,value,expect", [
    ("hover_thrust", 1.2, "identification.hover_thrust"),
    ("rate_tau_s", [0.1, 0.1], "identification.rate_tau_s"),
    ("bogus_key", 1.0, "unknown key"),
])
def test_a_bad_identified_block_is_refused(tmp_path, key, value, expect):
    block = identified_block(_result(), "PX4", "x")
    block[key] = value
    with pytest.raises(ConfigError, match=expect):
        load_config(files={"vehicle": _write(tmp_path, block)})


def test_a_block_written_before_the_attitude_fit_still_loads(tmp_path):
    block = identified_block(_result(), "PX4", "x")
    for k in ("attitude_tau_s", "attitude_delay_s", "attitude_gain", "attitude_fit_r2"):
        del block[k]
    i = load_config(files={"vehicle": _write(tmp_path, block)}).vehicle.identification
    assert i.attitude_tau_s is None and i.rate_tau_s == (0.08, 0.12, 0.1)


def test_an_identified_block_needs_all_its_keys(tmp_path):
    block = identified_block(_result(), "PX4", "x")
    del block["rate_gain"]
    with pytest.raises(ConfigError, match="identification.rate_gain"):
        load_config(files={"vehicle": _write(tmp_path, block)})


# ---------------------------------------------------------------------- the setpoint source's landing
class _Hb:
    def __init__(self, mode, armed=True):
        self.mode, self.armed = mode, armed
        self.in_land_mode = mode in ("AUTO.LAND", "LAND")
        self.in_offboard = mode in ("OFFBOARD", "GUIDED_NOGPS")


class _Comp:
    def __init__(self):
        self.hb = _Hb("OFFBOARD")
        self.lands = 0

    def command_land(self):
        self.lands += 1


def test_the_land_is_resent_until_the_autopilot_shows_it_and_a_takeover_is_left_alone():
    from flightctl.companion import HandbackError
    from flightctl.identify.runner import IdentifySource

    src, comp = IdentifySource(), _Comp()
    src.state.phase = "land"
    for t in (0.0, 0.5, 1.0, 1.5, 2.0):          # offboard still: one land command a second
        src._land(comp, t)
    assert comp.lands == 3
    assert not src.over(comp)
    comp.hb = _Hb("AUTO.LAND")
    src._land(comp, 2.5)
    assert comp.lands == 3 and src.land_seen and not src.over(comp)
    comp.hb = _Hb("POSCTL")                        # a pilot took it during the land
    with pytest.raises(HandbackError, match="POSCTL"):
        src._land(comp, 3.0)
    comp.hb = _Hb("AUTO.LAND", armed=False)
    assert src.over(comp)
