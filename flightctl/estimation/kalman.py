"""Kalman filters of the estimator (MODEL.md §8 and §13), built on filterpy.

Two linear filters run side by side, each a filterpy ``KalmanFilter`` whose matrices are block
diagonal (exactly equivalent to one small filter per axis, at a third of the Python overhead):

* **attitude**, 6 states: (phi, phi_dot, theta, theta_dot, psi, psi_dot) [rad, rad/s]. The input is
  the design-model angular acceleration of MODEL.md §4 computed from the last *applied* U2..U4 and
  Omega_r; Q = sigma_u^2 B B^T per axis (paper Eqs. 34-39, corrected A#30-33). Measurements: the
  AHRS angles and the Euler rates W(eta) * gyro. Yaw is wrapped in the state and the innovation.
* **translational**, 9 states, per NED axis (position, velocity, unmodelled acceleration w)
  [m, m/s, m/s^2] (MODEL.md §13 item 2). It predicts with the applied thrust along the estimated
  attitude plus gravity and the model's linear drag; w is a random walk. The accelerometer, rotated
  to NED, is a measurement of a = a_drag v + u + w (H row (0, a_i, 1)); the position fix and the
  barometer measure position. On the pad (estimated height ~0, thrust below weight) the ground
  reaction is part of the model, so the input is zero.

Multi-rate: :meth:`KalmanEstimator.process` takes samples in any order, sorts them by timestamp,
predicts both filters to each distinct timestamp, then applies every sample of that time in one
stacked update per filter. Innovation gating: each sensor group's normalised innovation squared
(NIS, with the prior innovation covariance) must stay below gate_sigma^2 * dof; a failing group is
dropped from the update and counted in :attr:`KalmanEstimator.rejected`. After 10 consecutive
rejections of one sensor the next sample is accepted ungated (counted in ``gate_resets``), so a
filter that has drifted (for example through a touchdown it did not model) cannot lock its own
measurements out.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
from filterpy.kalman import KalmanFilter

from flightctl.control.smc import DesignModel
from flightctl.estimation.linalg import discretize
from flightctl.frames import body_rates_to_euler_rates, rotation_body_to_ned, wrap_pi
from flightctl.types import AttitudeSample, BaroSample, Estimate, ImuSample, PositionSample

_LP_ALPHA = 0.1  # low-pass of the measured upward acceleration per IMU sample (~50 ms at 200 Hz)
_LIFTOFF_FRACTION = 0.5
_LIFTOFF_MIN_ACCEL_M_S2 = 0.3  # below this predicted climb acceleration the ratio test is noise
_LIFTOFF_HEIGHT_M = 0.1
_LIFTOFF_VEL_STD_M_S = 0.1
_GROUND_TAU_S = 0.02  # on the ground the velocity estimate decays to zero with this time constant
_TOUCHDOWN_HEIGHT_M = 0.02
_GATE_RESET_COUNT = 10  # consecutive rejections of one sensor after which it is accepted again
_KIND_ORDER = {ImuSample: 0, AttitudeSample: 1, PositionSample: 2, BaroSample: 3}


class KalmanEstimator:
    """Multi-rate, gated Kalman estimator (see module docstring).

    Parameters
    ----------
    est_cfg : EstimatorConfig (params/estimator.yaml).
    vehicle : nominal VehicleConfig (mass, inertia, drag, gravity).
    start_ned_m : known start position [m, NED]; yaw0_rad : known start heading [rad].
    t0_us : filter time of the initial state [us].
    """

    def __init__(self, est_cfg, vehicle, start_ned_m=(0.0, 0.0, 0.0), yaw0_rad: float = 0.0, t0_us: int = 0) -> None:
        self.cfg = est_cfg
        self.model = DesignModel.from_vehicle(vehicle)
        self.m = vehicle.mass_kg
        self.g = vehicle.gravity_m_s2
        self.drag = (self.model.a9, self.model.a10, self.model.a11)
        self.gate2 = est_cfg.gate_sigma ** 2
        self.t_us = t0_us
        self.u_applied = (self.m * self.g, 0.0, 0.0, 0.0)
        self.omega_r = 0.0
        self.rejected: Counter = Counter()
        self.gate_resets: Counter = Counter()
        self._consecutive: Counter = Counter()
        self.late = 0
        self._landed = start_ned_m[2] >= -_TOUCHDOWN_HEIGHT_M
        self._a_up_lp = 0.0
        self._cache: dict = {}

        ta = est_cfg.attitude
        self.att = KalmanFilter(dim_x=6, dim_z=6, dim_u=3)
        x = np.zeros(6)
        x[4] = wrap_pi(yaw0_rad)
        self.att.x = x
        p0 = np.array(ta.initial_std, dtype=float) ** 2
        self.att.P = np.diag(np.tile(p0, 3))
        self._att_r = {"angle": ta.angle_meas_std_rad ** 2, "rate": ta.rate_meas_std_rad_s ** 2}

        tt = est_cfg.translational
        self.trn = KalmanFilter(dim_x=9, dim_z=3, dim_u=3)
        x = np.zeros(9)
        x[0::3] = start_ned_m
        self.trn.x = x
        p0 = np.array(tt.initial_std, dtype=float) ** 2
        self.trn.P = np.diag(np.tile(p0, 3))
        self._trn_r = {"accel": tt.accel_meas_std_m_s2 ** 2, "position": tt.position_meas_std_m ** 2,
                       "baro": tt.baro_meas_std_m ** 2}

    # ----------------------------------------------------------------- model matrices
    def _matrices(self, dt_us: int, landed: bool) -> tuple:
        """(F_att, B_att, Q_att, F_trn, B_trn, Q_trn) for a prediction of dt_us, cached.

        On the ground the translational model is held: velocity decays to zero and w does not
        drive it (the ground reaction balances every force).
        """
        mats = self._cache.get((dt_us, landed))
        if mats is not None:
            return mats
        dt = dt_us * 1e-6
        f2 = np.array([[1.0, dt], [0.0, 1.0]])
        b2 = np.array([[0.5 * dt * dt], [dt]])
        q2 = self.cfg.attitude.angular_accel_noise_rad_s2 ** 2 * (b2 @ b2.T)
        fa, ba, qa = np.zeros((6, 6)), np.zeros((6, 3)), np.zeros((6, 6))
        tt = self.cfg.translational
        ft, bt, qt = np.zeros((9, 9)), np.zeros((9, 3)), np.zeros((9, 9))
        g = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        for i in range(3):
            s2 = slice(2 * i, 2 * i + 2)
            fa[s2, s2], ba[s2, i:i + 1], qa[s2, s2] = f2, b2, q2
            qc = np.diag([tt.accel_noise_m_s2 ** 2, tt.w_rate_noise_m_s3[i] ** 2])
            if landed:
                a = np.array([[0.0, 1.0, 0.0], [0.0, -1.0 / _GROUND_TAU_S, 0.0], [0.0, 0.0, 0.0]])
            else:
                a = np.array([[0.0, 1.0, 0.0], [0.0, self.drag[i], 1.0], [0.0, 0.0, 0.0]])
            f, b, q = discretize(a, np.array([[0.0], [1.0], [0.0]]), g, qc, dt)
            s3 = slice(3 * i, 3 * i + 3)
            ft[s3, s3], bt[s3, i:i + 1], qt[s3, s3] = f, b, q
        mats = (fa, ba, qa, ft, bt, qt)
        if len(self._cache) < 64:
            self._cache[(dt_us, landed)] = mats
        return mats

    # ----------------------------------------------------------------- interface
    def set_actuators(self, u_applied: tuple, omega_r_rad_s: float) -> None:
        """Latest applied (U1 [N], U2..U4 [N m]) and Omega_r [rad/s], the filters' model inputs."""
        self.u_applied = tuple(u_applied)
        self.omega_r = omega_r_rad_s

    def landed(self) -> bool:
        """True while the estimator holds the vehicle on the ground (see :meth:`_update_landed`)."""
        return self._landed

    def _update_landed(self, a_up_meas_m_s2: float) -> None:
        """Ground-contact state of the model, from thrust, height and the measured acceleration.

        On the ground the ground reaction balances the forces, so the model input is zero and the
        accelerometer says nothing about w. Lift-off is declared when the thrust exceeds the
        nominal weight and the low-passed measured upward acceleration reaches half of what the
        model predicts, once that prediction exceeds 0.3 m/s^2 (or the height estimate exceeds 0.1 m): thrust alone cannot tell a
        heavier-than-modelled vehicle still on the pad from one climbing. Touchdown
        is declared when the height estimate is within 2 cm of the ground and the thrust is below
        the (nominal) weight.
        """
        self._a_up_lp += _LP_ALPHA * (a_up_meas_m_s2 - self._a_up_lp)
        x = self.att.x
        up = self.u_applied[0] * math.cos(x[0]) * math.cos(x[2])
        h = -self.trn.x[6]
        if self._landed:
            predicted = up / self.m - self.g
            if (predicted > _LIFTOFF_MIN_ACCEL_M_S2 and self._a_up_lp > _LIFTOFF_FRACTION * predicted) or h > _LIFTOFF_HEIGHT_M:
                self._landed = False
                self._reopen_after_liftoff()
        elif h < _TOUCHDOWN_HEIGHT_M and up < self.m * self.g:
            self._landed = True

    def _reopen_after_liftoff(self) -> None:
        """At lift-off the velocity and w become uncertain again: the detection lags the real
        lift-off, and nothing on the pad said what w is in flight (e.g. a heavier vehicle)."""
        p = self.trn.P
        w0 = self.cfg.translational.initial_std[2] ** 2
        for i in range(3):
            v, w = 3 * i + 1, 3 * i + 2
            p[v, :] = p[:, v] = 0.0
            p[w, :] = p[:, w] = 0.0
            p[v, v] = _LIFTOFF_VEL_STD_M_S ** 2
            p[w, w] = w0

    def predict_to(self, t_us: int) -> None:
        """Propagate both filters to t_us [us] with the current inputs (no-op if not later)."""
        dt_us = t_us - self.t_us
        if dt_us <= 0:
            return
        fa, ba, qa, ft, bt, qt = self._matrices(dt_us, self._landed)
        xa = self.att.x
        u = self.model.angular_accel((xa[1], xa[3], xa[5]), self.u_applied[1:], self.omega_r)
        self.att.predict(u=np.array(u), B=ba, F=fa, Q=qa)
        self.att.x[4] = wrap_pi(self.att.x[4])
        self.trn.predict(u=np.array(self._thrust_gravity_accel()), B=bt, F=ft, Q=qt)
        self.t_us = t_us

    def _thrust_gravity_accel(self) -> tuple:
        """Model acceleration from thrust along the estimated attitude plus gravity (NED) [m/s^2]."""
        if self.landed():
            return (0.0, 0.0, 0.0)
        x = self.att.x
        r = rotation_body_to_ned(x[0], x[2], x[4])
        k = self.u_applied[0] / self.m
        return (-k * r[0][2], -k * r[1][2], -k * r[2][2] + self.g)

    def process(self, samples) -> None:
        """Apply samples (any order): sort by timestamp, predict, stacked gated updates."""
        if not samples:
            return
        ordered = sorted(samples, key=lambda s: (s.t_us, _KIND_ORDER[type(s)]))
        i = 0
        while i < len(ordered):
            t = ordered[i].t_us
            j = i
            while j < len(ordered) and ordered[j].t_us == t:
                j += 1
            group = ordered[i:j]
            i = j
            if t < self.t_us:
                self.late += len(group)
                continue
            self.predict_to(t)
            self._update_group(group)

    def _update_group(self, group) -> None:
        att_rows, trn_rows = [], []
        imu = None
        for s in group:
            if isinstance(s, ImuSample):
                imu = s
            elif isinstance(s, AttitudeSample):
                xa = self.att.x
                ang = s.euler_rad
                att_rows.append(("angle", (ang[0], ang[1], xa[4] + wrap_pi(ang[2] - xa[4])), (0, 2, 4)))
            elif isinstance(s, PositionSample):
                trn_rows.append(("position", (s.north_m, s.east_m), ((0, 0), (3, 0))))
            elif isinstance(s, BaroSample):
                trn_rows.append(("baro", (-s.alt_m,), ((6, 0),)))
        if imu is not None:
            xa = self.att.x
            p, q, r = imu.gyro_frd_rad_s
            att_rows.append(("rate", body_rates_to_euler_rates(xa[0], xa[2], p, q, r), (1, 3, 5)))
        if att_rows:
            self._gated_update(self.att, att_rows, self._att_r, wrap_yaw=True)
        if imu is not None:
            xa = self.att.x
            rm = rotation_body_to_ned(xa[0], xa[2], xa[4])
            f = imu.accel_frd_m_s2
            u = self._thrust_gravity_accel()
            a_meas = tuple(rm[k][0] * f[0] + rm[k][1] * f[1] + rm[k][2] * f[2] for k in range(3))
            z = (a_meas[0] - u[0], a_meas[1] - u[1], a_meas[2] + self.g - u[2])
            self._update_landed(-(a_meas[2] + self.g))
            if not self.landed():
                trn_rows.insert(0, ("accel", z, None))
        if trn_rows:
            self._gated_update(self.trn, trn_rows, self._trn_r, wrap_yaw=False)

    def _h_rows(self, name, spec, dim_x):
        """Rows of H for one sensor group."""
        if name == "accel":
            rows = np.zeros((3, dim_x))
            for i in range(3):
                rows[i, 3 * i + 1] = self.drag[i]
                rows[i, 3 * i + 2] = 1.0
            return rows
        idx = spec if name in ("angle", "rate") else tuple(k for k, _ in spec)
        rows = np.zeros((len(idx), dim_x))
        for r, k in enumerate(idx):
            rows[r, k] = 1.0
        return rows

    def _stack(self, kf, rows, rdiag):
        key = (id(kf),) + tuple(name for name, _, _ in rows)
        hr = self._cache.get(key)
        if hr is None:
            hs, rs, groups, start = [], [], [], 0
            for name, z, spec in rows:
                h = self._h_rows(name, spec, kf.dim_x)
                hs.append(h)
                rs.extend([rdiag[name]] * h.shape[0])
                groups.append((name, start, start + h.shape[0]))
                start += h.shape[0]
            hr = (np.vstack(hs), np.diag(rs), groups)
            self._cache[key] = hr
        return hr

    def _gated_update(self, kf, rows, rdiag, wrap_yaw: bool) -> None:
        h, r, groups = self._stack(kf, rows, rdiag)
        z = np.array([v for _, zz, _ in rows for v in zz])
        x0, p0 = kf.x.copy(), kf.P.copy()
        kf.update(z, R=r, H=h)
        y, si = kf.y, kf.SI
        bad = []
        # Cheap test first: the stacked NIS bounds the gate of every group jointly; only when it
        # fails, or a sensor is due its ungated recovery, are the groups examined one by one.
        joint_ok = float(y @ si @ y) <= self.gate2 * len(y) and len(groups) == 1
        if not joint_ok or any(self._consecutive[name] for name, _, _ in groups):
            for name, a, b in groups:
                if self._consecutive[name] >= _GATE_RESET_COUNT:
                    # A sensor rejected this many times in a row means the estimate, not the
                    # sensor, has gone wrong (e.g. after touchdown): accept it and let the filter
                    # recover.
                    self._consecutive[name] = 0
                    self.gate_resets[name] += 1
                    continue
                yy = y[a:b]
                s_blk = kf.S[a:b, a:b]
                nis = float(yy @ np.linalg.solve(s_blk, yy)) if b - a > 1 else float(yy[0] ** 2 / s_blk[0, 0])
                if nis > self.gate2 * (b - a):
                    bad.append(name)
                    self._consecutive[name] += 1
                else:
                    self._consecutive[name] = 0
        if bad:
            for name in bad:
                self.rejected[name] += 1
            kf.x, kf.P = x0, p0
            keep = [row for row in rows if row[0] not in bad]
            if keep:
                h, r, _ = self._stack(kf, keep, rdiag)
                kf.update(np.array([v for _, zz, _ in keep for v in zz]), R=r, H=h)
        if wrap_yaw:
            kf.x[4] = wrap_pi(kf.x[4])

    def estimate(self) -> Estimate:
        """Current state estimate (at the filter time)."""
        a, t = self.att.x, self.trn.x
        return Estimate(
            t_us=self.t_us,
            pos_ned_m=(float(t[0]), float(t[3]), float(t[6])),
            vel_ned_m_s=(float(t[1]), float(t[4]), float(t[7])),
            accel_dist_ned_m_s2=(float(t[2]), float(t[5]), float(t[8])),
            euler_rad=(float(a[0]), float(a[2]), float(a[4])),
            euler_rates_rad_s=(float(a[1]), float(a[3]), float(a[5])),
        )
