"""Typed configuration loading with one-line, file-and-key error messages.

Every YAML file the project reads (vehicle, loop definitions, scenarios, controller artifacts) is turned into frozen
dataclasses here, once, at the edge. A user's mistake raises :class:`ConfigError`, whose message is a single line
naming the file, the dotted key and what was expected; the CLI prints that line and exits with status 2.

Schema
------
A schema is a frozen dataclass. Each field may carry ``metadata`` built with :func:`spec`:

- ``unit``: documentation only (shown in error messages),
- ``min`` / ``max`` and ``min_exclusive`` / ``max_exclusive``: numeric bounds, applied to scalars and to every
  element of a list,
- ``length``: the exact length of a list field,
- ``choices``: the allowed values.

Field types supported: ``float``, ``int``, ``bool``, ``str``, ``tuple[float, ...]``, ``tuple[int, ...]``,
``tuple[str, ...]``, ``Optional[...]`` of those, nested schema dataclasses and ``tuple[Schema, ...]``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from pathlib import Path
from typing import Any, Mapping, TypeVar

import yaml

T = TypeVar("T")

__all__ = ["ConfigError", "spec", "from_mapping", "load_yaml", "loads_yaml", "parse_yaml", "read_text", "to_mapping"]


class ConfigError(ValueError):
    """A configuration file is wrong. ``str(err)`` is one line: ``file: key: what was expected``."""

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        self.detail = message
        where = f"{source}: {key}: " if key else f"{source}: "
        super().__init__(where + message)

    def __reduce__(self):  # picklable, so that an error raised in a worker process reaches the user as it is
        return type(self), (self.source, self.key, self.detail)


def spec(
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "",
    min: float | None = None,  # noqa: A002 - mirrors the YAML vocabulary
    max: float | None = None,  # noqa: A002
    min_exclusive: bool = False,
    max_exclusive: bool = False,
    length: int | None = None,
    choices: tuple | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with validation metadata (see module docstring)."""
    meta = dict(unit=unit, min=min, max=max, min_exclusive=min_exclusive, max_exclusive=max_exclusive,
                length=length, choices=choices, doc=doc)
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    if isinstance(default, (list, dict, set)):
        raise TypeError("use tuples for defaults")
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        return f"list of {_type_name(args[0])}"
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return " or ".join(_type_name(a) for a in args) + " or null"
    if dataclasses.is_dataclass(tp):
        return "mapping"
    return {float: "number", int: "integer", bool: "true/false", str: "string"}.get(tp, str(tp))


def _check_bounds(value: float, meta: Mapping[str, Any], source: str, key: str) -> None:
    lo, hi = meta.get("min"), meta.get("max")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is not None:
        bad = value <= lo if meta.get("min_exclusive") else value < lo
        if bad:
            rel = ">" if meta.get("min_exclusive") else ">="
            raise ConfigError(source, key, f"must be {rel} {lo}{unit}, got {value!r}")
    if hi is not None:
        bad = value >= hi if meta.get("max_exclusive") else value > hi
        if bad:
            rel = "<" if meta.get("max_exclusive") else "<="
            raise ConfigError(source, key, f"must be {rel} {hi}{unit}, got {value!r}")


def _convert(value: Any, tp: Any, meta: Mapping[str, Any], source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, args[0], meta, source, key)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(source, key, f"expected a mapping, got {type(value).__name__}")
        return from_mapping(tp, value, source, prefix=key)
    if origin is tuple:
        (elem,) = typing.get_args(tp)[:1]
        if isinstance(value, (int, float)) and not isinstance(value, bool) and meta.get("length") and elem is float:
            value = [value] * meta["length"]  # a scalar broadcast to every element (e.g. one motor time constant)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, f"expected {_type_name(tp)}, got {type(value).__name__}")
        n = meta.get("length")
        if n is not None and len(value) != n:
            raise ConfigError(source, key, f"expected {n} elements, got {len(value)}")
        elem_meta = dict(meta)
        elem_meta["length"] = None
        return tuple(_convert(v, elem, elem_meta, source, f"{key}[{i}]") for i, v in enumerate(value))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(source, key, f"expected a finite number, got {value!r}")
        _check_bounds(value, meta, source, key)
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {type(value).__name__} {value!r}")
        _check_bounds(value, meta, source, key)
    elif tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {type(value).__name__} {value!r}")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(source, key, f"expected one of {', '.join(map(str, choices))}, got {value!r}")
    return value


@functools.lru_cache(maxsize=None)
def _fields_of(cls: type) -> tuple[dict[str, Any], dict[str, dataclasses.Field]]:
    """A config dataclass's resolved annotations and fields (resolving string annotations costs half of a load)."""
    return typing.get_type_hints(cls), {f.name: f for f in dataclasses.fields(cls)}


def from_mapping(cls: type[T], data: Mapping[str, Any], source: str = "<config>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, validating every key; raise :class:`ConfigError` on the first error."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix, f"expected a mapping, got {type(data).__name__}")
    hints, fields = _fields_of(cls)
    for k in data:
        if k not in fields:
            key = f"{prefix}.{k}" if prefix else str(k)
            known = ", ".join(sorted(fields))
            raise ConfigError(source, key, f"unknown key (known keys here: {known})")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f.metadata, source, key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(source, key, f"missing required key ({_type_name(hints[name])})")
    obj = cls(**kwargs)
    post = getattr(obj, "validate", None)
    if callable(post):
        try:
            post()
        except ConfigError:
            raise
        except ValueError as exc:  # validate() raises ValueError("key: message")
            msg = str(exc)
            sub, _, rest = msg.partition(": ")
            raise ConfigError(source, f"{prefix}.{sub}" if prefix else sub, rest or msg) from None
    return obj


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Read ``path`` and build ``cls``; missing files and YAML syntax errors are :class:`ConfigError` too."""
    return loads_yaml(cls, read_text(path), str(path))


#: PyYAML's safe loader, on libyaml when PyYAML was built with it (about 10× faster: every SITL start reads the
#: vehicle and four controller files), else the pure-Python one. Both build the same plain data.
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def safe_load(text: str) -> Any:
    """``yaml.safe_load`` on :data:`SAFE_LOADER`."""
    return yaml.load(text, Loader=SAFE_LOADER)  # noqa: S506 - a safe loader


def parse_yaml(text: str, source: str = "<string>") -> Any:
    """YAML ``text`` as plain data; a syntax error or an empty document is a one-line :class:`ConfigError`."""
    try:
        data = safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(source, "", f"YAML syntax error: {where}{problem}") from None
    if data is None:
        raise ConfigError(source, "", "file is empty")
    return data


def read_text(path: str | Path) -> str:
    """A config file's text; a missing or unreadable file is a one-line :class:`ConfigError`."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(path), "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(path), "", f"cannot read file ({exc.__class__.__name__}: {exc})") from None


def loads_yaml(cls: type[T], text: str, source: str = "<string>") -> T:
    """Parse YAML ``text`` and build ``cls`` (see :func:`load_yaml`)."""
    return from_mapping(cls, parse_yaml(text, source), source)


def to_mapping(obj: Any) -> Any:
    """Inverse of :func:`from_mapping`: plain dicts/lists suitable for YAML or JSON."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_mapping(v) for v in obj]
    return obj
