"""DROGON behind the env's predictor interface.

Builds the model's input from the env's last ``tau`` frames with
:class:`envs.bev.BevRenderer` (analytic BEV by default, LiDAR optional), runs
:class:`drogon.predictor.DrogonPredictor` and brings its output to the env's
convention: world frame, 10 Hz from now, ``horizon_steps`` steps (resampled if the
model's step differs; frames past its horizon hold its last position and are
marked by ``valid`` only per agent), intention padded to G = 5.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from envs.prediction import WorldPrediction, pad_intention, resample_time


class DrogonEnvPredictor:
    """A DROGON checkpoint (or model) predicting the env's agents.

    Args:
        checkpoint: ``model.safetensors`` or a run folder holding it.
        mode: DROGON sampling mode (``prob``, ``best``, ``single``).
        bev: ``"analytic"`` or ``"lidar"`` BEV frames.
        model: an already built :class:`drogon.model.Drogon` (instead of ``checkpoint``).
        seed: seed of the z samples.
    """

    name = "drogon"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        mode: str = "prob",
        bev: str = "analytic",
        model=None,
        seed: int = 0,
    ) -> None:

        from drogon.predictor import DrogonPredictor

        if model is not None:
            self.impl = DrogonPredictor(model, mode=mode, seed=seed)
        elif checkpoint is not None:
            self.impl = DrogonPredictor.from_checkpoint(checkpoint, mode=mode, seed=seed)
        else:
            raise ValueError("DrogonEnvPredictor needs checkpoint=PATH or model=MODEL")
        self.cfg = self.impl.cfg
        self.bev_kind = bev
        self._renderers: dict[str, object] = {}

    def _renderer(self, env):
        from envs.bev import BevRenderer
        from sim.conventions import BevGrid

        key = str(getattr(env, "files", None) and env.files.root)
        if key not in self._renderers:
            grid = BevGrid(self.cfg.grid_size_px, self.cfg.grid_res_m)
            scene = env.static_scene() if hasattr(env, "static_scene") else None
            if scene is None:
                from scenarios.scene import StaticScene

                scene = StaticScene.load(env.files.static_scene)
            self._renderers[key] = BevRenderer(scene, grid, self.bev_kind)
        return self._renderers[key]

    def predict(self, env, agent_ids, num_samples: int, horizon_steps: int) -> WorldPrediction:
        ids = tuple(agent_ids)
        now = env.sim.time_s
        if not ids:
            return WorldPrediction.empty(ids, num_samples, horizon_steps, now)
        sample = self._renderer(env).scene_sample(env, ids, self.cfg.tau)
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
