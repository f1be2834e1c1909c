"""Kalman filters of the estimator (docs/model.md §8 and §13), built on filterpy.

One filterpy ``KalmanFilter`` holds 15 states in two parts (one predict and one stacked update per time
step, at a fraction of the Python overhead of a filter per axis):

* **attitude**, states 0-5: (phi, phi_dot, theta, theta_dot, psi, psi_dot) [rad, rad/s]. The input is
  the design-model angular acceleration of docs/model.md §4 from the last *applied* U2..U4 and Omega_r;
  Q = sigma_u^2 B B^T per axis (paper Eqs. 34-39, corrected A#30-33). Measurements: the AHRS angles
  and the Euler rates W(eta) * gyro. Yaw is wrapped in the state and in the innovation.
* **translational**, states 6-14, per NED axis (position, velocity, unmodelled acceleration w)
  [m, m/s, m/s^2] (docs/model.md §13 item 2). It predicts with the applied thrust along the estimated
  attitude plus gravity and the model's linear drag; w is a random walk. The accelerometer, rotated
  to NED with the prior attitude, is a measurement of a = a_drag v + u + w (H row (0, a_i, 1)); the
  position fix and the barometer measure position. On the ground the ground reaction is part of the
  model (:func:`kalman_kernels.landed_step`); at lift-off position and velocity restart from the
  accelerometer's integral since the thrust exceeded the weight (:func:`kalman_kernels.shadow_step`), which
  covers the detection's lag.
* **the coupling** (in flight): the state is predicted with the thrust along the *estimated* attitude, and
  the covariance with the Jacobian of that (EKF, :func:`kalman_kernels.add_tilt_coupling`), so an attitude
  error moves the predicted position and a position fix corrects the tilt. P is then no longer block
  diagonal, and the innovation gate uses each sensor group's full block of S.

Multi-rate: :meth:`KalmanEstimator.process` takes samples in any order, sorts them by timestamp,
predicts to each distinct timestamp, then applies every sample of that time in one stacked update.
A second sample of the same kind with the same timestamp is the same measurement reported twice (PX4
and the bundled SITL stream ATTITUDE and ATTITUDE_QUATERNION from one attitude estimate): it is not
fused again, only counted in ``duplicates``; fusing it would count its noise as independent evidence.
Samples older than the filter time are dropped and counted in ``late``. Innovation gating: each
sensor group's normalised innovation squared (NIS, with the prior innovation covariance) must stay
below gate_sigma^2 * dof; a failing group is dropped from the update and counted in ``rejected``.
After 10 consecutive rejections of one sensor the next sample is accepted ungated (counted in
``gate_resets``) and the variance of what it measures grows by its squared innovation
(:meth:`KalmanEstimator._reopen_for`), so a filter that has drifted cannot lock its own measurements out.

The filter object is filterpy's ``KalmanFilter`` (state and covariance). Its arithmetic is in one module,
:mod:`flightctl.estimation.kalman_kernels`, compiled by numba: the prediction (filterpy's ``predict`` formula
on the ground), the gate and the measurement update (filterpy's ``update`` formula), each checked against
filterpy in the tests, and the per-sample functions around them (the model input, the measurement rows, the
ground-contact model). The usual prediction and time-group update are one fused compiled call; the rare
branches (a rejection, a gate reset, a lift-off, a non-finite state) are decided here, in Python, calling the
same compiled functions one at a time. This module keeps the bookkeeping: time alignment, the input queue,
the gate's counters, the restart after a divergence.
"""

from __future__ import annotations

import math
from collections import Counter, deque

import numpy as np
from filterpy.kalman import KalmanFilter

from flightctl.estimation import kalman_kernels as kk
from flightctl.estimation import thrust_scale as ts
from flightctl.estimation.kalman_kernels import GROUP_BITS, NX, TOUCHDOWN_HEIGHT_M
from flightctl.estimation.linalg import discretize
from flightctl.frames import wrap_pi
from flightctl.frozen import maker
from flightctl.model import DesignModel
from flightctl.types import AttitudeSample, BaroSample, Estimate, ImuSample, PositionSample

ATT = slice(0, 6)
TRN = slice(6, 15)
_YAW = 4
_POS = (6, 9, 12)   # position index of each NED axis; velocity +1, w +2

_GROUND_TAU_S = 0.02            # on the ground the velocity estimate decays to zero this fast
_Q_QUANTUM_US = 10              # process noise cached per 10 us of interval (see _matrices)
_MAX_EXTRAPOLATION_US = 100_000  # estimate_at never extrapolates further than this [us]
_GATE_RESET_COUNT = 10          # consecutive rejections of one sensor after which it is accepted again
_SHADOW_ACCEL_STD_M_S2 = 0.3    # accelerometer sigma assumed for the pre-lift-off integration [m/s^2]
_SHADOW_VEL_STD_M_S = 0.005     # velocity sigma added to it at lift-off (unmodelled ground release) [m/s]
_MAX_PENDING_INPUTS = 256      # inputs queued ahead of the filter time (1.3 s at 200 Hz); beyond, the oldest applies
_make_estimate = maker(Estimate)    # Estimate(...), positional, at half the cost (flightctl.frozen)
#: slot of each sample kind in a timestamp's group (:meth:`KalmanEstimator.process`)
_KIND_SLOT = {ImuSample: 0, AttitudeSample: 1, PositionSample: 2, BaroSample: 3}
#: the sensor groups of one stacked update, in stacking order, by bit mask (1 angle, 2 position, 4 baro,
#: 8 rate, 16 accel, ``kalman_kernels.GROUP_BITS``; :meth:`KalmanEstimator._update_group`)
_GROUP_NAMES = tuple(tuple(name for bit, name in enumerate(GROUP_BITS) if mask >> bit & 1) for mask in range(32))
_GROUP_BIT = {name: 1 << bit for bit, name in enumerate(GROUP_BITS)}
_NO_SHADOW = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
_ZERO3 = (0.0, 0.0, 0.0)


