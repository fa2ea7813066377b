"""The API boundary's argument check (cmmsd.boundary.checked): its fast path for the
usual call (issue 24, item 4) checks exactly what ``Signature.bind`` would, in the
signature's order, and every malformed call still ends in the typed error."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cmmsd.boundary import checked
from cmmsd.errors import ParameterError


@checked(ParameterError)
def sample(a: float, b: int = 1, *, c: str = "x") -> tuple:
    return a, b, c


@pytest.mark.parametrize("args, kwargs, name", [
    ((), {}, "sample"),                      # a required argument missing
    ((1.0, 2, 3), {}, "sample"),             # one positional too many (c is keyword-only)
    ((1.0,), {"a": 2.0}, "sample"),          # a given twice
    ((1.0,), {"d": 1}, "sample"),            # no such argument
    (("x",), {}, "a"),                       # the wrong kind
    ((1.0,), {"c": 3}, "c"),
    ((1.0,), {"b": True}, "b"),              # a bool is not an int
    (("x",), {"b": "y"}, "a"),               # the first in the signature's order
    ((1.0, "y"), {"c": 3}, "b"),
])
def test_malformed_calls_end_in_the_typed_error(args, kwargs, name):
    with pytest.raises(ParameterError) as raised:
        sample(*args, **kwargs)
    assert raised.value.name == name


def test_good_calls_pass_through_both_paths():
    assert sample(1.0) == (1.0, 1, "x")
    assert sample(b=2, a=1.5, c="y") == (1.5, 2, "y")


values = st.one_of(st.floats(allow_nan=False), st.integers(-3, 3), st.text(max_size=2),
                   st.booleans(), st.none())


@settings(max_examples=300)
@given(st.lists(values, max_size=4), st.dictionaries(st.sampled_from("abcd"), values,
                                                     max_size=3))
def test_the_fast_path_decides_as_bind_does(args, kwargs):
    """Against the unwrapped signature bound by hand: the same outcome, the same name."""
    import inspect

    signature = inspect.signature(sample.__wrapped__)
    try:
        bound = signature.bind(*args, **kwargs).arguments
    except TypeError:
        expected = "sample"
    else:
        expected = None
        for name, value in bound.items():
            kind = {"a": (float, int), "b": (int,), "c": (str,)}[name]
            if isinstance(value, bool) or not isinstance(value, kind):
                expected = name
                break
    try:
        sample(*args, **kwargs)
        outcome = None
    except ParameterError as error:
        outcome = error.name
    assert outcome == expected
