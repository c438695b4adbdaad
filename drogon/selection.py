"""Select training data by scenario: names and junction control kinds.

``select_samples(samples, cfg)`` keeps the samples whose scenario passes the
config's ``include_scenarios`` / ``exclude_scenarios`` / ``include_controls`` /
``exclude_controls`` (all empty: the samples unchanged). Training applies it
before the by-intersection split, so e.g. ``--set exclude_controls=all_way_stop``
holds a scenario family out of a run.

The control kind of a scenario is read from the built scenario folders of a
``drogon-sim generate`` dataset (``DIR/scenarios/<name>/spec.json``,
``control.kind``), or from a sample's ``meta["control"]`` where a source puts it
there. A source that tells neither cannot be selected by control kind (a
:class:`SelectionError` says so; select by name instead).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path

from drogon.config import DataConfig
from drogon.samples import scenario_of
from drogon.splits import SubsetSequence
from scenarios.spec import CONTROL_KINDS

log = logging.getLogger(__name__)


class SelectionError(ValueError):
    """A scenario selection names unknown scenarios/kinds or cannot be applied."""


def _dataset_root(samples: Sequence) -> Path | None:
    """The folder of a generate dataset under any wrapper (``base`` chains)."""
    seen = 0
    obj = samples
    while obj is not None and seen < 16:
        root = getattr(obj, "root", None)
        if root is not None and (Path(root) / "scenarios").is_dir():
            return Path(root)
        obj = getattr(obj, "base", None)
        seen += 1
    return None


def scenario_controls(samples: Sequence, names: set[str]) -> dict[str, str]:
    """Control kind of each scenario name in ``names``.

    Raises:
        SelectionError: the kind of some scenario is nowhere to be found.
    """
    out: dict[str, str] = {}
    root = _dataset_root(samples)
    if root is not None:
        for name in names:
            spec = root / "scenarios" / name / "spec.json"
            if spec.is_file():
                kind = json.loads(spec.read_text()).get("control", {}).get("kind")
                if kind:
                    out[name] = str(kind)
    missing = names - set(out)
    if missing:  # fall back to the samples' own meta (one read per scenario)
        for i in range(len(samples)):
            name = scenario_of(samples, i)
            if name in missing and name not in out:
                kind = samples[i].meta.get("control")
                if kind:
                    out[name] = str(kind)
                missing.discard(name)
            if not missing:
                break
    unknown = sorted(names - set(out))
    if unknown:
        raise SelectionError(
            f"the junction control kind of scenario(s) {unknown[:5]} is unknown: selecting by "
            "control needs a `drogon-sim generate` folder (scenarios/<name>/spec.json) or "
            "samples with meta['control']; select by name with include_scenarios/"
            "exclude_scenarios instead"
        )
    return out


def has_selection(cfg: DataConfig) -> bool:
    """True when the config selects scenarios at all."""
    return bool(
        cfg.include_scenarios
        or cfg.exclude_scenarios
        or cfg.include_controls
        or cfg.exclude_controls
    )


def select_samples(samples: Sequence, cfg: DataConfig) -> Sequence:
    """The samples whose scenario passes the config's selection.

    A scenario is kept when it is in ``include_scenarios`` (if given), not in
    ``exclude_scenarios``, its control kind in ``include_controls`` (if given) and
    not in ``exclude_controls``.

    Returns:
        ``samples`` itself without a selection, else a :class:`SubsetSequence`.

    Raises:
        SelectionError: an unknown control kind, an ``include_scenarios`` name the
            data does not hold, control kinds that cannot be read, or nothing left.
    """
    if not has_selection(cfg):
        return samples
    bad = sorted(set(cfg.include_controls + cfg.exclude_controls) - set(CONTROL_KINDS))
    if bad:
        raise SelectionError(f"unknown control kind(s) {bad}; known: {list(CONTROL_KINDS)}")
    names = [scenario_of(samples, i) for i in range(len(samples))]
    present = set(names)
    absent = sorted(set(cfg.include_scenarios) - present)
    if absent:
        raise SelectionError(
            f"include_scenarios names {absent[:5]} that the data does not hold; it holds "
            f"{sorted(present)[:10]}{' ...' if len(present) > 10 else ''}"
        )
    keep = set(cfg.include_scenarios) if cfg.include_scenarios else set(present)
    keep -= set(cfg.exclude_scenarios)
    if cfg.include_controls or cfg.exclude_controls:
        kinds = scenario_controls(samples, keep)
        if cfg.include_controls:
            keep = {n for n in keep if kinds[n] in cfg.include_controls}
        keep = {n for n in keep if kinds[n] not in cfg.exclude_controls}
    idx = [i for i, n in enumerate(names) if n in keep]
    if not idx:
        raise SelectionError(
            f"the scenario selection leaves no sample of {len(samples)} ({len(present)} "
            "scenarios): check include_/exclude_scenarios and include_/exclude_controls"
        )
    log.info(
        "scenario selection keeps %d of %d scenarios (%d of %d samples); left out: %s",
        len(keep),
        len(present),
        len(idx),
        len(samples),
        sorted(present - keep),
    )
    return SubsetSequence(samples, idx)
