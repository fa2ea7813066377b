"""Scenario files: any run the CLI can do, described in TOML.

A scenario file has a ``kind`` (what runs: see :mod:`cmmsd.io.catalog`), an optional
``seed``, and a ``[scenario]`` table that holds the fields of that kind's frozen
parameter object, nested as the objects nest (``[scenario.chain]``,
``[scenario.sensors]``, ...). What a file leaves out keeps its default, and a nested
table changes its parent's default object key by key (``[scenario.friction]`` with only
``coulomb`` keeps the scenario's viscous and break-away friction), so a file can be as
short as the one change it makes. ``cmmsd scenario show NAME`` prints a built-in
scenario whole, to start from.

Parsing is strict: an unknown key, a value of the wrong type, or a value its object
refuses gives a :class:`ScenarioFileError` naming the file, the key path
(``scenario.sensors.accelerometer_noise``) and what is allowed. Conversion goes through
the dataclasses' own fields and type hints, so every object keeps its one validation in
``__post_init__``.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
import typing
from pathlib import Path

import numpy as np

from ..errors import CmmsdError, ParameterError


class ScenarioFileError(ParameterError):
    """A scenario file, or a key in it, that cannot be used."""


def _type_name(kind) -> str:
    return getattr(kind, "__name__", str(kind))


def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def to_plain(value):
    """A frozen parameter object (or anything inside one) as TOML-ready plain data:
    dataclasses become tables (fields whose value is None are left out: TOML has no
    null), tuples and arrays become lists, numpy scalars Python numbers."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {}
        for f in dataclasses.fields(value):
            item = getattr(value, f.name)
            if item is None:
                continue
            out[f.name] = to_plain(item)
        return out
    if isinstance(value, dict):
        return {str(k): to_plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, list)):
        return [to_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if hasattr(value, "value") and isinstance(getattr(value, "value"), str):  # enums
        return value.value
    return value


def _fail(source: str, path: str, value, allowed: str) -> ScenarioFileError:
    shown = value if not isinstance(value, (dict, list)) or len(str(value)) < 80 \
        else f"{type(value).__name__} of {len(value)} items"
    return ScenarioFileError(f"{source}: {path}", shown, allowed)


def _coerce(kind, value, source: str, path: str):
    """``value`` (plain TOML data) as an instance of the annotated type ``kind``."""
    origin = typing.get_origin(kind)
    args = typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        errors = []
        for option in options:
            try:
                return _coerce(option, value, source, path)
            except ScenarioFileError as error:
                errors.append(error.allowed)
        raise _fail(source, path, value, " or ".join(errors))
    if kind is typing.Any or kind is object:
        return value
    if dataclasses.is_dataclass(kind):
        return from_plain(kind, value, source, path)
    if kind is bool:
        if not isinstance(value, bool):
            raise _fail(source, path, value, "must be true or false")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(source, path, value, "must be an integer")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _fail(source, path, value, "must be a number")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise _fail(source, path, value, "must be a string")
        return value
    if kind is np.ndarray:
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise _fail(source, path, value, "must be a (nested) array of numbers") from None
        return array
    if origin is tuple:
        if not isinstance(value, list):
            raise _fail(source, path, value, "must be an array")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, source, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise _fail(source, path, value, f"must be an array of {len(args)} items")
        return tuple(_coerce(a, v, source, f"{path}[{i}]") for i, (a, v) in
                     enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, dict):
            raise _fail(source, path, value, "must be a table")
        key_type, value_type = args
        return {_coerce(key_type, k, source, path): _coerce(value_type, v, source, f"{path}.{k}")
                for k, v in value.items()}
    if origin is list:
        if not isinstance(value, list):
            raise _fail(source, path, value, "must be an array")
        return [_coerce(args[0], v, source, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(kind, type) and hasattr(kind, "__members__"):  # an Enum
        try:
            return kind(value)
        except ValueError:
            raise _fail(source, path, value,
                        f"must be one of {[m.value for m in kind]}") from None
    raise _fail(source, path, value, f"has a type ({_type_name(kind)}) scenario files cannot set")


def _key_path(path: str, name: str) -> str:
    """``path`` joined with an object's own parameter name, which may already start with
    the object's field name (``sensors.accelerometer_noise`` inside ``scenario.sensors``)."""
    parent, _, last = path.rpartition(".")
    if parent and (name == last or name.startswith((last + ".", last + "["))):
        return f"{parent}.{name}"
    return f"{path}.{name}"


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _merge(base: dict, changes: dict) -> dict:
    out = dict(base)
    for key, value in changes.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(
            out.get(key), dict) else value
    return out


def from_plain(cls, data, source: str = "scenario", path: str = "scenario"):
    """Build the frozen dataclass ``cls`` from plain data, defaults for what is left out.
    Errors name ``source`` (the file), the key path and what is allowed."""
    if not isinstance(data, dict):
        raise _fail(source, path, data, f"must be a table of {cls.__name__} fields")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise _fail(source, f"{path}.{unknown[0]}", data[unknown[0]],
                    f"is not a key of {cls.__name__}; the keys are {sorted(fields)}")
    hints = _hints(cls)
    values = {}
    for name, value in data.items():
        default = _default(fields[name])
        if isinstance(value, dict) and dataclasses.is_dataclass(default):
            # a nested table changes the parent's default object, key by key
            value = _merge(to_plain(default), value)
        values[name] = _coerce(hints[name], value, source, f"{path}.{name}")
    try:
        return cls(**values)
    except ParameterError as error:
        raise ScenarioFileError(f"{source}: {_key_path(path, error.name)}", error.value,
                                error.allowed) from None
    except CmmsdError as error:  # pragma: no cover - every core error is a ParameterError
        raise ScenarioFileError(f"{source}: {path}", "values", str(error)) from None


def replace_path(obj, dotted: str, value, source: str = "sweep", prefix: str = ""):
    """A copy of the frozen object ``obj`` with the field at ``dotted`` (``a.b.c`` or
    ``a.b[1]`` for one item of a tuple) set to ``value`` (plain data, coerced to the
    field's type); the objects on the way are rebuilt, so each validates its new value."""
    head, _, rest = dotted.partition(".")
    index = None
    if head.endswith("]") and "[" in head:
        head, _, number = head[:-1].partition("[")
        try:
            index = int(number)
        except ValueError:
            raise _fail(source, prefix + dotted, value, "index must be an integer") from None
    here = f"{prefix}{head}"
    if not dataclasses.is_dataclass(obj):
        raise _fail(source, here, value, f"goes into a {type(obj).__name__}, which has no keys")
    fields = {f.name for f in dataclasses.fields(obj) if f.init}
    if head not in fields:
        raise _fail(source, here, value,
                    f"is not a key of {type(obj).__name__}; the keys are {sorted(fields)}")
    kind = _hints(type(obj))[head]
    current = getattr(obj, head)
    if index is not None:
        if not isinstance(current, tuple) or not -len(current) <= index < len(current):
            raise _fail(source, f"{here}[{index}]", value,
                        f"must index an item of {head} (it has "
                        f"{len(current) if isinstance(current, tuple) else 0})")
        item_type = typing.get_args(kind)[0] if typing.get_args(kind) else float
        if rest:
            new_item = replace_path(current[index], rest, value, source, f"{here}[{index}].")
        else:
            new_item = _coerce(item_type, value, source, f"{here}[{index}]")
        new = tuple(new_item if i == index % len(current) else v for i, v in enumerate(current))
    elif rest:
        new = replace_path(current, rest, value, source, f"{here}.")
    else:
        new = _coerce(kind, value, source, here)
    try:
        return dataclasses.replace(obj, **{head: new})
    except ParameterError as error:
        raise ScenarioFileError(f"{source}: {prefix}{dotted}", value,
                                f"{error.name}: {error.allowed}") from None


def file_seed(data: dict, origin: str, keys: set[str], error=ScenarioFileError) -> int:
    """Refuse top-level keys a file of this kind does not have; return its seed."""
    unknown = sorted(set(data) - keys)
    if unknown:
        raise error(f"{origin}: {unknown[0]}", data[unknown[0]],
                    f"is not a key of this file ({', '.join(sorted(keys))})")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise error(f"{origin}: seed", seed, "must be an integer >= 0")
    return seed


def read_toml(path: str | os.PathLike[str]) -> dict:
    from .bounded import read_bytes

    path = Path(path)
    data = read_bytes(path, "scenario", name="scenario file", error=ScenarioFileError)
    try:
        return tomllib.loads(data.decode("utf-8"))
    except tomllib.TOMLDecodeError as error:
        raise ScenarioFileError(str(path), "TOML", f"does not parse ({error})") from None
    except UnicodeDecodeError as error:
        raise ScenarioFileError(str(path), "TOML", f"is not UTF-8 text ({error.reason} at "
                                f"byte {error.start})") from None
    except RecursionError:
        raise ScenarioFileError(str(path), "TOML", "is nested too deeply to be a scenario "
                                "file") from None
    except OSError as error:
        raise ScenarioFileError("scenario file", str(path), f"cannot be read ({error})") from None


def dumps_toml(data: dict) -> str:
    import tomli_w  # TOML writes inf as inf, which tomllib reads back

    return tomli_w.dumps(data)
