"""How a flight session finds what to do with an event: the sample types, and a type's handler by its bases.

:class:`flightctl.session.flight.FlightSession` dispatches each decoded event by its exact type through two
tables (a sample's kind name, an event's handler); a type in neither (a subclass, or one nothing handles) is
resolved here once, as ``isinstance`` would, and cached in the table.
"""

from __future__ import annotations

from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample

_SAMPLES = (ImuSample, AttitudeSample, PositionSample, BaroSample, MagSample)
#: sample type -> its kind's name (FlightSession.last_t_us keys)
_SAMPLE_NAMES = {k: k.__name__ for k in _SAMPLES}
_UNRESOLVED, _SAMPLE = object(), object()


def _resolve_event_type(kind: type, handlers: dict):
    """The handler of an event type not in the tables (a subclass, or a type nothing handles), found as
    ``isinstance`` finds it (a sample first, then the handled types of ``handlers`` by the type's bases)
    and cached in ``handlers``; _SAMPLE for a sample type (the caller caches its name)."""
    if issubclass(kind, _SAMPLES):
        return _SAMPLE
    handler = None
    for base in kind.__mro__[1:]:
        if base in handlers:
            handler = handlers[base]
            break
    handlers[kind] = handler
    return handler
