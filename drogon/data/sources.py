"""Data-source registry: ``"<kind>:<path>"`` -> a sequence of SceneSamples.

Known kinds (``SOURCES``):

* ``ethucy:PATH`` -- :func:`drogon.data.ethucy.load_ethucy` (options ``scene``,
  ``split``, ``config``).
* ``hid:PATH`` / ``h3d:PATH`` -- :func:`drogon.data.h3d_samples.load_h3d`.
* ``interaction:PATH`` -- :func:`drogon.data.interaction.load_interaction`.
* ``synthetic:PATH`` (alias ``sim``) -- :class:`sim.dataset.SyntheticDataset`, a
  folder written by ``drogon-sim generate``.

A spec without a known prefix is an error that lists the known kinds (a bare
path is not guessed, except that a Windows drive letter is never a kind).
Modules are imported on first use, so listing the kinds costs nothing.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any

from sim.sample import SceneSample

SOURCES: dict[str, str] = {
    "ethucy": "drogon.data.ethucy:load_ethucy",
    "hid": "drogon.data.h3d_samples:load_h3d",
    "h3d": "drogon.data.h3d_samples:load_h3d",
    "interaction": "drogon.data.interaction:load_interaction",
    "synthetic": "sim.dataset:SyntheticDataset",
    "sim": "sim.dataset:SyntheticDataset",
}
"""kind -> ``"module:attribute"`` of a loader ``(path, **options) -> Sequence[SceneSample]``."""


class UnknownSourceError(ValueError):
    """A data spec names no known source kind."""


def register_source(kind: str, target: str | Callable[..., Sequence[SceneSample]]) -> None:
    """Add (or replace) a source kind: a loader or its ``"module:attribute"``."""
    if not kind or ":" in kind:
        raise ValueError(f"source kind must be a non-empty name without ':', got {kind!r}")
    SOURCES[kind] = target  # type: ignore[assignment]


def parse_source(spec: str) -> tuple[str, str]:
    """Split ``"kind:path"`` into ``(kind, path)`` (kind lower-cased).

    Raises:
        UnknownSourceError: no ``kind:`` prefix, or an unknown kind.
    """
    kind, sep, path = spec.partition(":")
    known = sorted(SOURCES)
    if not sep or len(kind) == 1:
        raise UnknownSourceError(
            f"data spec {spec!r} has no source prefix; write KIND:PATH with KIND one of {known}"
        )
    kind = kind.strip().lower()
    if kind not in SOURCES:
        raise UnknownSourceError(f"unknown data source {kind!r} in {spec!r}; known: {known}")
    if not path:
        raise UnknownSourceError(f"data spec {spec!r} has no path after '{kind}:'")
    return kind, path


def source_loader(kind: str) -> Callable[..., Sequence[SceneSample]]:
    """The loader registered for ``kind``."""
    target: Any = SOURCES.get(kind)
    if target is None:
        raise UnknownSourceError(f"unknown data source {kind!r}; known: {sorted(SOURCES)}")
    if callable(target):
        return target
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)


def load_source(spec: str, **options: Any) -> Sequence[SceneSample]:
    """Open a data source from its spec.

    Args:
        spec: ``"kind:path"``, e.g. ``"ethucy:data/ethucy/datasets"``.
        **options: passed to the loader (``scene=``, ``split=``, ``config=`` ...).

    Returns:
        A sequence of :class:`sim.sample.SceneSample`.
    """
    kind, path = parse_source(spec)
    return source_loader(kind)(path, **options)
