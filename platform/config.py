"""One config tree: dataclass schemas, a YAML preset and ``key=value`` overrides, merged with OmegaConf.

A component declares a dataclass config beside its code; a driver composes them into one root
dataclass and calls :func:`load_config` once. Every failure is a :class:`ConfigError` that names
the dotted key, the value given, the type expected and where the value came from (the preset
file, or "command line"); so is a value outside the range its field states (platform/checks.py). The
result is a fresh dataclass instance; bad input never half-applies.

    cfg = load_config(GstConfig, preset_path("gst", "smoke"), ["iters=3", "model.name=ViT-B-32"])
"""

from __future__ import annotations

import dataclasses
import enum
import importlib.util
import re
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ela.platform.checks import validate

T = TypeVar("T")

COMMAND_LINE = "command line"
PRESET_PACKAGE = "ela.orchestration"  # presets live in orchestration/conf/<pipeline>/<name>.yaml
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class ConfigError(ValueError):
    """A config value that cannot be used; the message names key, value, expected type and source."""

    def __init__(self, message: str, key: str = "", value: Any = None, expected: str = "", source: str = ""):
        super().__init__(message)
        self.key = key  # full dotted path, "" when the error is about a whole file or override
        self.value = value  # the value given
        self.expected = expected  # the expected type, in words
        self.source = source  # the preset file, "command line", or "preset (dict)"


# ---------------------------------------------------------------------------------------------
# Types: what the schema expects at a dotted key


def _unwrap_optional(hint: Any) -> Any:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


def _type_name(hint: Any) -> str:
    """``int``, ``list[str]``, ``Color (one of RED, GREEN)``, ``Model or None`` for a type hint."""
    inner = _unwrap_optional(hint)
    if inner is not hint:
        return f"{_type_name(inner)} or None"
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return f"{hint.__name__} (one of {', '.join(m.name for m in hint)})"
    if hint is Any:
        return "any value"
    if isinstance(hint, type) and not typing.get_args(hint):
        return hint.__name__
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is not None:
        return f"{getattr(origin, '__name__', str(origin))}[{', '.join(_type_name(a) for a in args)}]"
    return str(hint).replace("typing.", "")


def _fields(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls)}


def _child_hint(hint: Any, part: str, key: str, value: Any, source: str) -> Any:
    """The hint one level below ``hint`` at ``part``; an unknown key is a ConfigError."""
    inner = _unwrap_optional(hint)
    if dataclasses.is_dataclass(inner):
        fields = _fields(inner)
        if part not in fields:
            parent = key.rpartition(".")[0] or "<top level>"
            raise ConfigError(
                f"{source}: unknown key '{key}' (value {value!r}); known keys at {parent}: "
                f"{', '.join(fields)}",
                key=key,
                value=value,
                expected=f"one of {', '.join(fields)}",
                source=source,
            )
        return fields[part]
    origin, args = typing.get_origin(inner), typing.get_args(inner)
    if origin in (dict, Mapping) or inner is dict:
        return args[1] if len(args) == 2 else Any
    if origin in (list, tuple, Sequence) or inner in (list, tuple):
        if not part.isdigit():
            raise ConfigError(
                f"{source}: key '{key}': {part!r} is not a list index (expected an integer)",
                key=key,
                value=value,
                expected="an integer list index",
                source=source,
            )
        return args[0] if args else Any
    if inner is Any:
        return Any
    parent = key.rpartition(".")[0]
    raise ConfigError(
        f"{source}: key '{key}': '{parent}' is of type {_type_name(hint)} and has no sub-keys",
        key=key,
        value=value,
        expected=_type_name(hint),
        source=source,
    )


def _hint_at(schema: type, key: str, value: Any = None, source: str = "") -> Any:
    hint: Any = schema
    for i, part in enumerate(key.split(".")):
        hint = _child_hint(hint, part, ".".join(key.split(".")[: i + 1]), value, source)
    return hint


# ---------------------------------------------------------------------------------------------
# Applying values one key at a time, so every failure knows its key and value


def _set(cfg: DictConfig, key: str, value: Any, hint: Any, source: str) -> None:
    try:
        OmegaConf.update(cfg, key, value, merge=False)
    except OmegaConfBaseException as e:
        reason = (getattr(e, "msg", None) or str(e)).splitlines()[0]
        raise ConfigError(
            f"{source}: key '{key}': value {value!r} is not a valid {_type_name(hint)} ({reason})",
            key=key,
            value=value,
            expected=_type_name(hint),
            source=source,
        ) from None


