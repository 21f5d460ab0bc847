"""Strict YAML -> dataclass loading shared by every package.

Every config in the project is a (possibly nested) dataclass.  ``load_config`` reads a
YAML file and builds the dataclass, rejecting unknown keys, missing required keys, values of
the wrong type, NaN and infinite numbers (a field that means "no limit" by infinity says so
with ``field(metadata=ALLOW_INF)``; NaN is never accepted), duplicate keys and files that are
not UTF-8 text.  Range checks live in each dataclass' ``__post_init__`` and
raise :class:`ConfigError` through :func:`check`; the loader then prefixes the file and
the dotted key path, so every message says *where* the problem is::

    ConfigError: configs/robot/cr5.yaml: joints.max_velocity_rad_s[2]: must be > 0, got -1.0

Example:
    >>> from estimator.config import load_config
    >>> cfg = load_config("configs/gripper/ag95.yaml", GripperConfig)  # doctest: +SKIP
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

__all__ = ["ALLOW_INF", "ConfigError", "check", "from_dict", "int_at_least", "load_config", "load_yaml", "resolve_path",
           "to_dict"]

# Field metadata of a float field (or list of floats) that may be +-inf, e.g. a distance without limit.
ALLOW_INF = {"allow_inf": True}


class ConfigError(ValueError):
    """A config file or dict does not match its schema.  ``str()`` names file and key."""

    def __init__(self, message: str, *, source: str | None = None, key: str = "") -> None:
        self.source = source
        self.key = key
        self.reason = message
        where = ": ".join(p for p in (source, key) if p)
        super().__init__(f"{where}: {message}" if where else message)


def check(condition: bool, key: str, message: str) -> None:
    """Raise ConfigError for ``key`` (relative to the dataclass) unless ``condition``."""
    if not condition:
        raise ConfigError(message, key=key)


class _StrictLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last one)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        first_line: dict = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                seen = key in first_line
            except TypeError:  # an unhashable key: the base class reports it
                break
            if seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first given on line {first_line[key] + 1})",
                    key_node.start_mark)
            first_line[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file; a missing or binary file, a syntax error or a duplicate key becomes a ConfigError."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read file ({exc.strerror})", source=str(path)) from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not a YAML text file (not UTF-8 at byte {exc.start})", source=str(path)) from None
    if "\x00" in text:
        raise ConfigError(f"not a YAML text file (NUL byte at offset {text.index(chr(0))})", source=str(path))
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as exc:
        raise ConfigError(f"invalid YAML: {_one_line(exc)}", source=str(path)) from exc


def _one_line(exc: yaml.YAMLError) -> str:
    """PyYAML's multi-line message as one line: the problem and where (1-based line, column)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if problem and mark is not None:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return " ".join(str(exc).split())


def resolve_path(path: str | Path | None, base_dir: str | Path | None) -> Path | None:
    """A path from a config file: absolute as given, relative ones against ``base_dir`` (the file's folder)."""
    if path is None:
        return None
    path = Path(path)
    if path.is_absolute() or base_dir is None:
        return path
    return (Path(base_dir) / path).resolve()


def load_config(path: str | Path, cls: type[T]) -> T:
    """Load ``path`` (YAML) into the dataclass ``cls``; errors name the file and key."""
    data = load_yaml(path)
    if data is None:
        data = {}
    return from_dict(cls, data, source=str(path))


def _join(prefix: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{prefix}[{key}]"
    return f"{prefix}.{key}" if prefix else key


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, key: str, source: str | None, allow_inf: bool = False) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, key, source, allow_inf)
            except ConfigError as exc:
                errors.append(exc)
        if len(errors) == 1 and errors[0].key != key:  # the one arm's error inside a list or dataclass
            raise errors[0]
        if len(errors) == 1:  # ``X | None``: the reason of X
            raise ConfigError(errors[0].reason, source=source, key=key)
        raise ConfigError(f"expected {_type_name(tp)}, got {value!r}", source=source, key=key)
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"must be one of {list(args)}, got {value!r}", source=source, key=key)
        return value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, source=source, prefix=key)
    if origin in (list, tuple) or tp in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"expected a list, got {value!r}", source=source, key=key)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(
                    f"expected {len(args)} values, got {len(value)}", source=source, key=key
                )
            return tuple(_convert(a, v, _join(key, i), source, allow_inf) for i, (a, v) in enumerate(zip(args, value)))
        item = args[0] if args else Any
        out = [_convert(item, v, _join(key, i), source, allow_inf) for i, v in enumerate(value)]
        return tuple(out) if (origin is tuple or tp is tuple) else out
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"expected a mapping, got {value!r}", source=source, key=key)
        kt, vt = args if args else (Any, Any)
        return {_convert(kt, k, key, source): _convert(vt, v, _join(key, str(k)), source, allow_inf)
                for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"expected a number, got {value!r}", source=source, key=key)
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise ConfigError(f"must be a finite number, got {value}", source=source, key=key)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {value!r}", source=source, key=key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {value!r}", source=source, key=key)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}", source=source, key=key)
        return value
    if isinstance(tp, type) and issubclass(tp, Path):
        if not isinstance(value, (str, Path)):
            raise ConfigError(f"expected a path, got {value!r}", source=source, key=key)
        return Path(value)
    raise ConfigError(f"unsupported field type {tp!r}", source=source, key=key)


def from_dict(cls: type[T], data: Any, *, source: str | None = None, prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, strictly.

    Raises:
        ConfigError: unknown key, missing required key, wrong type, a NaN or infinite number
            (infinity only where the field's metadata is ``ALLOW_INF``), or a failed
            ``__post_init__`` check; the message names ``source`` and the dotted key.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"expected a mapping for {cls.__name__}, got {data!r}", source=source, key=prefix)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown key {unknown[0]!r} (allowed: {', '.join(sorted(fields))})",
            source=source,
            key=_join(prefix, unknown[0]),
        )
    kwargs = {}
    for name, field in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], _join(prefix, name), source,
                                    bool(field.metadata.get("allow_inf", False)))
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ConfigError("missing required key", source=source, key=_join(prefix, name))
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if exc.source is not None:
            raise
        raise ConfigError(exc.reason, source=source, key=_join(prefix, exc.key) if exc.key else prefix) from None


def to_dict(obj: Any) -> Any:
    """Dataclass -> plain YAML/JSON-able data (tuples become lists, Paths strings)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    return obj


def int_at_least(minimum: int):
    """argparse type: an integer >= ``minimum`` (argparse names the flag in its message)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value
    return parse
