"""The session's shared ArduCopter (tests/firmware/shared.py): what a lease puts back.

The last test changes what a user can change (mode, a parameter flightctl sets, a stream on SERIAL0, armed on
the pad) and checks that the next lease hands the vehicle over as it booted; it needs the firmware (skips
without it with the harness's reason)."""

from __future__ import annotations

import time

from tests.firmware import shared


def test_param_changes_reports_what_a_user_changed_and_leaves_the_firmwares_own_values():
    boot = {"GUID_TIMEOUT": (3.0, 9), "GUID_OPTIONS": (0.0, 2), "STAT_RUNTIME": (10.0, 6),
            "BARO1_GND_PRESS": (94500.0, 9), "MOT_THST_HOVER": (0.39, 9)}
    now = {"GUID_TIMEOUT": (0.2, 9), "GUID_OPTIONS": (0.0, 2), "STAT_RUNTIME": (300.0, 6),
           "BARO1_GND_PRESS": (94510.0, 9), "MOT_THST_HOVER": (0.35, 9)}
    assert shared.param_changes(boot, now) == {"GUID_TIMEOUT": (3.0, 9, 0.2), "MOT_THST_HOVER": (0.39, 9, 0.35)}
    assert shared.param_changes(boot, boot) == {}


def _link(url):
    return shared._connect(url, 20.0, source_system=252)


def test_a_lease_puts_back_mode_parameters_streams_and_disarms(arducopter, arducopter_pool):
    fw = arducopter
    boot_timeout = arducopter_pool.boot_params["GUID_TIMEOUT"][0]
    m = _link(fw.url)
    try:
        # what a user leaves behind: GUIDED, armed on the pad, GUID_TIMEOUT changed, ATTITUDE at 10 Hz on SERIAL0
        arducopter_pool._set_mode(m, 4)
        arducopter_pool._set_param(m, "GUID_TIMEOUT", 1.5, 9)
        m.mav.command_long_send(m.target_system, 1, 511, 0, 30, 100_000, 0, 0, 0, 0, 0)
        m.mav.command_long_send(m.target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 10
        armed = False
        while time.monotonic() < deadline and not armed:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            armed = hb is not None and hb.get_srcComponent() == 1 and bool(hb.base_mode & 128)
        assert armed
        deadline = time.monotonic() + 5.0           # (ArduCopter may pause its streams for a moment)
        while "ATTITUDE" not in shared.stream_types(m, 1.0):
            assert time.monotonic() < deadline, "no ATTITUDE stream on SERIAL0"
    finally:
        m.close()
    fw = arducopter_pool.lease()
    rec = arducopter_pool.leases[-1]
    assert not rec.restarted and rec.landed
    assert rec.params_restored == {"GUID_TIMEOUT": (1.5, boot_timeout)}
    m = _link(fw.url)
    try:
        hb = shared._heartbeat(m)
        assert not hb.base_mode & 128 and hb.custom_mode == shared.STABILIZE
        assert set(shared.stream_types(m, 2.0)) <= set(arducopter_pool.boot_streams)
        m.mav.param_request_read_send(m.target_system, 1, b"GUID_TIMEOUT", -1)
        pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3.0)
        assert pv is not None and pv.param_id == "GUID_TIMEOUT" and pv.param_value == boot_timeout
    finally:
        m.close()
