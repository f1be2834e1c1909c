"""The offboard companion: fly a mission on a PX4 or ArduPilot autopilot over MAVLink.

This is the top layer (it reads the clock and does I/O through :class:`flightctl.io.link.Link`).
Everything it decides with is the shared core: :class:`flightctl.core.FlightCore` (estimator,
guidance, sliding-mode controller), :mod:`flightctl.control.mapping` (U1..U4 to SET_ATTITUDE_TARGET
or SET_ACTUATOR_CONTROL_TARGET, docs/model.md §10), :mod:`flightctl.safety.failsafe` and the sans-IO
:class:`flightctl.mavlink.codec.Codec`. There is no second estimator or controller here.

Flight sequence (each step has a timeout and a clear message when the autopilot refuses):

1. wait for an autopilot HEARTBEAT (the --target-system, else the first rotorcraft autopilot as component 1;
   a second one heard before arming stops the flight), identify PX4 / ArduPilot;
2. request the telemetry rates, read the hover thrust (MPC_THR_HOVER / MOT_THST_HOVER) and, on
   ArduPilot, set GUID_OPTIONS bit 3 (thrust is thrust) and GUID_TIMEOUT (0.2 s: losing the companion
   levels the vehicle), each checked by its PARAM_VALUE;
3. wait until every telemetry stream is fresh and the estimator has converged;
4. start streaming setpoints (idle thrust) before any mode switch, as PX4 requires;
5. arm, then switch to OFFBOARD (PX4) or GUIDED_NOGPS (ArduPilot);
6. fly the mission profile (mission time 0 = the tick offboard is confirmed);
7. when the mission's landing has idled the motors on the ground: disarm, write the summary.

Safety (flightctl.safety): the failsafe's table each tick; crash signs (flightctl.safety.crash) make a failsafe
and a summary that is never completed; the land and disarm commands are re-sent until the heartbeat shows
them (flightctl.safety.commands).

Ticks: ``tick_source='wall'`` runs the control loop at ``rate_hz`` on the wall clock (a real
vehicle); ``'telemetry'`` ticks each time the autopilot's clock (from message timestamps) has
advanced one control period, which is how a lockstep simulator is flown. Either way the core is
fed the message timestamps, never the arrival time. On the wall clock each tick is stamped with the
autopilot's time, from TIMESYNC exchanges (one request a second; :class:`TimesyncEstimator`) or, with
``clock='telemetry'`` or before the first reply, from the newest telemetry timestamp plus its age.
"""

from __future__ import annotations

import math
import select
import sys
import time
from bisect import bisect_right
from collections import deque
from dataclasses import asdict, dataclass, field
from operator import attrgetter
from pathlib import Path

import numpy as np

from flightctl.autopilots import ardupilot as apm
from flightctl.control import mapping, mapping_kernel, smc_kernel
from flightctl.core import FlightCore
from flightctl.estimation import kalman, sensor_kernels
from flightctl.frozen import maker
from flightctl.guidance import segments
from flightctl.io.flightlog import FlightTableWriter
from flightctl.io.tlog import TlogWriter
from flightctl.mavlink import events as ev
from flightctl.mavlink.codec import Codec, signing_timestamp
from flightctl.mavlink.timesync import TimesyncEstimator
from flightctl.safety.commands import EXPIRED, RetriedCommand
from flightctl.safety.crash import CrashDetector
from flightctl.safety.limits import MissionLimits, limits_breach
from flightctl.safety.failsafe import (EXIT, HANDBACK, LAND, NOMINAL, Failsafe, FailsafeConfig, FailsafeInputs,
                                       estimate_fault)
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample

_make_failsafe_inputs = maker(FailsafeInputs)
_SAMPLES = (ImuSample, AttitudeSample, PositionSample, BaroSample, MagSample)
_T_US = attrgetter("t_us")

OUTPUTS = ("rates", "attitude", "actuator")
CLOCKS = ("timesync", "telemetry")
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
LANDED_ON_GROUND = 1
COMPANION_SYSID = 245      # the companion's MAVLink system id (ground stations use 255)
MAV_AUTOPILOT_INVALID = 8
MAV_COMP_ID_AUTOPILOT1 = 1
#: MAV_TYPE of the vehicles the companion flies: quadrotor, coaxial, helicopter, hexarotor, octorotor,
#: tricopter, dodecarotor, decarotor (rotorcraft; a GCS, an onboard computer or a gimbal is never chosen)
VEHICLE_TYPES = frozenset((2, 3, 4, 13, 14, 15, 29, 35))
#: tries of a COMMAND_LONG, step_timeout_s / 8 apart: 24 so that a link losing 60 % each way (16 % of the
#: round trips get through) still gets one through with 98 % odds
_COMMAND_ATTEMPTS = 24
#: the autopilot's position may move this much on the ground before arming [m] (Companion._reanchor_if_drifted)
REANCHOR_DRIFT_M = 0.03
#: landing: the vehicle is on the ground when it has not descended (|v_d| below this [m/s]) for this long [s]
#: while its reference is this far below it [m] (Companion._touchdown_check)
TOUCHDOWN_STALL_SPEED_M_S, TOUCHDOWN_STALL_S, TOUCHDOWN_GAP_M = 0.05, 1.0, 0.1
#: ... and only while the position telemetry is this fresh [us]
TOUCHDOWN_FRESH_US = 200_000
#: armed, before the mission starts: idle this long, then look at that drift [s]
REANCHOR_SETTLE_S = 0.5
#: the failsafe's land command is re-sent every 0.5 s (and the disarm every 1 s) until the heartbeat shows it
_SAFETY_RETRY_US = 500_000
#: after an ACCEPTED ACK, how long the heartbeat gets to show the command's effect before it is re-sent [s]
_STATE_WAIT_S = 1.5
#: how long an armed first autopilot's link is listened to for a second one [s] (heartbeats come at 1 Hz)
_TARGET_WINDOW_S = 1.2

#: Attitude output hands roll/pitch/yaw to the autopilot's attitude loop, which is slower than the SMC's
#: own inner loop (PX4 MC_ROLL_P 6.5/s over a 50 ms rate loop against the SMC's ~20 rad/s): the outer loop
#: must be slower too (time-scale separation, docs/model.md §6). With the default north/east gains it
#: oscillated (5 % settling 6-7 s); with these it settles in 1.7 s. Overridden by explicit --set values.
ATTITUDE_OUTPUT_GAINS = ("controller.axes.north.k=1.0", "controller.axes.east.k=1.0",
                         "controller.axes.north.boundary_layer=0.4", "controller.axes.east.boundary_layer=0.4")

#: Telemetry the companion asks for: message id -> interval [us]
_PARAM_SET_ATTEMPTS = 24         # PARAM_SET of GUID_OPTIONS / GUID_TIMEOUT, 0.5 s each (as _COMMAND_ATTEMPTS)
#: ArduPilot's GUID_TIMEOUT the companion sets and checks before flying [s] (docs/real-drone.md: losing the
#: companion): 40 setpoints at 200 Hz; ArduPilot's own lower limit is 0.1 s
GUID_TIMEOUT_S = 0.2
STREAMS_US = {105: 5_000, 30: 5_000, 32: 20_000, 141: 20_000, 245: 200_000, 1: 200_000}
#: where the altitude measurement (BaroSample) comes from, in order of preference: message id, the codec's
#: ``baro_from`` name, and how the one-line notice names it
ALTITUDE_SOURCES = ((141, "ALTITUDE", "ALTITUDE (141) altitude_local"),
                    (32, "LOCAL_POSITION_NED", "LOCAL_POSITION_NED (32) -z"),
                    (33, "GLOBAL_POSITION_INT", "GLOBAL_POSITION_INT (33) relative_alt"),
                    (105, "HIGHRES_IMU", "HIGHRES_IMU (105) pressure_alt"))
#: altitude sources that are the autopilot's fused estimate (centimetre-grade), not a barometer
PRECISE_ALTITUDE_SOURCES = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")
#: with one of them, the height above the pad that means lift-off [m]
LIFTOFF_MEASURED_M = 0.08
#: samples this much older than the newest, when the filter starts, are a link's backlog: dropped [us]
STALE_BACKLOG_US = 1_000_000
#: a chosen altitude source that sends nothing for this long, while other telemetry comes, is given up [s]
ALTITUDE_SOURCE_WAIT_S = 2.0
_STREAM_ACK_WAIT_S = 1.0         # the SET_MESSAGE_INTERVAL acks are awaited this long
#: the raw-sensor estimator's IMU and pressure when HIGHRES_IMU (105) is refused or never comes (ArduPilot's
#: scaled IMU and barometer, which the codec decodes where HIGHRES_IMU is missing): message id -> interval [us]
IMU_FALLBACK_STREAMS_US = {26: 5_000, 29: 20_000}


def streams_for(autopilot: str) -> dict:
    """The telemetry requested from an autopilot (message id -> interval [us]): ArduPilot's own list
    (:data:`flightctl.autopilots.ardupilot.STREAMS_US`: no ALTITUDE, plus ATTITUDE_TARGET), else STREAMS_US."""
    return dict(apm.STREAMS_US) if autopilot.lower() == "ardupilot" else dict(STREAMS_US)


def _result_name(result: int) -> str:
    """MAV_RESULT name without its prefix, e.g. 'DENIED'."""
    return {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
            5: "IN_PROGRESS", 6: "CANCELLED"}.get(result, str(result))


def needed_telemetry(estimator: str) -> tuple:
    """Sample kinds (type names) the estimator needs before arming: the Kalman filter of the paper fuses
    the autopilot's attitude and position; the raw-sensor estimator ('raw') needs the IMU and the barometer."""
    if estimator == "raw":
        return ("ImuSample", "BaroSample")
    # (BaroSample: the altitude measurement; an estimator without one is not converged)
    return ("ImuSample", "AttitudeSample", "PositionSample", "BaroSample")


def flight_core(cfg, estimator: str, profile: str | None, output: str, pending, origin_ned_m, newest_t_us: int,
                switching: str | None = None, ardupilot: bool = False) -> FlightCore:
    """The FlightCore of a flight over MAVLink, made at the first tick that knows the vehicle's local position.

    Parameters
    ----------
    cfg : Config; estimator : 'kf' | 'none' | 'raw'; profile : mission profile name (None = default);
    output : 'rates' | 'attitude' | 'actuator'; switching : switching-law override (None = params).
    pending : the samples received so far and not yet fused (their timestamps [us], autopilot clock).
    origin_ned_m : the first LOCAL_POSITION_NED position, NED [m]: the mission's start point.
    newest_t_us : timestamp of the newest sample received [us] (autopilot clock).
    ardupilot : the vehicle is an ArduPilot one (its rules for the tilt's heading: flightctl.autopilots.ardupilot).

    The heading is the newest pending attitude sample's yaw [rad] (else the profile's); mission time 0 is
    put far in the future until :meth:`FlightCore.start_mission`; the filter starts at the oldest pending
    sample. The companion and the study's MAVLink runner (:mod:`flightctl.simulate_mavlink`) both use this.
    """
    yaw0 = None
    att = [e for e in pending if isinstance(e, AttitudeSample)]
    if att:
        yaw0 = att[-1].euler_rad[2]
    core = FlightCore(cfg, estimator, switching, profile=profile, t0_us=newest_t_us + 10**12,
                      origin_ned_m=origin_ned_m, yaw0_rad=yaw0)
    core.estimator.t_us = min(e.t_us for e in pending) if pending else newest_t_us
    # an attitude setpoint is (roll_d, pitch_d, psi_d) as a whole: resolve the tilt about psi_d
    core.controller.tilt_at_commanded_heading = (apm.tilt_at_commanded_heading(output) if ardupilot
                                                 else output == "attitude")
    return core


class CompanionError(RuntimeError):
    """A step of the flight sequence failed; the message says which and why."""


class TargetError(CompanionError):
    """Which autopilot to fly is ambiguous (two heard, none named): a usage error (exit 2)."""


class OutputRefused(CompanionError):
    """The autopilot does not accept the chosen output mode (e.g. --output actuator on PX4 >= 1.14): refused
    before arming, a usage error (exit 2)."""


class HandbackError(CompanionError):
    """The autopilot left our mode (a pilot took over): stop streaming and leave it alone."""


