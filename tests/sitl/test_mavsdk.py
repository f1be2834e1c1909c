"""Acceptance: MAVSDK 4.x (the native ctypes binding, mavsdk.asyncio) flies the SITL.

It connects, reads position_velocity_ned, attitude_euler, imu, in_air, armed, flight_mode and an all-OK health,
arms, starts offboard with set_attitude and (separately) set_attitude_rate and climbs each time, stops offboard
(Hold), and lands with action.land, which also disarms. The SITL runs in a thread at x4 real time.
"""

from __future__ import annotations

import asyncio
import socket

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action.action import ActionAsync
from mavsdk.asyncio.plugins.offboard.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import Attitude, AttitudeRate
from mavsdk.plugins.telemetry import FlightMode

from tests.sitl.helpers import config, sitl_server

SPEED = 4.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def first(gen, timeout_s: float = 10.0):
    """The next value of a MAVSDK subscription."""
    async def get():
        async for value in gen:
            return value
    try:
        return await asyncio.wait_for(get(), timeout_s)
    finally:
        await gen.aclose()


async def until(make_gen, pred, timeout_s: float):
    """Poll a subscription until ``pred(value)``; returns the last value."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    value = None
    while loop.time() < end:
        value = await first(make_gen(), max(0.1, end - loop.time()))
        if pred(value):
            return value
        await asyncio.sleep(0.05)
    return value


async def fly(port: int, srv) -> dict:
    out: dict = {}
    conf = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
    async with Mavsdk(conf) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

        out["pv"] = await first(tel.subscribe_position_velocity_ned())
        out["euler"] = await first(tel.subscribe_attitude_euler())
        out["imu"] = await first(tel.subscribe_imu())
        out["in_air0"] = await first(tel.subscribe_in_air())
        out["armed0"] = await first(tel.subscribe_armed())
        out["mode0"] = await first(tel.subscribe_flight_mode())
        health = await until(tel.subscribe_health, lambda h: all(vars(h).values()), 15.0)
        out["health"] = vars(health)

        await action.arm()
        out["armed1"] = await until(tel.subscribe_armed, bool, 5.0)

        # offboard with set_attitude: a stream first (PX4 needs one recent setpoint; here 1.5 s of them), then start
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.56))
        await asyncio.sleep(1.5 / SPEED)
        await offboard.start()
        out["mode_att"] = await until(tel.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0)
        pv = await until(tel.subscribe_position_velocity_ned, lambda p: p.position.down_m < -1.5, 10.0)
        out["climb_att_down_m"] = pv.position.down_m
        out["in_air1"] = await until(tel.subscribe_in_air, bool, 5.0)
        await offboard.stop()
        out["mode_hold1"] = await until(tel.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0)

        # offboard with set_attitude_rate, from Hold
        start_down = (await first(tel.subscribe_position_velocity_ned())).position.down_m
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.56))
        await asyncio.sleep(1.5 / SPEED)
        await offboard.start()
        out["mode_rate"] = await until(tel.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0)
        pv = await until(tel.subscribe_position_velocity_ned,
                         lambda p: p.position.down_m < start_down - 1.0, 10.0)
        out["climb_rate_delta_m"] = start_down - pv.position.down_m
        await offboard.stop()
        out["mode_hold2"] = await until(tel.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0)

        await action.land()
        out["mode_land"] = await until(tel.subscribe_flight_mode, lambda m: m == FlightMode.LAND, 5.0)
        out["armed_end"] = await until(tel.subscribe_armed, lambda a: not a, 40.0)
        out["in_air_end"] = await until(tel.subscribe_in_air, lambda a: not a, 5.0)
        out["alt_end_m"] = -srv.vehicle.dyn.x[2]
    return out


def test_mavsdk_connects_reads_telemetry_flies_offboard_and_lands():
    port = free_udp_port()
    with sitl_server(config(), port, speed=SPEED) as srv:
        out = asyncio.run(asyncio.wait_for(fly(port, srv), 150.0))
    assert abs(out["pv"].position.down_m) < 0.5 and abs(out["pv"].velocity.down_m_s) < 0.5
    assert abs(out["euler"].roll_deg) < 5 and abs(out["euler"].pitch_deg) < 5
    assert out["imu"].acceleration_frd.down_m_s2 == pytest.approx(-9.81, abs=1.0)
    assert out["in_air0"] is False and out["armed0"] is False and out["mode0"] == FlightMode.HOLD
    assert all(out["health"].values()), out["health"]
    assert out["armed1"] is True
    assert out["mode_att"] == FlightMode.OFFBOARD and out["climb_att_down_m"] < -1.5 and out["in_air1"] is True
    assert out["mode_hold1"] == FlightMode.HOLD
    assert out["mode_rate"] == FlightMode.OFFBOARD and out["climb_rate_delta_m"] > 1.0
    assert out["mode_hold2"] == FlightMode.HOLD
    assert out["mode_land"] == FlightMode.LAND
    assert out["armed_end"] is False and out["in_air_end"] is False and out["alt_end_m"] < 0.05


async def _gps_and_hud(port: int, ardupilot: bool) -> dict:
    out: dict = {}
    conf = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(conf) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel = TelemetryAsync(system)
        if ardupilot:
            # ArduPilot sends GPS_RAW_INT / VFR_HUD only when asked: MAVSDK asks with SET_MESSAGE_INTERVAL
            await tel.set_rate_gps_info(5.0)
            await tel.set_rate_fixedwing_metrics(5.0)
        out["gps_info"] = await first(tel.subscribe_gps_info(), 10.0)
        out["raw_gps"] = await first(tel.subscribe_raw_gps(), 10.0)
        out["hud"] = await first(tel.subscribe_fixedwing_metrics(), 10.0)
    return out


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_gps_info_and_hud_yield(autopilot):
    port = free_udp_port()
    with sitl_server(config(f"sitl.autopilot={autopilot}"), port, speed=1.0):
        out = asyncio.run(asyncio.wait_for(_gps_and_hud(port, autopilot == "ardupilot"), 60.0))
    assert out["gps_info"].num_satellites > 0 and out["gps_info"].fix_type.name == "FIX_3D"
    home = config().sitl.home
    assert out["raw_gps"].latitude_deg == pytest.approx(home.lat_deg, abs=1e-5)
    assert out["raw_gps"].absolute_altitude_m == pytest.approx(home.alt_amsl_m, abs=0.5)
    assert abs(out["hud"].climb_rate_m_s) < 0.5 and out["hud"].throttle_percentage == 0


async def _mavsdk_example(port: int, srv) -> dict:
    """MAVSDK's own offboard example: arm, set_attitude once, start() at once (no wait for a stream)."""
    out: dict = {}
    conf = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
    async with Mavsdk(conf) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        await until(tel.subscribe_health, lambda h: all(vars(h).values()), 15.0)
        await action.arm()
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6))
        try:
            await offboard.start()
            out["started"] = True
        except Exception as exc:  # noqa: BLE001 - MAVSDK raises OffboardError on a refused mode change
            out["started"] = f"{type(exc).__name__}: {exc}"
        out["mode"] = await until(tel.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0)
        pv = await until(tel.subscribe_position_velocity_ned, lambda p: p.position.down_m < -0.5, 10.0)
        out["down_m"] = pv.position.down_m
    return out


def test_mavsdk_offboard_example_set_attitude_once_then_start_is_accepted():
    """PX4 accepts OFFBOARD as soon as one setpoint is recent (COM_OF_LOSS_T): MAVSDK's examples do exactly
    this, and the imitation used to refuse them (it wanted more than 1 s of stream)."""
    port = free_udp_port()
    with sitl_server(config(), port, speed=2.0) as srv:
        out = asyncio.run(asyncio.wait_for(_mavsdk_example(port, srv), 90.0))
    assert out["started"] is True, out["started"]
    assert out["mode"] == FlightMode.OFFBOARD and out["down_m"] < -0.5
