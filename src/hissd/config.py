"""Configs are frozen dataclasses; this module applies ``key=value`` overrides and YAML.

Values are parsed with YAML's scalar rules (``1e-4`` is a float, ``true`` a bool,
``null`` None) and cast to the field's declared type, so a typo fails loudly with the
field's name instead of silently training something else.
"""

from __future__ import annotations

import contextlib
import dataclasses
import types
import typing
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hissd.errors import HissdError

C = TypeVar("C")


class ConfigError(HissdError):
    """An override or config file that does not fit the config's fields."""


def _cast(config_type: type, name: str, value: Any) -> Any:
    hints = typing.get_type_hints(config_type)
    hint = hints[name]
    origin = typing.get_origin(hint)
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if value is None:
        if type(None) in typing.get_args(hint):
            return None
        raise ConfigError(f"config field {name!r} may not be null")
    target = (
        args[0]
        if origin in (typing.Union, types.UnionType) and args
        else hint
    )
    if dataclasses.is_dataclass(target) and isinstance(value, dict):
        return from_dict(target, value)
    if typing.get_origin(target) is tuple:
        # a command line's ``hidden=256,256`` reaches here as the one string "256,256"
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",")] if "," in value else [value]
        items = value if isinstance(value, list | tuple) else [value]
        element = (typing.get_args(target) or (Any,))[0]
        return tuple(_cast_scalar(element, name, v) for v in items)
    return _cast_scalar(target, name, value)


def _cast_scalar(target: Any, name: str, value: Any) -> Any:
    """``value`` as the scalar type ``target`` (int, float, str, bool; others unchanged)."""
    if target in (int, float) and isinstance(value, str):
        with contextlib.suppress(yaml.YAMLError):  # left as it is: the cast names it
            value = yaml.safe_load(value)
    try:
        if target is bool and not isinstance(value, bool):
            raise ValueError
        if target is int and isinstance(value, float) and not value.is_integer():
            raise ValueError
        return target(value) if target in (int, float, str, bool) else value
    except (TypeError, ValueError):
        raise ConfigError(
            f"config field {name!r}: expected {getattr(target, '__name__', target)}, got {value!r}"
        ) from None


def from_dict(config_type: type[C], values: dict[str, Any]) -> C:
    """Build ``config_type`` from a (possibly partial) dict, checking every key."""
    return replace(config_type(), values)


def replace(config: C, values: dict[str, Any]) -> C:
    names = {f.name for f in dataclasses.fields(config)}
    changes = {}
    for key, value in values.items():
        if key not in names:
            raise ConfigError(
                f"unknown config field {key!r} for {type(config).__name__}: "
                f"expected one of {', '.join(sorted(names))}"
            )
        changes[key] = _cast(type(config), key, value)
    return dataclasses.replace(config, **changes)


def apply_overrides(config: C, overrides: Iterable[str]) -> C:
    """Apply ``key=value`` strings (the command line's trailing arguments)."""
    values = {}
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r}: expected key=value")
        values[key.strip()] = yaml.safe_load(raw) if raw.strip() else None
    return replace(config, values)


def load_yaml(config_type: type[C], path: str | Path) -> C:
    try:
        values = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"{path}: cannot read config ({e})") from None
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: expected a mapping of config fields")
    return from_dict(config_type, values)