@dataclass(frozen=True)
class CompanionOptions:
    """Options of a companion run (units in the names)."""

    output: str = "rates"
    rate_hz: float = 200.0
    tau_rate_s: float = 0.05
    tick_source: str = "wall"
    #: live link: the autopilot's clock from TIMESYNC ('timesync') or from the telemetry's timestamps
    #: alone ('telemetry'); see Companion.ap_now_us and docs/real-drone.md §6
    clock: str = "timesync"
    dry_run: bool = False
    heartbeat_timeout_s: float = 10.0
    step_timeout_s: float = 5.0
    telemetry_timeout_s: float = 10.0
    land_timeout_s: float = 30.0
    prearm_timeout_s: float = 60.0     # ArduPilot: keep retrying a refused arm this long
    stream_before_offboard_s: float = 1.5
    mission_timeout_s: float | None = None
    record_dir: Path | None = None
    tlog_max_bytes: int = 50_000_000
    profile: str | None = None
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    #: the mission's limits: a flight that breaches them did not complete (flightctl.safety.limits)
    mission_limits: MissionLimits = field(default_factory=MissionLimits)
    limits: mapping.SetpointLimits = field(default_factory=mapping.SetpointLimits)
    status_line: bool = False
    dry_run_duration_s: float | None = None
    reorder_s: float = 0.025
    estimator: str = "kf"
    record_tlog: bool = True
    table_name: str = "flight.csv"
    param_overrides: tuple = ()        # the --set overrides of this flight, written to flight.meta.json
    #: our own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) on a live link, per second (0 = none: replays of
    #: recordings made before flightctl announced itself)
    heartbeat_hz: float = 1.0
    #: the autopilot to fly (--target-system / --target-component); 0 = choose (Companion._on_heartbeat)
    target_system: int = 0
    target_component: int = 0
    #: MAVLink 2 signing (--signing-key): the 32-byte key (None = unsigned) and our link id
    signing_key: bytes | None = field(default=None, repr=False)
    signing_link_id: int = 0
    #: a setpoint source that flies instead of the mission once offboard is confirmed (flightctl identify):
    #: ``setpoint(companion, tick, t_us) -> (Setpoint, U)``, ``over(companion) -> bool`` and, if it has one,
    #: ``on_event(event)`` with every decoded event; None: the SMC flies the mission profile
    setpoints: object | None = None


@dataclass
class FlightSummary:
    """What a flight did; written as JSON by ``--json`` (the study's metric keys plus these)."""

    completed: bool = False
    #: the flight was refused for a usage / input reason (which autopilot was ambiguous): exit 2
    input_error: bool = False
    #: a crash sign was seen (flightctl.safety.crash): never completed then
    crashed: bool = False
    failsafe: str | None = None
    autopilot: str | None = None
    output: str = ""
    thrust_calibration: str = ""
    loop_rate_hz: float = 0.0
    tick_jitter_ms: dict = field(default_factory=dict)
    setpoints_sent: int = 0
    setpoints_refused: int = 0        # non-finite setpoints never sent
    clamps_fired: dict = field(default_factory=dict)
    link: dict = field(default_factory=dict)
    estimator_rejected: dict = field(default_factory=dict)
    message: str = ""
    refused: bool = False             # the autopilot does not take this output mode (refused before arming)
    metrics: dict = field(default_factory=dict)