def _raise_if_infinite_angles(x) -> None:
    """Raise ValueError as CPython's ``math.cos`` does when an angle of the state x (roll, pitch, yaw [rad]) that
    the trigonometry reads is infinite: compiled code gives NaN there, and a diverged state must stop the tick
    (the session then refuses the setpoint and lands) rather than spread NaN."""
    if math.isinf(x[0]) or math.isinf(x[2]) or math.isinf(x[_YAW]):
        raise ValueError("math domain error")


#: bounds of a plausible state of the filter (:func:`implausible_state`): angles [rad] (roll is not wrapped, it
#: may pass pi a little in a flip; the AHRS pitch is within +-pi/2), Euler rates [rad/s] (past any gyro's range),
#: NED position [m] (far beyond any flight), velocity [m/s], unmodelled acceleration w [m/s^2], and the largest
#: variance of any state (sigma 1e4 in its unit)
PLAUSIBLE_ROLL_RAD, PLAUSIBLE_PITCH_RAD, PLAUSIBLE_RATE_RAD_S = 2.0 * math.pi, math.pi, 100.0
PLAUSIBLE_POS_M, PLAUSIBLE_VEL_M_S, PLAUSIBLE_W_M_S2, PLAUSIBLE_VAR = 1e6, 1e3, 1e3, 1e8


def implausible_state(x, p_diag) -> str | None:
    """Why the filter's state x (15 values, layout of the module docstring) and its variances p_diag (the
    diagonal of P) are no estimate any more, or None when they are one: a non-finite value, or one past the
    ``PLAUSIBLE_*`` bounds. A filter past them has diverged (log171's crash: the Euler-rate rows near 90 deg of
    pitch, the gate's reopened variances of 1e28, a roll of -1.5e30 rad, then NaN) and must start again."""
    for i in range(NX):
        if not (math.isfinite(x[i]) and math.isfinite(p_diag[i])):
            return "not finite"
    if abs(x[0]) > PLAUSIBLE_ROLL_RAD or abs(x[2]) > PLAUSIBLE_PITCH_RAD:
        return f"attitude ({x[0]:.3g}, {x[2]:.3g}) rad"
    if abs(x[1]) > PLAUSIBLE_RATE_RAD_S or abs(x[3]) > PLAUSIBLE_RATE_RAD_S or abs(x[5]) > PLAUSIBLE_RATE_RAD_S:
        return f"Euler rates ({x[1]:.3g}, {x[3]:.3g}, {x[5]:.3g}) rad/s"
    for k in (6, 9, 12):
        if abs(x[k]) > PLAUSIBLE_POS_M or abs(x[k + 1]) > PLAUSIBLE_VEL_M_S or abs(x[k + 2]) > PLAUSIBLE_W_M_S2:
            return f"position/velocity ({x[k]:.3g} m, {x[k + 1]:.3g} m/s)"
    for i in range(NX):
        if p_diag[i] > PLAUSIBLE_VAR:
            return f"variance {p_diag[i]:.3g} of state {i}"
    return None


class _Block:
    """Read view of one part (attitude or translational) of the joint filter: ``.x`` and ``.P``."""

    def __init__(self, kf: KalmanFilter, part: slice) -> None:
        self._kf, self._s = kf, part

    @property
    def x(self) -> np.ndarray:
        return self._kf.x[self._s]

    @property
    def P(self) -> np.ndarray:  # noqa: N802 (filterpy's name)
        return self._kf.P[self._s, self._s]


