"""Unit tests of the link-fault model, the battery model, the sitl config section and the parameter table."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flightctl.config import ConfigError, SitlConfig, load_config, with_overrides
from sitl.apparams import MAV_PARAM_TYPE_INT32, ParamError, build_param_store
from sitl.battery import CHARGE_STATE_LOW, CHARGE_STATE_OK, Battery
from sitl.linkfaults import LinkFaults
from sitl.modes import Personality
from tests.sitl.helpers import config


def faults(**kw):
    base = config().sitl.faults
    return dataclasses.replace(base, **kw)


def test_no_faults_by_default_deliver_at_once():
    lf = LinkFaults(config().sitl.faults, np.random.default_rng(0))
    assert not lf.active
    assert [lf.uplink(t) for t in (0, 5, 10)] == [0, 5, 10] and lf.downlink(7) == 7


def test_loss_rate_per_direction():
    lf = LinkFaults(faults(uplink_loss=0.3, downlink_loss=0.0), np.random.default_rng(1))
    up = [lf.uplink(0) for _ in range(20000)]
    assert sum(u is None for u in up) / 20000 == pytest.approx(0.3, abs=0.015)
    assert lf.lost_uplink == sum(u is None for u in up)
    assert all(lf.downlink(0) == 0 for _ in range(100)) and lf.lost_downlink == 0


def test_latency_and_jitter_bounds():
    lf = LinkFaults(faults(latency_s=0.05, jitter_s=0.02), np.random.default_rng(2))
    d = np.array([lf.downlink(1_000_000) - 1_000_000 for _ in range(5000)])
    assert d.min() >= 50_000 and d.max() < 70_000 and d.std() > 4000


def test_blackout_window_drops_both_directions():
    lf = LinkFaults(faults(blackout_start_s=2.0, blackout_duration_s=1.5), np.random.default_rng(3))
    assert lf.uplink(1_999_999) == 1_999_999
    assert lf.uplink(2_000_000) is None and lf.downlink(3_499_999) is None
    assert lf.downlink(3_500_000) == 3_500_000 and lf.blackout_drops == 2


def test_link_faults_are_deterministic_per_seed():
    def seq(seed):
        lf = LinkFaults(faults(uplink_loss=0.5, jitter_s=0.01), np.random.default_rng(seed))
        return [lf.uplink(0) for _ in range(200)]
    assert seq(5) == seq(5) and seq(5) != seq(6)


def test_battery_discharges_with_thrust_and_voltage_sags_under_load():
    cfg = config().sitl.battery
    b = Battery(cfg)
    v_rest = b.voltage_v
    assert v_rest == pytest.approx(cfg.cells * cfg.full_cell_v - cfg.avionics_current_a * cfg.internal_resistance_ohm)
    b.step(14.715, 14.715, True, 1.0)
    assert b.current_a == pytest.approx(cfg.hover_current_a + cfg.avionics_current_a)
    assert b.voltage_v < v_rest and b.consumed_mah == pytest.approx(b.current_a / 3.6)
    b.step(2 * 14.715, 14.715, True, 1.0)
    assert b.current_a == pytest.approx(cfg.hover_current_a * 2 ** 1.5 + cfg.avionics_current_a)
    assert b.charge_state == CHARGE_STATE_OK
    b.step(14.715, 14.715, True, 0.85 * cfg.capacity_mah * 3.6 / (cfg.hover_current_a + cfg.avionics_current_a))
    assert b.charge_state == CHARGE_STATE_LOW and b.remaining_pct < cfg.low_pct


def test_sitl_section_loads_and_is_typed():
    s = load_config().sitl
    assert isinstance(s, SitlConfig) and s.autopilot == "px4" and s.system_id == 1
    assert s.links["offboard"].remote_port == 14540 and s.links["gcs"].remote_port == 14550
    assert s.links["offboard"].local_port == 14580 and s.links["gcs"].local_port == 18570
    assert s.px4.com_of_loss_t_s == 1.0 and s.px4.com_obl_rc_act == 0
    assert s.faults.motor_thrust_loss == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("override, fragment", [
    ("sitl.inner_loops.rate_loop_hz=300", "sitl.inner_loops.rate_loop_hz"),
    ("sitl.autopilot=inav", "one of 'px4', 'ardupilot'"),
    ("sitl.px4.com_obl_rc_act=9", "sitl.px4.com_obl_rc_act"),
    ("sitl.battery.empty_cell_v=4.3", "empty_cell_v < full_cell_v"),
    ("sitl.links.gcs.local_port=14580", "distinct local UDP ports"),
    ("sitl.faults.motor_thrust_loss=[0.1, 2.0, 0, 0]", "sitl.faults.motor_thrust_loss[1]"),
    ("sitl.links.gcs.streams=fast", "one of 'onboard', 'normal'"),
])
def test_sitl_section_validation_names_the_key(override, fragment):
    with pytest.raises(ConfigError) as info:
        with_overrides(load_config(), [override])
    assert fragment in str(info.value)


def test_param_store_encodings_and_validation():
    cfg = load_config()
    px4 = build_param_store(Personality.PX4, cfg.sitl, cfg.vehicle)
    hit = px4.lookup("COM_OBL_RC_ACT")
    assert hit is not None and hit[1].param_type == MAV_PARAM_TYPE_INT32
    assert px4.wire_value(hit[1]) != 4.0  # bytewise, not a cast
    with pytest.raises(ParamError):
        px4.set_from_wire("COM_OF_LOSS_T", float("nan"), 9)
    with pytest.raises(ParamError):
        px4.set_from_wire("MC_ROLLRATE_MAX", 5000.0, 9)  # deg/s on the wire, out of range
    px4.set_from_wire("MC_ROLLRATE_MAX", 180.0, 9)
    assert px4["max_rate_p_rad_s"] == pytest.approx(3.14159265, rel=1e-6)
    ap = build_param_store(Personality.ARDUPILOT, cfg.sitl, cfg.vehicle)
    land = ap.lookup("LAND_SPEED")[1]
    assert ap.wire_value(land) == 50.0 and ap["land_speed_m_s"] == 0.5
    with pytest.raises(ParamError):
        ap.set_from_wire("GUID_OPTIONS", 1.5, MAV_PARAM_TYPE_INT32)
    assert all(len(s.name) <= 16 for s in ap.specs + px4.specs)
