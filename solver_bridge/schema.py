"""Typed, range-checked parameter records.

Every physical parameter of the twin is a field of a frozen dataclass declared with
:func:`param`, which records its unit and admissible range. :func:`validate` checks a
record tree against those declarations and :func:`from_mapping` builds a record tree
from nested mappings (a parsed TOML file), rejecting unknown keys. Errors name the
dotted field path, so a user can fix a config file from the one-line message.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


class ParameterError(ValueError):
    """A parameter is unknown, of the wrong type or out of range.

    ``field`` is the dotted path of the offending field (``fastening.clipped.k_z_n_per_m``).
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


def param(
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    doc: str = "",
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """Declare a dataclass field with its unit, bounds and meaning.

    ``lo``/``hi`` are inclusive unless ``lo_open`` (then ``value > lo`` is required,
    the usual case for stiffnesses and lengths).
    """
    meta = {"unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _check_number(path: str, value: Any, meta: Mapping[str, Any]) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(path, f"expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise ParameterError(path, f"must be finite, got {value}")
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = meta.get("unit") or ""
    if lo is not None:
        if meta.get("lo_open") and not value > lo:
            raise ParameterError(path, f"must be > {lo:g} {unit}, got {value:g}".rstrip())
        if not meta.get("lo_open") and value < lo:
            raise ParameterError(path, f"must be >= {lo:g} {unit}, got {value:g}".rstrip())
    if hi is not None and value > hi:
        raise ParameterError(path, f"must be <= {hi:g} {unit}, got {value:g}".rstrip())


def validate(record: Any, prefix: str = "") -> None:
    """Check every declared bound in a record tree; raise :class:`ParameterError`.

    Records may define ``_check(self, prefix)`` for cross-field rules (called after
    the per-field checks).
    """
    for f in dataclasses.fields(record):
        path = f"{prefix}{f.name}"
        value = getattr(record, f.name)
        meta = f.metadata
        if dataclasses.is_dataclass(value):
            validate(value, path + ".")
        elif isinstance(value, (tuple, list)):
            for i, item in enumerate(value):
                if dataclasses.is_dataclass(item):
                    validate(item, f"{path}[{i}].")
                elif isinstance(item, (int, float)) and "lo" in meta:
                    _check_number(f"{path}[{i}]", item, meta)
        elif isinstance(value, bool):
            continue  # a switch: its type was checked when it was read
        elif isinstance(value, (int, float)) and "lo" in meta:
            _check_number(path, value, meta)
    check = getattr(record, "_check", None)
    if check is not None:
        check(prefix)


def _resolve_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(path: str, hint: Any, value: Any) -> Any:
    """Convert a TOML value to the declared field type."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _coerce(path, non_none[0], value)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, Mapping):
            raise ParameterError(path, f"expected a table, got {type(value).__name__}")
        return from_mapping(hint, value, path + ".")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ParameterError(path, f"expected an array, got {type(value).__name__}")
        item_hint = args[0] if args else Any
        return tuple(_coerce(f"{path}[{i}]", item_hint, v) for i, v in enumerate(value))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(path, f"expected a number, got {type(value).__name__}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(path, f"expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ParameterError(path, f"expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ParameterError(path, f"expected a string, got {value!r}")
        return value
    return value


def from_mapping(cls: type[T], data: Mapping[str, Any], prefix: str = "", base: Any = None) -> T:
    """Build a record of type ``cls`` from a nested mapping, defaults for what is absent.

    Absent fields keep the value they have in ``base`` (default: ``cls()``), at every
    depth: a table that sets one field of a nested record keeps that record's other
    defaults *as its parent declares them* (the clipped fastening keeps the published
    lateral stiffness when only its vertical one is given).
    Unknown keys raise :class:`ParameterError` naming them (a typo in a config file
    must not silently fall back to a default).
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    hints = _resolve_hints(cls)
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ParameterError(f"{prefix}{key}", f"unknown field (known: {known})")
    if base is None:
        base = cls()
    kwargs = {}
    for name in data:
        hint = hints[name]
        current = getattr(base, name)
        if dataclasses.is_dataclass(hint) and dataclasses.is_dataclass(current) and isinstance(data[name], Mapping):
            kwargs[name] = from_mapping(type(current), data[name], f"{prefix}{name}.", current)
        else:
            kwargs[name] = _coerce(f"{prefix}{name}", hint, data[name])
    return dataclasses.replace(base, **kwargs)


def to_mapping(record: Any) -> dict[str, Any]:
    """Nested plain-dict form of a record tree (tuples become lists), for TOML/JSON."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_mapping(value)
        elif isinstance(value, tuple):
            out[f.name] = [to_mapping(v) if dataclasses.is_dataclass(v) else v for v in value]
        elif value is None:
            continue
        else:
            out[f.name] = value
    return out
