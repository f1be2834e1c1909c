"""Cheaper construction of the frozen per-tick records (``@dataclass(frozen=True, slots=True)``).

A frozen dataclass's generated ``__init__`` sets each field through ``object.__setattr__(self, name,
value)`` (its own ``__setattr__`` refuses), which looks the field's slot up by name every time. The
control tick builds several such records (the estimate, the tick, the failsafe's inputs and decision):
about 1 us each for ten fields, half of it that route. :func:`maker` returns a positional constructor
that sets the slots through their descriptors directly: the very same object (same fields, ``==``,
``hash``, ``repr``), still frozen afterwards, at about half the cost. Only for classes whose
``__init__`` does nothing else (no ``__post_init__``, no ``init=False`` field); every field is passed.
"""

from __future__ import annotations

import dataclasses


def maker(cls):
    """A function ``make(*fields)`` (every field, in declaration order) equivalent to ``cls(*fields)``
    for a frozen, slotted dataclass without ``__post_init__`` (see the module docstring).

    Raises
    ------
    TypeError
        If ``cls`` is not such a class (then its own constructor must be used).
    """
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type) and cls.__dataclass_params__.frozen
            and "__slots__" in cls.__dict__):
        raise TypeError(f"{cls!r} is not a frozen dataclass with slots")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has a __post_init__: use its constructor")
    fields = dataclasses.fields(cls)
    if any(not f.init for f in fields):
        raise TypeError(f"{cls.__name__} has init=False fields: use its constructor")
    names = [f.name for f in fields]
    ns = {"_new": object.__new__, "_cls": cls}
    for i, n in enumerate(names):
        ns[f"_set{i}"] = cls.__dict__[n].__set__          # the slot's member descriptor
    args = ", ".join(names)
    body = "".join(f"    _set{i}(o, {n})\n" for i, n in enumerate(names))
    exec(f"def make_{cls.__name__}({args}):\n    o = _new(_cls)\n{body}    return o\n", ns)   # noqa: S102
    make = ns[f"make_{cls.__name__}"]
    make.__doc__ = f"``{cls.__name__}({args})``, positional (:func:`flightctl.frozen.maker`)."
    return make
