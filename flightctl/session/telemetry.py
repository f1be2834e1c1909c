"""Which telemetry a flight session asks for, and what it does when a stream is refused or never comes.

A mixin of :class:`flightctl.session.flight.FlightSession` (its state, no I/O): the SET_MESSAGE_INTERVAL acks
matched to the requests, the altitude source chosen (ALTITUDE, else the autopilot's own position estimate,
else the IMU's pressure altitude), the raw-sensor estimator's scaled-IMU fallback, and ArduPilot's lost stream
requests sent again. What it sends goes to the session's outbox (requests only: a dry run sends them too).
"""

from __future__ import annotations

from flightctl.autopilots import ardupilot as apm
from flightctl.session.options import (_STREAM_ACK_WAIT_S, ALTITUDE_SOURCE_WAIT_S, ALTITUDE_SOURCES,
                                       IMU_FALLBACK_STREAMS_US, MAV_RESULT_ACCEPTED, PRECISE_ALTITUDE_SOURCES,
                                       _result_name, streams_for)


class TelemetryRequests:
    """The telemetry negotiation of a :class:`~flightctl.session.flight.FlightSession` (module docstring)."""

    def _request_missing_streams(self) -> None:
        """ArduPilot streams only what was asked for: a request lost on the link is sent again each
        STREAM_RETRY_S until its message comes (flightctl.autopilots.ardupilot)."""
        if self._now_us - max(self._streams_sent_us, self._stream_retry_us) < apm.STREAM_RETRY_S * 1e6:
            return
        refused = {m for m, r in self.stream_results.items() if r is not None and r != MAV_RESULT_ACCEPTED}
        refused |= {mid for mid, name, _ in ALTITUDE_SOURCES if name in self._altitude_given_up}
        again = apm.streams_to_request_again(streams_for(self.hb.autopilot), set(self.codec.stats.rx_by_type), refused)
        for mid, us in again.items():
            self._emit(self.codec.set_message_interval(mid, us), request=True)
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
        if self.opts.estimator != "sensor_ekf" or self._imu_fallback_sent:
            return
        self._imu_fallback_sent = True
        for mid, us in IMU_FALLBACK_STREAMS_US.items():
            self._emit(self.codec.set_message_interval(mid, us), request=True)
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
                self._emit(self.codec.set_message_interval(mid, 20_000), request=True)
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
        if (self.opts.estimator == "sensor_ekf" and "ImuSample" not in self.last_t_us and "AttitudeSample" in self.last_t_us
                and self._streams_sent_us and self._now_us - self._streams_sent_us >= ALTITUDE_SOURCE_WAIT_S * 1e6):
            self._imu_fallback(f"no IMU sample in {ALTITUDE_SOURCE_WAIT_S:.0f} s")
        if (self.altitude_source is None or "BaroSample" in self.last_t_us or "AttitudeSample" not in self.last_t_us
                or self._now_us - self._altitude_chosen_us < ALTITUDE_SOURCE_WAIT_S * 1e6):
            return
        self._altitude_given_up.append(self.altitude_source)
        self._choose_altitude_source(f"no {self.altitude_source} in {ALTITUDE_SOURCE_WAIT_S:.0f} s")
