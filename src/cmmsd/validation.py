"""Small checks shared by the frozen parameter objects.

Each raises the given :class:`~cmmsd.errors.ParameterError` subclass with the
parameter's name, its value and the allowed range.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .errors import ParameterError


def real_number(name: str, value: object, error: type[ParameterError]) -> float:
    """``value`` as a float (inf and NaN included), refusing what is not a real number:
    strings and booleans (which ``float`` would take), arrays, complex numbers, and
    integers beyond the float range."""
    if isinstance(value, (bool, str, bytes, np.bool_, complex, np.complexfloating)) or (
            isinstance(value, np.ndarray) and (value.ndim > 0 or value.dtype.kind == "c")):
        raise error(name, value, "must be a real number")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise error(name, value, "must be a real number") from None
    except OverflowError:  # an integer beyond the float range
        raise error(name, value, "must be finite (it is beyond the float range)") from None


def finite_float(name: str, value: object, error: type[ParameterError]) -> float:
    """Return ``value`` as a float, refusing NaN, inf and non-numbers."""
    number = real_number(name, value, error)
    if not math.isfinite(number):
        raise error(name, value, "must be finite (no NaN or inf)")
    return number


def positive(name: str, value: object, error: type[ParameterError]) -> float:
    number = finite_float(name, value, error)
    if number <= 0.0:
        raise error(name, value, "must be > 0")
    return number


def non_negative(name: str, value: object, error: type[ParameterError]) -> float:
    number = finite_float(name, value, error)
    if number < 0.0:
        raise error(name, value, "must be >= 0")
    return number


def positive_or_inf(name: str, value: object, error: type[ParameterError]) -> float:
    """A positive limit where ``inf`` means "unlimited" (NaN is refused)."""
    number = real_number(name, value, error)
    if math.isnan(number) or number <= 0.0:
        raise error(name, value, "must be > 0 (inf allowed)")
    return number


def float_tuple(
    name: str,
    values: Sequence[float],
    error: type[ParameterError],
    *,
    length: int | None = None,
    min_length: int = 0,
) -> tuple[float, ...]:
    if isinstance(values, (str, bytes, dict)):
        raise error(name, values, "must be a sequence of numbers")
    try:
        items = tuple(values)
    except TypeError:
        raise error(name, values, "must be a sequence of numbers") from None
    if length is not None and len(items) != length:
        raise error(name, values, f"must have exactly {length} entries, has {len(items)}")
    if len(items) < min_length:
        raise error(name, values, f"must have at least {min_length} entries")
    return tuple(finite_float(f"{name}[{i}]", v, error) for i, v in enumerate(items))


def real_array(name: str, value: object, error: type[ParameterError]) -> np.ndarray:
    """``value`` as a float64 array of any shape, refusing what numpy cannot make one of
    (text, objects, ragged nests, complex numbers, integers beyond the float range)."""
    if isinstance(value, (str, bytes)) or value is None:
        raise error(name, value, "must be numbers (an array or a number)")
    try:
        array = np.asarray(value)
        if array.dtype.kind == "c":
            raise error(name, value, "must be real numbers, not complex")
        return np.asarray(array, dtype=float)
    except (TypeError, ValueError, OverflowError) as problem:
        if isinstance(problem, ParameterError):
            raise
        raise error(name, value, f"must be numbers ({problem})") from None


def square_matrix(name: str, value: object, error: type[ParameterError]) -> np.ndarray:
    """A finite square matrix of at least 1 x 1, as a float64 array."""
    if isinstance(value, (str, bytes)):
        raise error(name, value, "must be a square matrix of numbers")
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as problem:
        raise error(name, value, f"must be a square matrix of numbers ({problem})") from None
    if array.ndim != 2 or array.shape[0] != array.shape[1] or array.shape[0] == 0:
        raise error(name, f"array of shape {array.shape}", "must be a square matrix (n, n), "
                    "n >= 1")
    if not np.all(np.isfinite(array)):
        raise error(name, "(matrix)", "must be finite")
    return array


def finite_array(
    name: str,
    values: object,
    error: type[ParameterError],
    *,
    shape: tuple[int | None, ...],
) -> np.ndarray:
    """Return a float64 array of the given shape (``None`` = any length), all finite."""
    if isinstance(values, (str, bytes)):
        raise error(name, values, "must be an array of numbers")
    try:
        raw = np.asarray(values)
        if raw.dtype.kind == "c":
            raise TypeError("complex numbers")
        array = np.asarray(raw, dtype=float)
    except (TypeError, ValueError, OverflowError) as problem:
        raise error(name, values, f"must be an array of real numbers ({problem})") from None
    if array.ndim != len(shape) or any(
        want is not None and have != want for have, want in zip(array.shape, shape)
    ):
        wanted = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise error(name, f"array of shape {array.shape}", f"must have shape {wanted}")
    if not np.all(np.isfinite(array)):
        bad = int(np.flatnonzero(~np.isfinite(array.ravel()))[0])
        raise error(name, f"array with non-finite entry at flat index {bad}", "must be finite")
    return array
