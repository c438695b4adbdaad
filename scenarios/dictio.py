"""Frozen-dataclass <-> JSON dict conversion that rejects unknown keys by name.

``from_dict(cls, d, path, err)`` builds ``cls`` from ``d`` following the field
type hints (nested dataclasses, ``tuple[X, ...]``, fixed tuples, ``X | None``,
bool/int/float/str); any unknown or missing key or wrong type raises ``err``
with the dotted path of the bad value (``spec.arms[2].lanes_in``).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any


def from_dict(cls: type, d: Any, path: str, err: type[ValueError] = ValueError) -> Any:
    """Build dataclass ``cls`` from a JSON-like dict (see the module docstring)."""
    return _value(cls, d, path, err)


def to_jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: to_jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [to_jsonable(x) for x in v]
    return v


def _value(tp: Any, v: Any, path: str, err: type[ValueError]) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
        return v
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if v is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        assert len(inner) == 1, tp
        return _value(inner[0], v, path, err)
    if dataclasses.is_dataclass(tp):
        if not isinstance(v, dict):
            raise err(f"{path}: expected an object, got {type(v).__name__} {v!r}")
        hints = typing.get_type_hints(tp)
        fields = {f.name: f for f in dataclasses.fields(tp)}
        unknown = sorted(set(v) - set(fields))
        if unknown:
            raise err(f"{path}: unknown key(s) {unknown}; known: {sorted(fields)}")
        kwargs = {}
        for name, f in fields.items():
            if name in v:
                kwargs[name] = _value(hints[name], v[name], f"{path}.{name}", err)
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise err(f"{path}: missing required key {name!r}")
        try:
            return tp(**kwargs)
        except err as e:
            raise err(f"{path}: {e}") from None
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(v, (list, tuple)):
            raise err(f"{path}: expected a list, got {type(v).__name__} {v!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(args[0], x, f"{path}[{i}]", err) for i, x in enumerate(v))
        if len(v) != len(args):
            raise err(f"{path}: expected {len(args)} values, got {len(v)}: {v!r}")
        return tuple(
            _value(a, x, f"{path}[{i}]", err) for i, (a, x) in enumerate(zip(args, v, strict=True))
        )
    if tp is bool:
        if not isinstance(v, bool):
            raise err(f"{path}: expected true/false, got {v!r}")
        return v
    if tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise err(f"{path}: expected an integer, got {v!r}")
        return v
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise err(f"{path}: expected a number, got {v!r}")
        return float(v)
    if tp is str:
        if not isinstance(v, str):
            raise err(f"{path}: expected a string, got {v!r}")
        return v
    raise TypeError(f"unsupported field type {tp!r} at {path}")  # internal: new field type
