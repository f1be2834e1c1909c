"""ArduPilot's rules (flightctl.autopilots.ardupilot) and the companion's use of them: type_mask all-or-none,
the attitude-target model of rate output, refused outputs, the spool-up signal, the altitude source
negotiation, a link's stale backlog and the heading at the start."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightctl.autopilots import ardupilot as apm
from flightctl.companion import CompanionOptions
from flightctl.session.flight import FlightSession
from flightctl.config import load_config
from flightctl.control import mapping
from flightctl.frames import euler_to_quaternion, quaternion_to_euler
from flightctl.mavlink import events as ev
from flightctl.mavlink.codec import Codec
from flightctl.types import AttitudeSample, BaroSample, ImuSample, PositionSample

CFG = load_config()


class _Sink:
    def __init__(self):
        self.sent = []

    def send(self, data):
        self.sent.append(bytes(data))


def _decode(data: bytes):
    return mavlink2.MAVLink(None).decode(bytearray(data))


# ----------------------------------------------------------------------------------------- type_mask
def test_attitude_setpoints_use_all_rate_fields_or_none_on_ardupilot():
    sp_ff = mapping.attitude_setpoint((0.1, -0.05, 1.0), 0.4, 1000, yaw_rate_ff_rad_s=0.3)
    sp = mapping.attitude_setpoint((0.1, -0.05, 1.0), 0.4, 1000)
    c = Codec()
    assert _decode(c.encode_setpoint(sp_ff)).type_mask == 3          # PX4 / imitation: yaw-rate feed-forward
    c.rate_fields_all_or_none = True
    m = _decode(c.encode_setpoint(sp_ff))
    assert m.type_mask & 7 == 0 and m.body_yaw_rate == pytest.approx(0.3) and m.body_roll_rate == 0.0
    assert _decode(c.encode_setpoint(sp)).type_mask & 7 == 7
    assert apm.attitude_type_mask(None) == (7, (0.0, 0.0, 0.0))


def test_actuator_output_is_refused_with_one_line_naming_the_firmware_and_mode():
    line = apm.refuse_output("actuator")
    assert "ArduPilot" in line and "--output actuator" in line and "\n" not in line
    assert apm.refuse_output("rates") is None and apm.refuse_output("attitude") is None


def test_free_to_move_only_once_armed_and_off_the_ground_state():
    assert not apm.free_to_move(False, 2)
    assert not apm.free_to_move(True, 1)
    assert not apm.free_to_move(True, None)
    assert apm.free_to_move(True, 2) and apm.free_to_move(True, 3)


# ------------------------------------------------------------------------------- rate-output mapping
def test_predict_target_turns_the_reported_target_by_the_rates_sent_since():
    q0 = euler_to_quaternion(0.0, 0.0, 0.5)
    # 0.2 rad/s of roll rate from t = 0 to t = 0.5 s (sent at -0.1 s, in force at the report), then 0 rad/s
    sent = [(-100_000, (0.2, 0.0, 0.0)), (500_000, (0.0, 0.0, 0.0))]
    q = apm.predict_target(q0, 0, sent, 1_000_000)
    roll, pitch, yaw = quaternion_to_euler(*q)
    assert roll == pytest.approx(0.1, abs=1e-9) and pitch == pytest.approx(0.0, abs=1e-9)
    assert yaw == pytest.approx(0.5, abs=1e-9)


def test_rates_toward_attitude_close_the_gap_in_tau_and_are_clamped():
    q_t = euler_to_quaternion(0.0, 0.0, 0.3)
    q_d = euler_to_quaternion(0.05, 0.0, 0.3)
    p, q, r = apm.rates_toward_attitude(q_t, q_d, 0.1)
    assert p == pytest.approx(0.5, rel=1e-6) and abs(q) < 1e-9 and abs(r) < 1e-9
    # integrating the command for tau moves the target by the whole gap (to first order)
    q1 = apm.predict_target(q_t, 0, [(0, (p, q, r))], 100_000)
    assert quaternion_to_euler(*q1)[0] == pytest.approx(0.05, abs=1e-6)
    big = apm.rates_toward_attitude(q_t, euler_to_quaternion(0.0, 0.0, 0.3 + math.pi / 2), 0.1, (4.0, 4.0, 1.0))
    assert big[2] == 1.0
    assert apm.rates_toward_attitude(q_t, q_t, 0.1) == (0.0, 0.0, 0.0)


def test_codec_decodes_attitude_target_and_global_position_int_altitude():
    peer = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    c = Codec(target_system=1, baro_from="GLOBAL_POSITION_INT")
    q = euler_to_quaternion(0.1, 0.0, 0.0)
    data = peer.attitude_target_encode(1234, 7, q, 0.1, 0.2, 0.3, 0.45).pack(peer)
    data += peer.global_position_int_encode(2000, 0, 0, 0, 1500, 0, 0, 0, 0).pack(peer)
    events = c.feed(data)
    at = next(e for e in events if isinstance(e, ev.AttitudeTarget))
    assert at.t_us == 1_234_000 and at.q_wxyz == pytest.approx(q) and at.thrust_norm == pytest.approx(0.45)
    baro = next(e for e in events if isinstance(e, BaroSample))
    assert baro.t_us == 2_000_000 and baro.alt_m == pytest.approx(1.5)


# ------------------------------------------------------------------------------------ the companion
def _companion(**opts):
    lines = []
    comp = FlightSession(CFG, CompanionOptions(**opts), log=lines.append)
    comp.now_us = 4000
    return comp, lines


def test_altitude_source_falls_back_when_denied_and_says_so_in_one_line():
    comp, lines = _companion()
    comp.streams.results = {141: 2, 32: 0}
    comp.streams.choose_altitude_source(comp.now_us)
    assert comp.codec.baro_from == "LOCAL_POSITION_NED"
    assert lines == ["altitude: ALTITUDE request DENIED: using LOCAL_POSITION_NED (32) -z"]


def test_altitude_source_that_never_comes_is_given_up():
    comp, lines = _companion(dry_run=True)
    comp.streams.results = {141: 0, 32: 0}
    comp.streams.choose_altitude_source(comp.now_us)
    assert comp.codec.baro_from == "ALTITUDE" and lines == []
    comp.on_event(AttitudeSample(10_000, (0.0, 0.0, 0.0)))
    comp.now_us = 4000 + 1_000_000
    comp.streams.check_streams(comp.now_us, comp.last_t_us)
    assert comp.codec.baro_from == "ALTITUDE"            # 1 s: not yet
    comp.now_us = 4000 + 2_100_000
    comp.streams.check_streams(comp.now_us, comp.last_t_us)
    assert comp.codec.baro_from == "LOCAL_POSITION_NED"
    assert lines == ["altitude: no ALTITUDE in 2 s: using LOCAL_POSITION_NED (32) -z"]


def test_no_altitude_measurement_is_not_ready():
    comp, _ = _companion()
    for e in (ImuSample(10_000, (0, 0, 0), (0, 0, -9.81)), AttitudeSample(10_000, (0.0, 0.0, 0.0)),
              PositionSample(10_000, 0.0, 0.0)):
        comp.on_event(e)
    assert "BaroSample" in comp._needed_telemetry()
    assert not comp.sequence._telemetry_ready()


def test_the_core_waits_for_a_heartbeat_and_an_attitude_and_drops_a_stale_backlog():
    comp, _ = _companion()
    old_pos = ev.LocalPosition(1_000_000, (5.0, 5.0, -2.0), (0.0, 0.0, 0.0))
    comp.on_event(old_pos)
    comp.on_event(PositionSample(1_000_000, 5.0, 5.0))
    comp.on_event(AttitudeSample(1_000_000, (0.0, 0.0, 0.3)))
    comp._maybe_make_core()
    assert comp.core is None                   # no heartbeat: which autopilot's rules the core takes is not known
    comp, _ = _companion()                     # a heartbeat first, then a position without an attitude
    comp.on_event(ev.Heartbeat(1, 1, "PX4", 12, 2, 1, 0, 3, False, "MANUAL"))
    comp.on_event(old_pos)
    comp.on_event(PositionSample(1_000_000, 5.0, 5.0))
    comp._maybe_make_core()
    assert comp.core is None                   # a position, no attitude: the heading is not known yet
    comp.on_event(PositionSample(12_000_000, 1.0, 2.0))
    comp.on_event(ev.LocalPosition(12_000_000, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0)))
    comp.on_event(AttitudeSample(12_000_000, (0.0, 0.0, 0.7)))
    comp._maybe_make_core()
    assert comp.core is not None
    assert all(e.t_us >= 11_000_000 for e in comp.pending)          # the 11 s old backlog is gone
    assert comp.origin == (1.0, 2.0, 0.0)                            # the start is where the vehicle is now
    assert comp.core.mission._heading[0] == pytest.approx(0.7)       # and the turn starts from the vehicle's heading


def test_stream_acks_are_matched_to_the_requests_by_order():
    comp, lines = _companion(dry_run=True)
    list(comp.sequence._request_streams({105: 5000, 141: 20000, 32: 20000}))
    for result in (0, 2):
        comp.on_event(ev.CommandAck(1, 1, 511, result, "", 0, 0, 245, 191))
    comp.streams.take_acks(comp.now_us)
    assert comp.codec.baro_from == "ALTITUDE" and comp.streams.results == {}     # one ack still due
    comp.on_event(ev.CommandAck(1, 1, 511, 0, "", 0, 0, 245, 191))
    comp.streams.take_acks(comp.now_us)
    assert comp.streams.results == {105: 0, 141: 2, 32: 0}
    assert comp.codec.baro_from == "LOCAL_POSITION_NED"
    assert lines == ["altitude: ALTITUDE request DENIED: using LOCAL_POSITION_NED (32) -z"]


def test_stream_results_unknown_when_an_ack_is_lost():
    comp, lines = _companion(dry_run=True)
    list(comp.sequence._request_streams({105: 5000, 141: 20000}))
    comp.on_event(ev.CommandAck(1, 1, 511, 2, "", 0, 0, 245, 191))
    comp.now_us = comp.streams.sent_us + 1_100_000
    comp.streams.take_acks(comp.now_us)
    assert comp.streams.results == {105: None, 141: None} and comp.codec.baro_from == "ALTITUDE"


class _Sent:
    """What a session sends: its Send steps (run) and its outbox."""

    def __init__(self, comp):
        self.comp, self.frames = comp, []

    def run(self, steps):
        self.frames += [step.data for step in steps]

    def intervals(self):
        self.frames += self.comp.take_outbox()
        msgs = [_decode(f) for f in self.frames]
        return [m.param1 for m in msgs if m.get_type() == "COMMAND_LONG" and m.command == 511]


def test_raw_estimator_asks_for_the_scaled_imu_when_highres_imu_is_refused():
    comp, lines = _companion(dry_run=True, estimator="sensor_ekf")
    sent = _Sent(comp)
    sent.run(comp.sequence._request_streams({105: 5000, 30: 5000, 32: 20000}))
    for result in (2, 0, 0):                   # HIGHRES_IMU denied
        comp.on_event(ev.CommandAck(1, 1, 511, result, "", 0, 0, 245, 191))
    comp.streams.take_acks(comp.now_us)
    assert sent.intervals()[-2:] == [26.0, 29.0]
    assert lines[-1] == ("IMU: HIGHRES_IMU (105) request DENIED: requesting SCALED_IMU (26) and SCALED_PRESSURE (29) "
                         "instead")
    comp.streams.check_streams(comp.now_us, comp.last_t_us)
    assert sent.intervals().count(26.0) == 1          # once


def test_raw_estimator_asks_for_the_scaled_imu_when_no_imu_sample_comes():
    comp, lines = _companion(dry_run=True, estimator="sensor_ekf")
    sent = _Sent(comp)
    sent.run(comp.sequence._request_streams({105: 5000, 30: 5000}))
    comp.on_event(AttitudeSample(10_000, (0.0, 0.0, 0.0)))
    comp.now_us += 1_000_000
    comp.streams.check_streams(comp.now_us, comp.last_t_us)
    assert 26.0 not in sent.intervals()                # 1 s: not yet
    comp.now_us += 1_100_000
    comp.streams.check_streams(comp.now_us, comp.last_t_us)
    assert sent.intervals()[-2:] == [26.0, 29.0]
    assert any(line.startswith("IMU: no IMU sample in 2 s") for line in lines)


def test_the_kf_estimator_does_not_ask_for_the_scaled_imu():
    comp, lines = _companion(dry_run=True)
    sent = _Sent(comp)
    sent.run(comp.sequence._request_streams({105: 5000}))
    comp.on_event(ev.CommandAck(1, 1, 511, 2, "", 0, 0, 245, 191))
    comp.streams.take_acks(comp.now_us)
    assert 26.0 not in sent.intervals() and not any(line.startswith("IMU:") for line in lines)


# ----------------------------------------------------------------------------------------- the tilt's heading
@pytest.mark.parametrize("output", ["rates", "attitude"])
def test_on_ardupilot_the_tilt_points_the_thrust_where_the_smc_wants_it_while_the_vehicle_still_turns(output):
    """Both outputs end in an attitude target (roll_d, pitch_d, psi_d) that ArduCopter flies whole, tilting its
    thrust vector first: the tilt must be resolved about psi_d. Resolved about the current heading (how rate
    output did it, as for PX4's rate loop), a fresh vehicle at heading 0 asked for psi_d 90 deg and a push
    north had its thrust vector pointed east (its first flight's east step settled 0.3 s later)."""
    from dataclasses import replace

    import numpy as np

    from flightctl.companion import flight_core
    from flightctl.frames import rotation_body_to_ned

    core = flight_core(CFG, "kf", None, output, [AttitudeSample(0, (0.0, 0.0, 0.0))], (0.0, 0.0, 0.0), 0,
                       ardupilot=True)
    assert core.controller.tilt_at_commanded_heading
    core.start_mission(0)
    tick = core.step(10_000)
    est = replace(tick.est, euler_rad=(0.0, 0.0, 0.0), pos_ned_m=(0.0, 0.0, -1.0), vel_ned_m_s=(0.0, 0.0, 0.0))
    ref = replace(tick.ref, pos_ned_m=(0.3, 0.0, -1.0), vel_ned_m_s=(0.0, 0.0, 0.0), acc_ned_m_s2=(0.0, 0.0, 0.0),
                  yaw_rad=math.pi / 2)
    out = core.controller.update(est, ref, 0.0, 0.005)
    r = np.array(rotation_body_to_ned(*out.euler_des_rad))
    thrust_dir = -r[:, 2]                       # the rotors push along -z_b
    assert thrust_dir[0] > 0.05 and abs(thrust_dir[1]) < 0.01 * thrust_dir[0], thrust_dir
    # PX4's rate output keeps resolving the tilt about the heading the body has (its rate loop acts on it)
    px4 = flight_core(CFG, "kf", None, "rates", [AttitudeSample(0, (0.0, 0.0, 0.0))], (0.0, 0.0, 0.0), 0)
    assert not px4.controller.tilt_at_commanded_heading
    assert apm.tilt_at_commanded_heading(output)


# ----------------------------------------------------------------------------------------- the altitude filter
def test_arducopter_altitude_filter_follows_a_lift_off_surge_without_lagging():
    """ArduCopter SITL's vehicle sticks to the pad and then breaks free: its own altitude (LOCAL_POSITION_NED,
    centimetre-grade) shows about +5 m/s^2 for 0.2 s. With the altitude's R of a barometer (8 cm) the filter
    trusted its thrust model over the measurement and its climb rate ran 0.3 m/s short 0.15 s after the surge:
    the SMC reacted late, and under CPU load the altitude overshot 5.4-8.7 %. The vehicle's estimator file
    gives the measurement the R it has (1 cm)."""
    from pathlib import Path

    from flightctl.estimation.kalman import KalmanEstimator

    veh = Path(__file__).resolve().parents[2] / "params" / "vehicles"
    cfg = load_config(files={"vehicle": veh / "arducopter-sitl.yaml",
                             "estimator": veh / "arducopter-sitl-estimator.yaml"})
    v = cfg.vehicle
    kf = KalmanEstimator(cfg.estimator, v, (0.0, 0.0, -1.0), 0.0, 0, on_ground=False)
    kf.set_actuators((v.mass_kg * v.gravity_m_s2, 0.0, 0.0, 0.0), 0.0)      # hover thrust: the model sees no climb
    h, vz, dt = 1.0, 0.0, 0.005
    for k in range(1, 271):                    # 200 Hz IMU and attitude, 50 Hz altitude; the surge at 1.0-1.2 s
        t = k * dt
        a = 5.0 if 1.0 <= t < 1.2 else 0.0
        vz += a * dt
        h += vz * dt
        t_us = int(round(t * 1e6))
        samples = [ImuSample(t_us, (0.0, 0.0, 0.0), (0.0, 0.0, -(9.81 + a))), AttitudeSample(t_us, (0.0, 0.0, 0.0))]
        if k % 4 == 0:
            samples.append(BaroSample(t_us, h))
        kf.process(samples)
    est = kf.estimate_at(int(round(1.35e6)))
    assert -est.vel_ned_m_s[2] == pytest.approx(vz, abs=0.1), (-est.vel_ned_m_s[2], vz)
    assert -est.pos_ned_m[2] == pytest.approx(h, abs=0.03)
