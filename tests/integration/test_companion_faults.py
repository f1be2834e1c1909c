"""The companion under autopilot and link faults (issue 17 F3-F6, lost heartbeats), each flown on the virtual
clock of tests/campaign/harness.py: a real-time flight (paced SITL, the companion on its wall clock, link
faults) that is deterministic and runs faster than real time. Each test fails without its fix (noted)."""

from __future__ import annotations

import struct

import pytest

from tests.campaign.harness import fly


def _disarms_sent(link) -> int:
    return sum(1 for d in link.sent if _command_long(d) == (400, 0.0))


def _command_long(d: bytes):
    """(command, param1) of a MAVLink 2 COMMAND_LONG datagram, else None."""
    if len(d) >= 40 and d[0] == 0xFD and d[7:10] == bytes((76, 0, 0)):
        payload = d[10:10 + d[1]] + bytes(33)
        return struct.unpack_from("<H", payload, 28)[0], struct.unpack_from("<f", payload, 0)[0]
    return None


@pytest.mark.parametrize("seed", [1, 2])
def test_a_frozen_autopilot_does_not_lose_control(seed):
    """F3: the SITL stopped for 0.4 s (SIGSTOP/SIGCONT) 10 s after arming, its clock paused meanwhile, the
    default TIMESYNC clock. Before the fix the companion's clock stayed 0.4 s ahead of the telemetry for
    3.5-5.5 s: peak tilt 69 deg (seed 1) and a crash (seed 2). Now the TIMESYNC estimate sees the step."""
    r = fly(seed=seed, profile=None, freeze=(10.0, 0.4))
    s = r.summary
    assert s.completed and not s.crashed and s.failsafe is None, s.message
    assert r.truth.crashes == 0 and r.truth.max_tilt_deg < 25.0, r.truth
    assert s.link["timesync"]["clock_steps"] >= 1


def test_a_crash_is_reported_as_a_crash_not_success(tmp_path):
    """F4: a crash that ends with the vehicle disarmed on the ground (the autopilot stops the motors) was
    reported 'mission completed: landed and disarmed', exit 0. Here: rotor 1 dead, the vehicle drifts off,
    the failsafe lands it and it crashes in the landing (lockstep, through the CLI). PX4 itself neither reports
    the impact nor stops the motors (as real PX4 SIH), so the companion must see the crash in the telemetry.
    With actuator output: the companion's torques go straight to the mixer; on rate or attitude setpoints the
    autopilot's allocation gives roll and pitch priority over thrust (sitl.loops.roll_pitch_priority) and the
    weak rotor keeps the vehicle on the pad ('mission not flown', exit 1). (With 60 % of rotor 1's thrust lost
    the vehicle flipped on take-off until the mission-box failsafe: now it lands it first, below.)"""
    import json

    from flightctl.cli import main

    out = tmp_path / "s.json"
    rc = main(["--profile", "short", "--no-record", "--output", "actuator", "--json", str(out), "--set",
               "sitl.faults.motor_thrust_loss=[1.0,0,0,0]"])
    s = json.loads(out.read_text())
    assert rc == 3 and s["crashed"] and not s["completed"] and s["failsafe"], s


def test_a_weak_rotor_that_pushes_the_vehicle_out_of_the_mission_box_is_landed_before_it_flips(tmp_path):
    """60 % of rotor 1's thrust lost (actuator output): the vehicle drifted east and flipped on take-off (the
    crash failsafe, after the tilt passed 80 deg). The mission-box row lands it once it is 0.5 m out of the box,
    and PX4's land mode sets it down without a crash."""
    import json

    from flightctl.cli import main

    out = tmp_path / "s.json"
    rc = main(["--profile", "short", "--no-record", "--output", "actuator", "--json", str(out), "--set",
               "sitl.faults.motor_thrust_loss=[0.6,0,0,0]"])
    s = json.loads(out.read_text())
    assert rc == 3 and not s["crashed"] and not s["completed"], s
    assert s["failsafe"].startswith("left the mission's box by"), s["failsafe"]
    assert s["message"].endswith("landed and disarmed"), s["message"]


