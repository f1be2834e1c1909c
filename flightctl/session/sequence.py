"""The flight sequence of a :class:`flightctl.session.flight.FlightSession`, as generators of steps.

Each step is a :class:`~flightctl.session.options.Wait` (tick until a condition holds or a timeout passes; the
driver sends back whether it held) or a :class:`~flightctl.session.options.Send`; a failed step raises
:class:`~flightctl.session.options.CompanionError` with the reason, which :meth:`FlightSequence.flight` turns into
the summary (and a landing of a vehicle we armed). The sequence (each step with a timeout and a clear message
when the autopilot refuses):

1. wait for an autopilot HEARTBEAT (the --target-system, else the first rotorcraft autopilot as component 1;
   a second one heard before arming stops the flight), identify PX4 / ArduPilot; refuse an output mode the
   autopilot does not take, or rates output whose roll/pitch law is unstable on the rate loop identify measured;
2. request the telemetry rates, read the hover thrust (MPC_THR_HOVER / MOT_THST_HOVER) and, on
   ArduPilot, set GUID_OPTIONS bit 3 (thrust is thrust) and GUID_TIMEOUT (0.2 s: losing the companion
   levels the vehicle), on PX4 COM_OF_LOSS_T (0.3 s: losing the companion hands over to PX4's failsafe),
   each checked by its PARAM_VALUE;
3. wait until every telemetry stream is fresh and the estimator has converged; refuse to arm when the link is
   already slower than the control loop is flown with (the failsafe's link-delay bound, measured by TIMESYNC);
4. start streaming setpoints (idle thrust) before any mode switch, as PX4 requires;
5. arm, then switch to OFFBOARD (PX4) or GUIDED_NOGPS (ArduPilot);
6. fly the mission profile (mission time 0 = the tick offboard is confirmed);
7. when the mission's landing has idled the motors on the ground: disarm, write the summary.

Commands are retried until the autopilot's *state* (its heartbeat) confirms them, not their ACK alone
(:meth:`FlightSequence._command`).
"""

from __future__ import annotations

import math

from flightctl.autopilots import ardupilot as apm
from flightctl.control import loop_margin, mapping
from flightctl.safety.failsafe import EXIT, HANDBACK, NOMINAL, link_delay_fault
from flightctl.session import samples
from flightctl.session.options import (_COMMAND_ATTEMPTS, _PARAM_SET_ATTEMPTS, _STATE_WAIT_S, _TARGET_WINDOW_S,
                                       GUID_TIMEOUT_S, LANDED_ON_GROUND, LINK_DELAY_ROUND_TRIPS, LINK_DELAY_WAIT_S,
                                       MAV_CMD_COMPONENT_ARM_DISARM,
                                       MAV_CMD_DO_SET_MODE, MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS,
                                       REANCHOR_DRIFT_M, REANCHOR_SETTLE_S, CompanionError, HandbackError,
                                       OperatorExit, OperatorStop, OutputRefused, Send, TargetError, Wait, streams_for)


