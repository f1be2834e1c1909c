"""The flight session: every decision of a companion flight, with no I/O (docs/architecture.md).

:class:`~flightctl.session.flight.FlightSession` takes decoded events (``on_event``), runs the control tick at
the times it is given (``tick``) and flies the pre-flight and flight sequence as a generator of
:class:`~flightctl.session.options.Wait` and :class:`~flightctl.session.options.Send` steps (``flight``). The
drivers own the time and the link: :mod:`flightctl.companion` (a live link, lockstep, replay) and
:mod:`flightctl.simulate_mavlink` (the study's lockstep run).
"""