def test_crash_statustext_after_the_landing_is_not_completed(monkeypatch):
    """F4: the autopilot's crash report counts even when it comes with the landing (the first sign kept)."""
    from flightctl.mavlink import events as ev
    from flightctl.session import flight as C

    orig = C.FlightSession._on_heartbeat

    def hb(self, e):
        orig(self, e)
        if self.mission_started and self.core.controller.idle:
            self.crash.on_statustext("Crash detected, motors stopped")

    monkeypatch.setitem(C._EVENT_HANDLERS, ev.Heartbeat, hb)
    r = fly(seed=1)
    assert not r.summary.completed and r.summary.crashed and r.exit_code == 3
    assert r.summary.failsafe == "crash: autopilot: Crash detected, motors stopped"


def test_ardupilot_lost_land_command_is_retried_until_the_mode_shows_it():
    """F6: a 1.5 s blackout on ArduPilot: the stale-telemetry LAND is sent into the blackout and lost. Before
    the fix it was never sent again and the vehicle hovered armed in GUIDED_NOGPS until the land timeout."""
    r = fly(autopilot="ardupilot", seed=1, profile=None,
            overrides=["sitl.faults.blackout_start_s=9", "sitl.faults.blackout_duration_s=1.5"])
    s = r.summary
    assert s.failsafe.startswith("telemetry stale") and "landed and disarmed" in s.message, s.message
    assert r.exit_code == 3 and not r.truth.final_armed
    assert any(m[1] == "LAND" for m in r.truth.modes), r.truth.modes
    set_modes = [d for d in r.link.sent if (_command_long(d) or (0,))[0] == 176]
    assert len(set_modes) >= 3, len(set_modes)          # GUIDED_NOGPS, then LAND lost and sent again


def test_landed_but_armed_disarm_is_rate_limited():
    """Disarm spam: with 200 ms latency the failsafe lands and asks for a disarm while the autopilot still
    says 'not landed'; it used to be sent on every tick (10 in 30 ms, up to 204 a flight), now once a second.
    (The link-delay bound lifted: with it, this link is refused before arming.)"""
    from flightctl.safety.failsafe import FailsafeConfig

    r = fly(seed=1, profile=None, overrides=["sitl.faults.latency_s=0.2", "sitl.faults.jitter_s=0.02"],
            opts_kw=dict(failsafe=FailsafeConfig(max_link_delay_s=1.0)))
    s = r.summary
    assert r.exit_code in (0, 3) and not s.crashed, s.message
    n = _disarms_sent(r.link)
    assert n <= 10, n


def test_losing_only_the_heartbeats_is_a_failsafe():
    """Lesser finding: HEARTBEATs lost mid-flight (the telemetry streams on) went unnoticed for the whole
    mission; now the stale-heartbeat row lands."""
    r = fly(seed=1, profile=None, heartbeat_loss=(4.0, 30.0))
    s = r.summary
    assert s.failsafe is not None and s.failsafe.startswith("heartbeat stale"), s.message
    assert r.exit_code == 3 and not r.truth.final_armed and r.truth.crashes == 0


def test_a_runaway_estimate_lands(monkeypatch):
    """F5: a finite but impossible estimate (roll 1e5 rad) streamed saturated commands for ~3 s with the
    failsafe NOMINAL; now the plausibility row lands at once."""
    from dataclasses import replace

    from flightctl.core import FlightCore

    orig = FlightCore.step

    def step(self, t_us, predict=True):
        tick = orig(self, t_us, predict)
        if not self.controller.idle and tick.t_s > 3.0:
            tick = replace(tick, est=replace(tick.est, euler_rad=(1e5, -3e8, 0.0)))
        return tick

    monkeypatch.setattr(FlightCore, "step", step)
    r = fly(seed=1)
    s = r.summary
    assert s.failsafe == "estimate implausible: roll 1e+05 rad", s.message
    assert r.exit_code == 3 and not r.truth.final_armed