class Companion:
    """One flight of the companion over a :class:`Link` (see module docstring).

    Parameters
    ----------
    cfg : Config (flightctl.config).
    link : Link (or anything with recv(), send(bytes), fileno()).
    opts : CompanionOptions.
    clock : monotonic clock [s]; wall_us : Unix time [us] (read once, to date the tlog records).
    clock_us : the same monotonic clock in integer microseconds (default: from ``clock``).

    Time on a live link: the clock is read once per received datagram and once per control tick (a
    *snapshot*, in whole microseconds rounded down to 4 us, the .tlog's resolution); everything that
    datagram or tick decides uses that snapshot, and its .tlog records carry it (Unix time =
    snapshot + a fixed offset). A replay of the .tlog therefore sees exactly the times the live
    companion decided with (docs/replay.md).
    log : callable taking one line of text.
    forwarder : flightctl.io.forward.Forwarder, optional
        Ground stations (``--forward``): every read from the link is copied to them, and what they send passes
        its filter to the link, in each pump.
    """

    def __init__(self, cfg, link, opts: CompanionOptions = CompanionOptions(), clock=time.monotonic,
                 wall_us=lambda: time.time_ns() // 1000, log=print, clock_us=None, forwarder=None) -> None:
        if opts.output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, got {opts.output!r}")
        if opts.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {opts.clock!r}")
        if opts.tick_source not in ("wall", "telemetry"):
            raise ValueError(f"tick_source must be 'wall' or 'telemetry', got {opts.tick_source!r}")
        self.cfg, self.link, self.opts = cfg, link, opts
        self.clock, self.wall_us, self.log = clock, wall_us, log
        self._clock_us = clock_us if clock_us is not None else (lambda: int(clock() * 1e6))
        self._now_us = self._snapshot()
        #: Unix time of clock 0 [us], a multiple of 4 so that tlog times are exactly offset + snapshot
        self.wall_offset_us = (int(wall_us()) - self._now_us) & ~3
        #: lockstep: Unix time of simulated time 0 in the .tlog (the flight's start) [us]
        self._sim_epoch_us = (self.wall_offset_us + self._now_us) & ~3
        self._in_tick = False
        self._tick_start_us = self._now_us
        #: clock snapshot of the first valid message received (the .tlog's first record) [us]
        self._first_rx_us = None
        # (BodyRates: no branch of _on_event uses them; MagSample: only the raw-sensor estimator does)
        # the autopilot is chosen here (_on_heartbeat), not by the codec's first heartbeat
        self.codec = Codec(source_system=COMPANION_SYSID, body_rates=False, mag=opts.estimator == "raw",
                           target_system=opts.target_system, target_component=opts.target_component,
                           auto_target=False)
        if opts.signing_key is not None:
            # sign what we send and accept only correctly signed frames (the autopilot's policy too)
            self.codec.setup_signing(opts.signing_key, signing_timestamp(int(wall_us())), opts.signing_link_id)
        self._event_tap = getattr(opts.setpoints, "on_event", None)
        spec = getattr(link, "spec", None)
        self._datagrams = spec is not None and spec.kind in ("udpin", "udpout", "memory")
        self._whole_packets = bool(getattr(link, "whole_packets", False))   # a replayed .tlog
        # a link that waits itself (a replay) and one that delivers decoded events (a replayed ULog / DataFlash log)
        self._link_waits = hasattr(link, "wait")
        self._link_events = hasattr(link, "wait_events")
        # a replay link's hooks (flightctl.replay.link): checks each tick, gives back recorded stops
        self._link_on_tick = getattr(link, "on_tick", None)
        self._link_stops_due = getattr(link, "stops_due", None)
        #: a socket link's peer update, called after each read that held a valid frame (io.link.UdpLink)
        self._accept_peer = getattr(link, "accept_peer", None)
        self.forwarder = forwarder
        self.period_s = 1.0 / opts.rate_hz
        self.period_us = int(round(1e6 / opts.rate_hz))
        # per-tick constants, looked up once
        self._lockstep = opts.tick_source == "telemetry"
        self._reorder_us = int(opts.reorder_s * 1e6)
        v = cfg.vehicle
        #: the vehicle and loop constants of the rate-mode mapping (mapping.body_rate_setpoint's arguments)
        self._rate_map = (v.inertia_kg_m2, v.rotor_inertia_kg_m2, 1.0 if v.front_rear_spin_cw else -1.0,
                          opts.tau_rate_s, self.period_s, opts.limits.rate_max_rad_s)
        #: the U a dry run tells the estimator: hover thrust, no torque
        self._hover_u = (v.mass_kg * v.gravity_m_s2, 0.0, 0.0, 0.0)
        self.summary = FlightSummary(output=opts.output)
        self.failsafe = Failsafe(opts.failsafe)
        self.crash = CrashDetector()
        self._hb_rx_us = None              # clock snapshot of the newest autopilot HEARTBEAT [us]
        self._disarm_requested = False     # we asked for a disarm or the land mode (a disarm then is no crash sign)
        self._arm_sent = False             # we asked for arming (only then may a failure land the vehicle)
        #: the failsafe's land and disarm, re-sent until the heartbeat confirms them (flightctl.safety.commands)
        self._land_cmd = RetriedCommand("land", _SAFETY_RETRY_US, int(opts.land_timeout_s * 1e6))
        self._disarm_cmd = RetriedCommand("disarm", 2 * _SAFETY_RETRY_US, int(opts.land_timeout_s * 1e6))
        self.stop_requests = 0             # operator stops (SIGINT/SIGTERM), counted by the signal handler
        self._stops_seen = 0
        self.core: FlightCore | None = None
        self.thrust = mapping.ThrustCalibration.from_model(cfg.vehicle.mass_kg, cfg.vehicle.gravity_m_s2,
                                                           cfg.vehicle.u1_max_n)
        # link state
        self.hb: ev.Heartbeat | None = None
        self.acks: dict = {}
        self.params: dict = {}
        self.statustext: deque = deque(maxlen=20)
        #: PX4's EVENT messages (its status reports to a link that sent no GCS heartbeat): the newest few
        self.autopilot_events: deque = deque(maxlen=20)
        self.autopilot_version: ev.AutopilotVersion | None = None
        self.landed_state: int | None = None
        self.prearm_ok: bool | None = None
        #: ArduPilot (from the first heartbeat): its rules in flightctl.autopilots.ardupilot
        self._ardupilot = False
        #: SET_MESSAGE_INTERVAL results by message id (MAV_RESULT; None: no ack came)
        self.stream_results: dict = {}
        self._stream_order = None          # the stream requests awaiting their acks (message ids, in order)
        self._stream_acks: list = []
        self._streams_sent_us = 0
        self._stream_retry_us = 0       # ArduPilot: the last re-request of streams that have not come
        #: the altitude source in use (a codec baro_from name), the ones given up, when it was chosen [us]
        self.altitude_source: str | None = None
        self._precise_altitude = False
        self._altitude_given_up: list = []
        self._altitude_chosen_us = 0
        self._imu_fallback_sent = False
        #: ArduPilot: the newest ATTITUDE_TARGET, and the body rates sent since (t_us, (p, q, r))
        self.attitude_target: ev.AttitudeTarget | None = None
        self._rates_sent: deque = deque(maxlen=400)
        self._target_fallback = None       # (q, t_us): own integration when no ATTITUDE_TARGET comes
        #: pre-mission thrust: 0, or on ArduPilot after arming a small one that lets it spool up
        self._idle_thrust = 0.0
        self._airborne_said = False
        #: ArduPilot: the landing was handed to its LAND mode for the last centimetres
        self._land_handover = False
        self.pending: list = []
        #: the pending samples are in time order (each arrived no older than the newest before it)
        self._pending_sorted = True
        self.last_t_us: dict = {}          # sample kind -> newest message timestamp [us]
        self.ap_clock = None               # (autopilot t_us, arrival snapshot [us]) of the newest sample
        self.origin = None                 # first LOCAL_POSITION_NED: the mission's start point
        self.pos_ned = None
        self.streaming = False
        self.mission_done = False
        self._estimator_failed = False
        self.decision = None
        self.marker_us = None              # lockstep: simulation time of the last period marker [us]
        #: live link: TIMESYNC round trips and clock offset (the autopilot's clock of ap_now_us with
        #: opts.clock 'timesync'), and how far the telemetry clock ran behind the TIMESYNC one [us]
        self.timesync = TimesyncEstimator()
        self.clock_lag_us: list = []
        #: our next HEARTBEAT, Unix time [us] (None: at the first tick after anything was received)
        self._next_heartbeat_us = None
        self._stall_since_us = None        # landing: when the descent stalled (Companion._touchdown_check)
        self._heartbeat_us = int(1e6 / opts.heartbeat_hz) if opts.heartbeat_hz > 0 else 0
        self.heartbeats_sent = 0
        self._status_prev = None           # (messages received, tick time [s]) at the last status line
        self.marker_pending = False
        self.mission_started = False
        self.mission_t0_us = None
        self.tick_times: list = []
        self.last_tick = None              # (t_us, Tick) of the latest control tick
        #: every control tick's (t_us, Tick) when a list (a replay's per-tick record), else not kept
        self.tick_log: list | None = None
        self.records: dict = {k: [] for k in ("t", "pos", "ref", "eul", "des", "u")}
        self.table = self.tlog = None
        if opts.record_dir is not None:
            d = Path(opts.record_dir)
            d.mkdir(parents=True, exist_ok=True)
            self.table = FlightTableWriter(d / opts.table_name)
            if opts.record_tlog:
                self.tlog = TlogWriter(d / "flight.tlog", max_bytes=opts.tlog_max_bytes)
                write_meta(d / META_NAME, opts)
                self.codec.on_message_bytes = lambda b: self.tlog.write(b, self._tlog_time_us())

    # ------------------------------------------------------------------------------ link I/O
    def _send(self, data: bytes, request: bool = False) -> None:
        """Send (and record) one encoded message; a dry run sends nothing but telemetry requests
        (``request``: SET_MESSAGE_INTERVAL, which commands no flight)."""
        if (self.opts.dry_run and not request) or not data:
            return
        self.link.send(data)
        if not self._in_tick:
            self._now_us = self._snapshot()
        if self.tlog is not None:
            self.tlog.write(data, self._tlog_time_us())

    def _tlog_time_us(self) -> int:
        """Time of a .tlog record [us, Unix]: on a live link our clock snapshot (Unix time = snapshot + a fixed
        offset); in lockstep the simulated time (the last period marker, or a newer telemetry timestamp) after
        the Unix time the flight started, so that log viewers show the flight's own duration."""
        if self._lockstep:
            ap = self.ap_clock
            sim_us = max(self.marker_us or 0, ap[0] if ap is not None else 0)
            return self._sim_epoch_us + sim_us
        return self.wall_offset_us + self._now_us

    def _snapshot(self) -> int:
        """The clock now [us], rounded down to 4 us (the .tlog's resolution)."""
        return int(self._clock_us()) & ~3

    def _pump(self, timeout_s: float) -> None:
        """Wait up to timeout_s for link data, parse it and dispatch the events.

        A link with ``wait(timeout_s)`` does its own waiting (a replayed log advances its clock); one
        with ``wait_events(timeout_s)`` waits and delivers decoded samples and events directly (a replayed ULog or
        DataFlash log, which is not MAVLink)."""
        if self._link_waits:
            if self._link_events:
                self._deliver(self.link.wait_events(timeout_s))
                return
            self.link.wait(timeout_s)
        elif timeout_s > 0:
            fd = self.link.fileno()
            if fd >= 0:
                select.select([fd], [], [], timeout_s)
            else:
                time.sleep(min(timeout_s, 0.001))
        # up to 64 reads, each decoded (a whole packet of a replayed .tlog, else bytes of the stream or a
        # datagram) and its events dispatched, on a clock snapshot taken after the read
        recv, codec, clock_us, on_event = self.link.recv, self.codec, self._clock_us, self._on_event
        st, whole, datagrams, accept_peer = codec.stats, self._whole_packets, self._datagrams, self._accept_peer
        fwd = self.forwarder
        for _ in range(64):
            data = recv()
            if not data:
                break
            if fwd is not None:
                fwd.queue(data)          # sent after the next tick (flightctl.io.forward)
            self._now_us = now = int(clock_us()) & ~3       # self._snapshot()
            before = st.rx_messages
            events = codec.feed_packet(data) if whole else codec.feed(data, datagram=datagrams)
            if st.rx_messages > before:
                if self._first_rx_us is None:
                    self._first_rx_us = now
                if accept_peer is not None:
                    accept_peer()      # only a valid frame from the autopilot moves the peer
            for e in events:
                on_event(e)

    def _forward(self) -> None:
        """After a tick: send what the pumps read to the ground stations, and what they sent (filtered) to the
        autopilot (not the companion's own packets: not in the .tlog)."""
        gcs = self.forwarder.flush()
        if self.opts.dry_run:        # a dry run sends nothing to the autopilot, a ground station's packets included
            if gcs:
                self.forwarder.blocked["dry run"] += len(gcs)
            return
        send = self.link.send
        for data in gcs:
            send(data)

    #: sample type -> its kind's name, and event type -> handler (:data:`_SAMPLE_NAMES`, :data:`_EVENT_HANDLERS`;
    #: a subclass may take other tables, e.g. a replay's taps)
    _sample_names: dict = None        # (set after the class, below)
    _event_handlers: dict = None

    def _deliver(self, events: list) -> None:
        """Dispatch decoded events (:meth:`_on_event`) a link delivered, on a clock snapshot taken now."""
        self._now_us = now = int(self._clock_us()) & ~3       # self._snapshot()
        if events:
            if self._first_rx_us is None:
                self._first_rx_us = now
            on_event = self._on_event
            for e in events:
                on_event(e)

    def _on_event(self, e) -> None:
        """Take one decoded event: a sample (:meth:`_take_sample`) or another event, by its type
        (:attr:`_sample_names`, :attr:`_event_handlers`; a subclass is looked up by its bases once and then
        cached, so that it is taken as its base type was)."""
        if self._event_tap is not None:
            self._event_tap(e)
        kind = type(e)
        name = self._sample_names.get(kind)
        if name is None:
            handler = self._event_handlers.get(kind, _UNRESOLVED)
            if handler is _UNRESOLVED:
                handler = _resolve_event_type(kind, self._event_handlers)
                if handler is _SAMPLE:
                    name = self._sample_names[kind] = kind.__name__
            if name is None:
                if handler is not None:
                    handler(self, e)
                return
        self._take_sample(e, name)

    def _take_sample(self, e, name: str) -> None:
        """A sample of kind ``name``: pending for the estimator; its kind's newest time and the telemetry
        clock (the newest sample time, with our clock snapshot at its arrival) [us]."""
        now = self._now_us
        t = e.t_us
        self.last_t_us[name] = (t, now)
        if name == "AttitudeSample":
            self.crash.on_attitude(t, e.euler_rad[0], e.euler_rad[1])
        if self.ap_clock is None or t >= self.ap_clock[0]:
            self.ap_clock = (t, now)
        else:
            self._pending_sorted = False      # older than a sample before it (:meth:`_release_samples`)
        self.pending.append(e)

    def _on_local_position(self, e: ev.LocalPosition) -> None:
        self.pos_ned = e.pos_ned_m
        if self.origin is None:
            self.origin = e.pos_ned_m
        self.crash.on_position(e.t_us, self.origin[2] - e.pos_ned_m[2], e.vel_ned_m_s[2])

    def _on_heartbeat(self, e: ev.Heartbeat) -> None:
        if self.hb is None:
            if not self._is_target(e):
                return
            # the choice: this system and component from now on (the codec drops the others' messages)
            self.codec.target_system, self.codec.target_component = e.sysid, e.compid
        elif (e.sysid, e.compid) != (self.hb.sysid, self.hb.compid):
            return
        if e.is_autopilot:
            h = self.crash.height_m
            on_ground = self.landed_state == LANDED_ON_GROUND or (h is not None and h < self.crash.cfg.air_height_m)
            now = self._now_us
            pos = self.last_t_us.get("PositionSample")
            # (a heartbeat within 1.5 s before, and a position within 0.5 s: no gap in which it could have landed)
            fresh = (self._hb_rx_us is not None and now - self._hb_rx_us < 1_500_000 and pos is not None
                     and now - pos[1] < 500_000)
            self.crash.on_armed(e.armed, on_ground, self._disarm_requested, fresh)
            self.hb = e
            self._hb_rx_us = now

    def _is_target(self, e: ev.Heartbeat) -> bool:
        """Whether a heartbeat is of the autopilot to fly: the --target-system (and component) when given, else
        an autopilot (MAV_AUTOPILOT not INVALID) of a rotorcraft (:data:`VEHICLE_TYPES`) as component 1."""
        o = self.opts
        if not e.is_autopilot:
            return False
        if o.target_system:
            return e.sysid == o.target_system and (not o.target_component or e.compid == o.target_component)
        return e.mav_type in VEHICLE_TYPES and e.compid == MAV_COMP_ID_AUTOPILOT1

    def _autopilots_heard(self) -> list:
        """The (system, component) pairs heard as autopilots that :meth:`_is_target` would choose (without a
        --target-system): more than one is an ambiguous choice."""
        if self.opts.target_system:
            return []
        return sorted(k for k, (ap, kind) in self.codec.heard.items()
                      if ap != MAV_AUTOPILOT_INVALID and kind in VEHICLE_TYPES and k[1] == MAV_COMP_ID_AUTOPILOT1)

    def _check_one_autopilot(self) -> None:
        """Refuse (TargetError, exit 2) when two autopilots have been heard and none was named."""
        heard = self._autopilots_heard()
        if len({k[0] for k in heard}) > 1:
            raise TargetError("two or more autopilots on the link (systems "
                              + ", ".join(str(k[0]) for k in heard) + "): choose one with --target-system")

    def _on_command_ack(self, e: ev.CommandAck) -> None:
        if e.target_system not in (0, COMPANION_SYSID):
            return          # the answer to another system's command (a ground station's, with --forward)
        if e.command == MAV_CMD_SET_MESSAGE_INTERVAL and self._stream_order is not None:
            self._stream_acks.append(e.result)
        self.acks[e.command] = e

    def _on_statustext(self, e: ev.StatusText) -> None:
        self.statustext.append(e.text)
        self.log(f"autopilot: {e.text}")
        self.crash.on_statustext(e.text)

    def _on_autopilot_version(self, e: ev.AutopilotVersion) -> None:
        self.autopilot_version = e

    def _on_autopilot_event(self, e: ev.AutopilotEvent) -> None:
        self.autopilot_events.append(e)

    def _on_param_value(self, e: ev.ParamValue) -> None:
        self.params[e.name] = e

    def _on_extended_sys_state(self, e: ev.ExtendedSysState) -> None:
        self.landed_state = e.landed_state

    def _on_sys_status(self, e: ev.SysStatus) -> None:
        self.prearm_ok = e.prearm_ok

    def _on_attitude_target(self, e: ev.AttitudeTarget) -> None:
        if self.attitude_target is None or e.t_us >= self.attitude_target.t_us:
            self.attitude_target = e

    def _on_timesync(self, e: ev.Timesync) -> None:
        now = self._now_us
        if self._lockstep:
            if e.tc1_ns == 0:
                # lockstep end-of-period marker (docs/sitl.md): simulation time in ns; one tick is due
                self.marker_us = e.ts1_ns // 1000
                self.marker_pending = True
        elif e.tc1_ns > 0 and self.timesync.on_reply(e.tc1_ns, e.ts1_ns, self.wall_offset_us + now):
            # a reply to our request: how far the telemetry clock is behind the autopilot's now
            ts_now = self.timesync.autopilot_now_us(self.wall_offset_us + now)
            tel_now = self._telemetry_clock_us(now)
            if tel_now is not None:
                self.clock_lag_us.append(ts_now - tel_now)

    def ap_now_us(self) -> int | None:
        """The autopilot's clock now [us]. In lockstep the period marker's time. On a live link, with
        ``opts.clock == 'timesync'`` (the default) our clock plus the TIMESYNC offset once the autopilot
        has answered a request (:class:`TimesyncEstimator`), else the telemetry clock: the newest message
        timestamp plus the time since it came, which runs behind by the downlink's delay."""
        if self.ap_clock is None:
            return None
        if self._lockstep:
            return self.marker_us if self.marker_us is not None else self.ap_clock[0]
        now = self._now_us if self._in_tick else self._snapshot()
        if self.opts.clock == "timesync" and self.timesync.offset_ns is not None:
            return self.timesync.autopilot_now_us(self.wall_offset_us + now)
        return self._telemetry_clock_us(now)

    def _telemetry_clock_us(self, now_us: int) -> int | None:
        """The telemetry clock (the newest message timestamp plus the time since it came) at our time
        now_us [us] (None before any telemetry)."""
        if self.ap_clock is None:
            return None
        t_us, at = self.ap_clock
        return t_us + (now_us - at)

    def _ages_at_s(self, ap_now_us: int | None, kind_a: str, kind_b: str) -> tuple:
        """Ages [s] of the newest samples of two kinds (None: none yet, or no autopilot clock), with the
        autopilot's clock now, ``ap_now_us`` [us], already read (the failsafe's attitude and altitude ages,
        once per tick)."""
        if ap_now_us is None:
            return None, None
        last = self.last_t_us
        va, vb = last.get(kind_a), last.get(kind_b)
        if self._lockstep:
            return (None if va is None else max(0.0, (ap_now_us - va[0]) * 1e-6),
                    None if vb is None else max(0.0, (ap_now_us - vb[0]) * 1e-6))
        now = self._now_us if self._in_tick else self._snapshot()
        return None if va is None else (now - va[1]) * 1e-6, None if vb is None else (now - vb[1]) * 1e-6

    # ------------------------------------------------------------------------------ the tick
    def _tick(self) -> None:
        """One control tick: estimator, controller, mapping, clamps, send, record, failsafe (all on
        one clock snapshot, taken here)."""
        self._now_us = self._snapshot()
        self._tick_start_us = self._now_us
        self._in_tick = True
        try:
            self._tick_body()
            self._poll_commands()
        finally:
            self._in_tick = False
        if self.forwarder is not None:
            self._forward()

    def _command_now_us(self) -> int:
        """The time the safety commands' schedules run on [us]: simulation time in lockstep (so that a
        lockstep flight stays deterministic), else the clock snapshot."""
        if self._lockstep:
            return self.marker_us or 0
        return self._now_us

    def _poll_commands(self) -> None:
        """Re-send the pending safety commands that are due, until the heartbeat confirms them: land (the
        land mode, or disarmed) and disarm (disarmed); say once when one is given up."""
        hb = self.hb
        if hb is None:
            return
        now = self._command_now_us()
        for cmd, confirmed, send in ((self._land_cmd, hb.in_land_mode or not hb.armed, self._send_land),
                                     (self._disarm_cmd, not hb.armed, self._send_disarm)):
            if cmd.pending:
                if cmd.poll(now, confirmed):
                    send()
                elif cmd.state == EXPIRED:
                    self.log(f"{cmd.name} not confirmed by the autopilot after {cmd.total_sends} sends")

    def _tick_body(self) -> None:
        t_us = ap_now = self.ap_now_us()    # (the same all through the tick: one snapshot, no events)
        lockstep = self._lockstep
        if t_us is not None and not lockstep:
            if self.last_tick is not None and t_us <= self.last_tick[0]:
                # a new TIMESYNC offset (a quicker round trip) may move the clock back a little: the
                # ticks' autopilot times stay increasing
                t_us = self.last_tick[0] + 1
            if self.tlog is not None or self._link_on_tick is not None:
                self._mark_tick(t_us)
            if self._heartbeat_us:
                self._maybe_heartbeat()
            unix_us = self.wall_offset_us + self._now_us
            if self.hb is not None and not self.opts.dry_run and self.timesync.due(unix_us):
                # measure the link: one TIMESYNC request a second (the reply comes in _on_event). Our times
                # in the exchange are Unix time, the .tlog records' base, so that a replay sends the same bytes
                self._send(self.codec.timesync(0, self.timesync.request(unix_us)))
        if self._link_stops_due is not None or self.stop_requests != self._stops_seen:
            self._observe_stops()
        if self.core is None:
            self._maybe_make_core()
        core = self.core
        if t_us is None or core is None:
            self._advance_lockstep()
            return
        if self._precise_altitude and self.mission_started and not self._airborne_said:
            self._check_liftoff(core)
        try:
            core.on_samples(self._release_samples())
            tick = core.step(t_us, predict=lockstep)
            if tick.ref.landing and not tick.out.idle and self.mission_started and self.opts.setpoints is None:
                self._touchdown_check(tick, t_us)       # (a setpoint source, e.g. identify, lands its own way)
            self.last_tick = last = (t_us, tick)
            if self.tick_log is not None:
                self.tick_log.append(last)
            sp, u_applied = self._setpoint(tick, t_us)
            sp, report = mapping.clamp_setpoint(sp, self.opts.limits)
        except (mapping.SetpointError, ArithmeticError, ValueError) as exc:
            # a non-finite value in the chain (a diverged estimate makes math.cos raise): never send
            # anything computed from it; land (the failsafe sees the estimator as failed)
            self.summary.setpoints_refused += 1
            self.log(f"setpoint not sent: {type(exc).__name__}: {exc}")
            self._estimator_failed = True
            self._failsafe_step(t_us, ap_now)
            self._advance_lockstep()
            return
        if report is not mapping.NO_CLAMP and report.any:
            fired = self.summary.clamps_fired
            for name in report.fired:
                fired[name] = fired.get(name, 0) + 1
        decision = self._failsafe_step(t_us, ap_now)
        if self.streaming and (decision.stream_setpoints or not self.mission_started):
            self._send(self.codec.encode_setpoint(sp))
            self.summary.setpoints_sent += 1
            if self._ardupilot and sp.kind == "rates":
                self._rates_sent.append((t_us, sp.body_rates_frd_rad_s))
        elif lockstep:
            self._advance_lockstep()
        if self.opts.dry_run:
            # nothing is sent, so our U is not what the vehicle applies: the model-based filter assumes
            # hover thrust and no torque (the accelerometer and the autopilot's attitude then carry it)
            u_applied = self._hover_u
        core.on_actuators(u_applied, 0.0, t_us)
        # loop timing: wall time on a live link; simulation time in lockstep (where wall time only
        # says how fast the simulator runs)
        self.tick_times.append(t_us * 1e-6 if lockstep else self._now_us * 1e-6)
        if self.mission_started:
            self._record(tick, sp)
        if self.opts.status_line and len(self.tick_times) % 20 == 0:
            self._status(tick, sp)

    def _maybe_heartbeat(self) -> None:
        """Announce ourselves at ``opts.heartbeat_hz`` (MAV_TYPE_ONBOARD_CONTROLLER, MAV_STATE_ACTIVE), as
        every MAVLink component does: routers route by it and autopilots keep per-link state with it.
        On a live link only (a lockstep simulator advances on setpoints), from the first tick that knows
        the autopilot's clock, after its tick marker (so that a replay of the .tlog sends it at the same
        ticks), on the tick's clock snapshot."""
        unix_us = self.wall_offset_us + self._now_us
        if self._next_heartbeat_us is None or unix_us >= self._next_heartbeat_us:
            self._next_heartbeat_us = unix_us + self._heartbeat_us
            self._send(self.codec.heartbeat())
            self.heartbeats_sent += 1

    def _mark_tick(self, t_us: int) -> None:
        """Write a tick marker into the .tlog (not sent): on the wall clock, the replay needs to know when
        each tick ran, and its time (the record's) and t_us (the marker's ts1) say exactly that. A replay
        link takes it through ``on_tick`` instead and checks it against the recorded one."""
        if self.tlog is not None:        # encoded only when recording (pymavlink's pack costs ~25 us)
            self.tlog.write(self.codec.tick_marker(t_us), self.wall_offset_us + self._now_us)
        if self._link_on_tick is not None:
            self._link_on_tick(t_us)

    def _observe_stops(self) -> None:
        """Take note of operator stops (they arrive asynchronously, from the signal handler): everything
        decides with the count seen here (``_stops_seen``), and the place that sees a new count writes a
        stop marker into the .tlog (not sent); a replay link gives the recorded stops back at the same
        place (``stops_due``)."""
        if self._link_stops_due is not None:
            self.stop_requests = max(self.stop_requests, self._link_stops_due())
        n = self.stop_requests
        if n != self._stops_seen:
            self._stops_seen = n
            if self.tlog is not None:
                if not self._in_tick:
                    self._now_us = self._snapshot()
                self.tlog.write(self.codec.stop_marker(n), self._tlog_time_us())

    def _mark_timeout(self) -> None:
        """A wait on the wall clock expired: take a clock snapshot and write a timeout marker into the
        .tlog (not sent), so that a replay expires the same wait at the same point."""
        if self._lockstep:
            return
        self._now_us = self._snapshot()
        if self.tlog is not None:
            self.tlog.write(self.codec.timeout_marker(), self.wall_offset_us + self._now_us)

    def _release_samples(self) -> list:
        """Samples due for fusion. Lockstep: all of them. A live link: those older than the newest
        by ``reorder_s`` (the fusion horizon), so datagrams delayed by jitter are fused in timestamp
        order rather than dropped as late; the controller uses the estimate extrapolated to now."""
        pending = self.pending
        if self._lockstep or self.opts.reorder_s <= 0 or not pending:
            self.pending = []
            self._pending_sorted = True
            return pending
        # the newest sample received is pending (with a horizon > 0 it is never due), so this is
        # max(t_us of pending) - horizon
        cutoff = self.ap_clock[0] - self._reorder_us
        if self._pending_sorted:           # (the usual case, e.g. a replayed log): the due ones are a prefix
            k = bisect_right(pending, cutoff, key=_T_US)
            self.pending = pending[k:]
            return pending[:k]
        times = [e.t_us for e in pending]
        keep = [t for t in times if t > cutoff]
        self._pending_sorted = keep == sorted(keep)
        self.pending = [e for e, t in zip(pending, times) if t > cutoff]
        return [e for e, t in zip(pending, times) if t <= cutoff]

    def _advance_lockstep(self) -> None:
        """In lockstep, a tick that streams no setpoint still lets simulation time advance: send
        the null setpoint (type_mask 0xC7: attitude, rates and thrust ignored; docs/sitl.md)."""
        if self._lockstep:
            t = self.marker_us or 0
            self._send(self.codec.set_attitude_target(t // 1000, 0xC7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))

    def _touchdown_check(self, tick, t_us: int) -> None:
        """Landing: the ground may be higher than the estimate's (PX4 SIH's EKF2 height drifts 0.2-0.6 m in a
        flight), and then the altitude rule that idles the motors 5 cm above it never fires: the vehicle
        pushed against the pad for a minute. When the reference is below the estimate by more than
        :data:`TOUCHDOWN_GAP_M` and the estimate has not descended for :data:`TOUCHDOWN_STALL_S`, the vehicle
        is on the ground: idle now (from the next tick; the autopilot's land detector then confirms it)."""
        est, ref = tick.est, tick.ref
        pos = self.last_t_us.get("PositionSample")
        # only on fresh telemetry: in a gap the estimate stops moving too, and idling then dropped the vehicle
        # from the air (a 1 s downlink blackout in the landing: "Crash detected")
        fresh = pos is not None and self._now_us - pos[1] < TOUCHDOWN_FRESH_US
        stalled = (fresh and abs(est.vel_ned_m_s[2]) < TOUCHDOWN_STALL_SPEED_M_S
                   and ref.pos_ned_m[2] - est.pos_ned_m[2] > TOUCHDOWN_GAP_M)
        if not stalled:
            self._stall_since_us = None
            return
        if self._stall_since_us is None:
            self._stall_since_us = t_us
        elif t_us - self._stall_since_us >= TOUCHDOWN_STALL_S * 1e6 and self._hands_over_landing():
            self._land_handover = True        # the autopilot's land mode and land detector take it from here
            self.log(f"touchdown: not descending for {TOUCHDOWN_STALL_S:.1f} s, "
                     f"{ref.pos_ned_m[2] - est.pos_ned_m[2]:.2f} m above the landing reference: handing over")
        elif t_us - self._stall_since_us >= TOUCHDOWN_STALL_S * 1e6:
            self.core.controller.idle = True
            self.log(f"touchdown: not descending for {TOUCHDOWN_STALL_S:.1f} s, "
                     f"{ref.pos_ned_m[2] - est.pos_ned_m[2]:.2f} m above the landing reference: motors to idle")

    def _reanchor_if_drifted(self) -> None:
        """Armed on the pad, before the mission: if the autopilot's local position has moved since the first
        sample while the vehicle sat on the ground (PX4 SIH's EKF2 height drifted 0.1-0.2 m in its first seconds
        and again at arming), the mission's start
        point is wrong by as much, and the estimator's ground with it (it then held the vehicle on the pad, or
        idled the motors in the air). Start again from where the autopilot says the vehicle is now, and wait
        for the new filter to converge."""
        if self.pos_ned is None or self.origin is None or self.ap_clock is None or self.mission_started:
            return
        d = [p - o for p, o in zip(self.pos_ned, self.origin)]
        if abs(d[2]) <= REANCHOR_DRIFT_M and math.hypot(d[0], d[1]) <= REANCHOR_DRIFT_M:
            return
        self.log(f"the autopilot's position moved ({d[0]:+.2f}, {d[1]:+.2f}, {d[2]:+.2f}) m NED on the ground "
                 "since the first sample: the mission starts from where it is now")
        self.origin = self.pos_ned
        self.core = flight_core(self.cfg, self.opts.estimator, self.opts.profile, self.opts.output, self.pending,
                                self.origin, self.ap_clock[0], ardupilot=self._ardupilot)
        if not self._run_for(self.opts.telemetry_timeout_s, self._converged, "re-converging the estimator"):
            raise CompanionError("estimator did not converge again after the start point moved")

    def _maybe_make_core(self) -> None:
        if self.origin is None or self.ap_clock is None:
            return
        if self.opts.estimator != "raw" and "AttitudeSample" not in self.last_t_us:
            # the mission's heading is the vehicle's (the newest attitude): without one yet it would be the
            # profile's, and the vehicle would turn to it at take-off (a position may come first, e.g. a
            # stream another client asked for)
            return
        # A link's backlog: ArduPilot keeps writing a TCP/serial port while no client reads it, and a new client
        # first gets those old bytes (seconds-old samples). The filter must not start from them (an 11 s
        # prediction on the ground overflowed its covariance), nor the mission from an old position.
        cutoff = self.ap_clock[0] - STALE_BACKLOG_US
        if any(e.t_us < cutoff for e in self.pending):
            self.pending = [e for e in self.pending if e.t_us >= cutoff]
            self._pending_sorted = all(a.t_us <= b.t_us for a, b in zip(self.pending, self.pending[1:]))
            if self.pos_ned is not None:
                self.origin = self.pos_ned
        self.core = flight_core(self.cfg, self.opts.estimator, self.opts.profile, self.opts.output, self.pending,
                                self.origin, self.ap_clock[0], ardupilot=self._ardupilot)

    def _setpoint(self, tick, t_us):
        """Map the controller output to a Setpoint; return it and the U the estimator should assume."""
        out = tick.out
        if not self.mission_started:
            idle = mapping.rates_setpoint((0.0, 0.0, 0.0), self._idle_thrust, t_us)
            return idle, (0.0, 0.0, 0.0, 0.0)
        if self.opts.setpoints is not None:
            return self.opts.setpoints.setpoint(self, tick, t_us)
        u_app = (out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm)
        # The estimator assumes the SMC's U was applied: ours in actuator mode; in rates mode the rate
        # setpoint is built so that the autopilot's rate loop produces the SMC's angular acceleration
        # (docs/model.md §10b); in attitude mode it is the acceleration the SMC expects the autopilot's
        # attitude loop to need (a zero-torque model tracked worse: 4.6-6.0 s against 1.8 s to 5 %).
        u_est = u_app
        output = self.opts.output
        euler_des = out.euler_des_rad
        if self._ardupilot and self._precise_altitude and not self._airborne_said:
            # still on the pad: level. A tilt asked for on the ground only winds up ArduPilot's rate
            # integrators (the vehicle cannot tilt), and they throw it over at lift-off
            euler_des = (0.0, 0.0, euler_des[2])
        if output == "rates" and self._ardupilot:
            # ArduPilot integrates body rates into its attitude target: move that target to the SMC's
            # desired attitude (flightctl.autopilots.ardupilot)
            q_d = mapping.attitude_quaternion(*euler_des)
            rates = apm.rates_toward_attitude(self._ardupilot_target(t_us), q_d, apm.TARGET_TC_S,
                                              apm.held_rate_limit(GUID_TIMEOUT_S, self.opts.limits.rate_max_rad_s))
            return mapping.rates_setpoint(rates, self.thrust.normalize(out.u1_n), t_us), u_est
        if output == "rates":
            if out.idle:
                # landed, motors idling: hold zero body rates. The torque mapping would send the measured
                # rate back (zero torque = keep turning as you are), and on the ground that tipped real PX4
                # SIH over while its land detector was still deciding (a roll past 150 deg at idle thrust)
                return mapping.rates_setpoint((0.0, 0.0, 0.0), self.thrust.normalize(out.u1_n), t_us), u_est
            est = tick.est
            rates, thrust = mapping_kernel.rate_command(est.euler_rad, est.euler_rates_rad_s, out.u1_n, u_app[1:],
                                                        0.0, self.thrust, *self._rate_map)
            return mapping.rates_setpoint(rates, thrust, t_us), u_est
        if output == "attitude":
            # the heading reference's rate as the yaw-rate feed-forward (non-zero while psi_d turns)
            return mapping.attitude_setpoint(euler_des, self.thrust.normalize(out.u1_n), t_us,
                                             tick.ref.yaw_rate_rad_s), u_est
        v = self.cfg.vehicle
        controls = mapping.actuator_controls(*u_app, v.u1_max_n, v.u2_max_nm, v.u3_max_nm, v.u4_max_nm)
        return mapping.actuator_setpoint(controls, t_us), u_app

    def _check_liftoff(self, core) -> None:
        """With the autopilot's own fused altitude as the measurement (LOCAL_POSITION_NED, GLOBAL_POSITION_INT:
        centimetres, not a barometer's decimetres), lift-off is when it reads LIFTOFF_MEASURED_M above the pad:
        tell the estimator, whose own test (thrust against the measured climb, or 0.3 m of barometer) lags it
        by half a second on ArduPilot, where the vehicle climbs slowly off the pad."""
        est = core.estimator
        if not hasattr(est, "declare_airborne") or self.pos_ned is None or self.origin is None:
            return
        if self.origin[2] - self.pos_ned[2] > LIFTOFF_MEASURED_M:
            self._airborne_said = True
            self.log(f"lift-off at mission time {(self.last_tick[0] - self.mission_t0_us) * 1e-6 if self.last_tick else 0:.2f} s")
            if est.declare_airborne():
                self.log(f"lift-off: {self.altitude_source} reads {self.origin[2] - self.pos_ned[2]:.3f} m "
                         "above the pad: estimator leaves its ground model")

    def _ardupilot_target(self, t_us: int) -> tuple:
        """ArduPilot's attitude target at t_us (autopilot clock) [quaternion w, x, y, z]: the newest
        ATTITUDE_TARGET turned by the rates sent since; without ATTITUDE_TARGET, integrated from the
        attitude at the mission's start (said once)."""
        at, sent = self.attitude_target, self._rates_sent
        if at is not None:
            while len(sent) > 1 and sent[1][0] <= at.t_us:
                sent.popleft()               # (the one in force at at.t_us stays)
            return apm.predict_target(at.q_wxyz, at.t_us, sent, t_us)
        if self._target_fallback is None:
            self.log("ArduPilot sends no ATTITUDE_TARGET: integrating its attitude target from the rates sent")
            e = self.last_tick[1].est.euler_rad if self.last_tick is not None else (0.0, 0.0, 0.0)
            self._target_fallback = (mapping.attitude_quaternion(*e), t_us)
        q0, t0 = self._target_fallback
        q = apm.predict_target(q0, t0, sent, t_us)
        self._target_fallback = (q, t_us)
        while len(sent) > 1:
            sent.popleft()
        return q

    def _failsafe_step(self, t_us: int, ap_now_us: int | None):
        """The failsafe's decision at the tick of time t_us [us] (autopilot clock), and its actions (land,
        disarm); ap_now_us: the autopilot's clock now (:meth:`ap_now_us`, read once for the tick) [us]."""
        if self.mission_done and self.decision is not None:
            return self.decision          # landed and idle: leaving offboard now is expected
        hb = self.hb
        pos, origin = self.pos_ned, self.origin
        home = None if pos is None or origin is None else (pos[0] - origin[0], pos[1] - origin[1], pos[2] - origin[2])
        altitude = "BaroSample" if "BaroSample" in self.last_t_us else "PositionSample"
        att_age, alt_age = self._ages_at_s(ap_now_us, "AttitudeSample", altitude)
        now = self._now_us if self._in_tick else self._snapshot()
        hb_age = None if self._hb_rx_us is None or self._lockstep else (now - self._hb_rx_us) * 1e-6
        fault = None
        if self.mission_started and self.last_tick is not None and origin is not None:
            est = self.last_tick[1].est
            p = est.pos_ned_m
            fault = estimate_fault(est.euler_rad, est.euler_rates_rad_s, (p[0] - origin[0], p[1] - origin[1],
                                   p[2] - origin[2]), est.vel_ned_m_s, self.opts.failsafe)
        # FailsafeInputs in field order (now_us, attitude_age_s, altitude_age_s, estimator_converged, mode,
        # in_offboard, armed, landed, pos_from_home_ned_m, stop_requests, in_land_mode): keywords cost 0.6 us,
        # and the dataclass's own constructor twice what flightctl.frozen.maker's does
        d = self.failsafe.update(_make_failsafe_inputs(
            t_us, att_age, alt_age, self._converged(),
            hb.mode if hb else "", bool(hb and hb.in_offboard), bool(hb and hb.armed),
            self.landed_state == LANDED_ON_GROUND, home, self._stops_seen, bool(hb and hb.in_land_mode),
            self.crash.reason, hb_age, fault))
        if d.changed and d.state != NOMINAL:
            self.log(f"failsafe {d.state}: {d.reason}")
            if d.state in (LAND, HANDBACK) or (d.state == EXIT and self._stops_seen >= 2):
                self.summary.failsafe = self.summary.failsafe or d.reason
        if d.command_land:
            self._command_land()
        if d.request_disarm:
            self._disarm_requested = True
            if self._disarm_cmd.start(self._command_now_us()):     # rate-limited (flightctl.safety.commands)
                self._send_disarm()
        self.decision = d
        return d

    def _converged(self) -> bool:
        """Estimator health: before take-off, position and attitude known to 5 cm / 0.05 rad (the
        arming condition); in flight, only a diverged filter (non-finite, or position sigma over
        1 m) counts, so that a telemetry gap is reported by the staleness watchdog as what it is."""
        core = self.core
        if core is None or self._estimator_failed:
            return False
        return bool(core.estimator.converged(in_flight=self.mission_started))

    def _command_land(self) -> None:
        """Command the autopilot's land mode now, and keep re-sending it until the heartbeat shows it
        (:meth:`_poll_commands`)."""
        self._land_cmd.start(self._command_now_us())
        self._send_land()

    def _send_disarm(self) -> None:
        self._send(self.codec.disarm())

    def _send_land(self) -> None:
        # the autopilot's land mode disarms by itself on touchdown: a disarm then is its land detector's,
        # not a crash sign (a crash in it still shows by tilt, impact or the autopilot's crash text)
        self._disarm_requested = True
        if self.hb is not None and self.hb.autopilot.lower() == "ardupilot":
            self._send(self.codec.set_mode_ardupilot("LAND"))
        else:
            self._send(self.codec.set_mode_px4("AUTO.LAND"))

    # ------------------------------------------------------------------------------ waiting
    def _run_for(self, seconds: float, until=None, what: str = "") -> bool:
        """Pump and tick for up to ``seconds``; return True as soon as ``until()`` holds.

        On a live link ``seconds`` is wall time. In lockstep it is simulation time (so that the same
        seed gives the same flight), with a wall-clock guard of 10x + 5 s in case the simulator stalls.
        """
        lockstep = self._lockstep
        start_wall = self.clock()
        # on the wall clock: integer microseconds, counted from the last clock snapshot (what a replay
        # of the .tlog knows), so that a replay computes the very same schedule
        start_us = self._now_us
        end_us = start_us + int(round(seconds * 1e6))
        next_tick_us = start_us
        hint = getattr(self.link, "recorded_tick_us", None)       # a replay: when the live ticks ran
        timed_out = getattr(self.link, "timeout_due", None)       # a replay: when the live waits expired
        start_sim = self.marker_us
        # In lockstep the condition is looked at on entry and after each tick only: the simulator's output
        # comes in bursts that end with the period marker, and a condition looked at after part of a burst
        # (however much the socket happened to hold) would make the flight depend on thread timing.
        check = True
        unanchored = self._first_rx_us is None
        link, clock_us, pump, period_us = self.link, self._clock_us, self._pump, self.period_us
        # a replayed log of decoded events (TimedEventLink): its recorded times pumped in one call
        events_link = self._link_waits and self._link_events and hint is None and timed_out is None
        while True:
            if getattr(link, "eof", False):
                return bool(until is not None and until())    # a replayed log has ended
            if self._link_stops_due is not None or self.stop_requests != self._stops_seen:
                self._observe_stops()       # (which has nothing to do otherwise)
            if self._stops_seen and not self.mission_started and not (self.hb and self.hb.armed):
                raise CompanionError(f"stopped by the operator while {what or 'waiting'}")
            if check and until is not None and until():
                return True
            if lockstep:
                if start_sim is None:
                    start_sim = self.marker_us
                if start_sim is not None and self.marker_us - start_sim >= seconds * 1e6:
                    return False
                if self.clock() - start_wall >= 10.0 * seconds + 5.0:
                    return False
                self._pump(0.005)
                check = False
                if self.marker_pending:
                    self.marker_pending = False
                    self._tick()
                    check = True
            else:
                now_us = int(clock_us())
                if (now_us >= end_us) if timed_out is None else timed_out():
                    self._mark_timeout()
                    return False
                due_us = next_tick_us if hint is None else hint(next_tick_us)
                if timed_out is None:
                    if events_link and not unanchored:
                        if self._pump_times(min(due_us, end_us), now_us, until):
                            return True
                    else:
                        pump(max(0, min(due_us, end_us) - now_us) * 1e-6)
                else:       # a replay's link stops at its next record whatever the timeout: give it room
                    pump(max(0, min(due_us - now_us, 1_000_000)) * 1e-6)
                if unanchored and self._first_rx_us is not None:
                    # The schedule of a wait that began before anything was received restarts at the
                    # first message: the clock before it is in no record, so a replay could not know
                    # the phase of ticks counted from it (and ticks with no telemetry do nothing).
                    next_tick_us, unanchored = self._first_rx_us, False
                due_us = next_tick_us if hint is None else hint(next_tick_us)
                if int(clock_us()) >= due_us:
                    # What this pump received may have ended the wait: look before ticking, so that a
                    # tick never depends on whether the data came just before or just after it was due
                    # (which the recording cannot tell a replay).
                    if until is not None and until():
                        return True
                    self._tick()
                    next_tick_us += period_us
                    if next_tick_us < self._tick_start_us - period_us:
                        next_tick_us = self._tick_start_us       # fell behind: do not burst

    def _pump_times(self, target_us: int, now_us: int, until) -> bool:
        """:meth:`_run_for`'s pumps on the wall clock towards ``target_us`` [us] (the next tick or the
        wait's end; ``now_us``: the clock now [us]) for a link that waits itself and delivers decoded
        events (a replayed log, which stops its clock at each recorded time): the same pumps, one per
        delivered time, with the same timeouts, and between them what the loop looks at between two
        of its pumps (nothing else can have changed: no tick or timeout is due before target_us).
        Returns True where the loop would return True (``until()`` holds); False to hand back to the
        loop: the target reached (the loop ticks or ends the wait), the log ended, or a stop request."""
        clock_us, link, deliver = self._clock_us, self.link, self._deliver
        wait_events = link.wait_events
        stops = self._link_stops_due is not None        # (a link that gives back recorded stops: the loop's)
        while True:
            deliver(wait_events((target_us - now_us if target_us > now_us else 0) * 1e-6))   # (self._pump's)
            now_us = int(clock_us())
            if (now_us >= target_us or link.eof or stops or self.stop_requests != self._stops_seen
                    or self._stops_seen):
                return False
            if until is not None and until():
                return True

    def _command(self, data: bytes, command: int, what: str, accept=None) -> None:
        """Send a COMMAND_LONG (retrying), wait for its ACK and for ``accept()``; explain refusals.

        It is re-sent (every ``step_timeout_s / 8``) until ``accept()`` holds: the autopilot's *state* (the
        heartbeat's mode or armed flag) confirms it, not the ACK alone, which may be lost while the command
        took effect or come while its effect is lost. After an ACCEPTED ACK the state gets ``_STATE_WAIT_S``
        before the next send. A refusal (an ACK other than ACCEPTED) ends it at once; the total time is
        bounded (:data:`_COMMAND_ATTEMPTS` tries of ``step_timeout_s / 8``, plus that wait after an ACK)."""
        self.acks.pop(command, None)
        acks = self.acks
        confirmed = accept if accept is not None else \
            (lambda: command in acks and acks[command].result == MAV_RESULT_ACCEPTED)
        refused = lambda: command in acks and acks[command].result not in (MAV_RESULT_ACCEPTED,  # noqa: E731
                                                                           MAV_RESULT_IN_PROGRESS)
        done = lambda: confirmed() or refused()  # noqa: E731
        answered = lambda: done() or command in acks  # noqa: E731
        per_try_s = self.opts.step_timeout_s / 8
        for _ in range(_COMMAND_ATTEMPTS):      # lossy links drop commands, acks and heartbeats: retry
            self._send(data)
            if self._run_for(per_try_s, answered, what):
                # accepted but not yet seen in effect: give the next heartbeat (1 Hz at least) time to show
                # it before sending again (a command the autopilot took is not re-sent on every try)
                if done() or self._run_for(_STATE_WAIT_S, done, what):
                    break
        if confirmed():
            return
        ack = acks.get(command)
        total_s = _COMMAND_ATTEMPTS * (per_try_s + _STATE_WAIT_S)
        if ack is None:
            raise CompanionError(f"{what}: no COMMAND_ACK and not in effect within {total_s:.1f} s")
        if ack.result != MAV_RESULT_ACCEPTED:
            raise CompanionError(f"{what} denied: {ack.result_name}: {self._last_status()}")
        raise CompanionError(f"{what}: acknowledged but not in effect after {total_s:.1f} s")

    # ------------------------------------------------------------------------------ sequence
    def run(self) -> FlightSummary:
        """Fly the mission; return the summary (also on failure, with the reason in ``message``)."""
        try:
            self._sequence()
        except CompanionError as exc:
            self.summary.input_error = isinstance(exc, (TargetError, OutputRefused))
            self.summary.message = str(exc)
            self.log(f"flightctl: {exc}")
            self.streaming = False
            if isinstance(exc, HandbackError):
                return self.summary           # never fight the pilot: no land command, just exit
            # land only a vehicle we armed: one armed before us (another's, or a pilot's) is left alone
            if self._arm_sent and self.hb is not None and self.hb.armed and not self.opts.dry_run:
                self._command_land()
                self._run_for(self.opts.land_timeout_s, lambda: not (self.hb and self.hb.armed), "landing")
        finally:
            if self.crash.crashed:
                # a crash is never a completed mission, however it ended (module docstring of safety.crash)
                s = self.summary
                s.crashed, s.completed = True, False
                s.failsafe = s.failsafe or self.crash.reason
            self._finish()
        return self.summary

    def _sequence(self) -> None:
        o = self.opts
        # numba compiles the estimator's and the controller's kernels once per install (~20 s; later runs load them in
        # ~0.5 s): before the link matters, not at the first estimator step (which the first tick makes)
        if o.estimator == "kf":
            kalman.warm_up(self.cfg.estimator, self.cfg.vehicle)
        elif o.estimator == "raw":
            sensor_kernels.warm_up()
        smc_kernel.warm_up()
        segments.warm_up()
        mapping_kernel.warm_up()
        # The wait below counts from the last clock snapshot: take one after the compile, or a first run's
        # compile would use up the heartbeat timeout before any waiting (a replay's clock has not moved)
        self._now_us = self._snapshot()
        self.log(f"waiting for an autopilot heartbeat on {getattr(getattr(self.link, 'spec', None), 'device', 'the link')}")
        if not self._run_for(o.heartbeat_timeout_s, lambda: self.hb is not None, "waiting for a heartbeat"):
            raise CompanionError(f"no autopilot heartbeat within {o.heartbeat_timeout_s:.0f} s "
                                 "(check the connection URL and the autopilot's MAVLink port)")
        self.summary.autopilot = self.hb.autopilot
        self.log(f"autopilot: {self.hb.autopilot} (system {self.hb.sysid}), mode {self.hb.mode}, "
                 f"{'armed' if self.hb.armed else 'disarmed'}")
        self.log(f"flying system {self.hb.sysid} component {self.hb.compid}: "
                 + ("named by --target-system" if o.target_system else
                    f"the first autopilot heard (MAV_TYPE {self.hb.mav_type}, component 1); "
                    "a second one before arming stops the flight"))
        if self.hb.armed and not o.target_system:
            # an armed vehicle may be another one flying nearby: listen a heartbeat period for a second
            # autopilot, so that the refusal says what is wrong
            self._run_for(_TARGET_WINDOW_S, lambda: len(self._autopilots_heard()) > 1, "listening for autopilots")
            self._check_one_autopilot()
        if self.hb.armed and not o.dry_run:
            raise CompanionError("the vehicle is already armed: refusing to take over a flying vehicle")
        self._ardupilot = self.hb.autopilot.lower() == "ardupilot"
        if self._ardupilot:
            refusal = apm.refuse_output(o.output)
            if refusal is not None:
                self.summary.refused = True
                raise OutputRefused(refusal)
            self.codec.rate_fields_all_or_none = True     # ArduCopter drops partly used rate fields
        # the telemetry requests go out on a dry run too: ArduPilot streams only HEARTBEAT until asked, and
        # asking commands nothing (a dry run sends nothing else)
        self._request_streams(streams_for(self.hb.autopilot))
        if not o.dry_run:
            self._calibrate_thrust()
        if not self._run_for(o.telemetry_timeout_s, self._telemetry_ready, "waiting for telemetry"):
            missing = [k for k in self._needed_telemetry() if k not in self.last_t_us]
            raise CompanionError(f"telemetry incomplete after {o.telemetry_timeout_s:.0f} s: missing "
                                 f"{', '.join(missing) or 'estimator convergence'}")
        self.log(f"telemetry ok; estimator converged; {self.thrust.describe()}")
        self.summary.thrust_calibration = self.thrust.describe()
        if o.dry_run:
            self._dry_run()
            return
        if self.hb.autopilot == "PX4" and o.output == "actuator" and not self._lockstep:
            # before anything is armed or streamed (live links: a lockstep simulator is the bundled SITL,
            # whose PX4 personality is 1.13, and the study's MAVLink runner mirrors its packets)
            self._check_px4_output()
        if self.prearm_ok is False:
            raise CompanionError("arming denied: autopilot reports pre-arm checks failing: " + self._last_status())
        self.streaming = True
        self._run_for(o.stream_before_offboard_s, None, "streaming setpoints")
        self._check_one_autopilot()            # the first window: from the first heartbeat to arming
        ardupilot = self.hb.autopilot.lower() == "ardupilot"
        def arm():
            self._arm_sent = True
            self._command(self.codec.arm(), MAV_CMD_COMPONENT_ARM_DISARM, "arming",
                          accept=lambda: self.hb is not None and self.hb.armed)
        if not ardupilot:
            arm()           # PX4: stream, arm, then OFFBOARD
        offboard = self.codec.set_mode_ardupilot("GUIDED_NOGPS") if ardupilot else self.codec.set_mode_px4("OFFBOARD")
        try:
            self._command(offboard, MAV_CMD_DO_SET_MODE, "offboard", accept=lambda: self.hb.in_offboard)
        except CompanionError as exc:
            raise CompanionError(f"offboard rejected: {exc}") from None
        if ardupilot:
            self._arm_when_ready(arm)     # ArduPilot arms in GUIDED_NOGPS
            self._wait_free_to_move()
        elif not self._lockstep:       # (a simulator in lockstep has no estimator settling on the pad)
            # PX4, armed and idling on the pad: SIH's EKF2 moved its height 0.1-0.2 m at arming; start from
            # where the autopilot says the vehicle is once that has happened
            self._run_for(REANCHOR_SETTLE_S, None, "idling on the pad")
            self._reanchor_if_drifted()
        self.mission_t0_us = self._mission_t0()
        self.core.start_mission(self.mission_t0_us)
        self.mission_started = True
        self.log(f"offboard: flying profile '{o.profile or self.cfg.mission.default}' with {o.output} setpoints"
                 if o.setpoints is None else f"offboard: flying {type(o.setpoints).__name__} with {o.output} setpoints")
        duration = self.core.profile.duration_s
        limit = o.mission_timeout_s or duration * 3 + 30.0
        done = self._run_for(limit, self._mission_over, "flying the mission")
        state = self.decision.state
        if state == EXIT and self._stops_seen >= 2:
            self.summary.message = f"operator stop twice: land commanded, exiting now ({self.summary.failsafe})"
            return
        if state == HANDBACK:
            raise HandbackError(f"handed back to the autopilot: {self.decision.reason}")
        if state == LAND or state == EXIT:
            self._run_for(o.land_timeout_s, lambda: not self.hb.armed, "landing")
            self.summary.message = f"failsafe: {self.summary.failsafe}; " + \
                ("landed and disarmed" if not self.hb.armed else "still armed after the land timeout")
            return
        if not done:
            raise CompanionError(f"mission not finished within {limit:.0f} s")
        if self._land_handover:
            self._land_with_autopilot()
            return
        self.mission_done = True
        self.streaming = False
        if self.hb.armed:
            self._disarm_requested = True
            self._command(self.codec.disarm(), MAV_CMD_COMPONENT_ARM_DISARM, "disarming",
                          accept=lambda: not self.hb.armed)
        if self.crash.crashed:       # seen after the landing's last tick (e.g. the autopilot's crash report)
            self.summary.failsafe = self.summary.failsafe or self.crash.reason
            self.summary.message = f"failsafe: {self.crash.reason}; disarmed"
            return
        self._check_flown()
        self.summary.completed = True
        self.summary.message = "mission completed: landed and disarmed"     # (the caller prints the summary)

    def _arm_when_ready(self, arm) -> None:
        """ArduPilot: arm, retrying once a second while it refuses (its pre-arm checks, e.g. the EKF, can take
        tens of seconds after boot), up to ``opts.prearm_timeout_s``; the last refusal is the error."""
        start = self._now_us
        while True:
            try:
                arm()
                return
            except CompanionError as exc:
                if "denied" not in str(exc) or (self._now_us - start) * 1e-6 >= self.opts.prearm_timeout_s:
                    raise
                self.log(f"{exc}: retrying (pre-arm checks may still be settling)")
                self._run_for(1.0, None, "waiting to arm")

    def _wait_free_to_move(self) -> None:
        """ArduPilot: stream a small thrust (motors spool only with a positive one) until EXTENDED_SYS_STATE
        leaves ON_GROUND, which it does once ARMING_DELAY and the spool-up are over: the mission starts then."""
        t_arm = self._now_us
        self._idle_thrust = min(0.1, 0.5 * self.thrust.hover_thrust_norm)   # well below hover: no lift-off
        ok = self._run_for(self.opts.step_timeout_s + 5.0,
                           lambda: apm.free_to_move(self.hb.armed, self.landed_state), "spooling up")
        self._idle_thrust = 0.0
        if not ok:
            raise CompanionError(f"ArduPilot did not leave ON_GROUND within {self.opts.step_timeout_s + 5.0:.0f} s "
                                 f"of arming (landed_state {self.landed_state}; is EXTENDED_SYS_STATE streamed?)")
        self.log(f"ArduPilot free to move {(self._now_us - t_arm) * 1e-6:.2f} s after arming "
                 "(EXTENDED_SYS_STATE left ON_GROUND): mission starts")

    def _hands_over_landing(self) -> bool:
        """Whether the last centimetres of the landing go to the autopilot's land mode (:meth:`_mission_over`):
        ArduPilot always, PX4 on a live link (the bundled SITL in lockstep idles on the estimate's ground)."""
        return self._ardupilot or (self.hb is not None and self.hb.autopilot == "PX4" and not self._lockstep)

    def _land_with_autopilot(self) -> None:
        """The last centimetres in the autopilot's own land mode (ArduPilot LAND, PX4 AUTO.LAND: see
        :meth:`_mission_over`); done when it reports ON_GROUND and disarmed."""
        o = self.opts
        self.mission_done = True          # leaving offboard / GUIDED_NOGPS for the land mode is ours, not a pilot's
        self.streaming = False
        self._disarm_requested = True     # the land mode disarms by itself on touchdown
        name = "LAND" if self._ardupilot else "AUTO.LAND"
        self.log(f"landing: below {apm.LAND_HANDOVER_M:.2f} m, handing over to {self.hb.autopilot}'s {name} mode")
        if self._ardupilot:
            self._command(self.codec.set_mode_ardupilot("LAND"), MAV_CMD_DO_SET_MODE, "LAND mode",
                          accept=lambda: self.hb.in_land_mode)
        else:
            self._command(self.codec.set_mode_px4("AUTO.LAND"), MAV_CMD_DO_SET_MODE, "AUTO.LAND mode",
                          accept=lambda: self.hb.in_land_mode)
        landed = lambda: self.landed_state == LANDED_ON_GROUND and not self.hb.armed  # noqa: E731
        if not self._run_for(o.land_timeout_s, landed, f"landing in {name} mode"):
            raise CompanionError(f"{name} mode: not on the ground and disarmed within {o.land_timeout_s:.0f} s "
                                 f"(landed_state {self.landed_state}, {'armed' if self.hb.armed else 'disarmed'})")
        self._check_flown()
        self.summary.completed = True
        self.summary.message = (f"mission completed: landed and disarmed ({self.hb.autopilot} {name} for the last "
                                "centimetres)")     # (the caller prints the summary)

    def _request_streams(self, streams: dict) -> None:
        """SET_MESSAGE_INTERVAL for each stream, all at once. An ack does not say which message it answers, but
        an autopilot answers one link's commands in order: the acks are matched to the requests by order when
        all of them came (:meth:`_take_stream_acks`), else the results stay unknown (and a stream that never
        comes is noticed by its absence, :meth:`_check_altitude_stream`)."""
        self._stream_order = list(streams)
        self._stream_acks = []
        for mid, us in streams.items():
            self._send(self.codec.set_message_interval(mid, us), request=True)
        self._streams_sent_us = self._now_us

    def _request_missing_streams(self) -> None:
        """ArduPilot streams only what was asked for: a request lost on the link is sent again each
        STREAM_RETRY_S until its message comes (flightctl.autopilots.ardupilot)."""
        if self._now_us - max(self._streams_sent_us, self._stream_retry_us) < apm.STREAM_RETRY_S * 1e6:
            return
        refused = {m for m, r in self.stream_results.items() if r is not None and r != MAV_RESULT_ACCEPTED}
        refused |= {mid for mid, name, _ in ALTITUDE_SOURCES if name in self._altitude_given_up}
        again = apm.streams_to_request_again(streams_for(self.hb.autopilot), set(self.codec.stats.rx_by_type), refused)
        for mid, us in again.items():
            self._send(self.codec.set_message_interval(mid, us), request=True)
        self._stream_retry_us = self._now_us

    def _take_stream_acks(self) -> None:
        """Once every stream request has its ack (or after ``_STREAM_ACK_WAIT_S``), note the results by
        message id and choose the altitude source."""
        order = self._stream_order
        if order is None:
            return
        if len(self._stream_acks) < len(order) and self._now_us - self._streams_sent_us < _STREAM_ACK_WAIT_S * 1e6:
            return
        if len(self._stream_acks) == len(order):
            self.stream_results = dict(zip(order, self._stream_acks))
        else:
            self.stream_results = {mid: None for mid in order}
        self._stream_order = None
        self._choose_altitude_source()
        res = self.stream_results.get(105, MAV_RESULT_ACCEPTED)
        if res is not None and res != MAV_RESULT_ACCEPTED:
            self._imu_fallback(f"HIGHRES_IMU (105) request {_result_name(res)}")

    def _imu_fallback(self, why: str) -> None:
        """The raw-sensor estimator without HIGHRES_IMU: ask for SCALED_IMU and SCALED_PRESSURE instead, once,
        and say so in one line (the other estimators do not use the IMU's raw axes)."""
        if self.opts.estimator != "raw" or self._imu_fallback_sent:
            return
        self._imu_fallback_sent = True
        for mid, us in IMU_FALLBACK_STREAMS_US.items():
            self._send(self.codec.set_message_interval(mid, us), request=True)
        self.log(f"IMU: {why}: requesting SCALED_IMU (26) and SCALED_PRESSURE (29) instead")

    def _choose_altitude_source(self, why: str | None = None) -> None:
        """The first altitude source of :data:`ALTITUDE_SOURCES` whose request was not refused and that was
        not given up; the codec's BaroSample then comes from it. Says so in one line when it is not the
        first choice (why: the reason the previous one was given up)."""
        notes = [why] if why else []
        for mid, name, label in ALTITUDE_SOURCES:
            if name in self._altitude_given_up:
                continue
            res = self.stream_results.get(mid, MAV_RESULT_ACCEPTED)
            if res is not None and res != MAV_RESULT_ACCEPTED:
                self._altitude_given_up.append(name)
                notes.append(f"{label.split(' ', 1)[0]} request {_result_name(res)}")
                continue
            if mid not in self.stream_results:
                self._send(self.codec.set_message_interval(mid, 20_000), request=True)
            self.altitude_source = self.codec.baro_from = name
            self._precise_altitude = name in PRECISE_ALTITUDE_SOURCES
            self._altitude_chosen_us = self._now_us
            if notes:
                self.log(f"altitude: {'; '.join(notes)}: using {label}")
            return
        self.altitude_source = None
        self.log(f"altitude: no source ({'; '.join(notes)}): the estimator has no altitude measurement")

    def _check_altitude_stream(self) -> None:
        """Give up an altitude source that sends nothing while the attitude comes (next one instead); for the
        raw-sensor estimator, likewise ask for the scaled IMU when no IMU sample came."""
        if (self.opts.estimator == "raw" and "ImuSample" not in self.last_t_us and "AttitudeSample" in self.last_t_us
                and self._streams_sent_us and self._now_us - self._streams_sent_us >= ALTITUDE_SOURCE_WAIT_S * 1e6):
            self._imu_fallback(f"no IMU sample in {ALTITUDE_SOURCE_WAIT_S:.0f} s")
        if (self.altitude_source is None or "BaroSample" in self.last_t_us or "AttitudeSample" not in self.last_t_us
                or self._now_us - self._altitude_chosen_us < ALTITUDE_SOURCE_WAIT_S * 1e6):
            return
        self._altitude_given_up.append(self.altitude_source)
        self._choose_altitude_source(f"no {self.altitude_source} in {ALTITUDE_SOURCE_WAIT_S:.0f} s")
    def _check_flown(self) -> None:
        """Raise CompanionError unless the mission was flown: the vehicle took off, and stayed within the
        mission's limits (flightctl.safety.limits). A setpoint source (identify) judges its own flight."""
        if self.opts.setpoints is not None:
            return
        climbed_m, wanted_m = self._climb_m()
        if climbed_m < 0.5 * wanted_m:
            raise CompanionError(f"mission not flown: the vehicle climbed {climbed_m:.2f} m of the profile's "
                                 f"{wanted_m:.2f} m")
        breach = limits_breach(self.records["pos"], self.records["ref"], self.crash.peak_tilt_deg, self.opts.mission_limits)
        if breach:
            raise CompanionError(f"mission not flown within its limits: {breach}")

    def _climb_m(self) -> tuple:
        """(highest estimated height above the start, highest reference height above it) over the mission
        [m]: a mission counts as flown only if the vehicle took off."""
        r = self.records
        if not r["pos"] or self.origin is None:
            return 0.0, 0.0
        z0 = self.origin[2]
        return (max(z0 - p[2] for p in r["pos"]), max(z0 - p[2] for p in r["ref"]))

    def _last_status(self) -> str:
        """The autopilot's last status text, for a refusal's message. PX4 sends STATUSTEXT only to a link that
        sent a GCS heartbeat (we announce as an onboard controller): then its last EVENT ids (the texts are in
        the firmware's event metadata, which flightctl does not read)."""
        if self.statustext:
            return self.statustext[-1]
        if self.autopilot_events:
            ids = ", ".join(f"0x{e.event_id:08x}" for e in list(self.autopilot_events)[-3:])
            return f"no STATUSTEXT (PX4 reports to onboard links by EVENT only; last event ids {ids})"
        return "no STATUSTEXT"

    def _check_px4_output(self) -> None:
        """PX4: may this output mode fly on this version? Asks for AUTOPILOT_VERSION (3 tries, 1 s each) and
        refuses before arming, with one line naming the firmware and the mode (flightctl.autopilots.px4)."""
        from flightctl.autopilots import px4

        for _ in range(3):
            self._send(self.codec.request_message(148))
            if self._run_for(1.0, lambda: self.autopilot_version is not None, "reading AUTOPILOT_VERSION"):
                break
        v = self.autopilot_version
        version = None if v is None else px4.Px4Version.from_sw_version(v.flight_sw_version)
        refusal = px4.output_refusal(self.opts.output, version)
        if refusal is not None:
            raise OutputRefused(refusal)
        self.log(f"PX4 {version}: --output {self.opts.output} accepted")

    def _mission_over(self) -> bool:
        d = getattr(self, "decision", None)
        if d is not None and d.state != NOMINAL:
            return True
        # ArduPilot's LAND mode takes the last centimetres (its land detector does not fire in GUIDED_NOGPS);
        # so does a live PX4's AUTO.LAND: real SIH's height drifts by decimetres in a flight, and idling the
        # motors where the estimate puts the ground dropped the vehicle 0.2 m ("impact at 2.1 m/s")
        if self._land_handover:
            return True
        if self._hands_over_landing() and self.last_tick is not None:
            tick = self.last_tick[1]
            if tick.ref.landing and self.core.controller.ground_down_m - tick.est.pos_ned_m[2] < apm.LAND_HANDOVER_M:
                self._land_handover = True
                return True
        if self.opts.setpoints is not None:
            return self.opts.setpoints.over(self)
        if not self.core.controller.idle:
            return False
        on_ground = self.landed_state == LANDED_ON_GROUND if self.landed_state is not None else True
        return on_ground or not self.hb.armed

    def _needed_telemetry(self) -> tuple:
        """Sample kinds the estimator needs before arming (:func:`needed_telemetry`)."""
        return needed_telemetry(self.opts.estimator)

    def _telemetry_ready(self) -> bool:
        self._take_stream_acks()
        self._check_altitude_stream()
        if self._ardupilot and self._stream_order is None and self._streams_sent_us:
            self._request_missing_streams()
        return all(k in self.last_t_us for k in self._needed_telemetry()) and self._converged()

    def _calibrate_thrust(self) -> None:
        name = "MOT_THST_HOVER" if self.hb.autopilot.lower() == "ardupilot" else "MPC_THR_HOVER"
        self._send(self.codec.param_request_read(name))
        veh = self.cfg.vehicle
        if self._run_for(2.0, lambda: name in self.params, f"reading {name}"):
            v = self.params[name].value
            if 0.0 < v < 1.0:
                self.thrust = mapping.ThrustCalibration.from_param(v, veh.mass_kg, veh.gravity_m_s2, name)
        if self.hb.autopilot == "PX4" and not self._lockstep:      # (a live PX4: what if we stop)
            from flightctl.autopilots import px4

            self._send(self.codec.param_request_read("COM_OBL_RC_ACT"))
            got = self._run_for(1.0, lambda: "COM_OBL_RC_ACT" in self.params, "reading COM_OBL_RC_ACT")
            self.log(px4.offboard_loss_note(self.params["COM_OBL_RC_ACT"].value if got else None))
        ident = getattr(self.cfg.vehicle, "identification", None)
        if ident is not None:
            # a vehicle file written by flightctl identify: its measured hover thrust, on the autopilot it
            # was measured on (another autopilot's figures say nothing about this one)
            if ident.autopilot.lower() == self.hb.autopilot.lower():
                self.thrust = mapping.ThrustCalibration.from_measurement(ident.hover_thrust, self.cfg.vehicle.mass_kg,
                                                                         self.cfg.vehicle.gravity_m_s2)
            else:
                self.log(f"vehicle identified on {ident.autopilot}, not on this {self.hb.autopilot}: its "
                         "measurements are not used")
        if self._ardupilot:
            # flightctl.autopilots.ardupilot.REQUIRED_PARAMS: GUID_OPTIONS bit 3 (GUIDED_NOGPS takes thrust as a
            # climb rate without it) and ATC_ANGLE_BOOST 0 (no tilt compensation on top of the SMC's U1): flying
            # without them confirmed would fly the wrong thrust, so retry and refuse to fly if they never confirm
            for pname, value, ptype, why in apm.REQUIRED_PARAMS:
                self.params.pop(pname, None)
                if pname == "GUID_OPTIONS":
                    ok = lambda: "GUID_OPTIONS" in self.params and int(self.params["GUID_OPTIONS"].value) & 8  # noqa: E731
                else:
                    ok = lambda n=pname, v=value: n in self.params and self.params[n].value == v  # noqa: E731
                self._set_param_confirmed(pname, value, ptype, ok, f"as {value} ({why})")
            # Losing the companion must not crash the vehicle: ArduPilot holds the last SET_ATTITUDE_TARGET
            # (a body rate too) for GUID_TIMEOUT, then levels and holds its altitude. At the default 3 s a
            # held rate flips it (kill -9 with rates output crashed the bundled SITL 2 of 2 times); at
            # GUID_TIMEOUT_S a saturated rate tilts it by at most rate_max * GUID_TIMEOUT_S before it
            # levels (docs/real-drone.md). Set it and check it, or refuse to fly.
            self.params.pop("GUID_TIMEOUT", None)
            ok = lambda: ("GUID_TIMEOUT" in self.params  # noqa: E731
                          and abs(self.params["GUID_TIMEOUT"].value - GUID_TIMEOUT_S) < 1e-3)
            self._set_param_confirmed("GUID_TIMEOUT", GUID_TIMEOUT_S, 9, ok, f"at {GUID_TIMEOUT_S} s")


    def _set_param_confirmed(self, name: str, value: float, param_type: int, ok, what: str) -> None:
        """PARAM_SET until the autopilot's PARAM_VALUE shows it (``ok()``), :data:`_PARAM_SET_ATTEMPTS` times
        0.5 s (the PARAM_SET or its PARAM_VALUE may be lost); CompanionError if it never does."""
        for _ in range(_PARAM_SET_ATTEMPTS):
            self._send(self.codec.param_set(name, value, param_type=param_type))
            if self._run_for(0.5, ok, f"setting {name}"):
                return
        got = self.params.get(name)
        raise CompanionError(f"{name} not confirmed {what} after {_PARAM_SET_ATTEMPTS} attempts"
                             + (f": the autopilot reports {got.value:g}" if got is not None else
                                ": no PARAM_VALUE received"))

    def _mission_t0(self) -> int:
        """Mission time 0 [us, autopilot clock]: now in lockstep (the period marker); on a live link the
        last control tick's time, so that it is a time the tick schedule (and a replay) knows."""
        if not self._lockstep and self.last_tick is not None:
            return self.last_tick[0]
        return self.ap_now_us()

    def _dry_run(self) -> None:
        """Listen, estimate, compute and print; send nothing but the telemetry requests."""
        self._check_one_autopilot()            # (which vehicle a dry run watches must not be a guess either)
        self.mission_t0_us = self._mission_t0()
        self.core.start_mission(self.mission_t0_us)
        self.mission_started = True
        limit = self.opts.dry_run_duration_s or 1e9
        self._run_for(limit, lambda: self._stops_seen > 0, "dry run")
        self.summary.completed = True
        self.summary.message = "dry run: nothing was sent but the telemetry requests"

    # ------------------------------------------------------------------------------ records
    def _record(self, tick, sp) -> None:
        r = self.records
        r["t"].append(tick.t_s)
        r["pos"].append(tick.est.pos_ned_m)
        r["ref"].append(tick.ref.pos_ned_m)
        r["eul"].append(tick.est.euler_rad)
        r["des"].append(tick.out.euler_des_rad)
        r["u"].append((tick.out.u1_n, tick.out.u2_nm, tick.out.u3_nm, tick.out.u4_nm))
        if self.table is not None:
            self.table.write(tick.t_s, tick.est, tick.ref, tick.out, sp.thrust_norm or 0.0, tick.ref.phase,
                             self.decision.state if self.decision.state != NOMINAL else "", sp=sp,
                             t_autopilot_us=tick.est.t_us)

    def _status(self, tick, sp) -> None:
        """The terminal's status line (every 20 ticks): phase ('pre' before the mission), mission time,
        altitude, attitude, U1..U4, received messages per second since the last line, drops, setpoints
        sent, the loop's largest deviation from its period over the last 20 ticks, and the last TIMESYNC
        round trip."""
        e, o = tick.est, tick.out
        t = self.tick_times[-21:]
        jitter_ms = max(abs(b - a - self.period_s) for a, b in zip(t, t[1:])) * 1e3 if len(t) > 1 else 0.0
        rx, now_s = self.codec.stats.rx_messages, t[-1]
        prev = self._status_prev
        rate = (rx - prev[0]) / (now_s - prev[1]) if prev is not None and now_s > prev[1] else 0.0
        self._status_prev = (rx, now_s)
        phase, t_s = (tick.ref.phase, tick.t_s) if self.mission_started else ("pre", 0.0)
        line = (f"\r{phase:5s} t={t_s:6.2f}s h={-e.pos_ned_m[2]:6.3f}m "
                f"att=({math.degrees(e.euler_rad[0]):5.1f},{math.degrees(e.euler_rad[1]):5.1f},"
                f"{math.degrees(e.euler_rad[2]):6.1f})deg U=({o.u1_n:5.2f}N,{o.u2_nm:+.3f},{o.u3_nm:+.3f},"
                f"{o.u4_nm:+.3f})Nm rx={rate:4.0f}/s drop={self.codec.stats.rx_dropped} "
                f"sent={self.summary.setpoints_sent} jit={jitter_ms:4.1f}ms"
                + (f" rtt={self.timesync.rtt_ns[-1] * 1e-6:.1f}ms" if self.timesync.rtt_ns else ""))
        sys.stderr.write(line)
        sys.stderr.flush()

    def _timesync_summary(self) -> dict:
        """TIMESYNC figures of a live link: requests and replies, round trip p50 / max [ms], the clock
        offset (autopilot minus companion) [ms] and how far the telemetry clock ran behind the TIMESYNC
        clock, p50 / max [ms] (about the downlink's delay). Round trips and lags are None without replies."""
        ts = self.timesync
        rtt = np.asarray(ts.rtt_ns, dtype=float) * 1e-6
        lag = np.asarray(self.clock_lag_us, dtype=float) * 1e-3
        live = not self._lockstep
        return {"clock": ("timesync" if self.opts.clock == "timesync" and ts.rtt_ns else "telemetry") if live
                else "lockstep",
                "requests": ts.requests, "replies": len(ts.rtt_ns), "unmatched": ts.unmatched, "clock_steps": ts.steps,
                "rtt_ms_p50": float(np.median(rtt)) if rtt.size else None,
                "rtt_ms_max": float(rtt.max()) if rtt.size else None,
                "offset_ms": None if ts.offset_ns is None else ts.offset_ns * 1e-6,
                "telemetry_clock_lag_ms_p50": float(np.median(lag)) if lag.size else None,
                "telemetry_clock_lag_ms_max": float(lag.max()) if lag.size else None}

    def _finish(self) -> None:
        s = self.summary
        t = np.diff(np.asarray(self.tick_times)) if len(self.tick_times) > 2 else np.zeros(0)
        if t.size:
            s.loop_rate_hz = float(1.0 / t.mean())
            s.tick_jitter_ms = {"p50": float(np.percentile(np.abs(t - self.period_s), 50) * 1e3),
                                "p99": float(np.percentile(np.abs(t - self.period_s), 99) * 1e3),
                                "max": float(np.abs(t - self.period_s).max() * 1e3)}
        st = self.codec.stats
        s.link = {"rx_messages": st.rx_messages, "rx_dropped": st.rx_dropped, "rx_wrong_system": st.rx_wrong_system,
                  "rx_bad_crc": st.rx_bad_crc, "rx_garbage_bytes": st.rx_garbage_bytes,
                  "timesync": self._timesync_summary()}
        if self.forwarder is not None:
            self.forwarder.flush()           # the last reads to the ground stations (theirs no longer go on)
            s.link["forward"] = self.forwarder.stats()
        if self.core is not None:
            s.estimator_rejected = dict(self.core.estimator.rejected)
            s.estimator_rejected["late"] = self.core.estimator.late
            s.estimator_rejected["duplicate"] = getattr(self.core.estimator, "duplicates", 0)
        s.metrics = self._metrics()
        for w in (self.table, self.tlog):
            if w is not None:
                w.close()
        if self.opts.status_line:
            sys.stderr.write("\n")

    def _metrics(self) -> dict:
        """The study's position metrics on the estimates (the truth is unknown in flight)."""
        r = self.records
        if len(r["t"]) < 10 or self.core is None:
            return {}
        from flightctl.metrics import compute_metrics
        from flightctl.records import RunRecord, rows_array

        n = len(r["t"])
        pos, u, eul = rows_array(r["pos"], 3), rows_array(r["u"], 4), rows_array(r["eul"], 3)
        rec = RunRecord(
            t_s=np.asarray(r["t"]), pos_ned_m=pos, vel_ned_m_s=np.zeros((n, 3)), euler_rad=eul,
            rates_frd_rad_s=np.zeros((n, 3)), ref_pos_ned_m=rows_array(r["ref"], 3),
            ref_euler_rad=rows_array(r["des"], 3), est_pos_ned_m=pos, est_euler_rad=eul, u_cmd=u, u_applied=u,
            rotor_sat=np.zeros((n, 4), dtype=bool), yaw_desat=np.zeros(n, dtype=bool),
            start_ned_m=np.asarray(self.core.profile.start_ned_m), target_ned_m=np.asarray(self.core.mission.final_goto_target_ned_m),
            heading_ref_rad=self.core.mission.yaw_rad, control_rate_hz=self.opts.rate_hz)
        window = tuple(self.core.profile.metrics_window_s)
        if rec.t_s[-1] < window[1]:
            window = (window[0], float(rec.t_s[-1]))
        m = compute_metrics(rec, window_s=window)
        m.pop("sat_frac", None)      # unknown: the autopilot's mixer is not reported here
        m["truth"] = "estimate"
        return m


META_NAME = "flight.meta.json"
#: options a replay needs to run the recorded flight's companion again (flightctl replay)
META_KEYS = ("output", "rate_hz", "tau_rate_s", "tick_source", "clock", "dry_run", "profile", "estimator",
             "reorder_s", "param_overrides", "target_system", "target_component", "heartbeat_hz")


#: sample type -> its kind's name (Companion.last_t_us keys); the samples of :data:`_SAMPLES`
_SAMPLE_NAMES = {k: k.__name__ for k in _SAMPLES}
#: event type -> what Companion._on_event does with it (None: nothing; BodyRates, which the codec of a
#: Companion does not even make, and the events no branch takes)
_EVENT_HANDLERS = {ev.LocalPosition: Companion._on_local_position, ev.Heartbeat: Companion._on_heartbeat,
                   ev.CommandAck: Companion._on_command_ack, ev.StatusText: Companion._on_statustext,
                   ev.ParamValue: Companion._on_param_value, ev.ExtendedSysState: Companion._on_extended_sys_state,
                   ev.SysStatus: Companion._on_sys_status, ev.Timesync: Companion._on_timesync,
                   ev.AttitudeTarget: Companion._on_attitude_target, ev.AutopilotEvent: Companion._on_autopilot_event,
                   ev.AutopilotVersion: Companion._on_autopilot_version, ev.BodyRates: None}
_UNRESOLVED, _SAMPLE = object(), object()


def _resolve_event_type(kind: type, handlers: dict):
    """The handler of an event type not in the tables (a subclass, or a type nothing handles), found as
    ``isinstance`` finds it (a sample first, then the handled types of ``handlers`` by the type's bases)
    and cached in ``handlers``; _SAMPLE for a sample type (the caller caches its name)."""
    if issubclass(kind, _SAMPLES):
        return _SAMPLE
    handler = None
    for base in kind.__mro__[1:]:
        if base in handlers:
            handler = handlers[base]
            break
    handlers[kind] = handler
    return handler


Companion._sample_names, Companion._event_handlers = _SAMPLE_NAMES, _EVENT_HANDLERS


def write_meta(path: Path, opts: CompanionOptions) -> None:
    """Write the options of a recorded flight next to its .tlog (read back by ``flightctl replay``)."""
    import json

    d = {k: getattr(opts, k) for k in META_KEYS}
    d["param_overrides"] = list(d["param_overrides"])
    d["failsafe"] = asdict(opts.failsafe)
    Path(path).write_text(json.dumps({"format": "flightctl-flight-meta", "version": 1, "options": d}, indent=1))


def summary_dict(summary: FlightSummary) -> dict:
    """The summary as a JSON-ready dict (the study's metric keys at the top level)."""
    d = asdict(summary)
    metrics = d.pop("metrics") or {}
    return {**metrics, **d}
