"""The vocabulary of a flight session: its options, its summary, its errors and the MAVLink figures it
flies by (command ids, the telemetry it asks for, retry counts and the landing's thresholds).

Nothing here does anything: :class:`flightctl.session.flight.FlightSession` decides with these, and the
drivers (:mod:`flightctl.companion`, :mod:`flightctl.simulate_mavlink`, :mod:`flightctl.replay.run`) pass
them on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from flightctl.autopilots import ardupilot as apm
from flightctl.control import mapping
from flightctl.estimation.names import canonical
from flightctl.safety.failsafe import FailsafeConfig
from flightctl.safety.limits import MissionLimits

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
#: the autopilot's position may move this much on the ground before arming [m] (FlightSession._reanchor_if_drifted)
REANCHOR_DRIFT_M = 0.03
#: landing: the vehicle is on the ground when it has not descended (|v_d| below this [m/s]) for this long [s]
#: while its reference is this far below it [m] (FlightSession._touchdown_check)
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
#: ... or this many times the standard deviation of that height on the pad, if larger: a source as noisy as a
#: barometer (the bundled SITL's raw sensors: 5 cm) read 8 cm on its noise in the first ticks [-]
LIFTOFF_PAD_SIGMAS = 4.0
#: without one, the autopilot's fused position this far above the pad means the estimator missed the lift-off [m]
LIFTOFF_BACKSTOP_M = 0.15
#: on a live link a setpoint sent at t acts from t + the uplink's delay (half the quickest TIMESYNC round trip):
#: the controller acts on the estimate for then, and the estimator takes the input as in force from then, up to
#: this much [us]. Beyond it the whole extrapolation (the fusion horizon, the downlink's delay and this) would
#: pass the estimator's 100 ms bound, and it then gives a stale state for the time asked: on the bundled SITL
#: compensating 55 ms in full made two flights of two leave the mission box (docs/real-drone.md §6)
UPLINK_COMPENSATION_MAX_US = 30_000
#: TIMESYNC round trips the pre-arm link-delay check waits for before it judges (flightctl.autopilot_clock's
#: DELAY_WINDOW, which the delay is the quickest of: one slow exchange, an autopilot busy at connect, is not a
#: slow link); and how long it waits for them [s] before judging on what it has
LINK_DELAY_ROUND_TRIPS = 2
LINK_DELAY_WAIT_S = 3.0


class RunningStats:
    """Mean and (population) standard deviation of a stream of numbers, by Welford's update."""

    __slots__ = ("n", "mean", "_m2")

    def __init__(self) -> None:
        self.n, self.mean, self._m2 = 0, 0.0, 0.0

    def add(self, x: float) -> None:
        """Take one more value."""
        self.n += 1
        d = x - self.mean
        self.mean += d / self.n
        self._m2 += d * (x - self.mean)

    @property
    def std(self) -> float:
        """The standard deviation of the values so far (0 with fewer than two)."""
        return (self._m2 / self.n) ** 0.5 if self.n > 1 else 0.0


def liftoff_height_m(pad_std_m: float) -> float:
    """The height above the pad's mean [m] at which the autopilot's fused altitude means lift-off, given that
    height's standard deviation on the pad [m] (ArduCopter's EKF: 0.03 mm; 8 cm applies)."""
    return max(LIFTOFF_MEASURED_M, LIFTOFF_PAD_SIGMAS * pad_std_m)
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
    the autopilot's attitude and position; the raw-sensor estimator ('sensor_ekf') needs the IMU and the barometer."""
    if estimator == "sensor_ekf":
        return ("ImuSample", "BaroSample")
    # (BaroSample: the altitude measurement; an estimator without one is not converged)
    return ("ImuSample", "AttitudeSample", "PositionSample", "BaroSample")


class CompanionError(RuntimeError):
    """A step of the flight sequence failed; the message says which and why."""


class TargetError(CompanionError):
    """Which autopilot to fly is ambiguous (two heard, none named): a usage error (exit 2)."""


class OutputRefused(CompanionError):
    """The autopilot does not accept the chosen output mode (e.g. --output actuator on PX4 >= 1.14): refused
    before arming, a usage error (exit 2)."""


class OperatorStop(CompanionError):
    """An operator stop (Ctrl-C, SIGTERM) ended the pre-flight."""


class OperatorExit(OperatorStop):
    """The operator stopped twice: land commanded, the flight ends at once."""


class HandbackError(CompanionError):
    """The autopilot left our mode (a pilot took over): stop streaming and leave it alone."""


@dataclass(frozen=True)
class CompanionOptions:
    """Options of a companion run (units in the names)."""

    output: str = "rates"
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
    record_dir: "Path | None" = None     # (a pathlib.Path: where the driver records the flight)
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
    #: the sliding-mode switching law ('sign', 'sat', 'super_twisting'; None: the params'), for the study
    switching: str | None = None
    #: False: no failsafe at all, every tick streams its setpoint (the study over MAVLink, which compares
    #: controllers and has no pilot or ground station to hand back to); a flight always has it
    failsafe_enabled: bool = True

    def __post_init__(self) -> None:
        # the estimator by its name (flightctl.estimation.names; an old name with a FutureWarning)
        object.__setattr__(self, "estimator", canonical(self.estimator))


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


@dataclass(frozen=True, slots=True)
class Wait:
    """A step of the flight sequence: wait up to ``timeout_s`` (wall time on a live link, simulation time in
    lockstep) until ``until()`` holds (None: the whole time), ticking meanwhile; the driver sends the
    sequence back True when it held, else False. ``what`` names the wait in messages."""

    timeout_s: float
    until: object = None
    what: str = ""


@dataclass(frozen=True, slots=True)
class Send:
    """A step of the flight sequence: send one encoded MAVLink message now (``request``: a telemetry request,
    the only thing a dry run sends)."""

    data: bytes
    request: bool = False
