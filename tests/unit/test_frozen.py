"""flightctl.frozen.maker: the positional constructor of the frozen per-tick records builds the very
object the dataclass's own constructor builds, and refuses classes it cannot stand in for."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given
from hypothesis import strategies as st

from flightctl.core import Tick
from flightctl.frozen import maker
from flightctl.safety.failsafe import FailsafeDecision, FailsafeInputs, FailsafeMemory
from flightctl.types import Estimate

values = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=False),
                   st.text(max_size=8), st.tuples(st.floats(allow_nan=False), st.floats(allow_nan=False)))


def _same(a, b) -> None:
    assert type(a) is type(b)
    assert a == b and hash(a) == hash(b) and repr(a) == repr(b)
    for f in dataclasses.fields(a):
        assert getattr(a, f.name) is getattr(b, f.name)       # the same objects in every field


@pytest.mark.parametrize("cls", [FailsafeInputs, FailsafeDecision, FailsafeMemory, Tick, Estimate])
@given(data=st.data())
def test_maker_builds_the_same_object_as_the_constructor(cls, data):
    vals = [data.draw(values) for _ in dataclasses.fields(cls)]
    made = maker(cls)(*vals)
    _same(made, cls(*vals))
    with pytest.raises(dataclasses.FrozenInstanceError):      # still frozen
        setattr(made, dataclasses.fields(cls)[0].name, 1)


def test_maker_takes_every_field_positionally():
    make = maker(FailsafeMemory)
    with pytest.raises(TypeError):
        make("NOMINAL")                                       # no defaults: every field is passed
    _same(make("LAND", "x", 3, True, False, 4), FailsafeMemory("LAND", "x", 3, True, False, 4))


def test_maker_refuses_what_it_cannot_stand_in_for():
    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        a: int

        def __post_init__(self) -> None:
            if self.a < 0:
                raise ValueError("negative")

    @dataclasses.dataclass(slots=True)
    class Mutable:
        a: int

    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        a: int

    @dataclasses.dataclass(frozen=True, slots=True)
    class Derived:
        a: int
        b: int = dataclasses.field(init=False, default=0)

    for cls in (Checked, Mutable, NoSlots, Derived, int):
        with pytest.raises(TypeError):
            maker(cls)
