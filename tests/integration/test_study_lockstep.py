"""Issue 4's lockstep acceptance test: "the companion's setpoints equal those of the in-process `flightctl study`
run of the same scenario within float tolerance, which proves one core serves both."

The companion flies the default mission against the bundled SITL in lockstep over the in-process memory link
(byte-identical to a UDP lockstep flight: tests/integration/test_inprocess.py), PX4 personality, ``--output
actuator`` (normalised U1..U4: the paper's law unmodified). The study runs the same scenario (default seed,
profile and params) with ``Scenario(link='mavlink')`` (:mod:`flightctl.simulate_mavlink`): its own tick loop,
pre-flight sequence and core, given the inputs a lockstep flight gives the companion.

The tolerance is zero: U1..U4 must be bitwise equal on every tick, aligned on mission time 0. Both runs execute
the same float64 operations on bitwise-identical inputs (the float32 rounding of telemetry and of the actuator
controls happens in both, identically), so any difference at all means different inputs or different code. A
float tolerance would hide real differences: a change of one controller gain by 5e-6 (relative) moves U by at
most ~3e-5 over the flight, which a relative tolerance of 1e-4 would let pass (test_comparison_detects_*).
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

import sitl.inprocess
from flightctl.cli import main
from flightctl.config import load_config
from flightctl.io.tlog import scan_tlog
from flightctl.simulate import Scenario, simulate

SENDER = 245                     # the companion's MAVLink system id
MSG_SET_ACTUATOR_CONTROL_TARGET = 139
U_COLS = ("u1_n", "u2_nm", "u3_nm", "u4_nm")
EST_COLS = ("est_north_m", "est_east_m", "est_down_m", "est_roll_rad", "est_pitch_rad", "est_yaw_rad")


def _msg_id(packet: bytes) -> int:
    return packet[7] | (packet[8] << 8) | (packet[9] << 16)


@pytest.fixture(scope="module")
def companion(tmp_path_factory):
    """The companion's lockstep flight: its flight table and the packets it sent."""
    rec = tmp_path_factory.mktemp("companion")
    rc = main(["--in-process", "--autopilot", "px4", "--output", "actuator", "--record", str(rec),
               "--json", str(rec / "summary.json")])
    assert rc == 0
    with open(rec / "flight.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    records = scan_tlog((rec / "flight.tlog").read_bytes()).records
    sent = [bytes(r.packet) for r in records if r.packet[0] == 0xFD and r.packet[5] == SENDER]
    t_s = np.array([float(r["t_s"]) for r in rows])
    t_ap_us = np.array([int(r["t_autopilot_us"]) for r in rows])
    return {"t_s": t_s, "t_autopilot_us": t_ap_us, "mission_t0_us": int(t_ap_us[0] - round(t_s[0] * 1e6)),
            "u": np.array([[float(r[k]) for k in U_COLS] for r in rows]),
            "est": np.array([[float(r[k]) for k in EST_COLS] for r in rows]),
            "failsafe": {r["failsafe"] for r in rows}, "sent": sent}


def _study(monkeypatch, *overrides, **scenario):
    """The study's kf configuration (params' switching law) over the MAVLink link; returns (record, packets sent)."""
    sent = []
    send = sitl.inprocess.InProcessLink.send

    def recording_send(self, data):
        sent.append(bytes(data))
        send(self, data)

    monkeypatch.setattr(sitl.inprocess.InProcessLink, "send", recording_send)
    cfg = load_config(None, overrides=["sitl.autopilot=px4", *overrides])
    rec = simulate(cfg, "kf", cfg.controller.switching, Scenario(link="mavlink", **scenario), "kf")
    monkeypatch.setattr(sitl.inprocess.InProcessLink, "send", send)
    return rec, sent


def test_study_over_mavlink_gives_the_companions_setpoints(companion, monkeypatch):
    # the study runs as long as the companion's flight: PX4's land detector takes 3 s after an offboard
    # touchdown (real PX4 SIH: 3.1 s), so the companion's flight, landed and disarmed, outlasts the profile
    c = companion
    rec, sent = _study(monkeypatch, duration_s=len(c["t_s"]) * 0.005)
    assert c["failsafe"] == {""}                               # a nominal flight (the study has no failsafe)
    # aligned on mission time 0: the same period marker, then tick for tick on the autopilot's clock
    assert rec.meta["mission_t0_us"] == c["mission_t0_us"] == 3_000_000
    # the study ends with its profile; the companion's table goes on while the autopilot's land detector
    # confirms the touchdown (PX4's takes seconds): the ticks both have, through the landing
    n = min(len(c["t_s"]), len(rec.t_s))
    assert n >= 2900 and len(rec.t_s) >= 2900                  # through the landing, not a handful of ticks
    t_ap_study = rec.meta["mission_t0_us"] + np.round(rec.t_s[:n] * 1e6).astype(np.int64)
    np.testing.assert_array_equal(t_ap_study, c["t_autopilot_us"][:n])
    # U1..U4 and the estimates they came from: bitwise equal on every tick (tolerance 0, module docstring)
    diff = np.abs(rec.u_cmd[:n] - c["u"][:n])
    assert diff.max() == 0.0, f"max |dU| = {diff.max(axis=0)} first at t = {rec.t_s[np.argmax(diff.max(axis=1) > 0)]} s"
    est = np.column_stack([rec.est_pos_ned_m[:n], rec.est_euler_rad[:n]])
    np.testing.assert_array_equal(est, c["est"][:n])
    # and the setpoints themselves: every packet the companion sent up to its last actuator setpoint (the
    # pre-flight's commands and idle setpoints included), byte for byte. The companion stops streaming once
    # the landing has idled the motors on the ground (then it disarms; its table goes on until the disarm shows)
    last = max(i for i, p in enumerate(c["sent"]) if _msg_id(p) == MSG_SET_ACTUATOR_CONTROL_TARGET)
    assert 2800 <= sum(_msg_id(p) == MSG_SET_ACTUATOR_CONTROL_TARGET for p in c["sent"]) <= len(c["t_s"])
    last = min(last, len(sent) - 1)                             # (the study stops sending when its profile ends)
    assert last > 2800 and sent[:last + 1] == c["sent"][:last + 1]


@pytest.mark.parametrize("change", [{"seed": 2}, {"overrides": ("controller.axes.roll.k=20.0000001",)}],
                         ids=["other_seed", "roll_gain_plus_5e-9"])
def test_comparison_detects_small_differences(companion, monkeypatch, change):
    """The comparison can fail: another noise seed, or a roll gain changed by 5e-9 (relative), in the study only."""
    rec, _ = _study(monkeypatch, *change.get("overrides", ()), duration_s=0.5,
                    **{k: v for k, v in change.items() if k != "overrides"})
    n = len(rec.t_s)
    assert rec.meta["mission_t0_us"] == companion["mission_t0_us"]
    assert np.abs(rec.u_cmd - companion["u"][:n]).max() > 0.0


def test_study_cli_link_mavlink(tmp_path, capsys):
    """``flightctl study --link mavlink`` runs the configurations over the MAVLink link and writes the metrics;
    the options it cannot honour are refused."""
    import json

    out = tmp_path / "m.json"
    assert main(["study", "--link", "mavlink", "--configs", "raw_sign,kf_sat", "--duration", "3",
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data) == {"raw_sign", "kf_sat"} and not data["kf_sat"]["crashed"]
    capsys.readouterr()
    assert main(["study", "--link", "mavlink", "--mass-scale", "1.2"]) == 2      # a usage error, one line
    assert "--mass-scale" in capsys.readouterr().err
    with pytest.raises(ValueError, match="link must be one of"):
        simulate(load_config(None), "kf", "sat", Scenario(link="udp"))
