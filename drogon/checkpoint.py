"""Checkpoints: model weights as safetensors with the config inside, training state apart.

* ``model.safetensors``: the weights, plus metadata ``format``,
  ``drogon_config`` (JSON of :class:`~drogon.config.DrogonConfig`, which holds the
  data layout too: tau, delta, grid) and ``meta`` (JSON: step, data source,
  split, the command that made it). Loading builds the model from the config
  alone; nothing is unpickled.
* ``state.pt``: everything needed to resume training (model, optimiser and
  scheduler state, step, RNG states, config JSON); plain tensors and
  containers, loaded with ``torch.load(weights_only=True)``.

Both are written to a temporary file and renamed, so a kill at any time leaves
the previous complete checkpoint.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, safe_open, save_file

from drogon.config import DrogonConfig
from drogon.model import Drogon

FORMAT = "drogon-sim/model/1"
MODEL_FILE = "model.safetensors"
STATE_FILE = "state.pt"


class CheckpointError(ValueError):
    """A checkpoint file is missing, of another format, or does not match its config."""


def resolve_model_path(path: str | Path) -> Path:
    """A run folder -> its ``model.safetensors``; a file -> itself."""
    p = Path(path)
    if p.is_dir():
        p = p / MODEL_FILE
    if not p.is_file():
        raise FileNotFoundError(
            f"no checkpoint at {path} (expected a .safetensors file or a run "
            f"folder holding {MODEL_FILE})"
        )
    return p


def save_model(path: str | Path, model: Drogon, meta: dict[str, Any] | None = None) -> Path:
    """Write weights + config + meta to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    metadata = {
        "format": FORMAT,
        "drogon_config": model.cfg.to_json(),
        "meta": json.dumps(meta or {}, sort_keys=True),
    }
    tmp = path.with_name(path.name + ".tmp")
    save_file(state, str(tmp), metadata=metadata)
    os.replace(tmp, path)
    return path


def read_metadata(path: str | Path) -> tuple[DrogonConfig, dict[str, Any]]:
    """Config and meta of a model checkpoint, without loading the weights."""
    p = resolve_model_path(path)
    with safe_open(str(p), framework="pt") as f:
        md = f.metadata() or {}
    if md.get("format") != FORMAT:
        raise CheckpointError(f"{p}: format {md.get('format')!r}, expected {FORMAT!r}")
    return DrogonConfig.from_stored(md["drogon_config"]), json.loads(md.get("meta", "{}"))


def load_model(
    path: str | Path, device: str | torch.device = "cpu"
) -> tuple[Drogon, dict[str, Any]]:
    """Rebuild a model from a checkpoint (eval mode) and return it with its meta."""
    cfg, meta = read_metadata(path)
    model = Drogon(cfg)
    state = load_file(str(resolve_model_path(path)), device="cpu")
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"{path}: weights do not match the config (missing {missing[:5]}, unexpected "
            f"{unexpected[:5]})"
        )
    return model.to(device).eval(), meta


def save_state(path: str | Path, state: dict[str, Any]) -> None:
    """``torch.save`` to a temp file, then rename."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_state(path: str | Path) -> dict[str, Any]:
    """Load a training state with ``weights_only=True``."""
    try:
        return torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - re-raised with the path
        raise CheckpointError(f"cannot read training state {path}: {exc}") from exc
