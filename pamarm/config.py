"""Typed, validated configuration loaded from TOML.

Every configuration is a tree of frozen dataclasses. Each leaf field declares its unit,
its allowed range and the source of its default through :func:`param`; :func:`from_dict`
builds the tree from a mapping and refuses an unknown key, a wrong type, a wrong length
or an out-of-range value with a :class:`ConfigError` that names the key, the allowed
range and the value given.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import tomllib
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

DEFAULTS = importlib.resources.files("pamarm") / "configs"
"""The default configuration files shipped inside the package (``pamarm/configs/*.toml``)."""


class ConfigError(ValueError):
    """A configuration value was refused; the message names key, allowed range and value."""


def param(
    default: Any,
    *,
    unit: str = "1",
    lo: float | None = None,
    hi: float | None = None,
    source: str = "",
    length: int | None = None,
) -> Any:
    """Declare a configuration field.

    Args:
        default: default value (a tuple for per-DoF or per-muscle vectors).
        unit: physical unit, e.g. ``"bar"`` or ``"N*m*s/rad"``; ``"1"`` if dimensionless.
        lo, hi: inclusive bounds checked on every element; ``None`` for unbounded.
        source: where the default comes from (paper section, datasheet, public model).
        length: required length of a tuple-valued field.
    """
    meta = {"unit": unit, "lo": lo, "hi": hi, "source": source, "length": length}
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return dataclasses.field(default_factory=lambda: value, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The resolved field types of the dataclass ``cls`` (``typing.get_type_hints`` evaluates every
    annotation string on each call: a replay builds thousands of configurations)."""
    return typing.get_type_hints(cls)


def _range_text(lo: float | None, hi: float | None) -> str:
    return f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"


def _check_scalar(key: str, value: Any, kind: type, meta: Mapping[str, Any]) -> Any:
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected a boolean, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}: expected a number ({kind.__name__}), got {value!r}")
    if kind is int and not float(value).is_integer():
        raise ConfigError(f"{key}: expected an integer, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi) or value != value:
        unit = meta.get("unit", "1")
        raise ConfigError(f"{key}: allowed range {_range_text(lo, hi)} {unit}, got {value!r}")
    return kind(value)


def _convert(key: str, value: Any, hint: Any, meta: Mapping[str, Any]) -> Any:
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return from_dict(hint, value, prefix=key)
    origin = typing.get_origin(hint)
    if origin is tuple:
        (elem, *_rest) = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        length = meta.get("length")
        if length is not None and len(value) != length:
            raise ConfigError(f"{key}: expected a list of {length} values, got {len(value)}: {value!r}")
        return tuple(_check_scalar(f"{key}[{i}]", v, elem, meta) for i, v in enumerate(value))
    return _check_scalar(key, value, hint, meta)


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build the dataclass ``cls`` from ``data``, validating every key.

    Missing keys take their defaults; nested tables build nested dataclasses.

    Raises:
        ConfigError: unknown key, wrong type, wrong length or out-of-range value.
    """
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = prefix or cls.__name__
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed keys are {sorted(fields)}")
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _convert(key, value, hints[name], fields[name].metadata)
    obj = cls(**kwargs)
    validate(obj, prefix)
    return obj


def validate(obj: Any, prefix: str = "") -> None:
    """Check every field of a dataclass tree (also those built in code) against its range."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        key = f"{prefix}.{f.name}" if prefix else f.name
        value = getattr(obj, f.name)
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            validate(value, key)
        elif not isinstance(hint, types.GenericAlias) or typing.get_origin(hint) is tuple:
            _convert(key, value, hint, f.metadata)


def field_range(cls: type, name: str) -> tuple[float | None, float | None]:
    """The inclusive bounds ``(lo, hi)`` declared by :func:`param` for field ``name`` of ``cls``."""
    meta = {f.name: f.metadata for f in dataclasses.fields(cls)}[name]
    return meta.get("lo"), meta.get("hi")


def to_dict(obj: Any) -> dict[str, Any]:
    """The dataclass tree as plain TOML-compatible values (tuples become lists)."""

    def plain(v: Any) -> Any:
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(dataclasses.asdict(obj))


def read(path: str | Path | None, default: str, parse: Callable[[dict[str, Any]], T]) -> T:
    """``parse`` the table of the TOML file ``path`` (``None``: the packaged default ``default``).

    The one reader of every configuration file. Errors name the file and (``parse``'s
    :class:`ConfigError`) the key.
    """
    resource = DEFAULTS / default if path is None else Path(path)
    try:
        with resource.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as err:
        raise ConfigError(f"configuration file not found: {resource}") from err
    except IsADirectoryError as err:
        raise ConfigError(f"{resource}: a folder, not a configuration file") from err
    except OSError as err:
        raise ConfigError(f"{resource}: cannot read the configuration file: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{resource}: not a text (UTF-8) file: {err.reason} at byte {err.start}") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{resource}: not valid TOML: {err}") from err
    try:
        return parse(data)
    except ConfigError as err:
        raise ConfigError(f"{resource}: {err}") from err


def load(cls: type[T], path: str | Path | None, default: str) -> T:
    """Load the TOML file ``path`` (``None``: the packaged default ``default``) into ``cls``.

    Errors name the file and the key.
    """
    return read(path, default, lambda data: from_dict(cls, data))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def to_toml(obj: Any, header: str = "") -> str:
    """The dataclass tree ``obj`` as TOML text that :func:`load` reads back; ``header`` as comments.

    The one writer of configuration files: keys of the top level first, each nested dataclass a
    ``[table]`` (``[a.b]`` deeper down).
    """
    lines = [f"# {line}" for line in header.splitlines()]

    def table(data: Mapping[str, Any], name: str) -> None:
        if name:
            lines.extend(["", f"[{name}]"])
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict))
        for k, v in data.items():
            if isinstance(v, dict):
                table(v, f"{name}.{k}" if name else k)

    table(to_dict(obj), "")
    return "\n".join(lines) + "\n"