def _apply(cfg: DictConfig, key: str, hint: Any, value: Any, source: str) -> None:
    """Set ``value`` at dotted ``key``, descending into mappings and lists of dataclasses."""
    inner = _unwrap_optional(hint)
    origin = typing.get_origin(inner)
    if isinstance(value, Mapping) and (dataclasses.is_dataclass(inner) or origin is dict or inner is dict):
        current = OmegaConf.select(cfg, key, default=None) if key else cfg
        if not isinstance(current, DictConfig):  # None, missing or absent: start from the defaults
            start = OmegaConf.structured(inner) if dataclasses.is_dataclass(inner) else {}
            _set(cfg, key, start, hint, source)
        for k, v in value.items():
            child = f"{key}.{k}" if key else str(k)
            _apply(cfg, child, _child_hint(inner, str(k), child, v, source), v, source)
        return
    elem = typing.get_args(inner)[0] if origin is list and typing.get_args(inner) else None
    if isinstance(value, list) and dataclasses.is_dataclass(elem):
        _set(cfg, key, [OmegaConf.structured(elem) for _ in value], hint, source)
        for i, v in enumerate(value):
            _apply(cfg, f"{key}.{i}", elem, v, source)
        return
    _set(cfg, key, value, hint, source)


def _prepare_path(cfg: DictConfig, cls: type, key: str, value: Any) -> None:
    """Make the parents of an override's dotted ``key`` exist: an optional dataclass that is None
    starts from its defaults (``teacher.width=5``); a list index must exist already."""
    parts = key.split(".")
    for i in range(1, len(parts)):
        prefix = ".".join(parts[:i])
        node = OmegaConf.select(cfg, prefix, default=None)
        hint = _hint_at(cls, prefix, value, COMMAND_LINE)
        if node is None and dataclasses.is_dataclass(_unwrap_optional(hint)):
            _set(cfg, prefix, OmegaConf.structured(_unwrap_optional(hint)), hint, COMMAND_LINE)
        if isinstance(node, ListConfig) and parts[i].isdigit() and int(parts[i]) >= len(node):
            raise ConfigError(
                f"{COMMAND_LINE}: key '{key}' (value {value!r}): list '{prefix}' has "
                f"{len(node)} items, so index {parts[i]} does not exist "
                f"(expected an index below {len(node)})",
                key=key,
                value=value,
                expected=f"an index below {len(node)}",
                source=COMMAND_LINE,
            )


def _parse_override(item: str) -> tuple[str, Any]:
    if not isinstance(item, str) or "=" not in item or not item.split("=", 1)[0].strip():
        raise ConfigError(
            f"{COMMAND_LINE}: override {item!r} is not key=value "
            "(expected e.g. iters=3 or model.name=ViT-B-32)",
            value=item,
            expected="key=value",
            source=COMMAND_LINE,
        )
    key, text = (s.strip() for s in item.split("=", 1))
    if text == "":
        return key, ""
    try:
        return key, yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(
            f"{COMMAND_LINE}: key '{key}': value {text!r} is not valid YAML ({e})",
            key=key,
            value=text,
            expected="a YAML value",
            source=COMMAND_LINE,
        ) from None


def _read_preset(preset: str | Path) -> dict:
    path = Path(preset)
    if not path.is_file():
        raise ConfigError(f"preset file '{path}' does not exist", value=str(path), source=str(path))
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise ConfigError(
            f"preset file '{path}' is not valid YAML: {e}", value=str(path), source=str(path)
        ) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"preset file '{path}' must hold a mapping of keys to values at the top level, "
            f"got a {type(data).__name__}",
            value=data,
            expected="a mapping",
            source=str(path),
        )
    return data


# ---------------------------------------------------------------------------------------------
# The public door


def load_config(
    schema: type[T] | T, preset: str | Path | dict | None = None, overrides: Sequence[str] = ()
) -> T:
    """Build a config: the dataclass ``schema``'s defaults, then ``preset``, then ``overrides``.

    ``schema`` is a dataclass (or an instance, whose values become the defaults). ``preset`` is a
    YAML file path or a dict; ``overrides`` are ``key=value`` strings whose values parse as YAML
    (``iters=3``, ``flag=true``, ``tags=[a,b]``; ``key=`` is the empty string). Required fields
    (``omegaconf.MISSING``) must be set by then. Returns a new instance of the schema's class with
    interpolations resolved, each value checked against its field's range (platform/checks.py). Every
    failure raises :class:`ConfigError`.
    """
    cls = schema if isinstance(schema, type) else type(schema)
    if not dataclasses.is_dataclass(cls):
        raise ConfigError(f"config schema {cls!r} is not a dataclass", value=cls, expected="a dataclass")
    if isinstance(overrides, str):  # a lone string would be split into characters
        overrides = [overrides]
    cfg = OmegaConf.structured(schema)
    if preset is not None:
        if isinstance(preset, Mapping):
            data, source = dict(preset), "preset (dict)"
        else:
            data, source = _read_preset(preset), str(preset)
        _apply(cfg, "", cls, data, source)
    for item in overrides:
        key, value = _parse_override(item)
        hint = _hint_at(cls, key, value, COMMAND_LINE)  # unknown keys fail here, before any change
        _prepare_path(cfg, cls, key, value)
        _apply(cfg, key, hint, value, COMMAND_LINE)
    try:
        _check_required(cfg, cls, preset)
        built = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as e:  # an interpolation that points nowhere
        key = str(getattr(e, "full_key", "") or "")
        raise ConfigError(
            f"config key '{key}' cannot be resolved: {str(e).splitlines()[0]}", key=key
        ) from None
    except ConfigError:
        raise
    except ValueError as e:  # a config's own __post_init__ check (it names its key and value)
        raise ConfigError(str(e)) from None
    return validate(built)  # type: ignore[return-value]


