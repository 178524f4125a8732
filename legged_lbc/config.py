"""Typed configuration: dataclasses filled from YAML and `key.sub=value` overrides, validated on load.

Every error names the offending key: an unknown key suggests the nearest valid one, a value of the wrong
type names the expected type.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message names the key and the fix."""


def _nearest(key: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.0)
    return f"; did you mean '{close[0]}'?" if close else ""


def _convert(value: Any, typ: Any, path: str) -> Any:
    """Return `value` checked/converted to the annotated type `typ`."""
    origin = typing.get_origin(typ)
    args = typing.get_args(typ)
    if typ is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _convert(value, option, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"config key '{path}': expected {typ}, got {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"config key '{path}': expected one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{path}': expected a mapping for {typ.__name__}, got {value!r}")
        return _build(typ, value, path)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key '{path}': expected a list, got {value!r}")
        inner = args[0] if args else Any
        items = [_convert(v, inner, f"{path}[{i}]") for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{path}': expected a mapping, got {value!r}")
        vt = args[1] if len(args) == 2 else Any
        return {k: _convert(v, vt, f"{path}.{k}") for k, v in value.items()}
    if typ is float:
        if isinstance(value, str):  # YAML 1.1 reads exponents without a dot ("1e-4") as strings
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key '{path}': expected float, got {type(value).__name__} {value!r}")
        return float(value)
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key '{path}': expected int, got {type(value).__name__} {value!r}")
        return value
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{path}': expected bool, got {type(value).__name__} {value!r}")
        return value
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{path}': expected str, got {type(value).__name__} {value!r}")
        return value
    return value


def _build(cls: type[T], data: dict, prefix: str = "") -> T:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        path = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            raise ConfigError(f"unknown config key '{path}'{_nearest(key, list(fields))}")
        kwargs[key] = _convert(value, hints[key], path)
    missing = [n for n, f in fields.items() if n not in kwargs and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"config for {cls.__name__} at '{prefix or '<root>'}' is missing keys {missing}")
    obj = cls(**kwargs)
    if hasattr(obj, "validate"):
        obj.validate()
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split `a.b.c=value` into its key path and YAML-parsed value."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' must have the form key.sub=value")
    key, raw = text.split("=", 1)
    if not key:
        raise ConfigError(f"override '{text}' has an empty key; expected key.sub=value")
    return key.split("."), yaml.safe_load(raw)


def _apply_override(cls: type, data: dict, keys: list[str], value: Any) -> None:
    """Set data[k0][k1]...=value, checking each key against the dataclass schema."""
    node, typ, path = data, cls, ""
    for i, key in enumerate(keys):
        path = f"{path}.{key}" if path else key
        names = [f.name for f in dataclasses.fields(typ)] if dataclasses.is_dataclass(typ) else None
        if names is not None and key not in names:
            raise ConfigError(f"unknown config key '{path}'{_nearest(key, names)}")
        if i == len(keys) - 1:
            node[key] = value
            return
        sub_typ = typing.get_type_hints(typ)[key] if names is not None else Any
        if dataclasses.is_dataclass(sub_typ):
            if key not in node or node[key] is None:
                node[key] = dataclasses.asdict(sub_typ()) if _has_defaults(sub_typ) else {}
            node, typ = node[key], sub_typ
        else:
            node = node.setdefault(key, {})
            typ = Any


def _has_defaults(cls: type) -> bool:
    return all(f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
               for f in dataclasses.fields(cls))


def load_config(cls: type[T], path: str | Path | None = None, overrides: list[str] | None = None,
                data: dict | None = None) -> T:
    """Build a `cls` dataclass from a YAML file (and/or a dict), then apply `key.sub=value` overrides."""
    merged = read_config_file(path) if path is not None else {}
    if data:
        merged = deep_merge(merged, data)
    for text in overrides or []:
        keys, value = parse_override(text)
        _apply_override(cls, merged, keys, value)
    return _build(cls, merged)


BASE_KEY = "base"
"""A config file's `base: OTHER.yaml` (relative to it): that file is read first and this one's keys merged in."""


def read_config_file(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict:
    """A YAML config file as a dict, its `base` chain resolved (ConfigError naming a missing file or a cycle)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file '{path}' does not exist")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file '{path}' must hold a mapping at the top level")
    if BASE_KEY not in data:
        return data
    base = path.parent / str(data.pop(BASE_KEY))
    if base.resolve() in _seen + (path.resolve(),):
        raise ConfigError(f"config file '{path}': its base '{base}' leads back to itself")
    if not base.is_file():
        raise ConfigError(f"config file '{path}': its base '{base}' does not exist (the path is relative to it)")
    return deep_merge(read_config_file(base, _seen + (path.resolve(),)), data)


def deep_merge(base: dict, extra: dict) -> dict:
    """`base` with `extra`'s keys merged in, recursively (extra wins)."""
    out = dict(base)
    for k, v in extra.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out
