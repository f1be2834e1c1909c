"""Each estimator is an Estimator (flightctl.estimation.protocols) and has exactly the capabilities its
module says: what the flight core and the session check with isinstance instead of probing attributes."""

from __future__ import annotations

import pytest

from flightctl.config import load_config
from flightctl.estimation.protocols import Estimator, Extrapolating, GroundModel, Predicting
from flightctl.session.flight import flight_core

CFG = load_config()


@pytest.mark.parametrize("name, predicts, extrapolates, ground", [
    ("kf", True, True, True), ("sensor_ekf", True, True, False), ("measured", False, False, False)])
def test_each_estimator_has_the_capabilities_it_says(name, predicts, extrapolates, ground):
    core = flight_core(CFG, name, None, "rates", [], (0.0, 0.0, 0.0), 0)
    est = core.estimator
    assert isinstance(est, Estimator)
    assert (isinstance(est, Predicting), isinstance(est, Extrapolating), isinstance(est, GroundModel)) == \
        (predicts, extrapolates, ground)
    assert core._predicts == predicts and core._extrapolates == extrapolates   # what the core then does
    assert est.late == 0 and est.duplicates == 0 and not any(est.rejected.values())


def test_an_object_without_the_methods_is_not_an_estimator():
    class NotOne:
        rejected, late, duplicates = {}, 0, 0

        def estimate(self):
            return None

    assert not isinstance(NotOne(), Estimator) and not isinstance(NotOne(), Predicting)
