"""``flightctl identify``: learn the vehicle. :mod:`.fit` (the measurement maths, pure), :mod:`.plan`
(the flight as functions of time and state), :mod:`.runner` (the setpoint source on the companion's
flight sequence, and the analysis), :mod:`.cli` (the subcommand)."""
