"""``flightctl replay``: run a recorded flight's telemetry through the companion, the estimator and the
controller, exactly as in flight, with time taken from the log.

Replay is the third way to run the one core (after the in-process study and the live companion): a replay
driver (:mod:`flightctl.replay.driver`) feeds the same :class:`flightctl.session.flight.FlightSession` the
recorded records and markers with their times, so the flight sequence, the tick schedule, the estimator, the
controller, the setpoint mapping, the clamps and the failsafe are the live code. Nothing is transmitted.

How each kind of log is replayed:

==========================================  =================================================================
a .tlog ``flightctl`` recorded in lockstep  the whole flight sequence again, order-driven; every packet the
                                            companion sends is compared with the recorded one
a .tlog ``flightctl`` recorded on the wall  the whole flight sequence again, driven by the clock snapshots
clock (a real vehicle, ``--realtime``)      and the tick / timeout markers the live companion recorded;
                                            every packet and every tick compared
any other .tlog, a PX4 .ulg, an ArduPilot   a dry run (``--dry-run``: listen, estimate, compute, send
.bin                                        nothing), time-driven by the log's timestamps
==========================================  =================================================================

Packets are compared byte for byte, and where the bytes differ, field by field within float tolerance
(:func:`flightctl.replay.driver.packets_close`). docs/replay.md explains why a wall-clock flight replays
exactly.

The options of a flightctl recording (output mode, rate, estimator, --set overrides) are read from the
``flight.meta.json`` written next to its .tlog; explicit options override them.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightctl.companion import META_NAME, CompanionOptions, FlightSummary, needed_telemetry
from flightctl.estimation.names import canonical
from flightctl.session.flight import _SAMPLES, FlightSession
from flightctl.io.tlog import scan_tlog
from flightctl.mavlink import events as ev
from flightctl.records import rows_array
from flightctl.safety.failsafe import FailsafeConfig
from flightctl.replay.driver import (LockstepReplay, RecordedReplay, TimedReplay, own_sequence_breaks,
                                     sequence_break_warnings)
from flightctl.types import AttitudeSample, ImuSample

COMPANION_SYSID, COMPANION_COMPID = 245, 191
_MSG_TIMESYNC = 111
_MSG_SET_ATTITUDE_TARGET, _MSG_SET_ACTUATOR_CONTROL_TARGET = 82, 139


class ReplayError(RuntimeError):
    """Nothing usable in the file (the CLI exits 2 with this message)."""


@dataclass(frozen=True)
class ReplayOptions:
    """What to replay and how (None = from the recording's meta file, else the default).

    estimator : 'kf' | 'sensor_ekf' (or 'measured'; :mod:`flightctl.estimation.names`); output : 'rates' | 'attitude' | 'actuator'; rate_hz : control rate [Hz];
    out_dir : directory for the table (replay.csv); t_start_s / t_end_s : a window of a ULog or
    DataFlash log, in seconds of log time (None = all); watch : called once before the replay runs with a
    function giving (items replayed so far, items in all), which another thread may call (progress).
    """

    estimator: str | None = None
    output: str | None = None
    rate_hz: float | None = None
    profile: str | None = None
    out_dir: Path | None = None
    t_start_s: float | None = None
    t_end_s: float | None = None
    watch: object = None


@dataclass
class ReplayResult:
    """The outcome of one replay.

    Attributes
    ----------
    fmt : 'tlog' | 'ulog' | 'dataflash'; mode : 'lockstep' | 'timed' | 'dry-run'.
    summary : the companion's FlightSummary of the replayed flight.
    warnings : what was unreadable in the file (with byte offsets) or missing.
    setpoints : comparison of the sent setpoints with the recorded ones (flightctl recordings).
    ticks : per-tick estimate: 't_us' (autopilot clock) [us], 'euler_rad' (n, 3) [rad], 'alt_m' [m, up].
    reference : the autopilot's own estimate from the log: 'att_t_us', 'att_euler_rad', 'alt_t_us', 'alt_m'.
    table : path of the per-tick table, if written.
    messages : input items (records or samples) replayed.
    """

    fmt: str
    mode: str
    summary: FlightSummary
    warnings: list
    setpoints: dict
    ticks: dict
    reference: dict
    table: Path | None
    messages: int
    info: dict = field(default_factory=dict)
    sent: list = field(default_factory=list)     # the packets the replayed companion sent (bytes)


class _ReplayCompanion(FlightSession):
    """The flight session with the replay's taps: every tick's estimate (not only the mission's; the
    companion's own ``tick_log``), and what ``--compare`` needs from the events.

    Only a .tlog needs event taps (:class:`_TlogReplayCompanion`); a ULog or DataFlash log gives its
    reference itself, and its arming time is found in the delivered events afterwards
    (:func:`_first_armed_ap_clock_us`)."""

    #: the arming time and the reference are taken from the events as they arrive
    taps_events = False

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self.codec.packets_crc_checked = True     # every packet is a record of scan_tlog, CRC checked
        self.tick_log = []
        self.ref_att: list = []
        self.ref_alt: list = []

    t_armed_us = None

    #: sample kinds present in the replayed log (None: unknown, e.g. a .tlog)
    available = None

    def _needed_telemetry(self) -> tuple:
        need = super()._needed_telemetry()
        if self.available is None:
            return need
        return tuple(k for k in need if k in self.available)   # a dry run starts with what the log has

    #: the estimator met the companion's arming condition (or stayed healthy in flight) at some point
    ever_converged = False

    def _converged(self) -> bool:
        ok = FlightSession._converged(self)
        if ok:
            self.ever_converged = True
        return ok

    def tick_series(self) -> dict:
        """The per-tick estimate: 't_us' (autopilot clock) [us], 'euler_rad' (n, 3) [rad], 'alt_m' [m, up]."""
        ticks = self.tick_log
        return {"t_us": np.asarray([t for t, _ in ticks], dtype=np.int64),
                "euler_rad": rows_array([k.est.euler_rad for _, k in ticks], 3),
                "alt_m": np.asarray([-k.est.pos_ned_m[2] for _, k in ticks], dtype=float)}


class _TlogReplayCompanion(_ReplayCompanion):
    """:class:`_ReplayCompanion` with the event taps: the autopilot's clock at the first armed heartbeat,
    and its own attitude and altitude as they arrive (the reference of ``--compare`` for a .tlog). The taps
    are entries of the companion's dispatch tables (:attr:`FlightSession._event_handlers`): only the tapped
    types pay for them, each tap then taking the event as the companion does."""

    taps_events = True

    def _tap_heartbeat(self, e: ev.Heartbeat) -> None:
        if self.t_armed_us is None and e.armed and self.ap_clock is not None:
            self.t_armed_us = self.ap_clock[0]
        FlightSession._on_heartbeat(self, e)

    def _tap_attitude(self, e: AttitudeSample) -> None:
        self.ref_att.append((e.t_us, *e.euler_rad))
        self._take_sample(e, "AttitudeSample")

    def _tap_local_position(self, e: ev.LocalPosition) -> None:
        self.ref_alt.append((e.t_us, -e.pos_ned_m[2]))
        FlightSession._on_local_position(self, e)


def _tap_thrust(self, e: ImuSample) -> None:
    """A dry run's thrust from the accelerometer: U1 = m * (-f_z) [N] (the specific force along the body's
    down axis is -U1 / m, drag aside), the U the model-based filter is told (instead of hover thrust;
    see :func:`_with_thrust_tap`)."""
    fz = e.accel_frd_m_s2[2]
    if fz < 0.0:
        self._hover_u = (-fz * self._mass_kg, 0.0, 0.0, 0.0)
    self._take_sample(e, "ImuSample")


def _with_thrust_tap(cls: type) -> type:
    """``cls`` whose ImuSample also sets the thrust a dry run tells the model-based ('kf') filter.

    Nothing is sent in a dry run, so the autopilot applied its own thrust, which the log does not give;
    told hover thrust instead, the filter's translational model predicted a constant vertical
    acceleration error whenever the vehicle climbed, descended or hovered off its nominal thrust: an
    altitude estimate diverging as a parabola (to 21 m in a 1 m flight of the bundled SITL, recorded at the
    2 Hz IMU of a ground-station link), cut back by the barometer's gate resets into a sawtooth. The
    accelerometer measures that thrust."""
    return type(cls.__name__ + "WithThrust", (cls,), {
        "_sample_names": {k: v for k, v in cls._sample_names.items() if k is not ImuSample},
        "_event_handlers": {**cls._event_handlers, ImuSample: _tap_thrust}})


_TlogReplayCompanion._sample_names = {k: v for k, v in FlightSession._sample_names.items() if k is not AttitudeSample}
_TlogReplayCompanion._event_handlers = {**FlightSession._event_handlers, ev.Heartbeat: _TlogReplayCompanion._tap_heartbeat,
                                        AttitudeSample: _TlogReplayCompanion._tap_attitude,
                                        ev.LocalPosition: _TlogReplayCompanion._tap_local_position}


def _first_armed_ap_clock_us(events) -> int | None:
    """The autopilot's clock (:attr:`FlightSession.ap_clock`: the newest sample timestamp so far [us]) at the
    first armed Heartbeat that comes after a sample, among the delivered ``events`` in delivery order:
    what :meth:`_TlogReplayCompanion.on_event` takes as it goes, found afterwards."""
    newest = None
    for e in events:
        kind = type(e)
        if kind in _SAMPLES:         # (final types: isinstance is the same)
            if newest is None or e.t_us >= newest:
                newest = e.t_us
        elif kind is ev.Heartbeat and e.armed and newest is not None:
            return newest
    return None


#: a .tlog record isolated by a time jump longer than this [us] is damage (see _drop_time_jumps)
TLOG_JUMP_MIN_US = 60_000_000


def _drop_time_jumps(records: list, warnings: list) -> list:
    """The records without those a time jump isolates from the rest (a flipped bit in a record's
    timestamp: :func:`flightctl.logs.common.isolated_jumps` on the times in time order, with jumps of
    at least :data:`TLOG_JUMP_MIN_US`); each dropped record is warned about with its byte offset. A
    replay would otherwise tick through the whole jump (up to a day, which the scan still accepts)."""
    from flightctl.logs.common import MAX_LISTED, isolated_jumps

    if len(records) < 3:
        return records
    t = np.fromiter((r.t_us for r in records), dtype=np.int64, count=len(records))
    order = np.argsort(t, kind="stable")
    bad_sorted = isolated_jumps(t[order], TLOG_JUMP_MIN_US)
    if not bad_sorted.any():
        return records
    bad = np.zeros(len(records), dtype=bool)
    bad[order[bad_sorted]] = True
    idx = np.flatnonzero(bad).tolist()
    where = ", ".join(f"byte {records[i].offset}" for i in idx[:MAX_LISTED])
    warnings.append(f"{len(idx)} record(s) isolated by a time jump (damage), dropped: at {where}"
                    + (f", ... ({len(idx) - MAX_LISTED} more)" if len(idx) > MAX_LISTED else ""))
    return [r for r, b in zip(records, bad.tolist()) if not b]


#: the raw-sensor estimator integrates no IMU interval longer than ``max_imu_gap_s``; it needs its mean
#: interval at most this fraction of it (margin for jitter): 20 Hz with the default 0.1 s
IMU_GAP_FRACTION = 0.5
#: IMU messages of a .tlog (HIGHRES_IMU; ArduPilot's RAW_IMU, SCALED_IMU, SCALED_IMU2, SCALED_IMU3)
_TLOG_IMU_IDS = {105: "HIGHRES_IMU", 27: "RAW_IMU", 26: "SCALED_IMU", 116: "SCALED_IMU2", 129: "SCALED_IMU3"}


def needed_imu_rate_hz(estimator: str, cfg) -> float:
    """The IMU rate [Hz] an estimator needs (0.0: no such limit): the raw-sensor EKF integrates no IMU
    interval longer than ``sensor_ekf.max_imu_gap_s``, so it needs a mean interval of at most
    :data:`IMU_GAP_FRACTION` of that (20 Hz with the default 0.1 s). Radio telemetry (1-10 Hz) is too slow."""
    if canonical(estimator) != "sensor_ekf":
        return 0.0
    gap_s = float(cfg.estimator.sensor_ekf.max_imu_gap_s)
    return 1.0 / (IMU_GAP_FRACTION * gap_s) if gap_s > 0 else 0.0


def tlog_imu_rate_hz(records: list) -> tuple:
    """(rate [Hz], message name) of the IMU a .tlog's replay uses: HIGHRES_IMU when there is any, else the
    most frequent of ArduPilot's IMU messages; (0.0, None) without any. Rate = (n - 1) / span."""
    times: dict = {}
    for r in records:
        name = _TLOG_IMU_IDS.get(r.msgid)
        if name is not None and not _is_ours(r):
            times.setdefault(name, []).append(r.t_us)
    if not times:
        return 0.0, None
    name = "HIGHRES_IMU" if "HIGHRES_IMU" in times else max(times, key=lambda k: len(times[k]))
    t = times[name]
    span = max(t) - min(t)
    return ((len(t) - 1) / span * 1e6 if span > 0 else 0.0), name


def log_is_damaged(info: dict, warnings: list) -> bool:
    """A ULog or DataFlash log read with damage: corrupt or skipped bytes, a cut end, or samples dropped
    (time going back, non-finite, isolated by a time jump, physically impossible or marked valid by damage:
    ``dropped_implausible``). Gaps and missing kinds are not damage."""
    return bool(info.get("corrupt_regions") or info.get("bytes_skipped") or info.get("truncated_at") is not None
                or info.get("dropped_backwards") or info.get("dropped_nonfinite") or info.get("dropped_jumps")
                or info.get("dropped_implausible")
                or any(w.startswith(("corrupt data", "truncated file", "skipped well-formed")) for w in warnings))


def _log_wait_s(span_s: float) -> float:
    """How long a dry run of a log waits for a heartbeat or telemetry: the log's span plus a second [s]."""
    return max(1.0, float(span_s) + 1.0)


def _read_meta(path: Path) -> dict | None:
    """The recorded options in the flight meta file next to ``path``; None when there is no such file."""
    meta = path.with_name(META_NAME)
    if not meta.exists():
        return None
    try:
        d = json.loads(meta.read_text())
        return dict(d.get("options", {}))
    except (OSError, ValueError) as exc:
        raise ReplayError(f"{meta}: unreadable flight meta file: {exc}") from None


def _is_ours(r) -> bool:
    return r.sysid == COMPANION_SYSID and r.compid == COMPANION_COMPID


def _infer_output(records) -> str:
    """The output mode of a flightctl recording, from the setpoints it sent."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav = mavlink2.MAVLink(None)
    attitude = False
    for r in records:
        if not _is_ours(r):
            continue
        if r.msgid == _MSG_SET_ACTUATOR_CONTROL_TARGET:
            return "actuator"
        if r.msgid == _MSG_SET_ATTITUDE_TARGET:
            try:
                m = mav.decode(bytearray(r.packet))
            except Exception:
                continue
            if m.type_mask in (3, 7):
                attitude = True
    return "attitude" if attitude else "rates"


def load_replay_config(cfg_loader, meta: dict):
    """The flight's config: ``cfg_loader(extra_overrides)`` with the recording's --set overrides first."""
    return cfg_loader(list(meta.get("param_overrides", [])))


#: pause Python's cyclic garbage collector during a replay (see :func:`_gc_paused`)
PAUSE_GC = True


def _gc_paused():
    """Python's cyclic garbage collector off for the duration (:func:`flightctl.logs.common.gc_paused`).

    A replay allocates its whole input at once (about 30,000 sample objects for a one-minute ULog) and
    then a few objects per tick that it keeps (the per-tick records); each collection of the older
    generations walks all of them again, for nothing: a replay makes next to no cyclic garbage
    (a few hundred objects for the logs of docs/replay.md, freed by reference counting otherwise)."""
    from flightctl.logs.common import gc_paused

    return gc_paused() if PAUSE_GC else contextlib.nullcontext()


def replay_file(path, cfg_loader, opts: ReplayOptions = ReplayOptions(), log=lambda s: None) -> ReplayResult:
    """Replay one log file (see the module docstring; Python's garbage collector is paused meanwhile).

    Parameters
    ----------
    path : str or Path
        A .tlog, .ulg or .bin file (the format is detected from the content).
    cfg_loader : callable(list of str) -> Config
        Loads the params with extra ``--set`` overrides (the recording's, applied before the user's).
    opts : ReplayOptions
    log : callable taking one line of text (the companion's messages).

    Raises
    ------
    ReplayError
        When the file holds nothing usable.
    """
    with _gc_paused():
        return _replay_file(Path(path), cfg_loader, opts, log)


@dataclass
class _Source:
    """What a log holds for its replay, as read (:func:`_read_source`), before anything is replayed."""

    fmt: str                         # 'tlog' | 'ulog' | 'dataflash'
    mode: str                        # 'lockstep' | 'timed' | 'dry-run'
    estimator: str
    output: str
    make: object                     # callable(cfg, CompanionOptions, session class) -> the replay driver
    n_items: int                     # the records or events to deliver
    span_s: float
    damaged: bool
    imu_rate_hz: float | None
    imu_source: str | None
    warnings: list
    meta: dict = field(default_factory=dict)
    reference: dict | None = None    # the log's own attitude and altitude (None: the .tlog's taps give it)
    imu_gaps: list = field(default_factory=list)
    logdata: object = None           # a ULog's or DataFlash log's flightctl.logs data (None for a .tlog)


def _replay_file(path: Path, cfg_loader, opts: ReplayOptions, log) -> ReplayResult:
    src = _read_source(path, opts, log)
    cfg = _replay_config(cfg_loader, src.meta, opts)
    copts = _companion_options(src, cfg, opts)
    not_run = _imu_too_slow(src, cfg)
    if not_run:
        src.warnings.append(not_run)
    cls = _TlogReplayCompanion if src.fmt == "tlog" else _ReplayCompanion   # a log's own reference: no event tap
    if copts.dry_run and src.estimator == "kf":
        cls = _with_thrust_tap(cls)
    driver = src.make(cfg, copts, cls)
    comp = driver.session
    comp._mass_kg = cfg.vehicle.mass_kg
    trim = _prepare_log_session(src, comp) if src.fmt != "tlog" else None
    if opts.watch is not None:
        opts.watch(lambda: (driver.i, src.n_items))
    summary = driver.run()
    return _result(src, driver, summary, copts, opts, trim, not_run)


def _read_source(path: Path, opts: ReplayOptions, log) -> _Source:
    """The log read and judged: its format, how it is replayed, with which estimator and output, and what it
    holds (ReplayError when nothing usable)."""
    from flightctl.logs import detect_format

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ReplayError(f"{path}: {exc.strerror or exc}") from None
    fmt = detect_format(path)
    if fmt is None:
        raise ReplayError(f"{path}: not a .tlog, ULog or DataFlash log (first bytes {data[:8].hex(' ') or 'none'})")
    return _tlog_source(path, data, opts, log) if fmt == "tlog" else _log_source(path, fmt, opts, log)


def _tlog_source(path: Path, data: bytes, opts: ReplayOptions, log) -> _Source:
    """A .tlog: a flightctl recording in lockstep (its period markers), one on the wall clock, or another's
    (a dry run); the recording's options from its meta file."""
    scan = scan_tlog(data)
    warnings = list(scan.warnings)
    if not scan.records:
        raise ReplayError(f"{path}: no readable MAVLink record in {len(data)} bytes")
    # (before the time jumps' drop: a record dropped there is reported there, not as a break too)
    breaks = own_sequence_breaks(scan.records, _is_ours)
    warnings += sequence_break_warnings(breaks)
    records = _drop_time_jumps(scan.records, warnings)
    damaged = not scan.clean or len(records) != len(scan.records) or bool(breaks)
    ours = any(map(_is_ours, records))       # (both stop at the first such record, early in a flight)
    markers = any(r.msgid == _MSG_TIMESYNC and not _is_ours(r) for r in records)   # lockstep periods
    meta: dict = {}
    if ours:
        meta = _read_meta(path)
        if meta is None:
            meta = {}
            warnings.append(
                f"no {META_NAME} next to {path.name} (a flightctl recording): replayed with the default options "
                "(profile, rate, estimator, failsafe limits, --set overrides), so where the flight used others the "
                "setpoints depart from the recorded ones; keep the meta file with its .tlog, or give --profile, "
                "--output, --rate and --estimator")
    # (a recording's meta may carry an old estimator name: accepted without a warning, it cannot be changed)
    est = canonical(opts.estimator) if opts.estimator else canonical(meta.get("estimator", "kf"), warn=False)
    if ours and markers and meta.get("tick_source", "telemetry") == "telemetry":
        mode = "lockstep"
        make = lambda cfg, copts, cls: LockstepReplay(cfg, copts, records, _is_ours, log=log, session_cls=cls)  # noqa: E731
    elif ours:
        mode = "timed"
        make = lambda cfg, copts, cls: RecordedReplay(cfg, copts, records, _is_ours, log=log, session_cls=cls)  # noqa: E731
    else:
        mode = "dry-run"
        make = lambda cfg, copts, cls: TimedReplay(cfg, copts, [(r.t_us, r.packet) for r in records], log=log,  # noqa: E731
                                                   session_cls=cls)
    output = opts.output or meta.get("output") or (_infer_output(records) if ours else "rates")
    imu_rate_hz, imu_source = tlog_imu_rate_hz(records)
    span_s = (records[-1].t_us - records[0].t_us) * 1e-6 if records else 0.0
    return _Source("tlog", mode, est, output, make, len(records), span_s, damaged, imu_rate_hz, imu_source,
                   warnings, meta=meta)


def _log_source(path: Path, fmt: str, opts: ReplayOptions, log) -> _Source:
    """A ULog or a DataFlash log: a dry run on its decoded events, with its own attitude and altitude as the
    reference."""
    from flightctl.logs import LogFormatError, read_log

    try:
        logdata = read_log(path, t_start_s=opts.t_start_s, t_end_s=opts.t_end_s)
    except LogFormatError as exc:
        raise ReplayError(str(exc)) from None
    warnings = list(logdata.warnings)
    damaged = log_is_damaged(logdata.info, logdata.warnings)
    if not logdata.events:
        raise ReplayError(f"{path}: no samples in the log")
    make = lambda cfg, copts, cls: TimedReplay(  # noqa: E731
        cfg, copts, list(zip(logdata.event_t_us.tolist(), logdata.events)), events=True, log=log, session_cls=cls)
    return _Source(fmt, "dry-run", canonical(opts.estimator or "kf"), opts.output or "rates", make,
                   len(logdata.events), logdata.duration_s, damaged, logdata.imu_rate_hz,
                   logdata.info.get("sources", {}).get("ImuSample"), warnings, reference=dict(logdata.reference),
                   imu_gaps=list(logdata.info.get("imu_gaps", [])), logdata=logdata)


def _replay_config(cfg_loader, meta: dict, opts: ReplayOptions):
    """The params of the replay: the recording's (:func:`load_replay_config`) at the rate flown or asked for."""
    cfg = load_replay_config(cfg_loader, meta)
    rate_hz = opts.rate_hz or meta.get("rate_hz")
    if rate_hz is not None and float(rate_hz) != cfg.sim.control_rate_hz:
        # the recorded rate is the params' control rate (one value: the tick and the controller's step);
        # a recording's --set overrides may not say it (the CLI's --rate is one of them): set it
        cfg = cfg_loader(list(meta.get("param_overrides", [])) + [f"sim.control_rate_hz={float(rate_hz)!r}"])
    return cfg


def _companion_options(src: _Source, cfg, opts: ReplayOptions) -> CompanionOptions:
    """The session's options: the recording's (its meta file), else the defaults of the flight's time."""
    meta, mode = src.meta, src.mode
    tau = meta.get("tau_rate_s")
    if tau is None:
        tau = cfg.sitl.inner_loops.rate_time_constant_s if hasattr(cfg, "sitl") else 0.05
    return CompanionOptions(
        output=src.output, tau_rate_s=tau,
        tick_source="telemetry" if mode == "lockstep" else "wall",
        clock=meta.get("clock", "telemetry"),           # recordings before the TIMESYNC clock used telemetry
        dry_run=(mode == "dry-run") or bool(meta.get("dry_run", False)),
        profile=opts.profile or meta.get("profile"), estimator=src.estimator, reorder_s=meta.get("reorder_s", 0.025),
        record_dir=opts.out_dir, record_tlog=False, table_name="replay.csv",
        heartbeat_hz=meta.get("heartbeat_hz", 0.0),     # recordings before flightctl sent its own HEARTBEAT
        failsafe=FailsafeConfig(**meta["failsafe"]) if "failsafe" in meta else FailsafeConfig(),
        # a dry run waits as long as the log lasts (the companion's messages then name the log's span)
        heartbeat_timeout_s=10.0 if mode != "dry-run" else _log_wait_s(src.span_s),
        telemetry_timeout_s=_log_wait_s(src.span_s) if mode == "dry-run" else 10.0,
        # the vehicle that was flown: a recording names it; a ULog's or DataFlash log's synthesised heartbeat is
        # system 1, component 1 whatever the airframe (a VTOL's MAV_TYPE is no rotorcraft to the chooser)
        target_system=int(meta.get("target_system", 1 if src.fmt != "tlog" else 0)),
        target_component=int(meta.get("target_component", 1 if src.fmt != "tlog" else 0)))


def _imu_too_slow(src: _Source, cfg) -> str | None:
    """Why the estimate is not compared when the log's IMU is slower than the estimator needs (None: it is)."""
    need_hz = needed_imu_rate_hz(src.estimator, cfg)
    if need_hz and src.imu_rate_hz and src.imu_rate_hz < need_hz:
        return (f"IMU rate {src.imu_rate_hz:.1f} Hz ({src.imu_source or 'IMU'}) is too low for the '{src.estimator}' "
                f"estimator, which needs at least {need_hz:.0f} Hz: its estimate is not compared")
    return None


def _prepare_log_session(src: _Source, comp) -> tuple | None:
    """A ULog's or DataFlash log's session: the sample kinds the log has, and no altitude reference without a
    barometer; returns ArduPilot's AHRS trim (roll, pitch) [rad] from the log's params (None: none)."""
    logdata, trim = src.logdata, None
    params = logdata.info.get("params", {}) or {}
    if "AHRS_TRIM_X" in params or "AHRS_TRIM_Y" in params:
        trim = (float(params.get("AHRS_TRIM_X", 0.0)), float(params.get("AHRS_TRIM_Y", 0.0)))
    comp.available = {k for k, n in logdata.counts.items() if n}
    if not logdata.counts.get("BaroSample"):
        # without a barometer the altitude estimate is unobservable (the raw estimator integrates
        # the accelerometer): comparing it with the autopilot's would measure nothing useful
        src.reference = {**src.reference, "alt_t_us": np.zeros(0, dtype=np.int64), "alt_m": np.zeros(0)}
        src.warnings.append("altitude not compared: the log has no barometer")
    return trim


def _result(src: _Source, driver, summary, copts, opts: ReplayOptions, trim, not_run) -> ReplayResult:
    """The replay's result once the driver has run: the packets compared, the ticks, the reference, and the
    warnings about what the log lacked."""
    comp, est, warnings = driver.session, src.estimator, src.warnings
    if not comp.taps_events:        # no event tap: the arming time from the delivered events
        comp.t_armed_us = _first_armed_ap_clock_us(driver.delivered())
    setpoints = driver.comparison()
    reference = src.reference if src.reference is not None else _reference_from_taps(comp)
    ticks = comp.tick_series()
    table = (Path(opts.out_dir) / "replay.csv") if opts.out_dir is not None else None
    missing = [k for k in needed_telemetry(est) if k not in comp.last_t_us]
    if missing:
        warnings.append(f"missing message types for the '{est}' estimator: {', '.join(missing)}")
        if "ImuSample" in missing or str(summary.message).startswith("telemetry incomplete"):
            # (a ULog or DataFlash log starts with the kinds it has: without a barometer the attitude still runs)
            not_run = not_run or f"the '{est}' estimator did not run (no {', '.join(missing)} in the log)"
    return ReplayResult(fmt=src.fmt, mode=src.mode, summary=summary, warnings=warnings, setpoints=setpoints,
                        ticks=ticks, reference=reference, table=table, messages=src.n_items,
                        info={"estimator": est, "output": src.output, "mission_t0_us": comp.mission_t0_us,
                              "t_armed_us": comp.t_armed_us, "trim_rad": trim, "imu_rate_hz": src.imu_rate_hz,
                              "imu_source": src.imu_source, "estimator_not_run": not_run,
                              "never_converged": not comp.ever_converged and not not_run, "span_s": src.span_s,
                              "damaged": src.damaged, "imu_gaps": src.imu_gaps, "dry_run": copts.dry_run},
                        sent=list(driver.sent))


def _reference_from_taps(comp: _ReplayCompanion) -> dict:
    att, alt = rows_array(comp.ref_att, 4), rows_array(comp.ref_alt, 2)
    return {"att_t_us": att[:, 0].astype(np.int64), "att_euler_rad": att[:, 1:4],
            "alt_t_us": alt[:, 0].astype(np.int64), "alt_m": alt[:, 1]}


def compare_result(res: ReplayResult) -> dict:
    """:func:`flightctl.replay.compare.compare` of a replay: its estimate against the log's own, over the
    flight (take-off to the first fault) when the log shows one, with ArduPilot's AHRS trim applied."""
    from flightctl.replay.compare import compare, never_converged_fault

    if res.info.get("estimator_not_run"):       # no figures for an estimator that did not run
        return {"samples": 0, "faults": [], "note": f"no figures: the '{res.info.get('estimator')}' estimator did not "
                "run (the warning above says why)", "not_run": res.info["estimator_not_run"]}
    extra = []
    if res.info.get("never_converged"):
        t = res.ticks["t_us"]
        extra.append(never_converged_fault(int(t[0]) if len(t) else None, float(res.info.get("span_s") or 0.0)))
    c = compare(res.ticks, res.reference, t_armed_us=res.info.get("t_armed_us"), trim_rad=res.info.get("trim_rad"),
                extra_faults=extra, gaps_us=res.info.get("imu_gaps", ()))
    if extra and not c.get("samples"):          # nothing to compare with: the fault all the same
        c = {**c, "faults": extra, "estimator_faults": len(extra)}
    return c


def result_dict(res: ReplayResult, comparison: dict | None = None) -> dict:
    """The replay summary as a JSON-ready dict: the flight summary's keys (the study's metric keys at
    the top level), plus format, mode, warnings, setpoint reproduction and the comparison figures."""
    from flightctl.companion import summary_dict

    d = summary_dict(res.summary)
    if res.info.get("dry_run"):
        # a dry run sends nothing: the vehicle flew its own flight, not the mission, so the mission's
        # metrics (settling, overshoot, steady-state RMS against the paper's 1 m steps) measure nothing
        for k in (res.summary.metrics or {}):
            d.pop(k, None)
        d["mission_metrics"] = "not reported: a dry run (the vehicle flew its own flight, not this mission)"
    d.update({"file_format": res.fmt, "replay_mode": res.mode, "items": res.messages, "warnings": list(res.warnings),
              "ticks": int(len(res.ticks["t_us"])), "setpoints_vs_recording": res.setpoints,
              "estimator": res.info.get("estimator"), "output": res.info.get("output")})
    if comparison is not None:
        d["compare"] = {k: v for k, v in comparison.items() if k != "series"}
    return d


__all__ = ["ReplayError", "ReplayOptions", "ReplayResult", "compare_result", "replay_file", "result_dict"]
