"""Companion safety: the pure failsafe state machine (see :mod:`flightctl.safety.failsafe`)."""

from flightctl.safety.failsafe import (EXIT, HANDBACK, LAND, NOMINAL, STATES, Failsafe, FailsafeConfig,
                                       FailsafeDecision, FailsafeInputs, FailsafeMemory, failsafe_step)

__all__ = ["EXIT", "HANDBACK", "LAND", "NOMINAL", "STATES", "Failsafe", "FailsafeConfig", "FailsafeDecision",
           "FailsafeInputs", "FailsafeMemory", "failsafe_step"]
