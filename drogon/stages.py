"""Named stages of a :class:`~drogon.model.Drogon` model, for freezing while finetuning.

``STAGES`` maps a stage name to the attribute paths of its modules:

* ``stems``: the per-frame BEV and map conv stems (the perception front end);
* ``relational``: all of Stage 1, relational inference (stems, 3D convs, phi, theta);
* ``past``: the past-motion encoder (q);
* ``intention``: the Stage-2 intention head;
* ``cvae``: the CVAE posterior encoder and the F mask of z;
* ``decoder``: the Stage-3 heatmap decoder.

Frozen modules get ``requires_grad = False`` (so the optimiser never sees them)
and stay in eval mode while the rest trains (:func:`train_mode`), which keeps any
normalisation statistics and dropout of theirs fixed.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch.nn as nn

STAGES: dict[str, tuple[str, ...]] = {
    "stems": ("stage1.bev_stem", "stage1.map_stem"),
    "relational": ("stage1",),
    "past": ("past",),
    "intention": ("intent",),
    "cvae": ("posterior", "f_mask"),
    "decoder": ("decoder",),
}
"""Stage name -> attribute paths of its modules (missing ones are skipped)."""


class StageError(ValueError):
    """An unknown stage name, or a stage the model's variant does not have."""


def check_stage_names(names: Iterable[str]) -> None:
    """Raise :class:`StageError` for names that are not in :data:`STAGES`."""
    bad = sorted(set(names) - set(STAGES))
    if bad:
        raise StageError(f"unknown stage(s) {bad} to freeze; known: {list(STAGES)}")


def stage_modules(model: nn.Module, names: Iterable[str]) -> list[nn.Module]:
    """The modules of the named stages (each once).

    Raises:
        StageError: an unknown name, or a stage with no module in this model
            (e.g. ``intention`` of the w/o Intention variant).
    """
    names = list(names)
    check_stage_names(names)
    out: list[nn.Module] = []
    for name in names:
        found = []
        for path in STAGES[name]:
            mod: nn.Module | None = model
            for part in path.split("."):
                mod = getattr(mod, part, None) if mod is not None else None
            if isinstance(mod, nn.Module):
                found.append(mod)
        if not found:
            variant = getattr(getattr(model, "cfg", None), "variant", "?")
            raise StageError(f"stage {name!r} has no module in a {variant!r} model")
        out += [m for m in found if all(m is not o for o in out)]
    return out


def freeze_stages(model: nn.Module, names: Iterable[str]) -> list[nn.Module]:
    """Turn off gradients of the named stages; returns their modules."""
    mods = stage_modules(model, names)
    for m in mods:
        m.requires_grad_(False)
        m.eval()
    return mods


def train_mode(model: nn.Module, frozen: list[nn.Module]) -> None:
    """``model.train()`` with the frozen modules kept in eval mode."""
    model.train()
    for m in frozen:
        m.eval()


def trainable_parameters(model: nn.Module) -> list[nn.Parameter]:
    """Parameters with ``requires_grad`` (what the optimiser gets)."""
    return [p for p in model.parameters() if p.requires_grad]
