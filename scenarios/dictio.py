"""Frozen-dataclass <-> JSON dict conversion that rejects unknown keys by name.

``from_dict(cls, d, path, err)`` builds ``cls`` from ``d`` following the field
type hints (nested dataclasses, ``tuple[X, ...]``, fixed tuples, ``X | None``,
bool/int/float/str); any unknown or missing key or wrong type raises ``err``
with the dotted path of the bad value (``spec.arms[2].lanes_in``).

The key check on its own is :func:`check_keys` (any mapping against any allowed
names) and :func:`check_fields` (a mapping against a dataclass's fields): every
config loader, option dict and override set in the project refuses unknown keys
through them, with one message form::

    WHERE: unknown WHAT ['lanez'] (did you mean 'lanes'?); known: ['lanes', ...]

naming the unknown keys, the closest allowed name for each near miss, every
allowed key and, when the caller knows it, where the keys came from (a file, a
command-line option, a section of a config).
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Callable, Iterable
from typing import Any


def unknown_keys_message(
    unknown: Iterable[Any],
    allowed: Iterable[Any],
    what: str = "key(s)",
    where: str | None = None,
) -> str:
    """The message for ``unknown`` keys (see the module docstring).

    Args:
        unknown: the keys that are not allowed.
        allowed: every allowed key (listed sorted).
        what: what the keys are, e.g. ``"config key(s)"``, ``"LidarConfig keys"``.
        where: where the keys came from (``"gen.json: record"``); omitted when None.
    """
    unknown = sorted(unknown, key=str)
    names = sorted(allowed, key=str)
    close = {}
    for k in unknown:
        match = difflib.get_close_matches(str(k), [str(n) for n in names], n=1, cutoff=0.75)
        if match:
            close[k] = match[0]
    hint = ""
    if close:
        hint = " (did you mean " + ", ".join(f"{v!r} for {k!r}" for k, v in close.items()) + "?)"
        if len(close) == 1 and len(unknown) == 1:
            hint = f" (did you mean {next(iter(close.values()))!r}?)"
    head = f"{where}: " if where else ""
    return f"{head}unknown {what} {unknown}{hint}; known: {names}"


def check_keys(
    d: Iterable[Any],
    allowed: Iterable[Any],
    what: str = "key(s)",
    where: str | None = None,
    err: Callable[[str], Exception] = ValueError,
) -> None:
    """Raise ``err`` (:func:`unknown_keys_message`) if ``d`` has a key not in ``allowed``.

    Args:
        d: a mapping (its keys are checked) or any iterable of keys.
        allowed: the allowed keys.
        what, where: see :func:`unknown_keys_message`.
        err: the exception type (or factory) to raise.
    """
    allowed = set(allowed)
    unknown = [k for k in d if k not in allowed]
    if unknown:
        raise err(unknown_keys_message(unknown, allowed, what, where))


def check_fields(
    cls: type,
    d: Iterable[Any],
    what: str | None = None,
    where: str | None = None,
    err: Callable[[str], Exception] = ValueError,
) -> dict[str, dataclasses.Field]:
    """:func:`check_keys` of ``d`` against the fields of dataclass ``cls``.

    ``what`` defaults to ``"<ClassName> keys"``. Returns the fields by name.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    check_keys(d, fields, what or f"{cls.__name__} keys", where, err)
    return fields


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
        fields = check_fields(tp, v, "key(s)", path, err)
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
