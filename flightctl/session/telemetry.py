"""Which telemetry a flight session asks for, and what it does when a stream is refused or never comes.

:class:`StreamRequests` owns the negotiation (no I/O, no session): the SET_MESSAGE_INTERVAL requests and their
acks matched to them, the altitude source chosen (ALTITUDE, else the autopilot's own position estimate, else the
IMU's pressure altitude, set as the codec's ``baro_from``), the raw-sensor estimator's scaled-IMU fallback, and
ArduPilot's lost stream requests sent again. Its requests go to the ``emit`` it is given (requests only: a dry
run sends them too); the time and the sample kinds received so far are passed in.
"""

from __future__ import annotations

from flightctl.autopilots import ardupilot as apm
from flightctl.session.options import (_STREAM_ACK_WAIT_S, ALTITUDE_SOURCE_WAIT_S, ALTITUDE_SOURCES,
                                       IMU_FALLBACK_STREAMS_US, MAV_RESULT_ACCEPTED, PRECISE_ALTITUDE_SOURCES,
                                       _result_name, streams_for)


class StreamRequests:
    """The telemetry negotiation of one flight (module docstring).

    Parameters
    ----------
    codec : flightctl.mavlink.codec.Codec (encodes the requests; its ``baro_from`` is set here).
    estimator : the flight's estimator name ('kf' | 'measured' | 'sensor_ekf').
    emit : callable(bytes) queueing a request for the driver; log : callable taking one line of text.
    """

    def __init__(self, codec, estimator: str, emit, log) -> None:
        self.codec, self.estimator, self.emit, self.log = codec, estimator, emit, log
        #: SET_MESSAGE_INTERVAL results by message id (MAV_RESULT; None: no ack came)
        self.results: dict = {}
        self.order = None           # the stream requests awaiting their acks (message ids, in order)
        self.acks: list = []
        self.sent_us = 0            # when the requests went out [us, the driver's clock]; 0: not yet
        self.retry_us = 0           # ArduPilot: the last re-request of streams that have not come [us]
        #: the altitude source in use (a codec baro_from name), whether it is the autopilot's fused altitude,
        #: the ones given up, when it was chosen [us]
        self.altitude_source: str | None = None
        self.precise_altitude = False
        self.given_up: list = []
        self.chosen_us = 0
        self.imu_fallback_sent = False

    def request(self, streams: dict) -> list:
        """The SET_MESSAGE_INTERVAL of each stream (message id -> interval [us]), all at once, for the driver to
        send (then :meth:`sent_at`). An ack does not say which message it answers, but an autopilot answers one
        link's commands in order: the acks are matched to the requests by order when all of them came
        (:meth:`take_acks`), else the results stay unknown (and a stream that never comes is noticed by its
        absence, :meth:`check_streams`)."""
        self.order = list(streams)
        self.acks = []
        return [self.codec.set_message_interval(mid, us) for mid, us in streams.items()]

    def sent_at(self, now_us: int) -> None:
        """The requests of :meth:`request` went out at now_us [us]."""
        self.sent_us = now_us

    def on_ack(self, result: int) -> None:
        """A SET_MESSAGE_INTERVAL's COMMAND_ACK (its MAV_RESULT), while the requests await theirs."""
        if self.order is not None:
            self.acks.append(result)

    @property
    def settled(self) -> bool:
        """Every request was sent and its ack taken (or given up: :meth:`take_acks`)."""
        return self.order is None and bool(self.sent_us)

    def take_acks(self, now_us: int) -> None:
        """Once every stream request has its ack (or after ``_STREAM_ACK_WAIT_S``), note the results by
        message id and choose the altitude source."""
        order = self.order
        if order is None:
            return
        if len(self.acks) < len(order) and now_us - self.sent_us < _STREAM_ACK_WAIT_S * 1e6:
            return
        if len(self.acks) == len(order):
            self.results = dict(zip(order, self.acks))
        else:
            self.results = {mid: None for mid in order}
        self.order = None
        self.choose_altitude_source(now_us)
        res = self.results.get(105, MAV_RESULT_ACCEPTED)
        if res is not None and res != MAV_RESULT_ACCEPTED:
            self._imu_fallback(f"HIGHRES_IMU (105) request {_result_name(res)}")

    def request_missing(self, now_us: int, autopilot: str, received) -> None:
        """ArduPilot streams only what was asked for: a request lost on the link is sent again each
        STREAM_RETRY_S until its message comes (flightctl.autopilots.ardupilot). ``autopilot``: its name (what
        was asked for: :func:`streams_for`); ``received``: the message names received so far."""
        if now_us - max(self.sent_us, self.retry_us) < apm.STREAM_RETRY_S * 1e6:
            return
        refused = {m for m, r in self.results.items() if r is not None and r != MAV_RESULT_ACCEPTED}
        refused |= {mid for mid, name, _ in ALTITUDE_SOURCES if name in self.given_up}
        for mid, us in apm.streams_to_request_again(streams_for(autopilot), set(received), refused).items():
            self.emit(self.codec.set_message_interval(mid, us))
        self.retry_us = now_us

    def _imu_fallback(self, why: str) -> None:
        """The raw-sensor estimator without HIGHRES_IMU: ask for SCALED_IMU and SCALED_PRESSURE instead, once,
        and say so in one line (the other estimators do not use the IMU's raw axes)."""
        if self.estimator != "sensor_ekf" or self.imu_fallback_sent:
            return
        self.imu_fallback_sent = True
        for mid, us in IMU_FALLBACK_STREAMS_US.items():
            self.emit(self.codec.set_message_interval(mid, us))
        self.log(f"IMU: {why}: requesting SCALED_IMU (26) and SCALED_PRESSURE (29) instead")

    def choose_altitude_source(self, now_us: int, why: str | None = None) -> None:
        """The first altitude source of :data:`ALTITUDE_SOURCES` whose request was not refused and that was
        not given up; the codec's BaroSample then comes from it. Says so in one line when it is not the
        first choice (why: the reason the previous one was given up)."""
        notes = [why] if why else []
        for mid, name, label in ALTITUDE_SOURCES:
            if name in self.given_up:
                continue
            res = self.results.get(mid, MAV_RESULT_ACCEPTED)
            if res is not None and res != MAV_RESULT_ACCEPTED:
                self.given_up.append(name)
                notes.append(f"{label.split(' ', 1)[0]} request {_result_name(res)}")
                continue
            if mid not in self.results:
                self.emit(self.codec.set_message_interval(mid, 20_000))
            self.altitude_source = self.codec.baro_from = name
            self.precise_altitude = name in PRECISE_ALTITUDE_SOURCES
            self.chosen_us = now_us
            if notes:
                self.log(f"altitude: {'; '.join(notes)}: using {label}")
            return
        self.altitude_source = None
        self.log(f"altitude: no source ({'; '.join(notes)}): the estimator has no altitude measurement")

    def check_streams(self, now_us: int, kinds) -> None:
        """Give up an altitude source that sends nothing while the attitude comes (next one instead); for the
        raw-sensor estimator, likewise ask for the scaled IMU when no IMU sample came. ``kinds``: the sample
        kinds received so far (flightctl.types class names)."""
        if (self.estimator == "sensor_ekf" and "ImuSample" not in kinds and "AttitudeSample" in kinds
                and self.sent_us and now_us - self.sent_us >= ALTITUDE_SOURCE_WAIT_S * 1e6):
            self._imu_fallback(f"no IMU sample in {ALTITUDE_SOURCE_WAIT_S:.0f} s")
        if (self.altitude_source is None or "BaroSample" in kinds or "AttitudeSample" not in kinds
                or now_us - self.chosen_us < ALTITUDE_SOURCE_WAIT_S * 1e6):
            return
        self.given_up.append(self.altitude_source)
        self.choose_altitude_source(now_us, f"no {self.altitude_source} in {ALTITUDE_SOURCE_WAIT_S:.0f} s")


class HeartbeatSchedule:
    """When our HEARTBEAT is due (MAV_TYPE_ONBOARD_CONTROLLER, MAV_STATE_ACTIVE), as every MAVLink component
    sends one: routers route by it and autopilots keep per-link state with it.

    Parameters
    ----------
    heartbeat_hz : its rate [Hz] (0: none, e.g. in lockstep, where the simulator advances on setpoints).
    """

    def __init__(self, heartbeat_hz: float) -> None:
        self.period_us = int(1e6 / heartbeat_hz) if heartbeat_hz > 0 else 0
        self.next_us = None         # the next one, Unix time [us] (None: at the first call)
        self.sent = 0

    def due(self, unix_us: int) -> bool:
        """Whether one is due at Unix time unix_us [us] (then it counts as sent, and the next is scheduled)."""
        if not self.period_us or (self.next_us is not None and unix_us < self.next_us):
            return False
        self.next_us = unix_us + self.period_us
        self.sent += 1
        return True