def _check_required(cfg: DictConfig, cls: type, preset: Any) -> None:
    missing = sorted(re.sub(r"\[(\d+)\]", r".\1", k) for k in OmegaConf.missing_keys(cfg))
    if not missing:
        return
    where = f"preset '{preset}'" if isinstance(preset, str | Path) else "the preset"
    parts = [f"'{k}' (expected {_type_name(_hint_at(cls, k))})" for k in missing]
    raise ConfigError(
        f"missing required value for key {', '.join(parts)}: set it in {where} or on the "
        f"{COMMAND_LINE} as {missing[0]}=VALUE",
        key=missing[0],
        value="???",
        expected=_type_name(_hint_at(cls, missing[0])),
        source="schema defaults",
    )


def _as_conf(cfg: Any) -> DictConfig | ListConfig:
    if isinstance(cfg, DictConfig | ListConfig):
        return cfg
    if dataclasses.is_dataclass(cfg):
        return OmegaConf.structured(cfg)
    if isinstance(cfg, Mapping):
        return OmegaConf.create(dict(cfg))
    raise TypeError(f"expected a dataclass instance, DictConfig or dict, got {type(cfg).__name__}")


def to_yaml(cfg: Any) -> str:
    """The config (dataclass instance, DictConfig or dict) as YAML, resolved, enums by name."""
    return OmegaConf.to_yaml(_as_conf(cfg), resolve=True)


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as nested plain dicts and lists (enums by name), e.g. for JSON."""
    return OmegaConf.to_container(_as_conf(cfg), resolve=True, enum_to_str=True)  # type: ignore[return-value]


def flatten(cfg: Any) -> dict[str, Any]:
    """The config as ``{"model.name": "ViT-B-32", "iters": 3, ...}`` (lists kept whole), for MLflow params."""
    out: dict[str, Any] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, dict) and node:
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            out[prefix] = node

    walk("", to_dict(cfg))
    return out


# ---------------------------------------------------------------------------------------------
# Presets: orchestration/conf/<pipeline>/<name>.yaml inside the installed package


def preset_dir(pipeline: str, root: str | Path | None = None) -> Path:
    """The folder of ``pipeline``'s presets: ``<root>/<pipeline>``, or without ``root`` the ``conf/``
    of the pipeline's package in the installed ``ela.orchestration`` (found without importing it)."""
    if not _NAME.match(pipeline):
        raise ConfigError(
            f"pipeline name {pipeline!r} is not a plain name", value=pipeline, expected="a name"
        )
    if root is None:
        spec = importlib.util.find_spec(PRESET_PACKAGE)
        if spec is None or not spec.submodule_search_locations:
            raise ConfigError(f"package {PRESET_PACKAGE} is not installed; cannot find presets")
        return Path(next(iter(spec.submodule_search_locations))) / pipeline / "conf"
    return Path(root) / pipeline


def list_presets(pipeline: str, root: str | Path | None = None) -> list[str]:
    """The preset names (file stems) known for ``pipeline``, sorted; [] when it has none."""
    folder = preset_dir(pipeline, root)
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def preset_path(pipeline: str, name: str, root: str | Path | None = None) -> Path:
    """The path of preset ``<pipeline>/<name>.yaml``; a ConfigError listing the known names if absent."""
    if not _NAME.match(name) or name.endswith(".yaml"):
        raise ConfigError(
            f"preset name {name!r} is not a plain name (e.g. 'smoke')", value=name, expected="a name"
        )
    path = preset_dir(pipeline, root) / f"{name}.yaml"
    if not path.is_file():
        known = list_presets(pipeline, root)
        raise ConfigError(
            f"no preset '{name}' for pipeline '{pipeline}' (looked for {path}); known presets: "
            f"{', '.join(known) if known else 'none'}",
            key=pipeline,
            value=name,
            expected=f"one of {', '.join(known)}" if known else "an existing preset",
            source=str(path),
        )
    return path
