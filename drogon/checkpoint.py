"""Checkpoints: model weights as safetensors with the config inside, training state apart.

* ``model.safetensors``: the weights, plus metadata ``format``,
  ``drogon_config`` (JSON of the :class:`~drogon.config.ModelConfig`, which holds the
  data layout too: tau, delta, grid) and ``meta`` (JSON: step, data source,
  split, the command that made it, the run's whole config for the record). Loading
  builds the model from the model config alone; nothing is unpickled. Files of
  earlier versions, whose ``drogon_config`` is a whole flat run config, load too
  (:meth:`~drogon.config.ModelConfig.from_stored`).
* ``state.pt``: everything needed to resume training (model, optimiser and
  scheduler state, step, RNG states, the run's :class:`~drogon.config.DrogonConfig`
  JSON); plain tensors and containers, loaded with ``torch.load(weights_only=True)``.

Both are written to a temporary file and renamed, so a kill at any time leaves
the previous complete checkpoint.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, safe_open, save_file

from drogon.config import DataConfig, DrogonConfig, ModelConfig
from drogon.model import Drogon
from scenarios.atomic import atomic_path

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
    with atomic_path(path) as tmp:
        save_file(state, str(tmp), metadata=metadata)
    return path


def _config_from(text: object, where: Path, what: str, cls: type = ModelConfig) -> Any:
    """The stored config JSON of a checkpoint -> ``cls`` (:class:`ModelConfig` or
    :class:`DrogonConfig`), or a CheckpointError naming why."""
    if not isinstance(text, str):
        raise CheckpointError(f"{where}: no {what} (not a drogon-sim checkpoint?)")
    try:
        return cls.from_stored(text)
    except (ValueError, TypeError) as exc:  # unknown keys, bad JSON, invalid values
        raise CheckpointError(
            f"{where}: its {what} does not fit this version's {cls.__name__}: {exc}"
        ) from None


def read_metadata(path: str | Path) -> tuple[ModelConfig, dict[str, Any]]:
    """Model config and meta of a model checkpoint, without loading the weights.

    Raises:
        FileNotFoundError: no checkpoint at ``path``.
        CheckpointError: not a safetensors file, another format, or a config this
            version cannot build (the message names the file and the fields).
    """
    p = resolve_model_path(path)
    try:
        with safe_open(str(p), framework="pt") as f:
            md = f.metadata() or {}
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types
        raise CheckpointError(f"{p}: not a readable safetensors file: {exc}") from None
    if md.get("format") != FORMAT:
        raise CheckpointError(f"{p}: format {md.get('format')!r}, expected {FORMAT!r}")
    cfg = _config_from(md.get("drogon_config"), p, "drogon_config metadata")
    try:
        meta = json.loads(md.get("meta", "{}"))
    except ValueError as exc:
        raise CheckpointError(f"{p}: unreadable meta metadata: {exc}") from None
    meta = meta if isinstance(meta, dict) else {}
    stored = json.loads(md["drogon_config"])
    if "config" not in meta and set(stored) - set(cfg.to_dict()):
        # an earlier version kept the whole run config, flat, in drogon_config
        meta["config"] = DrogonConfig.from_stored(md["drogon_config"]).to_dict()
    return cfg, meta


def training_split(meta: dict[str, Any]) -> tuple[int, tuple[float, float, float]]:
    """``(split_seed, split_fractions)`` of the run that made a checkpoint (its meta's
    run config; the default split where the meta has none)."""
    data = (meta.get("config") or {}).get("data") or {}
    try:
        sel = DataConfig.from_dict(data)
    except (TypeError, ValueError):
        sel = DataConfig()
    return sel.split_seed, sel.split_fractions


def load_model(
    path: str | Path, device: str | torch.device = "cpu"
) -> tuple[Drogon, dict[str, Any]]:
    """Rebuild a model from a checkpoint (eval mode) and return it with its meta."""
    cfg, meta = read_metadata(path)
    model = Drogon(cfg)
    p = resolve_model_path(path)
    try:
        state = load_file(str(p), device="cpu")
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types
        raise CheckpointError(f"{p}: cannot read the weights: {exc}") from None
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = [
        f"{k} {tuple(state[k].shape)} (the config needs {tuple(v.shape)})"
        for k, v in expected.items()
        if k in state and state[k].shape != v.shape
    ]
    if missing or unexpected or wrong:
        raise CheckpointError(
            f"{p}: the weights do not match the config stored with them (missing "
            f"{missing[:5]}, unexpected {unexpected[:5]}, other shapes {wrong[:5]})"
        )
    model.load_state_dict(state)
    return model.to(device).eval(), meta


def save_state(path: str | Path, state: dict[str, Any]) -> None:
    """``torch.save`` ``state`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_state(path: str | Path) -> dict[str, Any]:
    """Load a training state with ``weights_only=True`` (no pickled code runs).

    Raises:
        CheckpointError: unreadable, holding objects other than tensors and plain
            containers (a pickle of arbitrary classes is refused, not run), or a
            config this version cannot build (the message names the file and fields).
    """
    try:
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - re-raised with the path
        first = str(exc).strip().splitlines()
        raise CheckpointError(
            f"cannot read training state {path}: {first[0] if first else type(exc).__name__}"
            " (only tensors and plain containers are loaded)"
        ) from exc
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: a training state is a dict, got {type(state).__name__}")
    _config_from(state.get("config"), Path(path), "config", DrogonConfig)
    return state
