"""The dataclass-TOML engine: frozen config dataclasses from and to plain data and TOML files.

:func:`from_dict` builds a dataclass tree from nested mappings, with the dataclass defaults for missing
keys; unknown keys, wrong types and values the dataclass rejects raise a
:class:`~companion.errors.ConfigError` that names the key (``in [camera]: camera.fx must be > 0``).
:func:`to_dict` is its inverse, :func:`dumps_toml` writes plain data as TOML, :func:`load` /
:func:`loads` read a file / text into a dataclass.  ``companion.config`` (mission settings) and
``sitl.scenarios`` (scenario files) both use it.  A leaf: standard library and ``companion.errors``.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

from companion.errors import ConfigError

__all__ = ["dumps_toml", "from_dict", "load", "loads", "read_toml", "to_dict"]

T = TypeVar("T")


def _convert(tp: Any, value: Any, key: str) -> Any:
    """Convert a TOML value to the annotated type ``tp`` or raise a ConfigError naming ``key``."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a table, got {type(value).__name__}")
        return from_dict(tp, value, prefix=key)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(args[0], value, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} must be an array, got {type(value).__name__}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{key} must have {len(args)} elements, got {len(value)}")
        return tuple(_convert(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be a whole number, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported config type {tp!r}")  # pragma: no cover - programming error


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from plain data, with the dataclass's defaults for missing keys.

    Unknown keys, wrong types and values the dataclass rejects raise :class:`ConfigError` naming the key.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    where = f"[{prefix}]" if prefix else "the top level"
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(unknown)} in {where}; "
                          f"known keys: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _convert(hints[name], value, key)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"in {where}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"in {where}: {exc}") from None


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain data (TOML/JSON-ready) from a config dataclass; the inverse of :func:`from_dict`."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning a missing file or a syntax error into a ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {p} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"{p} is a folder, not a TOML file: give the path of a .toml file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p} is not UTF-8 text (byte {exc.start}): TOML files are UTF-8; save it as UTF-8"
                          ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{p} nests tables or arrays too deeply to be a config file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {p}: {exc.strerror or exc}") from None


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Write plain data (nested dicts of numbers, strings, bools and arrays) as TOML text."""
    lines: list[str] = []

    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(f"cannot write {type(v).__name__} to TOML")

    def table(prefix: str, d: Mapping[str, Any]) -> None:
        plain = {k: v for k, v in d.items() if not isinstance(v, Mapping) and v is not None}
        nested = {k: v for k, v in d.items() if isinstance(v, Mapping)}
        if prefix and (plain or not nested):
            lines.append(f"[{prefix}]")
        for k, v in plain.items():
            lines.append(f"{k} = {scalar(v)}")
        if plain:
            lines.append("")
        for k, v in nested.items():
            table(f"{prefix}.{k}" if prefix else k, v)

    table("", data)
    return "\n".join(lines).rstrip() + "\n"


def _build(cls: type[T], data: Mapping[str, Any], source: str,
           upgrade: Callable[[dict[str, Any], str], dict[str, Any]] | None) -> T:
    if upgrade is not None:
        data = upgrade(dict(data), source)
    try:
        return from_dict(cls, data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load(cls: type[T], path: str | Path, *,
         upgrade: Callable[[dict[str, Any], str], dict[str, Any]] | None = None) -> T:
    """Read the TOML file ``path`` into the dataclass ``cls`` (errors name the file and the key).

    ``upgrade(data, source)``, if given, may rewrite an older layout of the data before it is read.
    """
    return _build(cls, read_toml(path), str(path), upgrade)


def loads(cls: type[T], text: str, *, source: str = "<string>",
          upgrade: Callable[[dict[str, Any], str], dict[str, Any]] | None = None) -> T:
    """Read TOML text into the dataclass ``cls`` (see :func:`load`)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML: {exc}") from None
    return _build(cls, data, source, upgrade)
