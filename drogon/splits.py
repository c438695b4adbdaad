"""Train/val/test splits by intersection: a pure function of the scenario name and a seed.

Every sample of one scenario (intersection) lands in the same split, so test
intersections are never seen in training. The split of a name is decided by
``sha256(f"{seed}:{name}")`` read as a number in [0, 1) against the cumulative
fractions; it does not depend on which other scenarios exist, so adding data
never moves an intersection between splits.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Sequence

from drogon.samples import scenario_of

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")


def scenario_unit(name: str, seed: int = 0) -> float:
    """Deterministic number in [0, 1) for a scenario name and seed."""
    digest = hashlib.sha256(f"{seed}:{name}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def split_of(
    name: str, seed: int = 0, fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
) -> str:
    """The split (``train``/``val``/``test``) of a scenario name."""
    if len(fractions) != 3 or abs(sum(fractions) - 1.0) > 1e-6 or min(fractions) < 0:
        raise ValueError(f"fractions must be 3 non-negative numbers summing to 1, got {fractions}")
    u = scenario_unit(name, seed)
    if u < fractions[0]:
        return "train"
    if u < fractions[0] + fractions[1]:
        return "val"
    return "test"


def split_indices(
    dataset: Sequence,
    seed: int = 0,
    fractions: tuple[float, float, float] = (0.8, 0.1, 0.1),
) -> dict[str, list[int]]:
    """Sample indices of each split (by the scenario of each sample).

    Returns:
        ``{"train": [...], "val": [...], "test": [...]}`` (sorted).
    """
    out: dict[str, list[int]] = {s: [] for s in SPLITS}
    names: dict[str, str] = {}
    for i in range(len(dataset)):
        name = scenario_of(dataset, i)
        if name not in names:
            names[name] = split_of(name, seed, fractions)
        out[names[name]].append(i)
    counts = {s: sum(1 for v in names.values() if v == s) for s in SPLITS}
    empty = [s for s in SPLITS if not out[s] and fractions[SPLITS.index(s)] > 0]
    if empty:
        log.warning(
            "split(s) %s got no scenario of %d (seed %d); more scenarios or another seed "
            "would fill them",
            empty,
            len(names),
            seed,
        )
    log.info(
        "split by scenario (seed %d): %s scenarios, %s",
        seed,
        counts,
        {s: len(v) for s, v in out.items()},
    )
    return out


class SubsetSequence(Sequence):
    """A view of some indices of a sequence (keeps ``scenario_of`` working)."""

    def __init__(self, base: Sequence, indices: Sequence[int]) -> None:
        self.base = base
        self.indices = list(indices)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int):  # type: ignore[override]
        return self.base[self.indices[i]]

    def scenario_of(self, i: int) -> str:
        return scenario_of(self.base, self.indices[i])
