"""Frozen-dataclass configs and the one override syntax shared by every entry point.

Every component exposes a frozen dataclass built by a ``default_config()`` function.
Experiment configs nest them. Users change any field with ``key.sub=value`` strings::

    cfg = apply_overrides(cfg, ["train.num_iters=50", "env.obj=mug", "policy.hidden=(64,64)"])

Unknown keys and unparsable values raise :class:`ConfigError` naming the valid keys,
so a typo never silently falls back to a default.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import types
import typing
from typing import Any, Iterable, Mapping


class ConfigError(ValueError):
    """A config key or value is invalid; the message lists what is valid."""


def _field_types(cls) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # forward refs that cannot be resolved: fall back to raw annotations
        return {f.name: f.type for f in dataclasses.fields(cls)}


def flatten(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """Flattens a nested dataclass config into ``{"a.b.c": value}``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out.update(flatten(value, key + "."))
        else:
            out[key] = value
    return out


def flatten_dict(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flattens :func:`to_dict` (or its JSON) output into ``{"a.b.c": value}``, lists as tuples."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, Mapping):
            out.update(flatten_dict(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = tuple(v) if isinstance(v, list) else v
    return out


def valid_keys(cfg: Any) -> list[str]:
    return sorted(flatten(cfg))


def _parse_literal(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text  # bare words are strings: env.obj=mug


def _coerce(value: Any, typ: Any, key: str) -> Any:
    """Converts a parsed literal to the declared field type, or raises ConfigError."""
    origin = typing.get_origin(typ)
    args = typing.get_args(typ)
    if typ is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"{key}: cannot use {value!r} as {typ}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{key}: {value!r} is not one of {list(args)}")
        return value
    if origin in (tuple, list):
        if isinstance(value, (int, float, str)) and not isinstance(value, bool):
            value = (value,)
        if not isinstance(value, (tuple, list)):
            raise ConfigError(f"{key}: expected a tuple like (1,2), got {value!r}")
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], key) for v in value)
        if origin is tuple and args:
            if len(args) != len(value):
                raise ConfigError(f"{key}: expected {len(args)} values, got {value!r}")
            return tuple(_coerce(v, a, key) for v, a in zip(value, args))
        return tuple(value) if origin is tuple else list(value)
    if typ is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        raise ConfigError(f"{key}: expected true/false, got {value!r}")
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if typ is str:
        return str(value)
    return value


def replace_path(cfg: Any, key: str, value: Any, *, parse: bool = False) -> Any:
    """Returns ``cfg`` with the dotted field ``key`` set to ``value`` (type-checked)."""
    head, _, rest = key.partition(".")
    names = {f.name for f in dataclasses.fields(cfg)}
    if head not in names:
        raise ConfigError(
            f"unknown config key {key!r}; valid keys: {', '.join(valid_keys(cfg))}"
        )
    current = getattr(cfg, head)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"{key!r}: {head!r} is a value, not a section")
        return dataclasses.replace(cfg, **{head: replace_path(current, rest, value, parse=parse)})
    if dataclasses.is_dataclass(current):
        raise ConfigError(
            f"{key!r} is a section; set one of its fields: "
            + ", ".join(valid_keys(current))
        )
    if parse and isinstance(value, str):
        value = _parse_literal(value)
    value = _coerce(value, _field_types(type(cfg))[head], key)
    return dataclasses.replace(cfg, **{head: value})


def parse_override(text: str) -> tuple[str, str]:
    if "=" not in text:
        raise ConfigError(f"override {text!r} is not of the form key.sub=value")
    key, value = text.split("=", 1)
    return key.strip(), value.strip()


def apply_overrides(cfg: Any, overrides: Iterable[str] | Mapping[str, Any] = ()) -> Any:
    """Applies ``key.sub=value`` strings (or a mapping) to a frozen dataclass config."""
    if isinstance(overrides, Mapping):
        for key, value in overrides.items():
            cfg = replace_path(cfg, key, value)
        return cfg
    for text in overrides:
        key, value = parse_override(text)
        cfg = replace_path(cfg, key, value, parse=True)
    return cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    """Nested plain-dict view (JSON-serialisable for tuples/str/numbers)."""
    return dataclasses.asdict(cfg)


def to_json(cfg: Any) -> str:
    return json.dumps(to_dict(cfg), indent=2, sort_keys=True)


def from_dict(cfg: Any, data: Mapping[str, Any]) -> Any:
    """Rebuilds a config of the same type as ``cfg`` from :func:`to_dict` output."""
    return apply_overrides(cfg, flatten_dict(data))
