"""Configuration loading: YAML (``yaml.safe_load`` only) into frozen dataclasses.

Every loader rejects unknown keys with a message that names the key, its path
and the file, and lets the dataclass ``__post_init__`` do physical validation.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from railsim.params import AdhesionLevels, PolachParams, VehicleParams

T = TypeVar("T")

REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG_DIR = REPO_ROOT / "configs"
DEFAULT_VEHICLE = CONFIG_DIR / "vehicles" / "mk3.yaml"
DEFAULT_LEVELS = CONFIG_DIR / "adhesion_levels.yaml"


class ConfigError(ValueError):
    """A configuration file is missing, malformed, or has unknown/invalid keys."""


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping with ``safe_load``; errors name the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def _unwrap_optional(tp):
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def build_dataclass(cls: type[T], data: Any, source: str = "<config>", path: str = "") -> T:
    """Build dataclass ``cls`` from a nested mapping, strictly.

    Unknown keys raise :class:`ConfigError` naming ``source`` and the dotted key
    path; missing required keys likewise. Nested dataclass fields, ``list[...]``
    of dataclasses and ``dict[str, dataclass]`` are built recursively. Validation
    errors from ``__post_init__`` are re-raised with the file and key path.
    """
    where = f"{source}: {path}" if path else f"{source}:"
    if not isinstance(data, dict):
        raise ConfigError(f"{where} expected a mapping for {cls.__name__}, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(known))
    if unknown:
        prefix = f"{path}." if path else ""
        raise ConfigError(
            f"{source}: unknown key(s) {', '.join(prefix + str(k) for k in unknown)} "
            f"for {cls.__name__}; known keys: {', '.join(sorted(known))}"
        )
    kwargs = {}
    for name, f in known.items():
        key_path = f"{path}.{name}" if path else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{source}: missing required key {key_path} for {cls.__name__}")
            continue
        kwargs[name] = _convert(hints[name], data[name], source, key_path)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: {path or cls.__name__}: {exc}") from None


def _convert(tp, value, source: str, path: str):
    tp = _unwrap_optional(tp)
    origin = typing.get_origin(tp)
    if value is None:
        return None
    if dataclasses.is_dataclass(tp):
        return build_dataclass(tp, value, source, path)
    if origin in (list, tuple) and typing.get_args(tp):
        inner = typing.get_args(tp)[0]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: {path}: expected a list, got {type(value).__name__}")
        items = [_convert(inner, v, source, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict and typing.get_args(tp):
        inner = typing.get_args(tp)[1]
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: {path}: expected a mapping, got {type(value).__name__}")
        return {k: _convert(inner, v, source, f"{path}.{k}") for k, v in value.items()}
    if tp is float:
        if isinstance(value, str):
            # PyYAML (YAML 1.1) reads `2.0e6` (no exponent sign) as a string.
            try:
                return float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: {path}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: {path}: expected an integer, got {value!r}")
        return value
    if tp is str and not isinstance(value, str):
        raise ConfigError(f"{source}: {path}: expected a string, got {value!r}")
    if tp is bool and not isinstance(value, bool):
        raise ConfigError(f"{source}: {path}: expected true/false, got {value!r}")
    return value


def load_config(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Load ``cls`` from a YAML file (optionally one top-level ``section`` of it)."""
    data = read_yaml(path)
    if section is not None:
        if section not in data:
            raise ConfigError(f"{path}: missing section {section!r}")
        data = data[section]
    return build_dataclass(cls, data, source=str(path), path=section or "")


def repo_path(path: str | Path) -> Path:
    """``path`` as given when absolute, else relative to the repository root (config-file paths)."""
    path = Path(path)
    return path if path.is_absolute() else REPO_ROOT / path


def load_vehicle(path: str | Path = DEFAULT_VEHICLE) -> VehicleParams:
    """The vehicle parameter set (default: ``configs/vehicles/mk3.yaml``)."""
    return load_config(VehicleParams, path)


def load_adhesion_levels(path: str | Path = DEFAULT_LEVELS) -> AdhesionLevels:
    """The Polach parameters of the four levels (default: ``configs/adhesion_levels.yaml``)."""
    return load_config(AdhesionLevels, path)


__all__ = [
    "CONFIG_DIR", "REPO_ROOT", "ConfigError", "PolachParams", "build_dataclass", "load_adhesion_levels",
    "load_config", "load_vehicle", "read_yaml", "repo_path",
]
