"""When has the raw-sensor estimator lost its attitude in a tumble? A pure rule (a table, one step, no clock).

A crash or a flip can spin the vehicle past the gyro's range (a saturated gyro integrates the wrong angle),
or leave the filter's tilt far from the truth in some other way. Afterwards the filter would come back only
through its innovation gate's resets, slowly, with the altitude integrating the accelerometer along the wrong
tilt meanwhile (metres of sawtooth). Better to start again, as after a long IMU gap or an autopilot restart
(:meth:`flightctl.estimation.sensor_ekf.SensorEstimator._reinit`): tilt from the accelerometer, yaw from the
magnetometer, altitude from the barometer. The accelerometer measures gravity only when the vehicle is
(nearly) unaccelerated, so that is when the rule re-initialises.

The rule is evaluated once per gravity window of the estimator (a few tens of milliseconds of IMU samples):

==========================  ===========================================================  =================
row                         condition (in this order)                                    result
==========================  ===========================================================  =================
spin                        the fastest body rate in the window >= ``spin_rate_rad_s``   remember it
settled after a spin        a spin was seen, now every rate < ``calm_rate_rad_s`` and      re-initialise
                            | |f| - g | < ``static_dev_m_s2``
tilt lost                   the accelerometer's gravity direction is further than          re-initialise
                            ``tilt_error_rad`` from the estimate's, every rate <           once it lasted
                            ``calm_rate_rad_s`` and | |f| - g | < ``static_dev_m_s2``,     ``hold_s``
                            for ``hold_s``
otherwise                   --                                                            nothing (the tilt
                                                                                          timer restarts)
==========================  ===========================================================  =================

A spin by itself re-initialises nothing (a gyro within its range integrates a fast turn correctly, and while
it spins the accelerometer is no gravity reference); a tilt disagreement while the vehicle accelerates or turns
is what the gravity update's gate is for. In flight the specific force can be near g without being gravity (a
tilted vehicle braking while it sinks): log171 showed a 32 deg disagreement for half a second, 9 s before its
crash, with a good estimate; hence the 60 deg and the calm rates of the tilt row (at 60 deg, |f| near g would
need 17 m/s^2 of horizontal acceleration).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TumbleConfig", "TumbleState", "tumble_step"]


@dataclass(frozen=True, slots=True)
class TumbleConfig:
    """Thresholds of the tumble rule (module docstring).

    Attributes
    ----------
    spin_rate_rad_s : float
        A body rate this fast is a tumble's, near a gyro's range (the common 2000 deg/s is 34.9 rad/s;
        a multicopter flies at under 7 rad/s) [rad/s].
    calm_rate_rad_s : float
        Every body rate below this: the vehicle has stopped turning [rad/s].
    static_dev_m_s2 : float
        | |f| - g | below this: the specific force is gravity, the accelerometer gives the tilt [m/s^2].
    tilt_error_rad : float
        Tilt disagreement between the accelerometer and the estimate that means the tilt is lost [rad].
    hold_s : float
        How long the disagreement must last [s].
    """

    spin_rate_rad_s: float = 17.5      # 1000 deg/s
    calm_rate_rad_s: float = 0.5
    static_dev_m_s2: float = 1.0
    tilt_error_rad: float = 1.05       # 60 deg
    hold_s: float = 0.5


@dataclass(frozen=True, slots=True)
class TumbleState:
    """What the rule remembers: a spin since the last re-initialisation; when the tilt disagreement began
    [us] (None: not disagreeing)."""

    spun: bool = False
    disagree_since_us: int | None = None


def tumble_step(state: TumbleState, t_us: int, max_rate_rad_s: float, tilt_error_rad: float,
                accel_dev_m_s2: float, cfg: TumbleConfig = TumbleConfig()) -> tuple:
    """One evaluation of the tumble rule (module docstring) at the end of a gravity window.

    Parameters
    ----------
    state : TumbleState
    t_us : int
        Time of the window's end [us].
    max_rate_rad_s : float
        The largest body-rate magnitude |gyro| in the window [rad/s] (FRD).
    tilt_error_rad : float
        Angle between the window's mean specific force, rotated to NED with the estimated attitude, and NED up
        [rad] (0 when the estimate's tilt agrees with the accelerometer's).
    accel_dev_m_s2 : float
        | |mean specific force| - g | of the window [m/s^2].
    cfg : TumbleConfig

    Returns
    -------
    tuple
        (new TumbleState, reason: str or None). A reason means: re-initialise now; the state is then reset.
    """
    static = accel_dev_m_s2 < cfg.static_dev_m_s2           # (False for a NaN: never re-initialise on it)
    if max_rate_rad_s >= cfg.spin_rate_rad_s:
        return TumbleState(True, None), None
    if state.spun and max_rate_rad_s < cfg.calm_rate_rad_s and static:
        return TumbleState(), "tumble: spun past the gyro's range, now at rest"
    if static and max_rate_rad_s < cfg.calm_rate_rad_s and tilt_error_rad > cfg.tilt_error_rad:
        since = state.disagree_since_us if state.disagree_since_us is not None else t_us
        if t_us - since >= cfg.hold_s * 1e6:
            return TumbleState(), f"tumble: tilt {tilt_error_rad * 57.29577951308232:.0f} deg off the accelerometer"
        return TumbleState(state.spun, since), None
    return TumbleState(state.spun, None), None
