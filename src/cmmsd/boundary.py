"""The API boundary: every public function and parameter object checks the kinds of its
arguments against its own annotations before any work, so a wrong type, a complex
number, a string where a number belongs, a NaN, an empty or ragged container or an
object array gives the project's typed error naming the parameter, not a traceback from
deep inside numpy.

:func:`checked` wraps a function; :func:`checked_fields` a frozen dataclass (its fields
checked before its own ``__post_init__``). The rules, by annotation:

- ``float``: a real number (``int``, ``float``, numpy's real scalars; not ``bool``,
  ``str``, ``complex``, arrays, integers beyond the float range); NaN and ``inf`` are left
  to the callee's range check, which states what it allows (several limits take ``inf``
  for "none"; every one refuses NaN, which the API fuzz checks);
- ``int``: an integer (not ``bool``); ``bool``: ``True`` or ``False``; ``str``: text;
- ``np.ndarray``: anything numpy makes a numeric real array of (no object, string or
  complex dtype; ragged nests refused); NaN inside is left to the callee (some take NaN
  samples on purpose, and say so);
- ``tuple[float, ...]`` (and ``list[...]``, ``Sequence[...]``): a sequence, a 1-D array
  included, whose items pass the item's rule; ``dict[...]``: a mapping;
- a class: an instance of it; ``X | Y``: either; ``Literal[...]``: one of the values;
  ``Callable``: callable;
- anything else (``Any``, a name only a type checker sees) is not checked here.

Ranges and shapes stay with each callee, which knows them.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import functools
import inspect
import math
import numbers
import os
import types
import typing

import numpy as np

from .errors import ParameterError


class ArgumentError(ParameterError):
    """An argument of the wrong kind for a public function."""


# None: accepted; else what is allowed, or (an item's suffix such as "[1]", what is allowed)
_Check = typing.Callable[[object], "str | tuple[str, str] | None"]


def _real(value) -> str | None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.number)) \
            or isinstance(value, (complex, np.complexfloating)):
        return "must be a real number"
    try:
        float(value)
    except (TypeError, ValueError, OverflowError):
        return "must be a real number within the float range"
    return None  # NaN and inf: the callee's range check says what it allows


def _integer(value) -> str | None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral,
                                                                     np.integer)):
        return "must be an integer"
    return None


def _boolean(value) -> str | None:
    return None if isinstance(value, (bool, np.bool_)) else "must be True or False"


def _text(value) -> str | None:
    return None if isinstance(value, str) else "must be text (a str)"


def _array(value) -> str | None:
    if isinstance(value, (str, bytes, dict)) or value is None:
        return "must be an array of real numbers"
    try:
        array = np.asarray(value)
    except (ValueError, TypeError):  # ragged nests
        return "must be an array of real numbers (a regular nest of numbers)"
    if array.dtype.kind not in "fiub":
        return f"must be an array of real numbers (not of dtype {array.dtype})"
    if array.ndim == 0:
        return "must be an array (at least one dimension), not a scalar"
    return None


def _sequence(item: _Check | None, kind: str) -> _Check:
    def check(value) -> str | None:
        if isinstance(value, (str, bytes, dict)) or not (
                isinstance(value, collections.abc.Sequence)
                or (isinstance(value, np.ndarray) and value.ndim == 1)):
            return f"must be a {kind}" + ("" if kind == "sequence" else " (a sequence)")
        if item is not None:
            for i, entry in enumerate(value):
                problem = item(entry)
                if problem is not None:  # named as the callee names items: name[i]
                    suffix, text = problem if isinstance(problem, tuple) else ("", problem)
                    return f"[{i}]{suffix}", text
        return None
    return check


def _fixed_tuple(items: list) -> _Check:
    """``tuple[A, B]``: a sequence of exactly that many items, each of its own kind."""
    def check(value):
        if isinstance(value, (str, bytes, dict)) or not (
                isinstance(value, collections.abc.Sequence)
                or (isinstance(value, np.ndarray) and value.ndim == 1)):
            return f"must be a sequence of {len(items)} items"
        if len(value) != len(items):
            return f"must have exactly {len(items)} items, has {len(value)}"
        for i, (entry, item) in enumerate(zip(value, items)):
            problem = None if item is None else item(entry)
            if problem is not None:
                suffix, text = problem if isinstance(problem, tuple) else ("", problem)
                return f"[{i}]{suffix}", text
        return None
    return check


def _mapping(value) -> str | None:
    return None if isinstance(value, collections.abc.Mapping) else "must be a mapping (dict)"


def _instance(kind: type) -> _Check:
    def check(value) -> str | None:
        return None if isinstance(value, kind) else f"must be a {kind.__name__}"
    return check


def _path(value) -> str | None:
    return None if isinstance(value, (str, os.PathLike)) else "must be a path (str or Path)"


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _compile(hint) -> _Check | None:
    """The check of an annotation, or None where it checks nothing."""
    if hint is typing.Any or hint is inspect.Parameter.empty or isinstance(hint, typing.TypeVar):
        return None
    if hint is float:
        return _real
    if hint is int:
        return _integer
    if hint is bool:
        return _boolean
    if hint is str:
        return _text
    if hint is np.ndarray:
        return _array
    if hint is type(None):
        return lambda value: None if value is None else "must be None"
    origin = typing.get_origin(hint)
    arguments = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        options = [_compile(a) for a in arguments]
        if any(o is None for o in options):
            return None
        # a path is str | os.PathLike[str]
        if str in arguments and any(typing.get_origin(a) is os.PathLike or a is os.PathLike
                                    for a in arguments):
            return _path

        def either(value) -> str | None:
            problems = [o(value) for o in options]
            if any(p is None for p in problems):
                return None
            texts = [p[1] if isinstance(p, tuple) else p for p in problems]
            return "must be " + " or ".join(dict.fromkeys(t.removeprefix("must be ")
                                                          for t in texts))
        return either
    if origin is typing.Literal:
        allowed = arguments
        # the type first: an array compared with a literal is an array, not a truth
        return lambda value: None if any(type(value) is type(a) and value == a
                                          for a in allowed) else f"must be one of {allowed}"
    if origin in (tuple, list, collections.abc.Sequence):
        if origin is tuple and arguments and arguments[-1] is not Ellipsis:
            return _fixed_tuple([_compile(a) for a in arguments])
        item = _compile(arguments[0]) if arguments else None
        return _sequence(item, "sequence")
    if origin in (dict, collections.abc.Mapping):
        return _mapping
    if origin is collections.abc.Callable or hint is collections.abc.Callable:
        return lambda value: None if callable(value) else "must be callable"
    if origin is os.PathLike or hint is os.PathLike:
        return _path
    if origin is not None:
        return None
    if isinstance(hint, type):
        if hint.__module__ == "numpy" and hint is not np.ndarray:
            return _instance(hint)
        return _instance(hint)
    return None


def _hints(function) -> dict[str, object]:
    """The resolvable annotations of ``function``; one that names what only a type
    checker sees is skipped."""
    try:
        return typing.get_type_hints(function)
    except Exception:  # noqa: BLE001 - resolve them one by one
        pass
    hints = {}
    namespace = getattr(function, "__globals__", {})
    for name, text in getattr(function, "__annotations__", {}).items():
        try:
            hints[name] = eval(text, namespace) if isinstance(text, str) else text  # noqa: S307
        except Exception:  # noqa: BLE001
            continue
    return hints


def _checks(function) -> dict[str, _Check]:
    checks = {}
    for name, hint in _hints(function).items():
        if name == "return":
            continue
        check = _compile(hint)
        if check is not None:
            checks[name] = check
    return checks


def _error(error: type[ParameterError], name: str, value, problem) -> ParameterError:
    """The typed error of a check's ``problem``: text, or ``(suffix, text)`` for an item
    of a container (``masses[1]``)."""
    if isinstance(problem, tuple):
        suffix, text = problem
        item = value
        try:
            item = value[int(suffix[1:suffix.index("]")])]
        except (TypeError, ValueError, IndexError, KeyError):
            pass
        return error(name + suffix, item, text)
    return error(name, value, problem)


def checked(error: type[ParameterError] = ArgumentError):
    """Decorate a public function: its arguments are checked against its annotations
    (see the module) and a wrong one raises ``error(name, value, allowed)``."""
    def decorate(function):
        signature = inspect.signature(function)
        table: dict[str, _Check] | None = None
        # a fast path for the usual call (no *args or **kwargs in the signature, no
        # positional argument too many): ``Signature.bind`` costs about 30 us, 17 % of a
        # short simulate() (issue 24, item 4); anything else, and every malformed call,
        # goes through bind, whose message the typed error carries
        parameters = list(signature.parameters.values())
        plain = all(p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) for p in parameters)
        positional = [p.name for p in parameters if p.kind is p.POSITIONAL_OR_KEYWORD]
        order = [p.name for p in parameters]
        required = {p.name for p in parameters if p.default is p.empty}

        def arguments(args, kwargs) -> dict | None:
            if not plain or len(args) > len(positional):
                return None
            given = dict(zip(positional, args))
            for name in kwargs:
                if name in given or name not in signature.parameters:
                    return None
            given.update(kwargs)
            return given if required <= given.keys() else None

        @functools.wraps(function)
        def wrapper(*args, **kwargs):
            nonlocal table
            if table is None:
                table = _checks(function)
            given = arguments(args, kwargs)
            if given is None:
                try:
                    given = signature.bind(*args, **kwargs).arguments
                except TypeError as problem:
                    raise error(function.__name__, "arguments", str(problem)) from None
                names = list(given)
            else:
                names = [name for name in order if name in given]
            for name in names:
                check = table.get(name)
                if check is not None:
                    value = given[name]
                    problem = check(value)
                    if problem is not None:
                        raise _error(error, name, value, problem)
            return function(*args, **kwargs)

        wrapper.__cmmsd_checked__ = True
        return wrapper
    return decorate


def checked_fields(error: type[ParameterError] = ArgumentError):
    """Decorate a frozen dataclass: every field is checked against its annotation before
    the class's own ``__post_init__`` (which checks ranges). A class that is not a
    dataclass has its ``__init__``'s arguments checked (:func:`checked`)."""
    def decorate(cls):
        if not dataclasses.is_dataclass(cls):  # a plain class: its __init__'s annotations
            cls.__init__ = checked(error)(cls.__init__)
            cls.__cmmsd_checked__ = True
            return cls
        own = cls.__dict__.get("__post_init__")
        table: dict[str, _Check] | None = None

        def __post_init__(self, *args) -> None:
            nonlocal table
            if table is None:
                hints = _hints(cls)
                table = {}
                for f in dataclasses.fields(cls):
                    if f.init and f.name in hints:
                        check = _compile(hints[f.name])
                        if check is not None:
                            table[f.name] = check
            for name, check in table.items():
                value = getattr(self, name)
                problem = check(value)
                if problem is not None:
                    raise _error(error, name, value, problem)
            if own is not None:
                own(self, *args)

        if own is not None:  # the generated __init__ calls it: checks, then the class's
            cls.__post_init__ = __post_init__
        else:  # no __post_init__ to call: the checks run after the generated __init__
            init = cls.__init__

            @functools.wraps(init)
            def __init__(self, *args, **kwargs) -> None:
                init(self, *args, **kwargs)
                __post_init__(self)

            cls.__init__ = __init__
        cls.__cmmsd_checked__ = True
        return cls
    return decorate
