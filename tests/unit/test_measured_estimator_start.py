"""The 'measured' estimator (formerly 'none') built on a measured start point is ready at once.

The companion rebuilds its flight core on the pad when the autopilot's local position has moved (PX4 SIH's
EKF2 height drifts at arming). With the measured estimator the new core used to read 'not converged' for the few
ticks until the next position sample was due (the fusion horizon holds the newest samples back), and the
failsafe's NOMINAL row landed the vehicle: `flightctl identify` on real PX4 ended in 'estimator not
converged'. A start point taken from a measured position is a position seen."""

from flightctl.config import load_config
from flightctl.core import FlightCore
from flightctl.estimation.measured import MeasuredEstimator


def test_measured_estimator_with_a_measured_start_is_converged_before_any_sample():
    assert MeasuredEstimator((1.0, 2.0, -0.1), 0.0, 0, start_measured=True).converged(in_flight=False)


def test_measured_estimator_on_the_profile_start_waits_for_a_position():
    assert not MeasuredEstimator((0.0, 0.0, 0.0), 0.0, 0).converged(in_flight=False)


def test_flight_core_on_a_live_vehicle_origin_is_ready_at_once():
    cfg = load_config()
    assert FlightCore(cfg, "measured", origin_ned_m=(0.06, -0.06, -0.2)).estimator.converged(in_flight=False)
    assert not FlightCore(cfg, "measured").estimator.converged(in_flight=False)