def _foreign_heartbeat(sysid: int = 2, armed: bool = True) -> bytes:
    """A HEARTBEAT of another PX4 quadrotor: POSCTL, armed or not."""
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    base = 1 | (128 if armed else 0)
    return mav.heartbeat_encode(2, 12, base, 3 << 16, 4).pack(mav)


def _every_second(data: bytes, start_s: float = 0.0):
    state = {"next_us": int(start_s * 1e6)}

    def source(now_us):
        if now_us >= state["next_us"]:
            state["next_us"] += 1_000_000
            return [data]
        return []
    return source


def _commands(link) -> list:
    return [c for c in (_command_long(d) for d in link.sent) if c is not None and c[0] != 511]


def test_an_armed_foreign_autopilot_heard_first_is_refused_as_ambiguous():
    """F10: another system's heartbeat ('PX4 POSCTL armed', system 2) came first; the companion locked onto it,
    sent it AUTO.LAND twice and exited 3. Now it listens for a heartbeat period, hears two autopilots and
    refuses with one line, exit 2, having sent no command to either."""
    hb2 = _foreign_heartbeat()
    r = fly(seed=1, preamble=[hb2], extra_sources=[_every_second(hb2, 1.0)])
    s = r.summary
    assert r.exit_code == 2 and not s.completed, s.message
    assert s.message == "two or more autopilots on the link (systems 1, 2): choose one with --target-system"
    assert _commands(r.link) == [] and not r.truth.armed_seen


def test_a_second_autopilot_heard_before_arming_stops_the_flight():
    r = fly(seed=1, extra_sources=[_every_second(_foreign_heartbeat(armed=False), 0.3)])
    assert r.exit_code == 2 and "choose one with --target-system" in r.summary.message
    assert not r.truth.armed_seen and (400, 1.0) not in _commands(r.link)
    assert any("flying system 1 component 1: the first autopilot heard" in line for line in r.lines)


def test_target_system_flies_the_named_autopilot_and_ignores_the_other():
    hb2 = _foreign_heartbeat()
    r = fly(seed=1, preamble=[hb2], extra_sources=[_every_second(hb2, 0.5)], opts_kw={"target_system": 1})
    s = r.summary
    assert r.exit_code == 0 and s.completed, s.message
    assert s.link["rx_wrong_system"] >= 5
    assert any("flying system 1 component 1: named by --target-system" in line for line in r.lines)


def test_a_signed_mission_flies_end_to_end_against_the_signing_sitl(tmp_path):
    """--signing-key FILE: the bundled SITL signs with the key and accepts only correctly signed frames, the
    companion signs everything it sends; the mission completes (lockstep, over UDP, through the CLI)."""
    import json

    from flightctl.cli import main

    key = tmp_path / "key.hex"
    key.write_text("ab" * 32 + "\n")
    out, rec = tmp_path / "s.json", tmp_path / "rec"
    rc = main(["--profile", "short", "--signing-key", str(key), "--signing-link-id", "7", "--record", str(rec),
               "--json", str(out)])
    s = json.loads(out.read_text())
    assert rc == 0 and s["completed"], s["message"]
    from flightctl.io.tlog import scan_tlog

    records = scan_tlog((rec / "flight.tlog").read_bytes()).records
    ours = [r.packet for r in records if r.sysid == 245 and r.compid == 191]
    theirs = [r.packet for r in records if r.sysid == 1]
    assert len(ours) > 1000 and all(p[0] == 0xFD and p[2] & 1 for p in ours)       # every one signed
    assert len(theirs) > 1000 and all(p[0] == 0xFD and p[2] & 1 for p in theirs)
    bad = tmp_path / "bad.hex"
    bad.write_text("xyz")
    assert main(["--signing-key", str(bad)]) == 2


