"""What the flight core and the session need of an estimator, as small typed Protocols (no attribute probes).

Every estimator (:class:`~flightctl.estimation.kalman.KalmanEstimator` 'kf',
:class:`~flightctl.estimation.sensor_ekf.SensorEstimator` 'sensor_ekf',
:class:`~flightctl.estimation.measured.MeasuredEstimator` 'measured') is an :class:`Estimator`. Some can do
more, and say so by having the methods of a capability Protocol, checked once with ``isinstance``:

* :class:`Predicting`: propagates itself to a time between samples (``predict_to``): kf, sensor_ekf;
* :class:`Extrapolating`: gives its estimate at a time after its last sample (``estimate_at``): kf,
  sensor_ekf;
* :class:`GroundModel`: holds the vehicle on a ground model until told or until it sees the lift-off itself
  (``declare_airborne``): kf.

Times are microseconds of the autopilot's clock; estimates are :class:`flightctl.types.Estimate` (NED, FRD).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from flightctl.types import Estimate


@runtime_checkable
class Estimator(Protocol):
    """Every estimator: it takes samples, gives an estimate, judges its own convergence and counts what it
    refused (``rejected``: by sample kind; ``late``: samples older than its state; ``duplicates``: samples
    it had already taken)."""

    rejected: dict
    late: int
    duplicates: int

    def process(self, samples) -> None: ...

    def estimate(self) -> Estimate: ...

    def converged(self, in_flight: bool) -> bool: ...


@runtime_checkable
class Predicting(Protocol):
    """An estimator that propagates its state to ``t_us`` [us] with no sample there."""

    def predict_to(self, t_us: int) -> None: ...


@runtime_checkable
class Extrapolating(Protocol):
    """An estimator that gives its estimate at ``t_us`` [us], after its last sample."""

    def estimate_at(self, t_us: int) -> Estimate: ...


@runtime_checkable
class GroundModel(Protocol):
    """An estimator with a ground model: ``declare_airborne()`` tells it the vehicle has left the pad (True
    when that changed its state)."""

    def declare_airborne(self) -> bool: ...