class FlightSequence:
    """The sequence of one flight's session (module docstring): the script that waits for, commands and reads
    the session's state, as a driver would, and owns what only the sequence decides (we armed the vehicle;
    we are landing after a failure).

    Parameters
    ----------
    session : the flight's :class:`~flightctl.session.flight.FlightSession`.
    """

    def __init__(self, session) -> None:
        self.s = session
        self._arm_sent = False      # we asked for arming (only then may a failure land the vehicle)
        self._aborting = False      # landing after a failed sequence (:meth:`flight`)

    def _command(self, data: bytes, command: int, what: str, accept=None):
        """Send a COMMAND_LONG (retrying), wait for its ACK and for ``accept()``; explain refusals.

        It is re-sent (every ``step_timeout_s / 8``) until ``accept()`` holds: the autopilot's *state* (the
        heartbeat's mode or armed flag) confirms it, not the ACK alone, which may be lost while the command
        took effect or come while its effect is lost. After an ACCEPTED ACK the state gets ``_STATE_WAIT_S``
        before the next send. A refusal (an ACK other than ACCEPTED) ends it at once; the total time is
        bounded (:data:`_COMMAND_ATTEMPTS` tries of ``step_timeout_s / 8``, plus that wait after an ACK)."""
        self.s.acks.pop(command, None)
        acks = self.s.acks
        confirmed = accept if accept is not None else \
            (lambda: command in acks and acks[command].result == MAV_RESULT_ACCEPTED)
        refused = lambda: command in acks and acks[command].result not in (MAV_RESULT_ACCEPTED,  # noqa: E731
                                                                           MAV_RESULT_IN_PROGRESS)
        done = lambda: confirmed() or refused()  # noqa: E731
        answered = lambda: done() or command in acks  # noqa: E731
        per_try_s = self.s.opts.step_timeout_s / 8
        for _ in range(_COMMAND_ATTEMPTS):      # lossy links drop commands, acks and heartbeats: retry
            yield Send(data)
            if (yield Wait(per_try_s, answered, what)):
                # accepted but not yet seen in effect: give the next heartbeat (1 Hz at least) time to show
                # it before sending again (a command the autopilot took is not re-sent on every try)
                if done() or (yield Wait(_STATE_WAIT_S, done, what)):
                    break
        if confirmed():
            return
        ack = acks.get(command)
        total_s = _COMMAND_ATTEMPTS * (per_try_s + _STATE_WAIT_S)
        if ack is None:
            raise CompanionError(f"{what}: no COMMAND_ACK and not in effect within {total_s:.1f} s")
        if ack.result != MAV_RESULT_ACCEPTED:
            raise CompanionError(f"{what} denied: {ack.result_name}: {self.s.autopilot.last_status()}")
        raise CompanionError(f"{what}: acknowledged but not in effect after {total_s:.1f} s")

    def flight(self):
        """The flight, as a generator of :class:`Wait` and :class:`Send` steps (module docstring): the sequence,
        and after a failure the landing of a vehicle we armed. The summary says how it ended
        (:attr:`summary`; the driver calls :meth:`finish` afterwards)."""
        try:
            yield from self._sequence()
        except OperatorExit as exc:
            self._operator_exit(exc)
        except CompanionError as exc:
            self.s.summary.input_error = isinstance(exc, (TargetError, OutputRefused))
            self.s.summary.message = str(exc)
            self.s.log(f"flightctl: {exc}")
            self.s.streaming = False
            if isinstance(exc, HandbackError):
                return                        # never fight the pilot: no land command, just exit
            # land only a vehicle we armed: one armed before us (another's, or a pilot's) is left alone
            if self._arm_sent and self.s.hb is not None and self.s.hb.armed and not self.s.opts.dry_run:
                self._aborting = True         # (a first operator stop does not end this wait)
                self.s.command_land()
                try:
                    yield Wait(self.s.opts.land_timeout_s, lambda: not (self.s.hb and self.s.hb.armed), "landing")
                except OperatorExit as stop:
                    self._operator_exit(stop)

    def _operator_exit(self, exc: OperatorExit) -> None:
        """A second operator stop: the land mode commanded (unless already pending), the flight ends now."""
        self.s.summary.message = str(exc)
        self.s.summary.failsafe = self.s.summary.failsafe or "operator stop twice: exit now"
        self.s.log(f"flightctl: {exc}")
        self.s.streaming = False
        if self.s.hb is not None and self.s.hb.armed and not self.s.opts.dry_run and not self.s.safety.land_cmd.pending:
            self.s.command_land()

    def stop_check(self, what: str) -> CompanionError | None:
        """What the operator's stops (:meth:`take_stops`) end at a wait's next step, as the error the driver
        throws into :meth:`flight` there (None: go on). A second stop ends any wait (:class:`OperatorExit`:
        land commanded, exit at once). A first one ends the pre-flight: a vehicle we armed is then landed (not
        flown into offboard after the land command); in the mission the failsafe lands it."""
        if self.s.stops_seen >= 2:
            return OperatorExit("operator stop twice: land commanded, exited at once")
        if self.s.stops_seen and not self.s.mission_started and not self._aborting:
            if self.s.hb is not None and self.s.hb.armed:
                return OperatorStop(f"stopped by the operator while {what or 'waiting'}: landing")
            return OperatorStop(f"stopped by the operator while {what or 'waiting'}")
        return None

    def _sequence(self):
        """Steps 1-7 of the module docstring (a dry run: 1-3, then it listens)."""
        yield from self._preflight()
        if self.s.opts.dry_run:
            yield from self._dry_run()
            return
        yield from self._arm_and_engage()
        if self.s.decision is not None and self.s.decision.state != NOMINAL:
            # the failsafe took over before the mission could start (e.g. a link that slowed down past its
            # bound while ArduPilot spooled up on the pad): its ending, as in the mission
            yield from self._failsafe_ending()
            return
        yield from self._mission()

    def _preflight(self):
        """Steps 1-3: the autopilot, its telemetry and parameters, the estimator converged."""
        o = self.s.opts
        if not (yield Wait(o.heartbeat_timeout_s, lambda: self.s.hb is not None, "waiting for a heartbeat")):
            raise CompanionError(f"no autopilot heartbeat within {o.heartbeat_timeout_s:.0f} s "
                                 "(check the connection URL and the autopilot's MAVLink port)")
        self.s.summary.autopilot = self.s.hb.autopilot
        self.s.log(f"autopilot: {self.s.hb.autopilot} (system {self.s.hb.sysid}), mode {self.s.hb.mode}, "
                 f"{'armed' if self.s.hb.armed else 'disarmed'}")
        self.s.log(f"flying system {self.s.hb.sysid} component {self.s.hb.compid}: "
                 + ("named by --target-system" if o.target_system else
                    f"the first autopilot heard (MAV_TYPE {self.s.hb.mav_type}, component 1); "
                    "a second one before arming stops the flight"))
        if self.s.hb.armed and not o.target_system:
            # an armed vehicle may be another one flying nearby: listen a heartbeat period for a second
            # autopilot, so that the refusal says what is wrong
            yield Wait(_TARGET_WINDOW_S, lambda: len(self.s.autopilot.heard_autopilots()) > 1,
                       "listening for autopilots")
            self.s.autopilot.check_one()
        if self.s.hb.armed and not o.dry_run:
            raise CompanionError("the vehicle is already armed: refusing to take over a flying vehicle")
        self.s._ardupilot = self.s.hb.autopilot.lower() == "ardupilot"
        if self.s._ardupilot:
            refusal = apm.refuse_output(o.output)
            if refusal is not None:
                self.s.summary.refused = True
                raise OutputRefused(refusal)
            self.s.codec.rate_fields_all_or_none = True     # ArduCopter drops partly used rate fields
        elif o.output == "rates":
            self._check_rate_law()
        # the telemetry requests go out on a dry run too: ArduPilot streams only HEARTBEAT until asked, and
        # asking commands nothing (a dry run sends nothing else)
        yield from self._request_streams(streams_for(self.s.hb.autopilot))
        if not o.dry_run:
            yield from self._calibrate_thrust()
        if not (yield Wait(o.telemetry_timeout_s, self._telemetry_ready, "waiting for telemetry")):
            missing = [k for k in self.s._needed_telemetry() if k not in self.s.last_t_us]
            raise CompanionError(f"telemetry incomplete after {o.telemetry_timeout_s:.0f} s: missing "
                                 f"{', '.join(missing) or 'estimator convergence'}")
        self.s.log(f"telemetry ok; estimator converged; {self.s.thrust.describe()}")
        self.s.summary.thrust_calibration = self.s.thrust.describe()

    def _arm_and_engage(self):
        """Steps 4-5: stream idle setpoints, arm, switch to the offboard mode (and, ArduPilot, spool up)."""
        o = self.s.opts
        if self.s.hb.autopilot == "PX4" and o.output == "actuator" and not self.s._lockstep:
            # before anything is armed or streamed (live links: a lockstep simulator is the bundled SITL,
            # whose PX4 personality is 1.13, and the study's MAVLink runner mirrors its packets)
            yield from self._check_px4_output()
        if self.s.autopilot.prearm_ok is False:
            raise CompanionError("arming denied: autopilot reports pre-arm checks failing: "
                                 + self.s.autopilot.last_status())
        yield from self._check_link_delay()
        self.s.streaming = True
        yield Wait(o.stream_before_offboard_s, None, "streaming setpoints")
        self.s.autopilot.check_one()            # the first window: from the first heartbeat to arming
        ardupilot = self.s.hb.autopilot.lower() == "ardupilot"

        def arm():
            self._arm_sent = True
            yield from self._command(self.s.codec.arm(), MAV_CMD_COMPONENT_ARM_DISARM, "arming",
                                     accept=lambda: self.s.hb is not None and self.s.hb.armed)
        if not ardupilot:
            yield from arm()           # PX4: stream, arm, then OFFBOARD
        codec = self.s.codec
        offboard = codec.set_mode_ardupilot("GUIDED_NOGPS") if ardupilot else codec.set_mode_px4("OFFBOARD")
        try:
            yield from self._command(offboard, MAV_CMD_DO_SET_MODE, "offboard", accept=lambda: self.s.hb.in_offboard)
        except OperatorStop:
            raise
        except CompanionError as exc:
            raise CompanionError(f"offboard rejected: {exc}") from None
        if ardupilot:
            yield from self._arm_when_ready(arm)     # ArduPilot arms in GUIDED_NOGPS
            yield from self._wait_free_to_move()
        elif not self.s._lockstep:       # (a simulator in lockstep has no estimator settling on the pad)
            # PX4, armed and idling on the pad: SIH's EKF2 moved its height 0.1-0.2 m at arming; start from
            # where the autopilot says the vehicle is once that has happened
            yield Wait(REANCHOR_SETTLE_S, None, "idling on the pad")
            yield from self._reanchor_if_drifted()

    def _mission(self):
        """Steps 6-7: fly the profile from mission time 0, then land (or the failsafe's landing) and disarm."""
        o = self.s.opts
        self.s.mission_t0_us = self._mission_t0()
        self.s.core.start_mission(self.s.mission_t0_us)
        if self.s._holds_on_pad() and o.setpoints is None:
            # held level on the pad until lift-off (flightctl.session.output): the north/east steps wait for it
            self.s.core.mission.hold_horizontal()
        self.s.mission_started = True
        self.s.log(f"offboard: flying profile '{o.profile or self.s.cfg.mission.default}' with {o.output} setpoints"
                 if o.setpoints is None else f"offboard: flying {type(o.setpoints).__name__} with {o.output} setpoints")
        duration = self.s.core.profile.duration_s
        limit = o.mission_timeout_s or duration * 3 + 30.0
        done = (yield Wait(limit, self._mission_over, "flying the mission"))
        if self.s.decision.state != NOMINAL:
            yield from self._failsafe_ending()
            return
        if not done:
            raise CompanionError(f"mission not finished within {limit:.0f} s")
        if self.s.touchdown.handover:
            yield from self._land_with_autopilot()
            return
        self.s.mission_done = True
        self.s.streaming = False
        if self.s.hb.armed:
            self.s.safety.disarm_requested = True
            yield from self._command(self.s.codec.disarm(), MAV_CMD_COMPONENT_ARM_DISARM, "disarming",
                                     accept=lambda: not self.s.hb.armed)
        if self.s.crash.crashed:       # seen after the landing's last tick (e.g. the autopilot's crash report)
            self.s.summary.failsafe = self.s.summary.failsafe or self.s.crash.reason
            self.s.summary.message = f"failsafe: {self.s.crash.reason}; disarmed"
            return
        self._check_flown()
        self.s.summary.completed = True
        self.s.summary.message = "mission completed: landed and disarmed"     # (the caller prints the summary)

    def _check_link_delay(self):
        """Refuse to arm (one line, exit 1) when the link is already too slow to fly on: the failsafe's link-delay
        bound (flightctl.safety.failsafe.link_delay_fault), on the TIMESYNC-measured delay. A refusal waits for
        LINK_DELAY_ROUND_TRIPS round trips (at most LINK_DELAY_WAIT_S), since the delay is the quicker of the last
        two and a single first exchange can be slow on a fast link (real ArduCopter answered one in 154 ms on
        loopback while it took the stream requests); a delay within the bound needs no second one (a quicker
        round trip can only lower it). None measured (lockstep, a replay, no answer yet): no check."""
        if self.s._lockstep or self.s.link_delay_us is None:
            return
        cfg = self.s.failsafe.cfg
        slow = link_delay_fault(self.s.link_delay_us * 1e-6, cfg)
        if slow and self.s.link_round_trips < LINK_DELAY_ROUND_TRIPS:
            yield Wait(LINK_DELAY_WAIT_S, lambda: self.s.link_round_trips >= LINK_DELAY_ROUND_TRIPS,
                       "measuring the link's delay")
            slow = link_delay_fault(self.s.link_delay_us * 1e-6, cfg)
        if slow:
            raise CompanionError(f"refusing to arm: {slow} (half the quickest recent TIMESYNC round trip; the "
                                 "control loop closes over the link and is not flown beyond that bound: the "
                                 "autopilot's own modes fly without it)")

    def _failsafe_ending(self):
        """The flight's end once the failsafe has left NOMINAL: a second stop exits now, a handback hands back,
        a landing is waited for until the vehicle is disarmed (the summary says which)."""
        state = self.s.decision.state
        if state == EXIT and self.s.stops_seen >= 2:
            self.s.summary.message = f"operator stop twice: land commanded, exiting now ({self.s.summary.failsafe})"
            return
        if state == HANDBACK:
            raise HandbackError(f"handed back to the autopilot: {self.s.decision.reason}")
        yield Wait(self.s.opts.land_timeout_s, lambda: not self.s.hb.armed, "landing")
        self.s.summary.message = f"failsafe: {self.s.summary.failsafe}; " + \
            ("landed and disarmed" if not self.s.hb.armed else "still armed after the land timeout")

    def _arm_when_ready(self, arm):
        """ArduPilot: arm, retrying once a second while it refuses (its pre-arm checks, e.g. the EKF, can take
        tens of seconds after boot), up to ``opts.prearm_timeout_s``; the last refusal is the error."""
        start = self.s.now_us
        while True:
            try:
                yield from arm()
                return
            except CompanionError as exc:
                if "denied" not in str(exc) or (self.s.now_us - start) * 1e-6 >= self.s.opts.prearm_timeout_s:
                    raise
                self.s.log(f"{exc}: retrying (pre-arm checks may still be settling)")
                yield Wait(1.0, None, "waiting to arm")

    def _wait_free_to_move(self):
        """ArduPilot: stream a small thrust (motors spool only with a positive one) until EXTENDED_SYS_STATE
        leaves ON_GROUND, which it does once ARMING_DELAY and the spool-up are over: the mission starts then."""
        t_arm = self.s.now_us
        self.s._idle_thrust = min(0.1, 0.5 * self.s.thrust.hover_thrust_norm)   # well below hover: no lift-off
        # (or until the failsafe takes over: then its landing, not this wait's timeout, ends the flight)
        ok = yield Wait(self.s.opts.step_timeout_s + 5.0,
                        lambda: self._free_to_move() or (self.s.decision is not None
                                                         and self.s.decision.state != NOMINAL),
                        "spooling up")
        self.s._idle_thrust = 0.0
        if self.s.decision is not None and self.s.decision.state != NOMINAL:
            return
        if not ok:
            raise CompanionError(f"ArduPilot did not leave ON_GROUND within {self.s.opts.step_timeout_s + 5.0:.0f} s "
                                 f"of arming (landed_state {self.s.landed_state}; is EXTENDED_SYS_STATE streamed?)")
        self.s.log(f"ArduPilot free to move {(self.s.now_us - t_arm) * 1e-6:.2f} s after arming "
                 "(EXTENDED_SYS_STATE left ON_GROUND): mission starts")

    def _free_to_move(self) -> bool:
        """ArduPilot armed on the pad has left ON_GROUND. Stream requests lost on the link are sent again
        meanwhile too: EXTENDED_SYS_STATE is not needed to arm, so the telemetry's wait may end before it comes,
        and with 60 % of the datagrams lost each way its request was lost and the vehicle waited, armed on the
        pad, until this wait gave up."""
        if self.s.streams.settled:
            self._request_missing_streams()
        return apm.free_to_move(self.s.hb.armed, self.s.landed_state)

    def _land_with_autopilot(self):
        """The last centimetres in the autopilot's own land mode (ArduPilot LAND, PX4 AUTO.LAND: see
        :meth:`_mission_over`); done when it reports ON_GROUND and disarmed."""
        o = self.s.opts
        self.s.mission_done = True          # leaving offboard / GUIDED_NOGPS for the land mode is ours, not a pilot's
        self.s.streaming = False
        self.s.safety.disarm_requested = True     # the land mode disarms by itself on touchdown
        name = "LAND" if self.s._ardupilot else "AUTO.LAND"
        self.s.log(f"landing: below {apm.LAND_HANDOVER_M:.2f} m, handing over to {self.s.hb.autopilot}'s {name} mode")
        if self.s._ardupilot:
            yield from self._command(self.s.codec.set_mode_ardupilot("LAND"), MAV_CMD_DO_SET_MODE, "LAND mode",
                                     accept=lambda: self.s.hb.in_land_mode)
        else:
            yield from self._command(self.s.codec.set_mode_px4("AUTO.LAND"), MAV_CMD_DO_SET_MODE, "AUTO.LAND mode",
                                     accept=lambda: self.s.hb.in_land_mode)
        landed = lambda: self.s.landed_state == LANDED_ON_GROUND and not self.s.hb.armed  # noqa: E731
        if not (yield Wait(o.land_timeout_s, landed, f"landing in {name} mode")):
            raise CompanionError(f"{name} mode: not on the ground and disarmed within {o.land_timeout_s:.0f} s "
                                 f"(landed_state {self.s.landed_state}, {'armed' if self.s.hb.armed else 'disarmed'})")
        self._check_flown()
        self.s.summary.completed = True
        self.s.summary.message = (f"mission completed: landed and disarmed ({self.s.hb.autopilot} {name} for the last "
                                "centimetres)")     # (the caller prints the summary)

    def _check_rate_law(self) -> None:
        """Rates output with a vehicle file identify wrote on this autopilot (not ArduPilot, whose rate commands
        feed its attitude target, not a rate loop): refuse before arming, with one line, when the roll or pitch
        law is unstable on the rate loop identify measured (flightctl.control.loop_margin: one axis, linear,
        the most favourable loop delay, half a tick). The default (paper-vehicle) gains are, on real PX4 SIH's
        loop, which is how its first flights grew an oscillation and flipped."""
        ident = self.s.cfg.vehicle.identification
        ctl = samples.flight_config(self.s.cfg, "rates", self.s._ardupilot, self.s._is_px4(),
                                    self.s.opts.param_overrides).controller
        if ident is None or ident.autopilot.lower() != self.s.hb.autopilot.lower() or ctl.switching != "sat":
            return      # (sign has no linear region; super-twisting is not this law)
        lead_s = mapping.rate_lead_s(self.s.opts.tau_rate_s, self.s.period_s)
        for i, name in enumerate(("roll", "pitch")):
            g = getattr(ctl.axes, name)
            loop = loop_margin.first_order_loop(ident.rate_tau_s[i], ident.rate_delay_s[i], ident.rate_gain[i])
            law = loop_margin.smc_rate_law(lead_s, g.lambda_per_s, g.k, g.boundary_layer)
            pole = loop_margin.max_pole_real(loop, law, 0.5 * self.s.period_s)
            if pole >= 0.0:
                self.s.summary.refused = True
                raise OutputRefused(
                    f"--output rates refused: the {name} law (lambda {g.lambda_per_s:g} /s, k {g.k:g}, Phi "
                    f"{g.boundary_layer:g}, rate-mapping lead {lead_s:.3f} s) is unstable on the rate loop identified "
                    f"on {ident.autopilot} ({1e3 * ident.rate_tau_s[i]:.0f} ms + {1e3 * ident.rate_delay_s[i]:.0f} ms "
                    f"dead time, gain {ident.rate_gain[i]:.2f}; slowest pole {pole:+.1f} /s): fly a controller for "
                    "this loop (--params-file controller=FILE, e.g. params/vehicles/px4-sih-quadx-controller.yaml) "
                    "or --output attitude")

    def _check_px4_output(self):
        """PX4: may this output mode fly on this version? Asks for AUTOPILOT_VERSION (3 tries, 1 s each) and
        refuses before arming, with one line naming the firmware and the mode (flightctl.autopilots.px4)."""
        from flightctl.autopilots import px4

        for _ in range(3):
            yield Send(self.s.codec.request_message(148))
            if (yield Wait(1.0, lambda: self.s.autopilot.version is not None, "reading AUTOPILOT_VERSION")):
                break
        v = self.s.autopilot.version
        version = None if v is None else px4.Px4Version.from_sw_version(v.flight_sw_version)
        refusal = px4.output_refusal(self.s.opts.output, version)
        if refusal is not None:
            raise OutputRefused(refusal)
        self.s.log(f"PX4 {version}: --output {self.s.opts.output} accepted")

    def _calibrate_thrust(self):
        name = "MOT_THST_HOVER" if self.s.hb.autopilot.lower() == "ardupilot" else "MPC_THR_HOVER"
        yield Send(self.s.codec.param_request_read(name))
        veh = self.s.cfg.vehicle
        if (yield Wait(2.0, lambda: name in self.s.params, f"reading {name}")):
            v = self.s.params[name].value
            if 0.0 < v < 1.0:
                self.s.thrust = mapping.ThrustCalibration.from_param(v, veh.mass_kg, veh.gravity_m_s2, name)
        if self.s.hb.autopilot == "PX4" and not self.s._lockstep:      # (a live PX4: what if we stop)
            from flightctl.autopilots import px4

            yield Send(self.s.codec.param_request_read("COM_OBL_RC_ACT"))
            got = (yield Wait(1.0, lambda: "COM_OBL_RC_ACT" in self.s.params, "reading COM_OBL_RC_ACT"))
            self.s.log(px4.offboard_loss_note(self.s.params["COM_OBL_RC_ACT"].value if got else None))
            # PX4 flies the last setpoint for COM_OF_LOSS_T after we are lost: short, checked, or no flight
            # (flightctl.autopilots.px4.OFFBOARD_LOSS_TIMEOUT_S; the rate setpoints are limited to match)
            self.s.params.pop("COM_OF_LOSS_T", None)
            t_s = px4.OFFBOARD_LOSS_TIMEOUT_S
            params = self.s.params
            ok = lambda: px4.loss_timeout_confirmed(getattr(params.get("COM_OF_LOSS_T"), "value", None))  # noqa: E731
            yield from self._set_param_confirmed("COM_OF_LOSS_T", t_s, 9, ok, f"at {t_s} s")
            self.s.log(f"PX4 COM_OF_LOSS_T {t_s} s (read back): losing flightctl hands over within {t_s} s")
        ident = getattr(self.s.cfg.vehicle, "identification", None)
        if ident is not None:
            # a vehicle file written by flightctl identify: its measured hover thrust, on the autopilot it
            # was measured on (another autopilot's figures say nothing about this one)
            if ident.autopilot.lower() == self.s.hb.autopilot.lower():
                self.s.thrust = mapping.ThrustCalibration.from_measurement(ident.hover_thrust, veh.mass_kg,
                                                                           veh.gravity_m_s2)
            else:
                self.s.log(f"vehicle identified on {ident.autopilot}, not on this {self.s.hb.autopilot}: its "
                         "measurements are not used")
        if self.s._ardupilot:
            # flightctl.autopilots.ardupilot.REQUIRED_PARAMS: GUID_OPTIONS bit 3 (GUIDED_NOGPS takes thrust as a
            # climb rate without it) and ATC_ANGLE_BOOST 0 (no tilt compensation on top of the SMC's U1): flying
            # without them confirmed would fly the wrong thrust, so retry and refuse to fly if they never confirm
            for pname, value, ptype, why in apm.REQUIRED_PARAMS:
                self.s.params.pop(pname, None)
                if pname == "GUID_OPTIONS":
                    params = self.s.params
                    ok = lambda: "GUID_OPTIONS" in params and int(params["GUID_OPTIONS"].value) & 8  # noqa: E731
                else:
                    ok = lambda n=pname, v=value: n in self.s.params and self.s.params[n].value == v  # noqa: E731
                yield from self._set_param_confirmed(pname, value, ptype, ok, f"as {value} ({why})")
            # Losing the companion must not crash the vehicle: ArduPilot holds the last SET_ATTITUDE_TARGET
            # (a body rate too) for GUID_TIMEOUT, then levels and holds its altitude. At the default 3 s a
            # held rate flips it (kill -9 with rates output crashed the bundled SITL 2 of 2 times); at
            # GUID_TIMEOUT_S a saturated rate tilts it by at most rate_max * GUID_TIMEOUT_S before it
            # levels (docs/real-drone.md). Set it and check it, or refuse to fly.
            self.s.params.pop("GUID_TIMEOUT", None)
            ok = lambda: ("GUID_TIMEOUT" in self.s.params  # noqa: E731
                          and abs(self.s.params["GUID_TIMEOUT"].value - GUID_TIMEOUT_S) < 1e-3)
            yield from self._set_param_confirmed("GUID_TIMEOUT", GUID_TIMEOUT_S, 9, ok, f"at {GUID_TIMEOUT_S} s")


    def _set_param_confirmed(self, name: str, value: float, param_type: int, ok, what: str):
        """PARAM_SET until the autopilot's PARAM_VALUE shows it (``ok()``), :data:`_PARAM_SET_ATTEMPTS` times
        0.5 s (the PARAM_SET or its PARAM_VALUE may be lost); CompanionError if it never does."""
        for _ in range(_PARAM_SET_ATTEMPTS):
            yield Send(self.s.codec.param_set(name, value, param_type=param_type))
            if (yield Wait(0.5, ok, f"setting {name}")):
                return
        got = self.s.params.get(name)
        raise CompanionError(f"{name} not confirmed {what} after {_PARAM_SET_ATTEMPTS} attempts"
                             + (f": the autopilot reports {got.value:g}" if got is not None else
                                ": no PARAM_VALUE received"))

    def _dry_run(self):
        """Listen, estimate, compute and print; send nothing but the telemetry requests."""
        self.s.autopilot.check_one()            # (which vehicle a dry run watches must not be a guess either)
        self.s.mission_t0_us = self._mission_t0()
        self.s.core.start_mission(self.s.mission_t0_us)
        self.s.mission_started = True
        limit = self.s.opts.dry_run_duration_s or 1e9
        yield Wait(limit, lambda: self.s.stops_seen > 0, "dry run")
        self.s.summary.completed = True
        self.s.summary.message = "dry run: nothing was sent but the telemetry requests"

    def _reanchor_if_drifted(self):
        """Armed on the pad, before the mission: if the autopilot's local position has moved since the first
        sample while the vehicle sat on the ground (PX4 SIH's EKF2 height drifted 0.1-0.2 m in its first seconds
        and again at arming), the mission's start
        point is wrong by as much, and the estimator's ground with it (it then held the vehicle on the pad, or
        idled the motors in the air). Start again from where the autopilot says the vehicle is now, and wait
        for the new filter to converge."""
        if self.s.pos_ned is None or self.s.origin is None or self.s.ap_clock is None or self.s.mission_started:
            return
        d = [p - o for p, o in zip(self.s.pos_ned, self.s.origin)]
        if abs(d[2]) <= REANCHOR_DRIFT_M and math.hypot(d[0], d[1]) <= REANCHOR_DRIFT_M:
            return
        self.s.log(f"the autopilot's position moved ({d[0]:+.2f}, {d[1]:+.2f}, {d[2]:+.2f}) m NED on the ground "
                 "since the first sample: the mission starts from where it is now")
        self.s.origin = self.s.pos_ned
        self.s.core = self.s._new_core()
        if not (yield Wait(self.s.opts.telemetry_timeout_s, self.s._converged, "re-converging the estimator")):
            raise CompanionError("estimator did not converge again after the start point moved")

    # ------------------------------------------------------------------------------ what the sequence waits for
    def _mission_over(self) -> bool:
        """The mission is over: the failsafe left nominal, the landing was handed to the autopilot's land mode,
        the setpoint source says so, or the motors idle on the ground."""
        d = self.s.decision
        if d is not None and d.state != NOMINAL:
            return True
        if self.s.touchdown.handover:
            return True
        if self.s._hands_over_landing() and self.s.last_tick is not None and \
                self.s.touchdown.below_handover(self.s.last_tick[1], self.s.core.controller):
            return True
        if self.s.opts.setpoints is not None:
            return self.s.opts.setpoints.over(self.s)
        if not self.s.core.controller.idle:
            return False
        on_ground = self.s.landed_state == LANDED_ON_GROUND if self.s.landed_state is not None else True
        return on_ground or not self.s.hb.armed

    def _check_flown(self) -> None:
        """Raise CompanionError unless the mission was flown within its limits (:meth:`FlightRecord.check_flown`);
        a setpoint source (identify) judges its own flight."""
        if self.s.opts.setpoints is None:
            self.s.record.check_flown(self.s.origin, self.s.crash.peak_tilt_deg, self.s.opts.mission_limits)

    def _telemetry_ready(self) -> bool:
        self.s.streams.take_acks(self.s.now_us)
        self.s.streams.check_streams(self.s.now_us, self.s.last_t_us)
        if self.s._ardupilot and self.s.streams.settled:
            self._request_missing_streams()
        return all(k in self.s.last_t_us for k in self.s._needed_telemetry()) and self.s._converged()

    def _mission_t0(self) -> int:
        """Mission time 0 [us, autopilot clock]: now in lockstep (the period marker); on a live link the
        last control tick's time, so that it is a time the tick schedule (and a replay) knows."""
        if not self.s._lockstep and self.s.last_tick is not None:
            return self.s.last_tick[0]
        return self.s.lockstep_time_us() if self.s._lockstep else self.s.telemetry_clock_us(self.s.now_us)

    def _request_streams(self, streams: dict):
        """The telemetry requests as Send steps (:meth:`StreamRequests.request`), all at once."""
        for data in self.s.streams.request(streams):
            yield Send(data, request=True)
        self.s.streams.sent_at(self.s.now_us)

    def _request_missing_streams(self) -> None:
        """ArduPilot: stream requests lost on the link, sent again (:meth:`StreamRequests.request_missing`)."""
        self.s.streams.request_missing(self.s.now_us, self.s.hb.autopilot, self.s.codec.stats.rx_by_type)
