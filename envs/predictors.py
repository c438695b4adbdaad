"""Predictors as the closed loop uses them (a registry: name -> builder).

An :class:`EnvPredictor` looks at the live env (its agent history, its SUMO
simulation for the oracle) and returns a :class:`WorldPrediction` for a list of
agent ids: K weighted futures per agent at 10 Hz from the current time, in the
**world frame**. The drogon predictors (:mod:`drogon.predictor`) sit behind
adapters here; the oracle is in :mod:`envs.oracle`. What a predictor returns
(:class:`WorldPrediction`) lives in :mod:`envs.prediction`, which all of them import.

Registered: ``none`` (no predictions), ``const-vel`` (drogon's constant-velocity
baseline), ``oracle`` (SUMO's own futures), ``drogon`` (a trained checkpoint, by
default the shipped ``checkpoints/drogon-small``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from envs.prediction import (
    NUM_ZONES,
    WorldPrediction,
    const_vel_prediction,
    pad_intention,
    resample_time,
)

__all__ = [
    "DEFAULT_CHECKPOINT",
    "ENV_PREDICTORS",
    "NUM_ZONES",
    "ConstVelEnvPredictor",
    "EnvPredictor",
    "NoPredictor",
    "WorldPrediction",
    "make_env_predictor",
    "pad_intention",
    "register_predictor",
    "resample_time",
]
"""Public names; the prediction types come from :mod:`envs.prediction` (kept here too)."""

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "drogon-small"
"""The DROGON checkpoint used when none is given."""


class EnvPredictor(Protocol):
    """Anything that predicts the env's agents.

    ``frames`` names what it reads of the env (the closed-loop tables show it):
    ``tracks`` (the agents' past states), ``true futures``, or a BEV frame source
    (``lidar``, ``analytic``).
    """

    name: str
    frames: str

    def predict(
        self, env, agent_ids: tuple[str, ...], num_samples: int, horizon_steps: int
    ) -> WorldPrediction: ...


# ---------------------------------------------------------------------- predictors
class NoPredictor:
    """No predictions: every row invalid (planners fall back to their own assumption)."""

    name = "none"
    frames = "-"

    def predict(self, env, agent_ids, num_samples, horizon_steps) -> WorldPrediction:
        return WorldPrediction.empty(tuple(agent_ids), num_samples, horizon_steps, env.sim.time_s)


class ConstVelEnvPredictor:
    """drogon's :class:`~drogon.predictor.ConstVelPredictor` on the env's agent history
    (world frame: the local frame of the scene is the world itself)."""

    name = "const-vel"
    frames = "tracks"

    def __init__(self, history_frames: int = 5) -> None:
        self.history_frames = history_frames

    def predict(self, env, agent_ids, num_samples, horizon_steps) -> WorldPrediction:
        return const_vel_prediction(env, agent_ids, num_samples, horizon_steps, self.history_frames)


def _make_none(**_: object) -> NoPredictor:
    return NoPredictor()


def _make_const_vel(**kw: object) -> ConstVelEnvPredictor:
    return ConstVelEnvPredictor(**kw)


def _make_oracle(**kw: object):
    from envs.oracle import OraclePredictor

    return OraclePredictor(**kw)


def _make_drogon(checkpoint: str | Path | None = None, **kw: object):
    from envs.drogon_adapter import DrogonEnvPredictor

    path = Path(checkpoint) if checkpoint else DEFAULT_CHECKPOINT
    if not path.exists():
        raise FileNotFoundError(
            f"DROGON checkpoint {path} does not exist; train one (`drogon-sim train`) or pass "
            "checkpoint=PATH"
        )
    return DrogonEnvPredictor(path, **kw)


ENV_PREDICTORS: dict[str, Callable[..., EnvPredictor]] = {
    "none": _make_none,
    "const-vel": _make_const_vel,
    "oracle": _make_oracle,
    "drogon": _make_drogon,
}
"""name -> builder(**kwargs); add your own with :func:`register_predictor`."""


def _predictor_class(name: str) -> type | None:
    """The class a built-in predictor's builder makes (imported on demand), or None."""
    if name == "const-vel":
        return ConstVelEnvPredictor
    if name == "oracle":
        from envs.oracle import OraclePredictor

        return OraclePredictor
    if name == "drogon":
        from envs.drogon_adapter import DrogonEnvPredictor

        return DrogonEnvPredictor
    return None


def checkpoint_digest(path: str | Path) -> str | None:
    """The first 16 hex digits of the SHA-256 of a checkpoint's ``model.safetensors`` (a
    run folder's, or the file itself); None where there is none. Two checkpoints at one
    path (a refreshed ``checkpoints/drogon-small``) differ here."""
    import hashlib

    p = Path(path)
    if p.is_dir():
        p = p / "model.safetensors"
    if not p.is_file():
        return None
    h = hashlib.sha256()
    with p.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def predictor_settings(name: str, **kwargs: object) -> dict:
    """Every keyword setting predictor ``name`` is built with: its class's defaults with
    ``kwargs`` on top, as plain JSON values (paths as strings), without building it (no
    model is built). DROGON's includes the checkpoint path it loads and the digest of its
    weights (:func:`checkpoint_digest`), so results of another checkpoint at the same path
    are told apart. A registered predictor whose class is not known here gives its
    ``kwargs`` as they are.
    """
    cls = _predictor_class(name)
    out: dict[str, object] = {}
    if cls is not None:
        for k, p in inspect.signature(cls.__init__).parameters.items():
            if k != "self" and p.default is not inspect.Parameter.empty:
                out[k] = p.default
        out.pop("model", None)  # an in-memory model is not a setting
    out.update(kwargs)
    if name == "drogon":
        path = Path(out.get("checkpoint") or DEFAULT_CHECKPOINT)
        digest = checkpoint_digest(path)  # the file it loads (relative paths: from here)
        root = Path(__file__).resolve().parents[1]
        if path.is_absolute() and path.is_relative_to(root):  # the repository's, not a machine's
            path = path.relative_to(root)
        out["checkpoint"] = path
        out["checkpoint_sha256"] = digest
    return {
        k: str(v) if isinstance(v, Path) else v
        for k, v in out.items()
        if v is None or isinstance(v, str | int | float | bool | Path)
    }


def register_predictor(name: str, builder: Callable[..., EnvPredictor]) -> None:
    if name in ENV_PREDICTORS:
        raise ValueError(f"predictor {name!r} is already registered")
    ENV_PREDICTORS[name] = builder


def make_env_predictor(name: str, **kwargs: object) -> EnvPredictor:
    """Build a registered predictor.

    Raises:
        KeyError: unknown name (the message lists the known ones).
    """
    if name not in ENV_PREDICTORS:
        raise KeyError(f"unknown predictor {name!r}; known: {sorted(ENV_PREDICTORS)}")
    return ENV_PREDICTORS[name](**kwargs)
