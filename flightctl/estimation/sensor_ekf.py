"""Estimator on raw sensors: attitude error-state EKF, altitude KF and horizontal KF, on filterpy.

:class:`SensorEstimator` uses the gyro, accelerometer, magnetometer, barometer and (when present) a
horizontal position fix. It never uses :class:`~flightctl.types.AttitudeSample`, the autopilot's own
attitude estimate. Frames: NED world, FRD body, ZYX Euler angles; units SI (see :mod:`flightctl.frames`).

Attitude: error-state (multiplicative) EKF
------------------------------------------
*Nominal state*: the unit quaternion q (FRD body -> NED) and the gyro bias b [rad/s, FRD], held (with
the rotation matrix, the altitude and north/east states and the lazily accumulated covariance terms) in
one float64 array that small numba kernels update in place (:mod:`flightctl.estimation.sensor_kernels`:
the same float operations, in the same order, as the Python code they replaced). At every IMU sample q is integrated exactly over the sample's interval with the
bias-corrected rate w = gyro - b (q <- q (x) exp(w dt / 2)); the sample's rate is taken as the mean
over the interval that ends at its timestamp (PX4's delta-angle convention).

*Error state* (a filterpy ``KalmanFilter``, 6 states): dtheta = (dN, dE, dD) [rad], the small
rotation *in the NED frame* with R_true = exp([dtheta x]) R, and db = b_true - b [rad/s]. The filter is
extended in the error-state sense: the nominal state carries the nonlinearity and is relinearised at
every injection, while the error state's own models are linear with constant Jacobians (F_k below,
the gravity update's H), which is why filterpy's linear ``KalmanFilter`` is the exact filter for it
(its ``inv`` is a closed-form 2x2 inverse: scipy's general one cost more than the rest of the update). Its
dynamics, dtheta_dot = -R db - R n_g, db_dot = n_b, give per IMU step F_k = [[I, -R_k dt_k], [0, I]].
Why this formulation: (1) a quaternion has no gimbal lock and integrates exactly with a few floats;
(2) with the error expressed in NED, F_k products compose by *adding* the -R_k dt_k blocks, so the
covariance can be propagated exactly over any number of IMU samples in one filterpy ``predict``
with M = -sum(R_k dt_k) and the accumulated Q (lazily, just before an update or a covariance query).
The state is thus predicted at every IMU sample while the 6x6 covariance arithmetic runs only at the
update rate -- this is what kept the estimator near 13 us per IMU sample in pure Python (the 248 Hz
PX4 log of docs/replay.md, gravity and heading updates included; under 10 us with the kernels). (3) In NED,
dD *is* the yaw error and (dN, dE) the tilt error, so the gravity update cannot see yaw and the
heading update can be kept off the tilt exactly. After each update the error is injected into the
nominal state (q <- exp(dtheta) (x) q, b <- b + db) and reset to zero.

Process noise: gyro white noise density ``gyro_noise_rad_s`` (angle random walk; Q_theta =
sigma_g^2 T I) and bias random walk ``gyro_bias_rw_rad_s2`` (Q_b = sigma_b^2 T I, with its small
T/2 M and T/3 M M^T coupling terms).

*Gravity update* (every ``accel_update_every`` IMU samples): the mean of the specific force rotated
to NED with the nominal attitude over the window, u = mean(R f) / |mean(R f)|, should be (0, 0, -1).
The tilt error that rotates u onto (0, 0, -1) is a direct, exact measurement of (dN, dE): the 2-D
measurement z = (u_N, u_E) * angle / sin(angle) with H = [[0, 1, 0, 0, 0, 0], [-1, 0, 0, 0, 0, 0]]
(small errors: u_N = dE, u_E = -dN). Averaging in NED is immune to the rotation during the window.
Its sigma ``accel_dir_std`` is inflated by (1 + | |f| - g | / accel_inflation_m_s2) when the vehicle
accelerates, and the update is skipped (counted in ``accel_skipped``) beyond ``accel_skip_m_s2``.

*Heading update* (magnetometer, at most every ``mag_min_interval_s``): the field rotated to NED with
the nominal attitude has horizontal direction atan2(m_E, m_N), which should equal the declination;
the difference is the yaw error dD (H = e_3). The gain rows of dN and dE are set to zero (the
covariance is updated with the Joseph form, valid for any gain), so a magnetometer can never tilt
roll or pitch; it still corrects the gyro biases through their correlation with yaw. Without a
magnetometer yaw integrates the gyro from ``yaw0_rad``. Roll and pitch are initialised from the
first accelerometer sample, yaw from the first magnetometer sample.

Altitude and horizontal position
--------------------------------
*Altitude* (filterpy ``KalmanFilter``, error state of (down position [m], down velocity [m/s],
vertical accelerometer bias b_a [m/s^2])): predicted at every IMU sample with the accelerometer
rotated to NED with the EKF attitude plus gravity, a_D = (R f)_D + g - b_a; white acceleration noise
``vert_accel_noise_m_s2`` and bias random walk ``vert_accel_bias_rw_m_s3``. The model is linear and
time invariant, so F(T) and Q(T) over the accumulated interval (closed form) are exact. Updated by
the barometer, down = -alt_m (``baro_std_m``).

*North/east* are not observable from IMU and barometer: a constant-velocity filter per axis
(filterpy ``KalmanFilter``, states (N, vN, E, vE), white acceleration ``horiz_accel_noise_m_s2``)
fuses :class:`~flightctl.types.PositionSample` fixes; without fixes it holds the start position with
a growing covariance.

Robustness
----------
Innovation gating: a measurement whose normalised innovation squared (NIS, with the prior
innovation covariance) exceeds gate_sigma^2 per degree of freedom is dropped and counted in
``rejected[name]`` (names 'accel', 'mag', 'baro', 'position'). After ``gate_reset_count`` consecutive
rejections of one sensor the next sample is fused ungated with the measured states' variances
opened by the squared innovation (counted in ``gate_resets``), so the filter cannot lock itself out.
Non-finite samples are rejected and counted ('imu', 'mag', 'baro', 'position'); samples older than the
filter time are dropped and counted in ``late``. An IMU interval longer than ``max_imu_gap_s`` (or a
``predict_to`` beyond it) is not integrated: the attitude is held, the altitude and position coast
on their velocity, the covariances grow with the elapsed time, and the gap is counted in ``gaps``.

Limits: the gravity update assumes the mean specific force is gravity; a sustained horizontal
acceleration (which leaves |f| near g) biases the tilt towards it, which only the gate and the noise
weighting limit (no velocity aiding). The heading update needs a calibrated magnetometer free of
motor interference, and its tilt compensation uses the estimated roll/pitch. The altitude is the
barometer's (its datum, drift and prop-wash errors included), smoothed by the accelerometer. The
tilt-altitude coupling is neglected in the covariance (second order).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
from filterpy.kalman import KalmanFilter

from flightctl.estimation import sensor_kernels as sk
from flightctl.estimation.kalman_kernels import all_finite
from flightctl.estimation.tumble import TumbleConfig, TumbleState, tumble_step
from flightctl.frames import euler_to_quaternion, quaternion_to_euler, wrap_pi
from flightctl.frozen import maker
from flightctl.jit import JIT
from flightctl.types import AttitudeSample, BaroSample, Estimate, ImuSample, MagSample, PositionSample

_MAX_EXTRAPOLATION_US = 100_000     # estimate_at never extrapolates further than this [us]
#: an IMU gap at least this long [us] re-initialises the filters (:meth:`SensorEstimator._reinit`)
REINIT_GAP_US = 500_000
#: a sample this much older than the filter [us] is a restart of the autopilot's clock: re-initialise
RESTART_BACK_US = 1_000_000
#: after a re-initialisation the altitude follows the barometer for this long [us] (:meth:`_on_baro`)
REINIT_ALT_FOLLOW_US = 8_000_000
_ORDER = {ImuSample: 0, MagSample: 1, BaroSample: 2, PositionSample: 3, AttitudeSample: 4}
_PITCH_LIMIT = sk._PITCH_LIMIT      # Euler rates are singular at +-90 deg pitch (clamped off it)
_ZERO3 = (0.0, 0.0, 0.0)
_make_estimate = maker(Estimate)    # Estimate(...), positional, at half the cost (flightctl.frozen)
_H_ACC = np.array([[0.0, 1.0, 0.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
_H_BARO = np.array([[1.0, 0.0, 0.0]])
_H_POS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def _sort_key(s) -> tuple:
    return (s.t_us, _ORDER.get(type(s), 9))


def _estimate_of(t_us: int, e: tuple) -> Estimate:
    """The Estimate at t_us [us] of the 12 floats of :func:`flightctl.estimation.sensor_kernels.estimate`
    (Euler angles [rad], Euler rates [rad/s], NED position [m], NED velocity [m/s]); no disturbance."""
    if not JIT:                               # the kernel run by CPython reads numpy scalars: plain floats
        e = tuple(float(v) for v in e)
    # in field order (t_us, pos_ned_m, vel_ned_m_s, accel_dist_ned_m_s2, euler_rad, euler_rates_rad_s)
    return _make_estimate(t_us, e[6:9], e[9:12], _ZERO3, e[0:3], e[3:6], 1.0)


def _inv2(s: np.ndarray) -> np.ndarray:
    """Inverse of a 2x2 matrix in floats (the attitude filter's ``inv``: its innovation covariance is 2x2)."""
    (a, b), (c, d) = s.tolist()
    k = 1.0 / (a * d - b * c)
    return np.array(((d * k, -b * k), (-c * k, a * k)))


def _inv1(s: np.ndarray) -> np.ndarray:
    """Inverse of a 1x1 matrix (the altitude filter's ``inv``)."""
    return 1.0 / s


def _rotation(w: float, x: float, y: float, z: float) -> tuple:
    """Row-major FRD -> NED rotation matrix (9 floats) of a unit quaternion (w, x, y, z)."""
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


class SensorEstimator:
    """Raw-sensor estimator: attitude EKF + altitude KF + horizontal KF (see the module docstring).

    Parameters
    ----------
    ekf_cfg : SensorEkfConfig (params/estimator.yaml, section ``sensor_ekf``).
    start_ned_m : start position, NED [m]; held (north/east) until position fixes arrive.
    yaw0_rad : start heading [rad], used until the first magnetometer sample (or for good without one).
    t0_us : initial filter time [us] (the caller may also set ``t_us`` before the first process()).

    Attributes
    ----------
    t_us : filter time [us]. rejected : Counter, sensor name -> samples rejected by the innovation gate
    or as non-finite. gate_resets : Counter of ungated re-acceptances. late : samples older than the
    filter time, dropped. gaps : IMU intervals longer than max_imu_gap_s, not integrated.
    accel_skipped : gravity updates skipped because | |f| - g | was too large.
    att_kf, alt_kf, hor_kf : the filterpy filters of the error states (see :attr:`att_P` etc.).
    """

    def __init__(self, ekf_cfg, start_ned_m=(0.0, 0.0, 0.0), yaw0_rad: float = 0.0, t0_us: int = 0) -> None:
        c = self.cfg = ekf_cfg
        self.g = float(c.gravity_m_s2)
        self.t_us = int(t0_us)
        self.rejected: Counter = Counter()
        self.gate_resets: Counter = Counter()
        self._consecutive: Counter = Counter()
        self.late = 0
        self.duplicates = 0                    # (a repeated sample is fused again: none is counted here)
        self.gaps = 0
        self.reinits = 0                       # re-initialisations after a gap, a restart or a tumble
        self.tumbles = 0                       # ... of them after a tumble (flightctl.estimation.tumble)
        self.reinit_reason: str | None = None  # why the last re-initialisation after a tumble happened
        self._tumble = TumbleState()
        self._tumble_cfg = TumbleConfig()
        self._rate2_max = 0.0                  # the largest |gyro|^2 in the current gravity window [rad^2/s^2]
        self._alt_reinit = False               # the next barometer sample re-initialises the altitude
        self._alt_follow_until = None          # ... and the samples until then [us]
        self.accel_skipped = 0
        self._gate2 = c.gate_sigma ** 2
        self._gap_us = int(round(c.max_imu_gap_s * 1e6))
        self._mag_interval_us = int(round(c.mag_min_interval_s * 1e6))
        self._acc_every = int(c.accel_update_every)
        self._qg = c.gyro_noise_rad_s ** 2
        self._qb = c.gyro_bias_rw_rad_s2 ** 2
        self._qa = c.vert_accel_noise_m_s2 ** 2
        self._qab = c.vert_accel_bias_rw_m_s3 ** 2
        self._qh = c.horiz_accel_noise_m_s2 ** 2
        self._r_mag = c.mag_std_rad ** 2
        self._r_baro = c.baro_std_m ** 2
        self._r_pos = c.position_std_m ** 2
        self._R_baro = np.array([[self._r_baro]])             # the same R as matrices (built once)
        self._R_pos = np.eye(2) * self._r_pos
        self._bias_lim = c.gyro_bias_limit_rad_s

        # nominal states, the lazily propagated covariances' accumulated M = -sum(R dt) and intervals [s],
        # and the gravity window's sum: one float64 array (layout: flightctl.estimation.sensor_kernels),
        # updated in place by the compiled kernels; read through the properties _q, _r, _b, _alt, ...
        self._st = st = np.zeros(sk.SIZE)
        q = euler_to_quaternion(0.0, 0.0, wrap_pi(yaw0_rad))
        st[sk.Q:sk.Q + 4] = q
        st[sk.R:sk.R + 9] = _rotation(*q)
        n0, e0, d0 = (float(v) for v in start_ned_m)
        st[sk.ALT] = d0                        # down [m], down velocity [m/s], vertical accel bias [m/s^2]
        st[sk.HOR], st[sk.HOR + 2] = n0, e0    # north [m], vN [m/s], east [m], vE [m/s]
        # IMU bookkeeping: the last sample (its time is _t_imu), the gravity window's count, whether the tilt
        # is initialised (_tilt_init) and the constants imu_sample reads are in the state array
        st[sk.GRAV], st[sk.GAP_US], st[sk.ACC_EVERY] = self.g, self._gap_us, self._acc_every
        self._mag_init = False
        self._t_mag: int | None = None
        self._pos_seen = False

        self.att_kf = KalmanFilter(dim_x=6, dim_z=2)
        self.att_kf.inv = _inv2
        self.att_kf.x = np.zeros(6)
        self.att_kf.P = np.diag([c.initial_tilt_std_rad ** 2] * 2 + [c.initial_yaw_std_rad ** 2]
                                + [c.initial_gyro_bias_std_rad_s ** 2] * 3)
        self._f6 = np.eye(6)                   # F and Q of the attitude prediction, filled by the kernel
        self._q6 = np.zeros((6, 6))
        self._r_acc = np.eye(2)
        self.alt_kf = KalmanFilter(dim_x=3, dim_z=1)
        self.alt_kf.inv = _inv1
        self.alt_kf.x = np.zeros(3)
        self.alt_kf.P = np.diag([c.initial_pos_std_m ** 2, c.initial_vel_std_m_s ** 2,
                                 c.initial_accel_bias_std_m_s2 ** 2])
        self.hor_kf = KalmanFilter(dim_x=4, dim_z=2)
        self.hor_kf.inv = _inv2
        self.hor_kf.x = np.zeros(4)
        self.hor_kf.P = np.diag([c.initial_pos_std_m ** 2, c.initial_vel_std_m_s ** 2] * 2)
        self._p_finite = None                  # (att P, alt P, hor P, all finite) as last checked
        self._handlers = {ImuSample: self._on_imu, MagSample: self._on_mag, BaroSample: self._on_baro,
                          PositionSample: self._on_position}

    # ------------------------------------------------------------------------------ interface
    def set_actuators(self, u_applied, omega_r_rad_s, t_us=None) -> None:
        """No-op: the raw-sensor filters need no model input (kept for the estimator interface)."""

    def process(self, samples) -> None:
        """Fuse samples (ImuSample, MagSample, BaroSample, PositionSample; any order).

        They are sorted by t_us [us]; the filter is predicted to each and updated. AttitudeSample is
        ignored (it is the autopilot's estimate); samples older than the filter time count in ``late``.
        """
        if not samples:
            return
        if len(samples) > 1:
            prev = None
            for s in samples:                 # already in order (the usual case): no sort
                if prev is not None and (s.t_us < prev.t_us
                                         or (s.t_us == prev.t_us and _sort_key(s) < _sort_key(prev))):
                    samples = sorted(samples, key=_sort_key)
                    break
                prev = s
        handlers = self._handlers
        for s in samples:
            h = handlers.get(type(s))
            if h is None:
                continue
            if s.t_us < self.t_us:
                if self.t_us - s.t_us >= RESTART_BACK_US and type(s) is ImuSample:
                    self._restart(s.t_us)          # the autopilot's clock restarted: start again from it
                else:
                    self.late += 1
                    continue
            h(s)

    def predict_to(self, t_us: int) -> None:
        """Propagate to t_us [us] with the last IMU sample (no-op if t_us <= t_us of the filter).

        The last gyro/accelerometer values are integrated for at most max_imu_gap_s after their
        timestamp; beyond it the attitude is held and altitude/position coast on their velocity.
        """
        if t_us <= self.t_us:
            return
        if self._t_imu is not None:
            end = min(t_us, self._t_imu + self._gap_us)
            if end > self.t_us:
                self._propagate(end)
        if t_us > self.t_us:
            self._coast(t_us)

    def estimate(self) -> Estimate:
        """State at the filter time: NED position [m] and velocity [m/s], ZYX Euler angles [rad]
        (yaw in (-pi, pi]) and Euler rates [rad/s] from the bias-corrected gyro; no disturbance (zeros)."""
        return _estimate_of(self.t_us, sk.estimate_now(self._st))

    def estimate_at(self, t_us: int) -> Estimate:
        """The estimate extrapolated to t_us [us] (at most 100 ms ahead) with the last bias-corrected
        gyro and the last down acceleration, without changing the filter."""
        t = self.t_us
        if t_us <= t:
            return self.estimate()
        # (sensor_kernels.estimate_ahead: with the gyro while the last IMU sample is within the gap)
        return _estimate_of(t_us, sk.estimate_ahead(self._st, t_us - t, t, _MAX_EXTRAPOLATION_US))

    def converged(self, in_flight: bool) -> bool:
        """Filter health. Before flight (the arming condition): roll/pitch sigma < 0.05 rad (and yaw
        sigma once a magnetometer is fused) and altitude sigma below max(0.05 m, baro_std_m / 2) (a
        barometer of 0.3 m noise at 10 Hz settles near 0.09 m, so a fixed 5 cm would never arm). In
        flight: everything finite and the altitude sigma (and the north/east sigma, once position fixes
        are fused) < 1 m. Read-only: it uses the covariances at their last propagation (it does not
        flush them), so how often it is called never changes the filter.

        It runs at every control tick, while the covariances only change at the (lower) update rates:
        their finiteness is checked once per change (the filter marks each change; a covariance
        *replaced* from outside, ``att_kf.P = ...``, is noticed too, one changed in place is not)."""
        pa, pz, ph = self.att_kf.P, self.alt_kf.P, self.hor_kf.P
        c = self._p_finite
        if c is None or c[0] is not pa or c[1] is not pz or c[2] is not ph:
            # (np.isfinite(P).all() of each, compiled: flightctl.estimation.kalman_kernels.all_finite)
            c = self._p_finite = (pa, pz, ph, bool(all_finite(pa) and all_finite(pz) and all_finite(ph)))
        # q, b, the altitude and the north/east nominal states (their sum, in this order: sk.state_finite)
        if not (c[3] and sk.state_finite(self._st)):
            return False
        if in_flight:
            ok = pz[0, 0] < 1.0
            if self._pos_seen:
                ok = ok and ph[0, 0] < 1.0 and ph[2, 2] < 1.0
            return bool(ok)
        alt_sigma_max = max(0.05, 0.5 * self.cfg.baro_std_m)
        ok = self._tilt_init and max(pa[0, 0], pa[1, 1]) < 0.05 ** 2 and pz[0, 0] < alt_sigma_max ** 2
        if self._mag_init:
            ok = ok and pa[2, 2] < 0.05 ** 2
        return bool(ok)

    # ------------------------------------------------------------------------------ covariance views
    @property
    def att_P(self) -> np.ndarray:  # noqa: N802 (filter notation)
        """Covariance of (dN, dE, dD [rad], db [rad/s]) at the filter time (propagated on access)."""
        self._flush()
        return self.att_kf.P

    @property
    def alt_P(self) -> np.ndarray:  # noqa: N802
        """Covariance of (down [m], down velocity [m/s], vertical accel bias [m/s^2]) at the filter time."""
        self._flush()
        return self.alt_kf.P

    @property
    def hor_P(self) -> np.ndarray:  # noqa: N802
        """Covariance of (north [m], vN [m/s], east [m], vE [m/s]) at the filter time."""
        self._flush()
        return self.hor_kf.P

    @property
    def gyro_bias_rad_s(self) -> tuple:
        """Estimated gyro bias (FRD) [rad/s]."""
        return tuple(self._b)

    @property
    def accel_bias_down_m_s2(self) -> float:
        """Estimated vertical (down) accelerometer bias [m/s^2]."""
        return self._alt[2]

    # views of the state array (Python floats; the kernels write the array itself)
    @property
    def _q(self) -> tuple:
        """Nominal quaternion (w, x, y, z), FRD -> NED."""
        return tuple(self._st[sk.Q:sk.Q + 4].tolist())

    @property
    def _b(self) -> tuple:
        """Gyro bias [rad/s, FRD]."""
        return tuple(self._st[sk.B:sk.B + 3].tolist())

    @property
    def _alt(self) -> tuple:
        """Down [m], down velocity [m/s], vertical accelerometer bias [m/s^2]."""
        return tuple(self._st[sk.ALT:sk.ALT + 3].tolist())

    @property
    def _hor(self) -> tuple:
        """North [m], vN [m/s], east [m], vE [m/s]."""
        return tuple(self._st[sk.HOR:sk.HOR + 4].tolist())

    @property
    def _m(self) -> tuple:
        """Accumulated M = -sum(R dt) of the attitude covariance (row-major, 9 floats)."""
        return tuple(self._st[sk.M:sk.M + 9].tolist())

    @property
    def _t_imu(self) -> int | None:
        """Time of the last finite IMU sample [us] (None before the first), from the state array."""
        st = self._st
        return int(st[sk.T_IMU]) if st[sk.HAS_IMU] != 0.0 else None

    @property
    def _tilt_init(self) -> bool:
        """Roll and pitch have been initialised from the accelerometer (the state array's flag)."""
        return bool(self._st[sk.TILT] != 0.0)

    @property
    def _t_att(self) -> float:
        return float(self._st[sk.T_ATT])

    @property
    def _t_alt(self) -> float:
        return float(self._st[sk.T_ALT])

    @property
    def _t_hor(self) -> float:
        return float(self._st[sk.T_HOR])

    # ------------------------------------------------------------------------------ prediction
    def _propagate(self, t_end: int) -> None:
        """Integrate the nominal states from the filter time to t_end [us] with the last IMU sample and
        accumulate the covariance terms (:func:`flightctl.estimation.sensor_kernels.imu_hold`)."""
        sk.imu_hold(self._st, (t_end - self.t_us) * 1e-6)
        self.t_us = t_end

    def _coast(self, t_end: int) -> None:
        """Advance to t_end [us] without IMU data: attitude held, altitude/position on their velocity;
        the covariances grow with the elapsed time."""
        dt = (t_end - self.t_us) * 1e-6
        if dt <= 0.0:
            return
        if self._t_imu is None:               # the filters start at the first IMU sample
            self.t_us = t_end
            return
        sk.coast(self._st, dt)
        self.t_us = t_end

    def _flush(self) -> None:
        """Propagate the three covariances over their accumulated intervals (exact; see module doc)."""
        st = self._st
        if st[sk.T_ATT] > 0.0:
            self._flush_att()
        if st[sk.T_ALT] > 0.0:
            self._flush_alt()
        if st[sk.T_HOR] > 0.0:
            self._flush_hor()

    def _flush_att(self) -> None:
        """One filterpy predict of the attitude error over the accumulated interval T: F = [[I, M], [0, I]],
        Q = [[sg^2 T I + sb^2 T/3 M M^T, sb^2 T/2 M], [., sb^2 T I]] (M = -sum R dt), F and Q filled by
        :func:`flightctl.estimation.sensor_kernels.att_transition` (on 6x6 matrices numpy's per-call
        overhead, not the arithmetic, is what costs), the product F P F^T + Q by filterpy."""
        sk.att_transition(self._st, self._f6, self._q6, self._qg, self._qb)
        self.att_kf.predict(F=self._f6, Q=self._q6)
        self._p_finite = None

    def _flush_alt(self) -> None:
        """One filterpy predict of the altitude error over T: exact F(T), Q(T) of the LTI model."""
        t = float(self._st[sk.T_ALT])
        t2, t3 = t * t, t * t * t
        qa, qb = self._qa, self._qab
        f = np.array([[1.0, t, -0.5 * t2], [0.0, 1.0, -t], [0.0, 0.0, 1.0]])
        q = np.array([[qa * t3 / 3.0 + qb * t2 * t3 / 20.0, qa * t2 / 2.0 + qb * t2 * t2 / 8.0, -qb * t3 / 6.0],
                      [qa * t2 / 2.0 + qb * t2 * t2 / 8.0, qa * t + qb * t3 / 3.0, -qb * t2 / 2.0],
                      [-qb * t3 / 6.0, -qb * t2 / 2.0, qb * t]])
        self.alt_kf.predict(F=f, Q=q)
        self._st[sk.T_ALT] = 0.0
        self._p_finite = None

    def _flush_hor(self) -> None:
        """One filterpy predict of the north/east constant-velocity error over T (exact)."""
        t = float(self._st[sk.T_HOR])
        qh = self._qh
        f = np.array([[1.0, t, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, t], [0.0, 0.0, 0.0, 1.0]])
        a, b, c = qh * t * t * t / 3.0, qh * t * t / 2.0, qh * t
        q = np.array([[a, b, 0.0, 0.0], [b, c, 0.0, 0.0], [0.0, 0.0, a, b], [0.0, 0.0, b, c]])
        self.hor_kf.predict(F=f, Q=q)
        self._st[sk.T_HOR] = 0.0
        self._p_finite = None

    # ------------------------------------------------------------------------------ sample handlers
    def _on_imu(self, s: ImuSample) -> None:
        """Integrate one IMU sample over the interval ending at its timestamp; gravity update every N."""
        t = s.t_us
        g0, g1, g2 = s.gyro_frd_rad_s
        f0, f1, f2 = s.accel_frd_m_s2
        t_filter = self.t_us
        st = self._st
        t_prev = st[sk.T_IMU]
        # finite check, gap logic, propagation and gravity window in one call (sensor_kernels.imu_sample)
        flags = sk.imu_sample(st, t, t_filter, g0, g1, g2, f0, f1, f2)
        if flags:
            if flags & sk.IMU_REJECTED:
                self.rejected["imu"] += 1
                return
            if flags & sk.IMU_GAP:
                self.gaps += 1
                if t - t_prev >= REINIT_GAP_US:
                    self._reinit()
                    flags |= sk.IMU_INIT_TILT
        r2 = g0 * g0 + g1 * g1 + g2 * g2      # (the tumble rule's fastest rate of the window)
        if r2 > self._rate2_max:
            self._rate2_max = r2
        if t > t_filter:
            self.t_us = t
        if flags:
            if flags & sk.IMU_INIT_TILT:
                self._init_tilt(s.accel_frd_m_s2)
            elif flags & sk.IMU_GRAVITY:
                self._gravity_update()

    def _reinit(self, tumbled: bool = False) -> None:
        """Start the filters again after a long IMU gap, a restart or a tumble: roll and pitch from the next
        accelerometer sample, yaw from the next magnetometer sample, the altitude filter from the next
        barometer sample, each with its initial variance (the gyro bias is kept: it changes slowly).
        Integrating on from a stale state took 10-20 s to come back, and the altitude's gate resets made
        a sawtooth of 3-4 m teeth meanwhile. After a tumble (``tumbled``) the vertical accelerometer bias
        starts again too: it is held in NED, and a body-frame bias changes sign there when the vehicle ends
        upside down (log171's crash: the altitude drifted 2 m in 5 s after the barometer phase)."""
        c, st = self.cfg, self._st
        self.reinits += 1
        self._tumble = TumbleState()
        if tumbled:
            self._flush_alt()
            st[sk.ALT + 2] = 0.0
            p = self.alt_kf.P
            p[2, :] = 0.0
            p[:, 2] = 0.0
            p[2, 2] = c.initial_accel_bias_std_m_s2 ** 2
        st[sk.TILT] = 0.0
        self._mag_init = False
        self._t_mag = None
        self._alt_reinit = True
        self._alt_follow_until = None
        self._flush_att()
        p = self.att_kf.P
        p[:3, :] = 0.0
        p[:, :3] = 0.0
        p[0, 0] = p[1, 1] = c.initial_tilt_std_rad ** 2
        p[2, 2] = c.initial_yaw_std_rad ** 2
        self.att_kf.x = np.zeros(6)
        self._p_finite = None
        self._consecutive.clear()

    def _restart(self, t_us: int) -> None:
        """The autopilot's clock went back (a reboot): the filters restart at t_us [us] (:meth:`_reinit`),
        the next IMU sample being taken as the first."""
        self._flush()
        self._st[sk.HAS_IMU] = 0.0
        self.t_us = int(t_us)
        self._reinit()

    def _init_tilt(self, f: tuple) -> None:
        """Roll and pitch from one specific-force sample (at rest (0, 0, -g) level); yaw kept."""
        fx, fy, fz = f
        if math.sqrt(fx * fx + fy * fy + fz * fz) < 0.5 * self.g:   # free fall: no gravity direction
            return
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.hypot(fy, fz))
        yaw = quaternion_to_euler(*self._q)[2]
        q = euler_to_quaternion(roll, pitch, yaw)
        self._st[sk.Q:sk.Q + 4] = q
        self._st[sk.R:sk.R + 9] = _rotation(*q)
        self._st[sk.TILT] = 1.0

    def _gravity_update(self) -> None:
        """Tilt update from the mean NED specific force of the last accel_update_every samples (the mean, its
        norm and | norm - g | computed by :func:`flightctl.estimation.sensor_kernels.imu_sample`)."""
        sn, se, sd, norm, dev = self._st[sk.WINDOW:sk.WINDOW + 5].tolist()
        # a tumble? (flightctl.estimation.tumble: the tilt from the accelerometer against the estimate's)
        tilt_err = math.atan2(math.hypot(sn, se), -sd) if norm > 0.0 else 0.0
        self._tumble, why = tumble_step(self._tumble, self.t_us, math.sqrt(self._rate2_max), tilt_err, dev,
                                        self._tumble_cfg)
        self._rate2_max = 0.0
        if why is not None:
            self.tumbles += 1
            self.reinit_reason = why
            self._reinit(tumbled=True)
            return
        if dev > self.cfg.accel_skip_m_s2 or norm <= 0.0:
            self.accel_skipped += 1
            return
        un, ue = sn / norm, se / norm
        sin_a = math.hypot(un, ue)
        if sin_a > 1e-9:                      # exact tilt error angle / sin(angle)
            k = math.atan2(sin_a, -sd / norm) / sin_a
            un, ue = un * k, ue * k
        sig = self.cfg.accel_dir_std * (1.0 + dev / self.cfg.accel_inflation_m_s2)
        r = sig * sig
        self._flush_att()
        kf = self.att_kf
        p = kf.P
        s00, s01, s11 = p[1, 1] + r, -p[1, 0], p[0, 0] + r
        det = s00 * s11 - s01 * s01
        nis = (s11 * un * un - 2.0 * s01 * un * ue + s00 * ue * ue) / det
        ok, reset = self._gate("accel", nis, 2)
        if not ok:
            return
        if reset:
            p[0, 0] += ue * ue
            p[1, 1] += un * un
        ra = self._r_acc
        ra[0, 0] = ra[1, 1] = r
        kf.update(np.array((un, ue)), R=ra, H=_H_ACC)
        self._inject_att(kf.x)

    def _on_mag(self, s: MagSample) -> None:
        """Heading update (yaw only) from the field direction; the first sample sets the yaw."""
        mx, my, mz = s.mag_frd_gauss
        if not math.isfinite(mx + my + mz):
            self.rejected["mag"] += 1
            return
        if not self._tilt_init:
            return
        t = s.t_us
        if self._mag_init and self._t_mag is not None and t - self._t_mag < self._mag_interval_us:
            return
        self.predict_to(t)
        r = self._st[sk.R:sk.R + 6].tolist()
        mn = r[0] * mx + r[1] * my + r[2] * mz
        me = r[3] * mx + r[4] * my + r[5] * mz
        hn = math.hypot(mn, me)
        if hn <= 1e-3 * math.sqrt(mx * mx + my * my + mz * mz):   # field (nearly) vertical: no heading
            return
        self._t_mag = t
        y = wrap_pi(self.cfg.declination_rad - math.atan2(me, mn))
        self._flush_att()
        kf = self.att_kf
        p = kf.P
        if not self._mag_init:                # first sample: take its heading, yaw uncorrelated
            self._mag_init = True
            self._rotate_ned(0.0, 0.0, y)
            p[2, :] = 0.0
            p[:, 2] = 0.0
            p[2, 2] = self._r_mag
            self._p_finite = None
            return
        ok, reset = self._gate("mag", y * y / (p[2, 2] + self._r_mag), 1)
        if not ok:
            return
        if reset:
            p[2, 2] += y * y
        # yaw only (the gains of dN, dE zeroed: never tilt roll/pitch), Joseph form for that gain
        kf.P, dx = sk.yaw_update(p, y, self._r_mag)
        self._inject_att(dx)

    def _on_baro(self, s: BaroSample) -> None:
        """Altitude update: down = -alt_m [m]."""
        alt = s.alt_m
        if not math.isfinite(alt):
            self.rejected["baro"] += 1
            return
        self.predict_to(s.t_us)
        self._flush_alt()
        kf = self.alt_kf
        st = self._st
        if self._alt_reinit:                  # after a gap or a restart: start from the barometer again, and
            # again at each sample for REINIT_ALT_FOLLOW_US: the accelerometer, rotated with a tilt that is still
            # converging (in flight it hardly shows the tilt), would integrate metres of error meanwhile
            if self._alt_follow_until is None:
                self._alt_follow_until = s.t_us + REINIT_ALT_FOLLOW_US
            self._alt_reinit = s.t_us < self._alt_follow_until
            if not self._alt_reinit:
                self._alt_follow_until = None
            c = self.cfg
            st[sk.ALT], st[sk.ALT + 1] = -alt, 0.0
            kf.P = np.diag([self._r_baro, c.initial_vel_std_m_s ** 2, float(kf.P[2, 2])])
            kf.x = np.zeros(3)
            self._p_finite = None
            return
        y = -alt - float(st[sk.ALT])
        ok, reset = self._gate("baro", y * y / (kf.P[0, 0] + self._r_baro), 1)
        if not ok:
            return
        if reset:
            kf.P[0, 0] += y * y
        kf.update(np.array((y,)), R=self._R_baro, H=_H_BARO)
        dx = kf.x.tolist()
        al = st[sk.ALT:sk.ALT + 3].tolist()
        st[sk.ALT:sk.ALT + 3] = (al[0] + dx[0], al[1] + dx[1], al[2] + dx[2])
        kf.x = np.zeros(3)

    def _on_position(self, s: PositionSample) -> None:
        """North/east update from a horizontal position fix [m]."""
        n, e = s.north_m, s.east_m
        if not math.isfinite(n + e):
            self.rejected["position"] += 1
            return
        self.predict_to(s.t_us)
        self._flush_hor()
        kf, st = self.hor_kf, self._st
        hr = st[sk.HOR:sk.HOR + 4].tolist()
        yn, ye = n - hr[0], e - hr[2]
        p = kf.P
        s00, s01, s11 = p[0, 0] + self._r_pos, p[0, 2], p[2, 2] + self._r_pos
        nis = (s11 * yn * yn - 2.0 * s01 * yn * ye + s00 * ye * ye) / (s00 * s11 - s01 * s01)
        ok, reset = self._gate("position", nis, 2)
        if not ok:
            return
        if reset:
            p[0, 0] += yn * yn
            p[2, 2] += ye * ye
        kf.update(np.array((yn, ye)), R=self._R_pos, H=_H_POS)
        dx = kf.x.tolist()
        st[sk.HOR:sk.HOR + 4] = (hr[0] + dx[0], hr[1] + dx[1], hr[2] + dx[2], hr[3] + dx[3])
        kf.x = np.zeros(4)
        self._pos_seen = True

    # ------------------------------------------------------------------------------ helpers
    def _gate(self, name: str, nis: float, dof: int) -> tuple:
        """(accept, reset) for one measurement of NIS ``nis`` with ``dof`` degrees of freedom."""
        if self._consecutive[name] >= self.cfg.gate_reset_count:
            self._consecutive[name] = 0
            self.gate_resets[name] += 1
            return True, True
        if not nis <= self._gate2 * dof:      # also catches a NaN NIS
            self.rejected[name] += 1
            self._consecutive[name] += 1
            return False, False
        self._consecutive[name] = 0
        return True, False

    def _inject_att(self, dx) -> None:
        """Move the attitude error estimate dx = (dtheta_NED [rad], db [rad/s]) into the nominal state
        (the bias clamped to +-gyro_bias_limit_rad_s; :func:`flightctl.estimation.sensor_kernels.inject`)."""
        sk.inject(self._st, np.ascontiguousarray(dx, dtype=float), self._bias_lim)
        self.att_kf.x = np.zeros(6)

    def _rotate_ned(self, tn: float, te: float, td: float) -> None:
        """q <- exp(dtheta) (x) q for a rotation vector dtheta = (tn, te, td) in NED [rad]."""
        sk.rotate_ned(self._st, tn, te, td)
