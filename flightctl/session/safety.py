"""A flight session's safety collaborators: the commands the failsafe retries, and the estimate's own faults.

* :class:`SafetyCommands` owns the failsafe's land and disarm commands, re-sent until the heartbeat shows them
  (:mod:`flightctl.safety.commands`), on the time it is given (simulation time in lockstep);
* :class:`EstimateCheck` judges the tick's estimate for the failsafe: its own faults
  (:func:`flightctl.safety.failsafe.estimate_fault`), its age against the tick, and how far it is outside the
  mission's box (:func:`flightctl.safety.limits.box_excursion`).

Neither reads the session; the failsafe's step itself (:meth:`FlightSession._failsafe_step`) gathers the
inputs of the pure state machine of :mod:`flightctl.safety.failsafe` and acts on its decision through these.
"""

from __future__ import annotations

from flightctl.safety.commands import EXPIRED, RetriedCommand
from flightctl.safety.failsafe import NOMINAL, FailsafeDecision, estimate_fault
from flightctl.safety.limits import GROUND_M, box_excursion
from flightctl.session.options import _SAFETY_RETRY_US

#: the decision of every tick with the failsafe off (the study's runs: keep streaming whatever happens)
NO_FAILSAFE = FailsafeDecision(0, NOMINAL, None, False, True, False, False, True, None, False)


class SafetyCommands:
    """The land and disarm commands, retried until the autopilot's state confirms them.

    Parameters
    ----------
    codec : flightctl.mavlink.codec.Codec (encodes them); emit : callable(bytes) queueing one for the driver;
    log : callable taking one line of text; land_timeout_s : how long each is retried [s].
    """

    def __init__(self, codec, emit, log, land_timeout_s: float) -> None:
        self.codec, self.emit, self.log = codec, emit, log
        self.land_cmd = RetriedCommand("land", _SAFETY_RETRY_US, int(land_timeout_s * 1e6))
        self.disarm_cmd = RetriedCommand("disarm", 2 * _SAFETY_RETRY_US, int(land_timeout_s * 1e6))
        #: we asked for a disarm or the land mode (a disarm then is no crash sign: flightctl.safety.crash)
        self.disarm_requested = False

    def land(self, now_us: int, hb) -> None:
        """Command the autopilot's land mode now (``hb``: its newest heartbeat, None: not heard), and keep
        re-sending it until the heartbeat shows it (:meth:`poll`). Nothing is sent while the heartbeat already
        shows the land mode (the state confirms it: e.g. an operator stop during the landing after a failure)."""
        if hb is not None and hb.armed and hb.in_land_mode:
            self.disarm_requested = True      # (as _send_land: the land mode's own disarm is no crash sign)
            return
        self.land_cmd.start(now_us)
        self._send_land(hb)

    def disarm(self, now_us: int) -> None:
        """Ask for a disarm (rate-limited: a request while one is pending is not sent again)."""
        self.disarm_requested = True
        if self.disarm_cmd.start(now_us):
            self.emit(self.codec.disarm())

    def _send_land(self, hb) -> None:
        # the autopilot's land mode disarms by itself on touchdown: a disarm then is its land detector's,
        # not a crash sign (a crash in it still shows by tilt, impact or the autopilot's crash text)
        self.disarm_requested = True
        if hb is not None and hb.autopilot.lower() == "ardupilot":
            self.emit(self.codec.set_mode_ardupilot("LAND"))
        else:
            self.emit(self.codec.set_mode_px4("AUTO.LAND"))

    def poll(self, now_us: int, hb) -> None:
        """Re-send the pending commands that are due, until the heartbeat ``hb`` confirms them: land (the land
        mode, or disarmed) and disarm (disarmed); say once when one is given up."""
        if hb is None:
            return
        for cmd, confirmed in ((self.land_cmd, hb.in_land_mode or not hb.armed), (self.disarm_cmd, not hb.armed)):
            if cmd.pending:
                if cmd.poll(now_us, confirmed):
                    if cmd is self.land_cmd:
                        self._send_land(hb)
                    else:
                        self.emit(self.codec.disarm())
                elif cmd.state == EXPIRED:
                    self.log(f"{cmd.name} not confirmed by the autopilot after {cmd.total_sends} sends")


class EstimateCheck:
    """The tick's estimate as the failsafe judges it (module docstring).

    Parameters
    ----------
    failsafe_cfg : flightctl.safety.failsafe.FailsafeConfig (the estimate's fault bounds);
    mission_limits : flightctl.safety.limits.MissionLimits (the box's margin).
    """

    def __init__(self, failsafe_cfg, mission_limits) -> None:
        self.cfg, self.limits = failsafe_cfg, mission_limits
        self._box = None             # (core, lo, hi) of the mission's box, NED [m]

    def judge(self, tick, t_us: int, origin_ned_m, core) -> tuple:
        """(fault, age [s], excursion) of the tick's estimate at the tick's time t_us [us, autopilot clock]:
        its own fault relative to the start ``origin_ned_m`` (None: none), its time against the tick's, and
        how far it is outside the mission's box (None: inside, or not judged: ``core`` None, i.e. a setpoint
        source, which judges its own flight)."""
        est = tick.est
        p = est.pos_ned_m
        fault = estimate_fault(est.euler_rad, est.euler_rates_rad_s, (p[0] - origin_ned_m[0], p[1] - origin_ned_m[1],
                               p[2] - origin_ned_m[2]), est.vel_ned_m_s, self.cfg)
        age_s = (t_us - est.t_us) * 1e-6
        if core is None:
            return fault, age_s, None
        # how far outside the mission's box, when by more than the mission's limit (box_excursion); judged, as
        # the mission's end check judges it, only while the reference is in the air
        box = self._box
        if box is None or box[0] is not core:          # (a new core: the mission moved to where the vehicle is)
            pts = core.mission.waypoints_ned_m
            lo, hi = tuple(min(q[i] for q in pts) for i in range(3)), tuple(max(q[i] for q in pts) for i in range(3))
            self._box = box = (core, lo, hi)
        _, lo, hi = box
        if not tick.ref.pos_ned_m[2] < hi[2] - GROUND_M:       # (NED down: the ground is the largest down)
            return fault, age_s, None
        return fault, age_s, box_excursion(p, lo, hi, self.limits)
