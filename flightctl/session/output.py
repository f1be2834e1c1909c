"""From the controller's output to the setpoint sent, and what that mapping needs to know besides.

Three collaborators of :class:`flightctl.session.flight.FlightSession`, each with its own state and no I/O:

* :class:`SetpointMapper`: the controller's U to a rates, attitude or actuator setpoint (and the U the
  estimator should assume was applied), given the flight's vehicle, output mode and thrust calibration;
* :class:`ArduPilotTarget`: ArduPilot's attitude target, moved by the body rates sent since its last
  ATTITUDE_TARGET (:mod:`flightctl.autopilots.ardupilot`);
* :class:`Liftoff`: lift-off told to the estimator from the autopilot's fused altitude (and the pad's own
  reading of it before the mission).
"""

from __future__ import annotations

from collections import deque

from flightctl.autopilots import ardupilot as apm
from flightctl.autopilots import px4
from flightctl.control import mapping, mapping_kernel
from flightctl.estimation.protocols import GroundModel
from flightctl.session.options import GUID_TIMEOUT_S, LIFTOFF_BACKSTOP_M, RunningStats, liftoff_height_m


class SetpointMapper:
    """The setpoint mapping of one flight: constant vehicle and loop figures, per-tick inputs passed in.

    Parameters
    ----------
    cfg : Config (its vehicle); opts : CompanionOptions (output, tau_rate_s, limits); period_s : the control
        period [s] (the rate mapping's dt).
    """

    def __init__(self, cfg, opts, period_s: float) -> None:
        v = self.vehicle = cfg.vehicle
        self.output = opts.output
        self.rate_max_rad_s = opts.limits.rate_max_rad_s
        #: the vehicle and loop constants of the rate-mode mapping (mapping_kernel.rate_command's arguments)
        self.rate_map = (v.inertia_kg_m2, v.rotor_inertia_kg_m2, 1.0 if v.front_rear_spin_cw else -1.0,
                         opts.tau_rate_s, period_s, opts.limits.rate_max_rad_s)

    def setpoint(self, tick, t_us: int, thrust, level: bool, ardupilot_target=None, px4_live: bool = False):
        """The setpoint of a mission tick, and the U the estimator should assume was applied.

        Parameters
        ----------
        tick : flightctl.core Tick (its est, ref, out); t_us : its time [us, autopilot clock].
        thrust : mapping.ThrustCalibration (N to normalised thrust).
        level : hold roll and pitch level (the vehicle still on the pad: :meth:`Liftoff.holds_on_pad`).
        ardupilot_target : callable(t_us) -> ArduPilot's attitude target quaternion (w, x, y, z), for rates
            output on ArduPilot (:class:`ArduPilotTarget`); None on PX4.
        px4_live : a live PX4, which holds the last rate for COM_OF_LOSS_T if we die: the rates are limited.

        Returns
        -------
        (Setpoint, (U1 [N], U2, U3, U4 [N m]))
        """
        out = tick.out
        u_app = (out.u1_n, out.u2_nm, out.u3_nm, out.u4_nm)
        # The estimator assumes the SMC's U was applied: ours in actuator mode; in rates mode the rate
        # setpoint is built so that the autopilot's rate loop produces the SMC's angular acceleration
        # (docs/model.md §10b); in attitude mode it is the acceleration the SMC expects the autopilot's
        # attitude loop to need (a zero-torque model tracked worse: 4.6-6.0 s against 1.8 s to 5 %).
        output = self.output
        euler_des = out.euler_des_rad
        if level:
            # still on the pad: level. A tilt asked for on the ground only winds up ArduPilot's rate
            # integrators (the vehicle cannot tilt), and they throw it over at lift-off
            euler_des = (0.0, 0.0, euler_des[2])
        if output == "rates" and ardupilot_target is not None:
            # ArduPilot integrates body rates into its attitude target: move that target to the SMC's
            # desired attitude (flightctl.autopilots.ardupilot)
            q_d = mapping.attitude_quaternion(*euler_des)
            rates = apm.rates_toward_attitude(ardupilot_target(t_us), q_d, apm.TARGET_TC_S,
                                              apm.held_rate_limit(GUID_TIMEOUT_S, self.rate_max_rad_s))
            return mapping.rates_setpoint(rates, thrust.normalize(out.u1_n), t_us), u_app
        if output == "rates":
            if out.idle:
                # landed, motors idling: hold zero body rates. The torque mapping would send the measured
                # rate back (zero torque = keep turning as you are), and on the ground that tipped real PX4
                # SIH over while its land detector was still deciding (a roll past 150 deg at idle thrust)
                return mapping.rates_setpoint((0.0, 0.0, 0.0), thrust.normalize(out.u1_n), t_us), u_app
            est = tick.est
            rates, thr = mapping_kernel.rate_command(est.euler_rad, est.euler_rates_rad_s, out.u1_n, u_app[1:],
                                                     0.0, thrust, *self.rate_map)
            if px4_live:
                # PX4 holds the last rate for COM_OF_LOSS_T if we die: it must not tip the vehicle meanwhile
                rates = px4.clamp_rates(rates, px4.held_rate_limit(px4.OFFBOARD_LOSS_TIMEOUT_S, self.rate_max_rad_s))
            return mapping.rates_setpoint(rates, thr, t_us), u_app
        if output == "attitude":
            # the heading reference's rate as the yaw-rate feed-forward (non-zero while psi_d turns)
            return mapping.attitude_setpoint(euler_des, thrust.normalize(out.u1_n), t_us,
                                             tick.ref.yaw_rate_rad_s), u_app
        v = self.vehicle
        controls = mapping.actuator_controls(*u_app, v.u1_max_n, v.u2_max_nm, v.u3_max_nm, v.u4_max_nm)
        return mapping.actuator_setpoint(controls, t_us), u_app


