"""The one mapping-to-dataclass loader of the package: a YAML/JSON mapping becomes a typed config.

Every config of the toolkit (training :class:`~hipose_bop.train.config.TrainConfig`, the network's
:class:`~hipose_bop.model.presets.NetworkConfig`, the synthetic dataset's
:class:`~hipose_bop.synth.config.DemoConfig`) is a dataclass built by :func:`load_dataclass`. It
checks every value against the field's type hint and fails with ONE line that names the file (or
record), the dotted key and the expected form::

    bad.yaml: unknown key 'dataset.nmae'; expected one of ['root', 'name', ...]
    bad.yaml: schedule.batch_size: expected an integer, got '32'
    bad.yaml: dataset: expected a mapping of DatasetConfig fields, got 3

Supported hints: ``bool``, ``int``, ``float`` (an int is accepted and becomes a float), ``str``,
``pathlib.Path`` (from a string), ``list[X]``, ``tuple[X, ...]`` and fixed ``tuple[X, Y]`` (from a
list or tuple), ``dict[K, V]`` (shallow), ``Any``, unions with ``None``, and nested dataclasses
(built from a nested mapping). A ``ValueError`` raised by the dataclass's own ``__post_init__``
checks is re-raised with the source in front. Floor 0 (stdlib only), so every floor can use it.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["load_dataclass", "check_value"]

T = TypeVar("T")

_MAX_REPR = 80


def _short(value: Any) -> str:
    """``repr(value)`` cut to one readable line (a whole YAML section would flood the message)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= _MAX_REPR else text[: _MAX_REPR - 3] + "..."


def _is_plain_class(hint: Any) -> bool:
    return isinstance(hint, type) and typing.get_origin(hint) is None


def _union_args(hint: Any) -> tuple[Any, ...] | None:
    origin = typing.get_origin(hint)
    return typing.get_args(hint) if origin in (typing.Union, types.UnionType) else None


def check_value(value: Any, hint: Any, where: str) -> Any:
    """``value`` checked (and lightly converted: int -> float, list -> tuple, str -> Path) against
    the type ``hint``; a ``ValueError`` "``where``: expected ..., got ..." otherwise."""
    args = _union_args(hint)
    if args is not None:
        if value is None and type(None) in args:
            return None
        members = [arg for arg in args if arg is not type(None)]
        # A value that already has one of the union's plain types keeps it (``Path | str`` must not
        # turn the string "timm" into a Path); otherwise the first member that accepts it wins.
        exact = [arg for arg in members if _is_plain_class(arg) and _has_type(value, arg)]
        errors = []
        for arg in exact + [arg for arg in members if arg not in exact]:
            try:
                return check_value(value, arg, where)
            except ValueError as error:
                errors.append(str(error))
        if value is None:
            raise ValueError(f"{where}: expected {_describe(hint)}, got None")
        raise ValueError(errors[0] if errors else f"{where}: bad value {_short(value)}")
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if isinstance(value, hint):
            return value
        return load_dataclass(hint, value, source="", where=where)
    origin = typing.get_origin(hint)
    sub = typing.get_args(hint)
    if origin is list:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where}: expected a list, got {_short(value)}")
        return [check_value(v, sub[0], f"{where}[{i}]") for i, v in enumerate(value)] if sub else list(value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where}: expected a list, got {_short(value)}")
        if not sub or (len(sub) == 2 and sub[1] is Ellipsis):
            item = sub[0] if sub else Any
            return tuple(check_value(v, item, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(sub):
            raise ValueError(f"{where}: expected a list of {len(sub)} items, got {_short(value)}")
        return tuple(check_value(v, h, f"{where}[{i}]") for i, (v, h) in enumerate(zip(value, sub)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: expected a mapping, got {_short(value)}")
        return dict(value)
    if hint is Any:
        return value
    if hint in (bool, int, float, str, Path):
        if not _has_type(value, hint) and not (hint is Path and isinstance(value, str)):
            raise ValueError(f"{where}: expected {_describe(hint)}, got {_short(value)}")
        if hint is float:
            return float(value)
        return Path(value) if hint is Path else value
    raise ValueError(f"{where}: unsupported type {hint}")


def _has_type(value: Any, hint: type) -> bool:
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    return isinstance(value, hint)


def _describe(hint: Any) -> str:
    names = {bool: "true/false", int: "an integer", float: "a number", str: "a string", Path: "a path (string)"}
    if hint in names:
        return names[hint]
    args = _union_args(hint)
    if args is not None:
        return " or ".join("null" if a is type(None) else _describe(a) for a in args)
    return str(hint)


def load_dataclass(cls: type[T], data: Any, *, source: str, where: str = "", base: T | None = None) -> T:
    """Build the dataclass ``cls`` from the mapping ``data``.

    Args:
        cls: a dataclass type; its fields' type hints drive the checks.
        data: a mapping of field names (None = empty); nested dataclass fields take nested mappings.
        source: what the mapping came from (a file path, ``"<dict>"``), put in front of every error.
        where: dotted key of ``data`` inside the whole config (``""`` for the top level).
        base: an instance whose values the fields missing from ``data`` keep (default: the
            dataclass defaults), e.g. a named preset that the file overrides.

    Raises:
        ValueError: one line ``"<source>: <problem>"``: not a mapping, an unknown key (all of them
            named, with the expected field names), a wrongly typed value, or the dataclass's own
            ``__post_init__`` check.
    """
    prefix = f"{source}: " if source else ""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ValueError(f"{prefix}{where or 'top level'}: expected a mapping of {cls.__name__} fields, "
                         f"got {_short(data)}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]  # T is any dataclass, unbounded
    unknown = [key for key in data if key not in names]
    if unknown:
        keys = ", ".join(f"'{where}.{key}'" if where else f"'{key}'" for key in unknown)
        raise ValueError(f"{prefix}unknown key{'s' if len(unknown) > 1 else ''} {keys}; expected one of {names}")
    kwargs = {}
    for name in names:
        if name not in data:
            continue
        key = f"{where}.{name}" if where else name
        try:
            kwargs[name] = check_value(data[name], hints[name], key)
        except ValueError as error:
            raise ValueError(f"{prefix}{error}") from None
    try:
        if base is not None:
            return dataclasses.replace(base, **kwargs)  # type: ignore[type-var]  # as above
        return cls(**kwargs)
    except ValueError as error:
        raise ValueError(f"{prefix}{error}") from None
