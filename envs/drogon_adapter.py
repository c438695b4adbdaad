"""DROGON behind the env's predictor interface.

Builds the model's input from the env's last ``tau`` frames with
:class:`envs.bev.BevRenderer` (simulated LiDAR by default, as the training data;
the analytic rasterizer as an option), runs :class:`drogon.predictor.DrogonPredictor`
and brings its output to the env's convention: world frame, 10 Hz from now,
``horizon_steps`` steps (resampled if the model's step differs; frames past its
horizon hold its last position and are marked by ``valid`` only per agent),
intention padded to G = 5.

The renderer of an env is kept across replans (its LiDAR scans are cached, so a 2 Hz
replan casts only the 5 frames it has not seen). A checkpoint whose BEV settings
differ from the env's (grid size, cell size, channels, more frames than the env's
history) is refused with the setting named: the frames are never resampled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from envs.bev import BEV_CHANNELS, DEFAULT_FRAME_SOURCE, check_frame_source
from envs.prediction import WorldPrediction, pad_intention, resample_time


class CheckpointMismatch(ValueError):
    """A checkpoint's BEV settings differ from the env's; the message names them."""


def model_bev_channels(model) -> int:
    """Input channels of the model's BEV stem (the first 2D convolution of a module
    named ``bev_stem``)."""
    import torch

    for name, m in model.named_modules():
        if name.split(".")[-1] == "bev_stem":
            for c in m.modules():
                if isinstance(c, torch.nn.Conv2d):
                    return int(c.in_channels)
    raise ValueError("the model has no bev_stem with a Conv2d layer")


def bev_mismatches(cfg, channels: int, env) -> list[str]:
    """Settings where a model (its :class:`drogon.config.ModelConfig` and BEV input
    ``channels``) and an env disagree, each as ``"name: model X, env Y"``.

    Compared: ``grid_size_px`` with the env's ``bev_size_px``, ``grid_res_m`` with
    ``bev_res_m``, the channels with :data:`envs.bev.BEV_CHANNELS`, and ``tau`` with
    the env's ``history_frames`` (the env must keep at least ``tau`` frames). Settings
    the env's config does not have are not compared.
    """
    env_cfg = getattr(env, "config", None)
    out = []
    size = getattr(env_cfg, "bev_size_px", None)
    if size is not None and int(size) != int(cfg.grid_size_px):
        out.append(f"grid size: model {cfg.grid_size_px} px, env bev_size_px={size}")
    res = getattr(env_cfg, "bev_res_m", None)
    if res is not None and not np.isclose(float(res), float(cfg.grid_res_m)):
        out.append(f"resolution: model {cfg.grid_res_m} m, env bev_res_m={res}")
    if channels != BEV_CHANNELS:
        out.append(f"channels: model {channels}, env {BEV_CHANNELS}")
    hist = getattr(env_cfg, "history_frames", None)
    if hist is not None and int(hist) < int(cfg.tau):
        out.append(f"tau: model {cfg.tau} frames, env history_frames={hist}")
    return out


class DrogonEnvPredictor:
    """A DROGON checkpoint (or model) predicting the env's agents.

    Args:
        checkpoint: ``model.safetensors`` or a run folder holding it.
        mode: DROGON sampling mode (``prob``, ``best``, ``single``).
        bev: BEV frame source, one of :data:`envs.bev.FRAME_SOURCES` (default
            ``lidar``, what the model is trained on).
        model: an already built :class:`drogon.model.Drogon` (instead of ``checkpoint``).
        seed: seed of the z samples (and of the LiDAR noise).

    Raises:
        ValueError: an unknown ``bev`` (the message lists the known ones).
        CheckpointMismatch: at the first prediction in an env whose BEV settings the
            model does not match.
    """

    name = "drogon"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        mode: str = "prob",
        bev: str = DEFAULT_FRAME_SOURCE,
        model=None,
        seed: int = 0,
    ) -> None:
        from drogon.predictor import DrogonPredictor

        self.bev_kind = check_frame_source(bev)
        if model is not None:
            self.impl = DrogonPredictor(model, mode=mode, seed=seed)
        elif checkpoint is not None:
            self.impl = DrogonPredictor.from_checkpoint(checkpoint, mode=mode, seed=seed)
        else:
            raise ValueError("DrogonEnvPredictor needs checkpoint=PATH or model=MODEL")
        self.cfg = self.impl.cfg
        self.channels = model_bev_channels(self.impl.model)
        self.seed = seed
        self._renderers: dict[str, object] = {}

    @property
    def frames(self) -> str:
        """The BEV frame source it draws the model's input with."""
        return self.bev_kind

    def check_env(self, env) -> None:
        """Refuse an env whose BEV settings differ from the model's.

        Raises:
            CheckpointMismatch: naming every setting that differs.
        """
        bad = bev_mismatches(self.cfg, self.channels, env)
        if bad:
            raise CheckpointMismatch(
                "the DROGON checkpoint does not fit the env's BEV (frames are not resampled): "
                + "; ".join(bad)
                + ". Use a checkpoint trained on this BEV or set the env's config to match."
            )

    def renderer(self, env):
        """The env's :class:`envs.bev.BevRenderer` (one per scenario, kept across replans)."""
        from envs.bev import BevRenderer
        from sim.conventions import BevGrid

        key = str(getattr(env, "files", None) and env.files.root)
        if key not in self._renderers:
            grid = BevGrid(self.cfg.grid_size_px, self.cfg.grid_res_m)
            scene = env.static_scene() if hasattr(env, "static_scene") else None
            if scene is None:
                from scenarios.scene import StaticScene

                scene = StaticScene.load(env.files.static_scene)
            self._renderers[key] = BevRenderer(scene, grid, self.bev_kind, seed=self.seed)
        return self._renderers[key]

    def predict(self, env, agent_ids, num_samples: int, horizon_steps: int) -> WorldPrediction:
        self.check_env(env)
        ids = tuple(agent_ids)
        now = env.sim.time_s
        if not ids:
            return WorldPrediction.empty(ids, num_samples, horizon_steps, now)
        sample = self.renderer(env).scene_sample(env, ids, self.cfg.tau)
        p = self.impl.predict(sample, k=num_samples).to_world(sample.world_from_local)
        xy, _covered = resample_time(p.trajectories_m, p.dt_s, horizon_steps)
        return WorldPrediction(
            ids,
            xy.astype(np.float32),
            p.weights.astype(np.float32),
            pad_intention(p.intention),
            p.valid.copy(),
            now,
        )