class ArduPilotTarget:
    """ArduPilot's attitude target: its newest ATTITUDE_TARGET and the body rates sent since.

    Parameters
    ----------
    log : callable taking one line of text (the fallback is said once).
    """

    def __init__(self, log) -> None:
        self.log = log
        #: the newest ATTITUDE_TARGET (flightctl.mavlink.events.AttitudeTarget)
        self.reported = None
        #: the body rates sent since, (t_us, (p, q, r) [rad/s])
        self.sent: deque = deque(maxlen=400)
        self._fallback = None        # (q, t_us): own integration when no ATTITUDE_TARGET comes

    def on_report(self, e) -> None:
        """An ATTITUDE_TARGET (the newest by its time is kept)."""
        if self.reported is None or e.t_us >= self.reported.t_us:
            self.reported = e

    def on_sent(self, t_us: int, rates_frd_rad_s) -> None:
        """A rates setpoint sent at t_us [us, autopilot clock]."""
        self.sent.append((t_us, rates_frd_rad_s))

    def at(self, t_us: int, uplink_us: int, euler_now_rad=(0.0, 0.0, 0.0)) -> tuple:
        """The attitude target at t_us (autopilot clock) [quaternion w, x, y, z], for a setpoint that arrives
        uplink_us [us] later: the newest ATTITUDE_TARGET turned by the rates sent since (with ArduPilot's rate
        shaping); without ATTITUDE_TARGET, integrated from ``euler_now_rad`` (the estimate at the first call)."""
        at, sent = self.reported, self.sent
        if at is not None:
            apm.drop_superseded(sent, at.t_us, uplink_us)
            return apm.predict_target(at.q_wxyz, at.t_us, sent, t_us, at.body_rates_frd_rad_s, apm.ACCEL_MAX_RAD_S2,
                                      uplink_us)
        if self._fallback is None:
            self.log("ArduPilot sends no ATTITUDE_TARGET: integrating its attitude target from the rates sent")
            self._fallback = (mapping.attitude_quaternion(*euler_now_rad), t_us)
        q0, t0 = self._fallback
        q = apm.predict_target(q0, t0, sent, t_us)
        self._fallback = (q, t_us)
        while len(sent) > 1:
            sent.popleft()
        return q


class Liftoff:
    """When the vehicle has left the pad, by the autopilot's fused altitude (heights above the first position
    sample [m], up positive).

    Parameters
    ----------
    log : callable taking one line of text.
    """

    def __init__(self, log) -> None:
        self.log = log
        #: lift-off has been told (to the estimator, the mission, the log)
        self.said = False
        #: the height above the first position sample while on the pad, before the mission [m]
        self.pad = RunningStats()

    def on_pad(self, height_m: float) -> None:
        """A height reading on the pad, before the mission (how still the pad reads)."""
        self.pad.add(height_m)

    def check(self, est, mission, height_m: float, precise: bool, mission_t_s, source: str | None) -> None:
        """One check with the autopilot's height above the pad ``height_m`` [m].

        With the autopilot's own fused altitude as the measurement (``precise``: LOCAL_POSITION_NED,
        GLOBAL_POSITION_INT: centimetres, not a barometer's decimetres), lift-off is when it reads
        LIFTOFF_MEASURED_M above the pad (or 4 standard deviations of its reading on the pad, if larger:
        :func:`liftoff_height_m`): tell the estimator ``est``, whose own test (thrust against the measured
        climb, or 0.3 m of barometer) lags it by half a second on ArduPilot, where the vehicle climbs slowly
        off the pad; and start the ``mission``'s north/east steps if they waited for it (``mission_t_s()``: the
        mission time now [s], for the log). Without it, the backstop (:meth:`_backstop`)."""
        if not precise:
            if isinstance(est, GroundModel):
                self._backstop(est, height_m)
            return
        pad = self.pad
        if height_m - pad.mean > liftoff_height_m(pad.std):
            self.said = True
            t_s = mission_t_s()
            self.log(f"lift-off at mission time {t_s:.2f} s")
            if mission.horizontal_held:
                mission.release_horizontal(t_s)
                self.log(f"lift-off: the north/east steps start now, at mission time {t_s:.2f} s")
            if isinstance(est, GroundModel) and est.declare_airborne():
                self.log(f"lift-off: {source} reads {height_m:.3f} m above the pad: estimator leaves its ground model")

    def _backstop(self, est, height_m: float) -> None:
        """With a barometer-grade altitude source (PX4's ALTITUDE), a flight (not a dry run) still has the
        autopilot's fused position (LOCAL_POSITION_NED): once it reads LIFTOFF_BACKSTOP_M above the pad while the
        estimator still holds the vehicle on the ground, the estimator's own test has missed the lift-off, so
        it is told. With 60 % of the datagrams lost each way that test once lagged the real lift-off by 0.8 s:
        the estimate stayed on the pad while the vehicle climbed 0.65 m, the position loop wound its thrust up
        to 1.8 times the weight and its tilt to 16 deg, and the vehicle flew 1.2 m past its target. The margin
        is well above the test's own 0.1 m of estimated height, which it meets first in a flight without
        faults (the vehicle then is still within a centimetre of the pad)."""
        if height_m > LIFTOFF_BACKSTOP_M:
            self.said = True
            if est.declare_airborne():
                self.log(f"lift-off missed by the estimator: the autopilot's position reads {height_m:.2f} m above the "
                         "pad: estimator leaves its ground model")
