"""The estimators' names, by what each one estimates from, and the old names still accepted.

* ``kf``: the paper's Kalman filters on the autopilot's attitude and position (:mod:`flightctl.estimation.kalman`).
* ``measured``: no filter, the controller on the latest *measurements* (the paper's configuration (a);
  :mod:`flightctl.estimation.measured`). The study's ``raw_sign`` and ``raw_sat`` configurations fly it.
* ``sensor_ekf``: an attitude EKF on the raw *sensors* (gyro, accelerometer, magnetometer) plus barometer
  (:mod:`flightctl.estimation.sensor_ekf`), for logs and autopilots that give no fused attitude.

Before 2026-12-24 ``measured`` was called ``none`` and ``sensor_ekf`` ``raw``, so that "raw" meant raw
measurements in one place and raw sensors in another. The old names are still accepted everywhere (scripts,
the API, and the meta files of recordings, which must still replay), as deprecated aliases.
"""

from __future__ import annotations

import warnings

KF, MEASURED, SENSOR_EKF = "kf", "measured", "sensor_ekf"
ESTIMATORS = (KF, MEASURED, SENSOR_EKF)
#: old name -> name
DEPRECATED = {"none": MEASURED, "raw": SENSOR_EKF}


def deprecation_message(old: str) -> str:
    """The one line that says an old estimator name was used, and what to write instead."""
    return f"estimator name {old!r} is deprecated: it is {DEPRECATED[old]!r} (the same estimator)"


def canonical(name: str, *, warn: bool = True) -> str:
    """The estimator's name for name, one of :data:`ESTIMATORS` or :data:`DEPRECATED`'s old names.

    An old name gives a FutureWarning (:func:`deprecation_message`) when warn is True; callers that say it
    themselves in one line (the CLI) or must not (a recording's meta file, which the user cannot change) pass
    warn=False.

    Raises
    ------
    ValueError
        If name is neither.
    """
    if name in DEPRECATED:
        if warn:
            warnings.warn(deprecation_message(name), FutureWarning, stacklevel=3)
        return DEPRECATED[name]
    if name not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {name!r}")
    return name