class KalmanEstimator:
    """Multi-rate, gated Kalman estimator (see module docstring).

    Parameters
    ----------
    est_cfg : EstimatorConfig (params/estimator.yaml).
    vehicle : nominal VehicleConfig (mass, inertia, drag, gravity).
    start_ned_m : known start position [m, NED]; yaw0_rad : known start heading [rad].
    on_ground : the start position is on the ground (its down coordinate is then the ground of the
        landed model); None infers it from the start height with the ground at down = 0.
    t0_us : filter time of the initial state [us].
    """

    def __init__(self, est_cfg, vehicle, start_ned_m=(0.0, 0.0, 0.0), yaw0_rad: float = 0.0, t0_us: int = 0,
                 on_ground: bool | None = None) -> None:
        self.cfg = est_cfg
        self.model = DesignModel.from_vehicle(vehicle)
        self.m = vehicle.mass_kg
        self.g = vehicle.gravity_m_s2
        self.drag = (self.model.a9, self.model.a10, self.model.a11)
        self.gate2 = est_cfg.gate_sigma ** 2
        self.t_us = t0_us
        self.u_applied = (self.m * self.g, 0.0, 0.0, 0.0)   # the input in force at the filter time
        self.omega_r = 0.0
        # (t_us, U, Omega_r) of inputs that take effect after the filter time, in time order
        self._inputs: deque = deque()
        self.rejected: Counter = Counter()
        self.gate_resets: Counter = Counter()
        self._consecutive: Counter = Counter()
        self.late = 0
        self.duplicates = 0
        self.reinits = 0                            # re-initialisations after a divergence (:meth:`_reinit`)
        self.reinit_reason: str | None = None
        self._last_att = self._last_pos = self._last_baro = None   # the newest samples, to start again from
        self._start_ned_m = tuple(float(v) for v in start_ned_m)   # (where to start again without a fix)
        if on_ground is None:                       # no hint: the ground is at down = 0
            on_ground = start_ned_m[2] >= -TOUCHDOWN_HEIGHT_M
        self._ground_d = float(start_ned_m[2]) if on_ground else 0.0
        self._landed = bool(on_ground)
        self._a_up_lp = 0.0
        # displacement and velocity per NED axis integrated from the accelerometer while the filter
        # holds the vehicle on the ground with the thrust above the nominal weight (lift-off lag)
        self._shadow = _NO_SHADOW   # per axis (displacement [m], velocity [m/s])
        self._shadow_s = 0.0        # time integrated [s]
        self._shadow_dt2 = 0.0      # sum of squared IMU intervals [s^2] (velocity variance per sigma^2)
        self._imu_t_us = None
        self._h_meas = 0.0          # latest measured height above the ground (baro) [m]
        self._cache: dict = {}
        self._q_cache: dict = {}

        ta, tt = est_cfg.attitude, est_cfg.translational
        self.kf = KalmanFilter(dim_x=NX, dim_z=6, dim_u=6)
        x = np.zeros(NX)
        x[_YAW] = wrap_pi(yaw0_rad)
        x[list(_POS)] = start_ned_m
        self.kf.x = x
        p_att = np.array(ta.initial_std, dtype=float) ** 2
        p_trn = np.array(tt.initial_std, dtype=float) ** 2
        self.kf.P = np.diag(np.concatenate([np.tile(p_att, 3), np.tile(p_trn, 3)]))
        self._r = {"angle": ta.angle_meas_std_rad ** 2, "rate": ta.rate_meas_std_rad_s ** 2,
                   "accel": tt.accel_meas_std_m_s2 ** 2, "position": tt.position_meas_std_m ** 2,
                   "baro": tt.baro_meas_std_m ** 2}
        self._r_by_group = tuple(self._r[name] for name in GROUP_BITS)
        self.att = _Block(self.kf, ATT)
        self.trn = _Block(self.kf, TRN)
        #: the constants of the compiled steps (kalman_kernels.constants)
        self._consts = kk.constants(self.model, self.m, self.g, self.drag, self.gate2, self._r_by_group,
                                    self._ground_d)
        kk.warm_up(self._consts)     # compiled now (once per process), not in the first tick of a flight
        # the thrust scale k (flightctl.estimation.thrust_scale): off, k stays 1 and self.m the configured mass
        self.m_nominal = self.m
        self.thrust_scale = 1.0
        self._ts_on = bool(tt.thrust_scale)
        self._ts_var = tt.thrust_scale_initial_std ** 2
        self._ts_r = tt.thrust_scale_accel_std_m_s2 ** 2
        self._ts_q = tt.thrust_scale_rate_noise
        self._ts_tau_s = vehicle.motor_time_constant_s
        self._u1_lag_n = self.u_applied[0]          # the thrust the rotors deliver (first-order lag) [N]
        self._ts_t_us = None                        # time of the last IMU sample the thrust scale saw
        self.thrust_scale_rejected = 0
        self._ts_transfer = bool(getattr(tt, "thrust_scale_transfer", True))

    # ----------------------------------------------------------------- model matrices
    def _matrices(self, dt_us: int, landed: bool) -> tuple:
        """(F, B, Q) of the joint filter for a prediction of dt_us.

        B maps u = (attitude angular accelerations [rad/s^2], thrust+gravity acceleration NED
        [m/s^2]). On the ground the translational model is held: the velocity decays to zero and
        w does not drive it (the ground reaction balances every force).

        F and B are exact for every dt (closed form, :func:`_transition`). Q is computed by Van Loan's
        method and cached per (dt rounded to 10 us, landed): real autopilots' timestamps jitter by a few
        microseconds, and an uncached Van Loan per sample costs ~0.3 ms. Rounding dt by at most 5 us
        changes Q (which grows at most as dt^3) by at most 15 us / dt relative: 1.5 % at 1 ms, 0.3 %
        at 5 ms, and nothing for the whole-millisecond intervals of the SITL.
        """
        key = (dt_us, landed)
        mats = self._cache.get(key)
        if mats is not None:
            return mats
        f, b = self._transition(dt_us, landed)
        q_key = (int(round(dt_us / _Q_QUANTUM_US)) * _Q_QUANTUM_US or _Q_QUANTUM_US, landed)
        q = self._q_cache.get(q_key)
        if q is None:
            q = self._van_loan(q_key[0], landed)[2]
            if len(self._q_cache) < 4096:
                self._q_cache[q_key] = q
        mats = (f, b, q)
        if len(self._cache) < 256:
            self._cache[key] = mats
        return mats

    def _transition(self, dt_us: int, landed: bool) -> tuple:
        """(F, B) for dt_us in closed form. Translational axis i: x = (p, v, w), v_dot = c v + u + w
        (c = linear drag, or -1/tau on the ground with w decoupled), so with E = exp(c dt),
        phi1 = (E - 1)/c and phi2 = (E - 1 - c dt)/c^2: F = [[1, phi1, phi2], [0, E, phi1], [0, 0, 1]]
        (phi2 and the w column zero on the ground), B = (phi2, phi1, 0)."""
        dt = dt_us * 1e-6
        f, b = np.eye(NX), np.zeros((NX, 6))
        for i in range(3):
            j = 2 * i
            f[j, j + 1] = dt
            b[j, i], b[j + 1, i] = 0.5 * dt * dt, dt
            c = -1.0 / _GROUND_TAU_S if landed else self.drag[i]
            x = c * dt
            if abs(x) < 1e-5:
                e, phi1, phi2 = 1.0 + x, dt * (1.0 + 0.5 * x), dt * dt * (0.5 + x / 6.0)
            else:
                e = math.exp(x)
                phi1, phi2 = (e - 1.0) / c, (e - 1.0 - x) / (c * c)
            p = _POS[i]
            f[p, p + 1], f[p + 1, p + 1] = phi1, e
            if not landed:
                f[p, p + 2], f[p + 1, p + 2] = phi2, phi1
            b[p, 3 + i], b[p + 1, 3 + i] = phi2, phi1
        return f, b

    def _van_loan(self, dt_us: int, landed: bool) -> tuple:
        """(F, B, Q) by numerical discretisation (Van Loan); the reference for :meth:`_transition`."""
        dt = dt_us * 1e-6
        f, b, q = np.zeros((NX, NX)), np.zeros((NX, 6)), np.zeros((NX, NX))
        f2 = np.array([[1.0, dt], [0.0, 1.0]])
        b2 = np.array([[0.5 * dt * dt], [dt]])
        q2 = self.cfg.attitude.angular_accel_noise_rad_s2 ** 2 * (b2 @ b2.T)
        tt = self.cfg.translational
        g = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        for i in range(3):
            s2 = slice(2 * i, 2 * i + 2)
            f[s2, s2], b[s2, i:i + 1], q[s2, s2] = f2, b2, q2
            if landed:
                a = np.array([[0.0, 1.0, 0.0], [0.0, -1.0 / _GROUND_TAU_S, 0.0], [0.0, 0.0, 0.0]])
            else:
                a = np.array([[0.0, 1.0, 0.0], [0.0, self.drag[i], 1.0], [0.0, 0.0, 0.0]])
            qc = np.diag([tt.accel_noise_m_s2 ** 2, tt.w_rate_noise_m_s3[i] ** 2])
            fi, bi, qi = discretize(a, np.array([[0.0], [1.0], [0.0]]), g, qc, dt)
            s3 = slice(_POS[i], _POS[i] + 3)
            f[s3, s3], b[s3, 3 + i:4 + i], q[s3, s3] = fi, bi, qi
        return f, b, q

    # ----------------------------------------------------------------- interface
    def set_actuators(self, u_applied: tuple, omega_r_rad_s: float, t_us: int | None = None) -> None:
        """Applied (U1 [N], U2..U4 [N m]) and Omega_r [rad/s], the filter's model inputs, in force from
        t_us [us] on (None: from the filter time).

        A filter held back at a fusion horizon (:meth:`FlightCore.step` with ``predict=False``) is
        behind the inputs: an input stamped later than the filter time is queued, and the predictions
        (:meth:`predict_to`, :meth:`estimate_at`) use, on each stretch of time, the input that was in
        force then, switching at its time stamp. An input stamped at or before the filter time applies
        from the filter time on (and replaces any queued one)."""
        entry = (tuple(u_applied), omega_r_rad_s)
        q = self._inputs
        if t_us is None or t_us <= self.t_us:
            q.clear()
            self.u_applied, self.omega_r = entry
            return
        while q and q[-1][0] >= t_us:        # a newer stamp supersedes what was queued for the same time on
            q.pop()
        q.append((int(t_us), *entry))
        if len(q) > _MAX_PENDING_INPUTS:     # the filter has stalled (telemetry gap): let the oldest apply
            _, self.u_applied, self.omega_r = q.popleft()

    def landed(self) -> bool:
        """True while the estimator holds the vehicle on the ground (see :func:`kalman_kernels.landed_step`)."""
        return self._landed

    def declare_airborne(self) -> bool:
        """Lift-off known from outside (e.g. the autopilot's own fused altitude above the pad, which is far more
        precise than the barometer the built-in test assumes): leave the ground-contact model now, as a detected
        lift-off does. Returns True if the estimator was holding the vehicle on the ground."""
        if not self._landed:
            return False
        self._landed = False
        self._reopen_after_liftoff()
        return True

    def _reopen_after_liftoff(self) -> None:
        """At lift-off w becomes uncertain again (nothing on the pad said what w is in flight, e.g. a
        heavier vehicle). The detection lags the real lift-off; the motion it missed is the
        accelerometer's integral since the thrust exceeded the weight (:func:`kalman_kernels.shadow_step`), so
        position and velocity restart from it, with the variance of that integral (white
        accelerometer noise), instead of from rest with a wide velocity sigma."""
        p = self.kf.P
        w0 = self.cfg.translational.initial_std[2] ** 2
        sa2 = _SHADOW_ACCEL_STD_M_S2 ** 2
        t, dt2 = self._shadow_s, self._shadow_dt2
        var_v = sa2 * dt2 + _SHADOW_VEL_STD_M_S ** 2
        var_pv = 0.5 * sa2 * dt2 * t
        var_p_add = sa2 * dt2 * t * t / 3.0
        for i, k in enumerate(_POS):
            v, w = k + 1, k + 2
            var_p = p[k, k] + var_p_add
            p[k, :] = p[:, k] = 0.0
            p[v, :] = p[:, v] = 0.0
            p[w, :] = p[:, w] = 0.0
            p[k, k], p[v, v], p[k, v], p[v, k] = var_p, var_v, var_pv, var_pv
            p[w, w] = w0
            self.kf.x[k] += self._shadow[i][0]
            self.kf.x[v] = self._shadow[i][1]
        self._shadow = _NO_SHADOW
        self._shadow_s = self._shadow_dt2 = 0.0

    def _thrust_gravity_accel(self, r_ned: tuple | None = None, u1_n: float | None = None) -> tuple:
        """Model acceleration from thrust along the estimated attitude plus gravity (NED) [m/s^2]
        (:func:`kalman_kernels.thrust_gravity_accel`; zero on the ground). r_ned : the body-to-NED rotation of
        the current estimate, if the caller has it already; u1_n : the thrust [N] (None: the one in force at
        the filter time)."""
        if self._landed:
            return (0.0, 0.0, 0.0)
        if r_ned is None:
            x = self.kf.x
            r_ned = kk.rotation_body_to_ned(x[0], x[2], x[_YAW])
        return kk.thrust_gravity_accel(r_ned, self.u_applied[0] if u1_n is None else u1_n, self.m, self.g)

    def _model_input(self, x, u_applied: tuple | None = None, omega_r: float | None = None) -> np.ndarray:
        """u of the prediction for the state x (15 values): design-model angular accelerations [rad/s^2]
        from the applied torques, then thrust + gravity acceleration (NED) [m/s^2]
        (:func:`kalman_kernels.model_input`). u_applied, omega_r: the input (None: the one in force at the
        filter time)."""
        if u_applied is None:
            u_applied, omega_r = self.u_applied, self.omega_r
        x = np.asarray(x, dtype=float)
        if not self._landed:
            _raise_if_infinite_angles(x)
        return kk.model_input_array(x, u_applied, omega_r, self._consts, self._landed)

    def predict_to(self, t_us: int) -> None:
        """Propagate the filter to t_us [us] (no-op if not later), each stretch with the input in force
        then (see :meth:`set_actuators`): one prediction step per input change."""
        q = self._inputs
        while q and q[0][0] <= t_us:
            t_in, u, omega_r = q.popleft()
            self._predict_step(t_in)
            self.u_applied, self.omega_r = u, omega_r
        if t_us > self.t_us:         # (else a no-op: most calls, the tick's after the samples of its time)
            self._predict_step(t_us)

    def _predict_step(self, t_us: int) -> None:
        """One prediction to t_us [us] with the input in force at the filter time (no-op if not later).

        In flight the EKF step: the state is propagated with the input u evaluated at the estimate, the
        covariance with the Jacobian, which adds how an attitude error tilts the thrust (see
        kalman_kernels.add_tilt_coupling), so that the translational filter knows that the tilt estimate's error
        moves the vehicle and the position fixes correct the tilt (filterpy's predict takes one F for both,
        so the two steps are written out). On the ground filterpy's predict (kf.predict(u=u, B=b, F=f, Q=q)),
        compiled: the same products, its priors. Both are one compiled call (:func:`kalman_kernels.predict`);
        where it computes nothing, :meth:`_predict_step_plain`."""
        dt_us = t_us - self.t_us
        if dt_us <= 0:
            return
        f, b, q = self._matrices(dt_us, self._landed)
        kf = self.kf
        try:
            ok, x, p, x_prior, p_prior = kk.predict(f, b, q, kf.x, kf.P, self.u_applied, self.omega_r, self._consts, self._landed, dt_us)
        except (ArithmeticError, ValueError):
            ok = False
        if not ok:
            self._predict_step_plain(t_us, f, b, q)
            return
        kf.x, kf.P, kf.x_prior, kf.P_prior = x, p, x_prior, p_prior
        self.t_us = t_us

    def _predict_step_plain(self, t_us: int, f, b, q) -> None:
        """:meth:`_predict_step` by the plain steps, with F, B, Q of the interval."""
        kf = self.kf
        u = self._model_input(kf.x)
        if not self._landed:
            kf.x, kf.P = kk.coupled_predict(f, b, q, kf.x, kf.P, u, -self.u_applied[0] / self.m,
                                                 (t_us - self.t_us) * 1e-6)
            kf.x_prior, kf.P_prior = kf.x, kf.P     # filterpy's update makes new arrays: these stay the prior
        else:
            kf.x, kf.P = kk.linear_predict(f, f, b, q, kf.x, kf.P, u)
            kf.x_prior, kf.P_prior = kf.x.copy(), kf.P.copy()
        kk.wrap_state_yaw(kf.x)
        self.t_us = t_us

    def process(self, samples) -> None:
        """Apply samples (any order): by timestamp, predict, one stacked gated update per time.

        The samples are put into one slot per (timestamp, kind) in one pass, the first of a kind at a
        time in it and every further one counted in ``duplicates`` (what a stable sort by (time, kind)
        and a walk over each time's samples in that order gives, without the sort's key calls); kinds
        this filter does not use (MagSample) are ignored. A timestamp older than the filter time is
        late, all of its samples (its duplicates too) counted in ``late``: the filter time only moves
        forward while the times are applied in order, so that is each time against the one at entry."""
        if not samples:
            return
        t0 = self.t_us
        slots = _KIND_SLOT
        by_t: dict = {}
        late = dup = 0
        for s in samples:
            k = slots.get(type(s))
            if k is None:
                continue
            t = s.t_us
            if t < t0:
                late += 1
                continue
            g = by_t.get(t)
            if g is None:
                by_t[t] = g = [None, None, None, None]
                g[k] = s
            elif g[k] is None:
                g[k] = s
            else:
                dup += 1                # the same measurement reported twice (module docstring)
        self.late += late
        self.duplicates += dup
        if len(by_t) == 1:
            for t, g in by_t.items():
                self._advance(t, *g)
        else:
            for t in sorted(by_t):
                self._advance(t, *by_t[t])
        why = implausible_state(self.kf.x.tolist(), self.kf.P.diagonal().tolist())
        if why is not None:
            self._reinit(why)

    def _reinit(self, why: str) -> None:
        """Start again from the newest measurements when the filter has diverged (``why``, from
        :func:`kalman_kernels.implausible_state`): a filter must never go NaN. The attitude from the newest AHRS
        sample (Euler rates zero), north/east from the newest position fix and down from the newest barometer
        sample (else the start position), velocities and w zero, every variance at its initial value; the
        ground-contact state and the inputs are kept. Counted in ``reinits``."""
        self.reinits += 1
        self.reinit_reason = why
        ta, tt = self.cfg.attitude, self.cfg.translational
        x = np.zeros(NX)
        a = self._last_att
        if a is not None:
            x[0], x[2], x[_YAW] = a.euler_rad[0], a.euler_rad[1], wrap_pi(a.euler_rad[2])
        n, e, d = self._start_ned_m
        if self._last_pos is not None:
            n, e = self._last_pos.north_m, self._last_pos.east_m
        if self._last_baro is not None:
            d = kk.baro_rows(self._last_baro.alt_m, self._ground_d)[0]
        x[list(_POS)] = (n, e, d)
        self.kf.x = x
        p_att = np.array(ta.initial_std, dtype=float) ** 2
        p_trn = np.array(tt.initial_std, dtype=float) ** 2
        self.kf.P = np.diag(np.concatenate([np.tile(p_att, 3), np.tile(p_trn, 3)]))
        self.kf.x_prior, self.kf.P_prior = self.kf.x.copy(), self.kf.P.copy()
        self._consecutive.clear()
        self._shadow = _NO_SHADOW
        self._shadow_s = self._shadow_dt2 = 0.0

    def _advance(self, t_us: int, imu, att, pos, baro) -> None:
        """:meth:`predict_to` t_us [us], then :meth:`_update_group` with the samples of that time: one compiled
        call (:func:`kalman_kernels.step`) where the prediction is one step with the input in force."""
        if att is not None:
            self._last_att = att
        if pos is not None:
            self._last_pos = pos
        if baro is not None:
            self._last_baro = baro
        if imu is not None and self._ts_on:
            self._thrust_scale_step(imu)
        dt_us = t_us - self.t_us
        q = self._inputs
        if dt_us > 0 and not (q and q[0][0] <= t_us):
            args = self._group_args(imu, att, pos, baro)
            f, b, qm = self._matrices(dt_us, self._landed)
            kf = self.kf
            try:
                res = kk.step(f, b, qm, kf.x, kf.P, self.u_applied, self.omega_r, self._consts, dt_us,
                                         *args)
            except (ArithmeticError, ValueError):
                res = (False,)
            if res[0]:
                kf.x_prior, kf.P_prior = res[1], res[2]
                self.t_us = t_us
                self._commit_group(res[3:], args[0], imu)
                return
        self.predict_to(t_us)
        self._update_group(imu, att, pos, baro)

    def _thrust_scale_step(self, imu) -> None:
        """Learn the thrust scale k from one IMU sample (:func:`thrust_scale.update`) before the joint filter
        takes the sample, and fly the joint filter's model with it (mass m / k): its accelerometer rows then see
        the sample's innovation without the mass error, so w is left the slow, small rest. The thrust compared
        is the one in force at the sample's time through the rotors' lag; on the ground nothing is learned (the
        ground reaction is in the specific force)."""
        t = imu.t_us
        last = self._ts_t_us
        if last is not None and t <= last:
            return
        self._ts_t_us = t
        dt_s = (t - last) * 1e-6 if last is not None else 0.0
        u1 = self.u_applied[0]
        for t_in, u_in, _ in self._inputs:          # the input in force at t (queued ones stamped up to it)
            if t_in > t:
                break
            u1 = u_in[0]
        self._u1_lag_n = ts.lag_thrust(self._u1_lag_n, u1, dt_s, self._ts_tau_s)
        if self._landed:
            return
        self._ts_var = ts.predict_variance(self._ts_var, dt_s, self._ts_q)
        x = self.kf.x
        r = kk.rotation_body_to_ned(x[0], x[2], x[_YAW])
        drag_z = ts.drag_along((r[0][2], r[1][2], r[2][2]), (x[7], x[10], x[13]), self.drag)
        k, var, used = ts.update(self.thrust_scale, self._ts_var, imu.accel_frd_m_s2[2], self._u1_lag_n,
                                 self.m_nominal, self.g, drag_z, self._ts_r, self.gate2)
        if not used:
            self.thrust_scale_rejected += 1
            return
        self._ts_var = var
        if k != self.thrust_scale:
            if self._ts_transfer:
                # the joint filter's acceleration model at this thrust stays as it was: what k takes from the
                # thrust term, w gives back (ts.transfer_to_w), so only the model's slope in the thrust changes
                w = ts.transfer_to_w((x[8], x[11], x[14]), k - self.thrust_scale, u1 / self.m_nominal,
                                     (r[0][2], r[1][2], r[2][2]))
                x[8], x[11], x[14] = w
            self.thrust_scale = k
            self.m = self.m_nominal / k
            self._consts = kk.with_mass(self._consts, self.m)

    def _update_group(self, imu, att, pos, baro) -> None:
        """One stacked, gated update with the samples of one timestamp, one (or None) of each kind: the
        attitude, position and barometer, then the IMU's rates and (in flight) its accelerometer.

        The usual case is one compiled call (:func:`kalman_kernels.group_update`); where it decides nothing
        (a rejection, a gate reset, a lift-off, a non-finite input), :meth:`_update_group_plain`."""
        args = self._group_args(imu, att, pos, baro)
        kf = self.kf
        try:
            res = kk.group_update(kf.x, kf.P, self.u_applied[0], self._consts, *args)
        except (ArithmeticError, ValueError):
            res = (False,)
        if res[0]:
            self._commit_group(res[1:], args[0], imu)
        else:
            self._update_group_plain(imu, att, pos, baro)

    def _group_args(self, imu, att, pos, baro) -> tuple:
        """The samples of one timestamp and the ground-contact state as :func:`kalman_kernels.group_update`
        takes them (kinds to pending)."""
        kinds = 0
        euler = gyro = accel = _ZERO3
        north = east = alt = 0.0
        t_imu = 0
        if att is not None:
            kinds, euler = 1, att.euler_rad
        if pos is not None:
            kinds, north, east = kinds | 2, pos.north_m, pos.east_m
        if baro is not None:
            kinds, alt = kinds | 4, baro.alt_m
        if imu is not None:
            kinds, gyro, accel, t_imu = kinds | 8, imu.gyro_frd_rad_s, imu.accel_frd_m_s2, imu.t_us
        pending = 0
        consecutive = self._consecutive
        if consecutive:
            for name, count in consecutive.items():
                if count >= _GATE_RESET_COUNT:
                    pending |= _GROUP_BIT[name]
        last = self._imu_t_us
        return (kinds, euler, north, east, alt, gyro, accel, t_imu, last is not None, last or 0, self._landed,
                self._a_up_lp, self._h_meas, self._shadow, self._shadow_s, self._shadow_dt2, pending)

    def _commit_group(self, res: tuple, kinds: int, imu) -> None:
        """Take the results (x', P', landed, a_up_lp, h_meas, shadow, shadow_s, shadow_dt2) of a compiled
        update in which every group passed its gate (kinds as :meth:`_group_args`)."""
        kf = self.kf
        x, p, self._landed, self._a_up_lp, self._h_meas, self._shadow, self._shadow_s, self._shadow_dt2 = res
        kf.x, kf.P = x, p
        kf.x_post, kf.P_post = x, p
        if imu is not None:
            self._imu_t_us = imu.t_us
        consecutive = self._consecutive
        if consecutive:
            for name in _GROUP_NAMES[kinds | (16 if imu is not None and not self._landed else 0)]:
                consecutive.pop(name, None)

    def _update_group_plain(self, imu, att, pos, baro) -> None:
        """:meth:`_update_group` step by step (the same functions of :mod:`kalman_kernels` called one at a time),
        each state change where it happens."""
        x = self.kf.x
        z = []
        mask = 0
        if att is not None:
            mask = 1
            z += kk.attitude_rows(x, att.euler_rad)
        if pos is not None:
            mask |= 2
            z += (pos.north_m, pos.east_m)
        if baro is not None:
            mask |= 4
            z_d, self._h_meas = kk.baro_rows(baro.alt_m, self._ground_d)
            z.append(z_d)
        if imu is not None:
            mask |= 8
            last = self._imu_t_us
            _raise_if_infinite_angles(x)
            (rates, acc, self._landed, liftoff, self._a_up_lp, self._shadow, self._shadow_s,
             self._shadow_dt2) = kk.imu_rows(x, imu.gyro_frd_rad_s, imu.accel_frd_m_s2, imu.t_us, last is not None,
                                            last or 0, self._landed, self._a_up_lp, self._h_meas, self._shadow,
                                            self._shadow_s, self._shadow_dt2, self.u_applied[0], self.m, self.g,
                                            self._ground_d)
            self._imu_t_us = imu.t_us
            z += rates
            if liftoff:
                self._reopen_after_liftoff()
            if not self._landed:
                mask |= 16
                z += acc
        if mask:
            self._gated_update(mask, z)

    def _stack(self, mask: int) -> tuple:
        """(H, R, [(name, first row, end row)], first rows, end rows) of the sensor groups in mask (bits as
        ``kalman_kernels.GROUP_BITS``, :func:`kalman_kernels.stack_rows`), cached."""
        names = _GROUP_NAMES[mask]
        hr = self._cache.get(names)
        if hr is None:
            h, r, starts, ends = kk.stack_rows(mask, self.drag, self._r_by_group)
            hr = (h, r, list(zip(names, starts.tolist(), ends.tolist())), starts, ends)
            self._cache[names] = hr
        return hr

    def _gated_update(self, mask: int, z: list) -> None:
        """Gate each sensor group of one stacked measurement (the groups in mask, z in stacking order), then
        apply the accepted groups in one update (filterpy's formula, :func:`kalman_kernels.joseph_update`).

        The gate uses the prior innovation y = z - H x and its covariance S = H P H^T + R. With the
        attitude -> thrust coupling the axes are correlated, so each group's NIS y_g^T S_g^-1 y_g uses
        its full block of S (at most 3 x 3, :func:`kalman_kernels.gate_update`)."""
        kf = self.kf
        h, r, groups, starts, ends = self._stack(mask)
        z_arr = np.array(z)
        nis, x_post, p_post = kk.gate_update(h, r, kf.x, kf.P, z_arr, starts, ends)
        bad = 0
        reopened = False
        consecutive = self._consecutive      # no entry: zero
        for (name, a, b), nis_g in zip(groups, nis.tolist()):
            if consecutive[name] >= _GATE_RESET_COUNT:
                # A sensor rejected this many times in a row means the estimate, not the sensor,
                # has gone wrong (e.g. after touchdown): accept it and let the filter recover.
                del consecutive[name]
                self.gate_resets[name] += 1
                if nis_g > self.gate2 * (b - a):
                    self._reopen_for(h[a:b], z[a:b])
                    reopened = True
            elif nis_g > self.gate2 * (b - a):
                bad |= _GROUP_BIT[name]
                consecutive[name] += 1
                self.rejected[name] += 1
            else:
                consecutive.pop(name, None)
        if bad or reopened:
            # the update computed with the gate is not the one to apply: without the rejected groups,
            # or from the reopened covariance
            if bad:
                keep = mask & ~bad
                if not keep:
                    return
                h, r = self._stack(keep)[:2]
                z_arr = np.array([v for name, a, b in groups if not bad & _GROUP_BIT[name] for v in z[a:b]])
            x_post, p_post = kk.joseph_update(kf.x, kf.P, z_arr, h, r)
        kf.x, kf.P = x_post, p_post
        kf.x_post, kf.P_post = x_post, p_post
        kk.wrap_state_yaw(kf.x)

    def _reopen_for(self, h_rows: np.ndarray, z: list) -> None:
        """Make the filter able to follow a measurement it has rejected too often (the gate reset
        above): the variance of the state each row of h_rows measures most (an angle, a rate, a
        position, or w for the accelerometer) grows by that row's squared prior innovation. Without
        this, a filter confident of a wrong estimate (P of a few hundredths of a degree against a
        15 degree error, as after a touchdown on a tilted vehicle) takes the accepted sample with a
        gain of about 1 % and the gate closes again."""
        kf = self.kf
        y = np.asarray(z) - h_rows @ kf.x
        p = kf.P.copy()
        for row, yi in zip(h_rows, y.tolist()):
            k = int(np.argmax(np.abs(row)))
            p[k, k] += yi * yi
        kf.P = p

    def converged(self, in_flight: bool) -> bool:
        """Health of the filter. Before take-off (the arming condition): position and attitude known to
        5 cm / 0.05 rad (1 sigma). In flight only divergence counts (a non-finite covariance, or a
        position sigma over 1 m), so that a telemetry gap is reported by the staleness watchdog as what
        it is. (One compiled call, :func:`kalman_kernels.covariance_converged`.) A filter that diverged
        (:meth:`_reinit`) is not converged in flight from then on: it was restarted, so that its estimates are
        finite again, but a divergence in flight is the failsafe's business (a time jump of the telemetry
        made one, and hidden it would have flown on, 1000 s ahead of its samples, into the ground)."""
        if in_flight and self.reinits:
            return False
        return bool(kk.covariance_converged(self.kf.P, bool(in_flight)))

    def estimate_at(self, t_us: int) -> Estimate:
        """The estimate propagated to t_us [us] by the model, without changing the filter (for a
        controller running ahead of a fusion horizon held back to reorder delayed samples). Each
        stretch uses the input in force then (the queued inputs of :meth:`set_actuators`)."""
        end_us = self.t_us + min(t_us - self.t_us, _MAX_EXTRAPOLATION_US)   # beyond it, telemetry is stale anyway
        if end_us <= self.t_us:
            return self.estimate()
        x = self.kf.x
        t, u, omega_r = self.t_us, self.u_applied, self.omega_r
        for t_in, u_in, om_in in self._inputs:
            if t_in >= end_us:
                break
            if t_in > t:
                x = self._extrapolate(x, t_in - t, u, omega_r)
                t = t_in
            u, omega_r = u_in, om_in
        x = self._extrapolate(x, end_us - t, u, omega_r)
        x[_YAW] = wrap_pi(x[_YAW])
        return self._estimate(x.tolist(), t_us)

    def _extrapolate(self, x: np.ndarray, dt_us: int, u_applied: tuple, omega_r: float) -> np.ndarray:
        """The state x propagated by the model over dt_us [us] with the given input (a new array)."""
        fb = self._cache.get((dt_us, self._landed))     # (F, B, Q) of a prediction over the same interval
        f, b = fb[:2] if fb is not None else self._transition(dt_us, self._landed)
        return f @ x + b @ self._model_input(x, u_applied, omega_r)

    def estimate(self) -> Estimate:
        """Current state estimate (at the filter time)."""
        return self._estimate(self.kf.x.tolist(), self.t_us)

    def _estimate(self, x: list, t_us: int) -> Estimate:
        """Estimate of a state vector (list) at t_us."""
        # positional, in Estimate's field order (t_us, pos_ned_m, vel_ned_m_s, accel_dist_ned_m_s2, euler_rad,
        # euler_rates_rad_s): keyword matching costs more than the rest of the call
        return _make_estimate(t_us, (x[6], x[9], x[12]), (x[7], x[10], x[13]), (x[8], x[11], x[14]),
                              (x[0], x[2], x[4]), (x[1], x[3], x[5]), self.thrust_scale)


def warm_up(est_cfg, vehicle) -> None:
    """Compile every kernel the estimator runs (:mod:`kalman_kernels`; or load them from numba's disk cache:
    about 17 s the first time after an install, 0.3 s afterwards), by building one
    estimator for ``est_cfg`` and ``vehicle`` (EstimatorConfig, VehicleConfig): a live companion does it
    before it waits for the autopilot, not when its first tick with telemetry makes the flight's estimator."""
    KalmanEstimator(est_cfg, vehicle)