def test_a_companion_with_the_wrong_key_hears_no_autopilot():
    """Signed SITL, companion signing with another key: every frame is refused both ways, nothing flies."""
    r = fly(seed=1, signing_key=bytes(range(32)), opts_kw={"signing_key": bytes(32), "heartbeat_timeout_s": 2.0})
    assert r.exit_code == 1 and "no autopilot heartbeat" in r.summary.message
    assert not r.truth.armed_seen


def test_the_same_key_flies_signed_and_every_frame_sent_is_signed():
    key = bytes(range(32))
    r = fly(seed=1, signing_key=key, opts_kw={"signing_key": key, "signing_link_id": 3})
    assert r.exit_code == 0 and r.summary.completed, r.summary.message
    assert r.link.sent and all(d[0] == 0xFD and d[2] & 1 for d in r.link.sent)


@pytest.mark.parametrize("kill_s", [0.5, 3.5, 7.0])
def test_ardupilot_companion_killed_with_rates_output_holds_level(kill_s):
    """F7: kill -9 of the companion flying ArduPilot with body-rate setpoints. ArduPilot holds the last rate for
    GUID_TIMEOUT, then levels and holds altitude; at the default 3 s the held rate crashed the vehicle (here:
    crashes in 2 of 3 seeds at 2.5-5 s, 3 of 3 at 7 s). The companion now sets and checks GUID_TIMEOUT = 0.2 s
    before flying: the vehicle levels (under 20 deg) and holds, armed, in the air."""
    r = fly(autopilot="ardupilot", seed=2, profile=None, kill_s=kill_s, after_kill_s=8.0)
    t = r.truth
    assert r.summary is None                      # killed: nothing after the kill came from the companion
    assert t.crashes == 0 and t.max_tilt_after_kill_deg < 20.0 and t.final_tilt_deg < 5.0, t
    assert t.final_armed and t.final_mode == "GUIDED_NOGPS"
    if kill_s > 1.0:                              # (killed during the take-off, it holds wherever it was)
        assert t.final_alt_m > 0.5, t


def test_ardupilot_guid_timeout_is_set_and_checked():
    r = fly(autopilot="ardupilot", seed=1)
    assert r.summary.completed, r.summary.message
    assert abs(r.link.vehicle.params["guid_timeout_s"] - 0.2) < 1e-6


def test_a_dry_run_requests_the_telemetry_an_ardupilot_does_not_stream_by_default():
    """Issue 16 §1: ArduPilot streams only HEARTBEAT until asked, and a dry run sent nothing, so it never got
    telemetry ('telemetry incomplete after 10 s'). A dry run now sends the SET_MESSAGE_INTERVAL requests, which
    command no flight, and nothing else; the SITL here streams nothing but HEARTBEAT until asked."""
    quiet = [f"sitl.streams.onboard.{k}_hz=0" for k in (
        "sys_status", "highres_imu", "attitude", "attitude_quaternion", "local_position_ned", "global_position_int",
        "altitude", "distance_sensor", "scaled_pressure", "home_position", "extended_sys_state", "battery_status")]
    r = fly(autopilot="ardupilot", seed=1, overrides=quiet,
            opts_kw={"dry_run": True, "dry_run_duration_s": 2.0, "telemetry_timeout_s": 5.0})
    s = r.summary
    assert s.completed and s.message == "dry run: nothing was sent but the telemetry requests", s.message
    assert s.setpoints_sent == 0 and not r.truth.armed_seen
    kinds = {d[7] | d[8] << 8 | d[9] << 16 for d in r.link.sent}
    assert kinds == {76} and {c[0] for c in _commands_all(r.link)} == {511}     # COMMAND_LONG 511 only


def _commands_all(link) -> list:
    return [c for c in (_command_long(d) for d in link.sent) if c is not None]
