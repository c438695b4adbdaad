"""DROGON behind the env's predictor interface.

Builds the model's input from the env's last ``tau`` frames with
:class:`envs.bev.BevRenderer` (simulated LiDAR by default, as the training data;
the analytic rasterizer as an option), runs :class:`drogon.predictor.DrogonPredictor`
and brings its output to the env's convention: world frame, 10 Hz from now,
``horizon_steps`` steps (resampled if the model's step differs; frames past its
horizon hold its last position and are marked by ``valid`` only per agent),
intention padded to G = 5.

**The grid is DROGON's domain.** Its heatmaps cover the BEV extent around the ego
(80 m for ``small``), so it cannot place a point outside it, and it is trained and
scored (``in-grid``) only on agents whose future stays inside. In the closed loop
every observed agent is asked for, and about half the moving ones leave the grid
within 4 s; DROGON's futures for them point anywhere (``bench/in_loop_accuracy.py``).
By default (``outside_grid="const-vel"``) an agent whose constant-velocity path over
the horizon leaves the grid (less ``grid_margin_m``) is handed over to Const-Vel, as
a production stack keeps a learned model to the domain it was trained on;
``outside_grid="model"`` keeps DROGON's output for every agent.
**Standing agents.** DROGON's samples for a car that stands never stand quite still: they
drift by up to a metre or two over the horizon, in every direction, and some start it
towards each of its likely exits, since the model cannot tell when a car waiting at a red
light, behind a queue or for a gap will go. In the loop this puts a waiting car's nose
into the ego's path often enough to hold the ego back at the junction, and on standing
agents DROGON's futures are further off than Const-Vel's (``bench/in_loop_accuracy.py``).
By default (``standing="const-vel"``) standing agents are handed over to Const-Vel (they
stay where they are); the choice was made on suite seeds other than the evaluation suite's
(``docs/results.md``). ``standing="snap"`` keeps the model's starting samples of a
standing agent (those whose end point is at least ``standing_drift_m`` away) and sets the
others to standing where it is, their weights unchanged; ``standing="model"`` keeps the
model's samples as they are.
**Lanes.** DROGON's samples of a car driving along its lane drift sideways by half a metre
or so over the horizon (its heatmap cells are 2 m), and a car in the next lane that
drifts towards the ego's lane, its box turned with its drift, comes within the planner's
margin of the ego beside it. ``lanes="keep"`` removes that drift: each sample of a
vehicle on a lane before the junction that stays in its lane is moved onto the lane's
centre line at the same arc length, up to where it leaves the lane (into the junction),
and keeps that shift after (:func:`envs.road.keep_to_lane`); a sample that leaves the
lane sideways (a lane change) is kept as the model drew it. ``lanes="through"`` goes on
through the junction: a sample that follows one of its lane's connections past the lane's
end is moved onto that connection's path (:func:`envs.road.keep_through_junction`), and
the samples of a vehicle inside the junction onto the connection it is on
(:func:`envs.road.keep_in_junction`). Tried on suite seeds 1 and 2, it cost collisions
and routes there, so ``keep`` is the default (``docs/results.md``).
**Exits.** The model does not see which way each lane leads (its map is the drivable
area), and gives a car in a lane that only goes straight on or left samples that turn
right, across the lane beside it. ``exits="lane"`` gives weight 0 to the samples of a vehicle
on a lane before the junction that keep to the lane up to its end and then leave by an
arm none of the lane's connections leads to (:func:`envs.road.sample_exits`; samples that
change lanes are not judged), and shares the agent's weight among its other samples; an
agent all of whose judged samples leave that way keeps its samples as drawn. The
intention distribution stays the model's. Tried on suite seeds 1 and 2, it did not show
that it costs no collision, so ``model`` (the samples as drawn) is the default
(``docs/results.md``).
**Sampling spread.** In the loop the adapter draws DROGON's latent from ``N(0, s^2 I)``
with ``s = latent_scale`` = :data:`LOOP_LATENT_SCALE` (0.5) rather than the prior
``N(0, I)`` (s = 1, the paper's and ``drogon-sim evaluate``'s default): the samples of
one intention keep to its mean path more closely (the "truncation trick" of generative
models, traded here for coverage the planner does not need), while the intentions
and their weights are the model's. A planner that brakes for every weighted sample
gives up less to samples spread across the lanes. The choice was made on suite seeds
other than the evaluation suite's, as the standing hand-over (``docs/results.md``).
``last_handed_over`` holds the agents handed over at the last prediction, and
``last_model_prediction`` the model's own output for every agent (before the hand-over).

The renderer of an env is kept across replans (its LiDAR scans are cached, so a 2 Hz
replan casts only the 5 frames it has not seen). A checkpoint whose BEV settings
differ from the env's (grid size, cell size, channels, more frames than the env's
history) is refused with the setting named: the frames are never resampled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from envs.bev import BEV_CHANNELS, DEFAULT_FRAME_SOURCE, check_frame_source
from envs.geometry import apply
from envs.prediction import WorldPrediction, const_vel_prediction, pad_intention, resample_time
from sim.conventions import DT_S, AgentClass, invert_se2

OUTSIDE_GRID = ("const-vel", "model")
"""What :class:`DrogonEnvPredictor` predicts for an agent that leaves its grid:
Const-Vel's future, or the model's own."""

STANDING = ("model", "snap", "const-vel")
"""What :class:`DrogonEnvPredictor` predicts for an agent that stands (slower than
:data:`STANDING_MPS`): the model's future; the model's future with the samples that drift
less than ``standing_drift_m`` set to standing (``snap``); or Const-Vel's (it stays where
it is)."""

LANES = ("model", "keep", "through")
"""What :class:`DrogonEnvPredictor` does with the model's samples of a vehicle on a lane:
keeps them (``model``); removes their drift within the lane before the junction
(``keep``: :func:`envs.road.keep_to_lane`; samples that change lanes are kept); or that,
and on through the junction along the lane's connection each sample follows, and along
its connection for a vehicle inside the junction (``through``:
:func:`envs.road.keep_through_junction`, :func:`envs.road.keep_in_junction`)."""

EXITS = ("model", "lane")
"""What :class:`DrogonEnvPredictor` does with the samples of a vehicle on a lane that leave
the junction by an arm its lane does not lead to: keeps them (``model``), or gives them
weight 0 (``lane``; see the module docstring)."""

LANE_KEEP_CLASSES = frozenset(
    map(
        int,
        (AgentClass.CAR, AgentClass.TRUCK, AgentClass.BUS, AgentClass.MOTORCYCLE,
         AgentClass.OTHER_VEHICLE),
    )
)  # fmt: skip
"""Agent classes whose samples ``lanes="keep"`` moves: cars, trucks, buses, motorcycles
and other vehicles (:class:`sim.conventions.AgentClass`; not cyclists or pedestrians)."""

LANE_KEEP_MAX_ANGLE_RAD = 0.5
"""``lanes="keep"`` leaves an agent alone whose heading differs from its lane's by more."""

STANDING_MPS = 0.5
"""Below this speed (m/s, of its constant-velocity future) an agent counts as standing."""

LOOP_LATENT_SCALE = 0.5
"""The adapter's default latent scale (see the module docstring; 1 = the paper's prior)."""


def snap_drift(xy_m: np.ndarray, at_m: np.ndarray, drift_m: float) -> np.ndarray:
    """Samples ``(N, K, T, 2)`` of standing agents, each sample whose end point is nearer
    than ``drift_m`` to where its agent stands (``at_m``, ``(N, 1, 2)``) set to standing
    there for the whole horizon; the others (starts) unchanged. Returns a new array."""
    xy = np.array(xy_m, copy=True)
    at = np.asarray(at_m, xy.dtype).reshape(-1, 1, 1, 2)
    drifts = np.linalg.norm(xy[:, :, -1] - at[:, :, 0], axis=-1) < drift_m  # (N, K)
    xy[drifts] = np.broadcast_to(at, xy.shape)[drifts]
    return xy


def _nearest_aligned(candidates, xy_m: np.ndarray, yaw_rad: float):
    """Of ``(key, path, width)`` candidates (paths of None skipped), the one whose path is
    nearest to the point ``xy_m``, as ``(key, path, lateral offset, width)``, if the point
    is within half its width and ``yaw_rad`` within :data:`LANE_KEEP_MAX_ANGLE_RAD` of the
    path's heading there; else None."""
    best = None
    for key, path, width in candidates:
        if path is None:
            continue
        s, lat = path.project(xy_m)
        if best is None or abs(float(lat)) < abs(best[2]):
            best = (key, path, float(lat), float(s), width)
    if best is None:
        return None
    key, path, lat0, s0, width = best
    if abs(lat0) >= 0.5 * float(width):  # not on it
        return None
    dh = float(path.heading_at(s0)) - float(yaw_rad)
    if abs(np.arctan2(np.sin(dh), np.cos(dh))) > LANE_KEEP_MAX_ANGLE_RAD:
        return None
    return key, path, lat0, width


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
        outside_grid: one of :data:`OUTSIDE_GRID`: ``const-vel`` hands an agent whose
            constant-velocity path leaves the grid over to Const-Vel (see the module
            docstring); ``model`` keeps DROGON's output.
        grid_margin_m: the hand-over starts this far inside the grid's edge.
        standing: one of :data:`STANDING` (see the module docstring): ``snap`` sets the
            samples of a standing agent that end nearer than ``standing_drift_m`` to
            standing; ``const-vel`` (the default) hands standing agents over to
            Const-Vel; ``model`` keeps DROGON's output for them.
        standing_drift_m: ``snap``: a standing agent's sample whose end point is at
            least this far from where the agent stands is a start and is kept.
        lanes: one of :data:`LANES` (see the module docstring): ``keep`` removes the
            drift within their lane from the samples of vehicles on a lane; ``through``
            also keeps them to their connection through the junction.
        exits: one of :data:`EXITS` (see the module docstring): ``lane`` gives weight 0
            to the samples of a vehicle on a lane that leave by an arm its lane does not
            lead to.
        goal_temperature, latent_scale: DROGON's sampling settings
            (:class:`drogon.predictor.DrogonPredictor`; 1 = the paper's); the
            latent scale defaults to :data:`LOOP_LATENT_SCALE` (see the module docstring).

    Raises:
        ValueError: an unknown ``bev``, ``outside_grid``, ``standing``, ``lanes`` or ``exits`` (the message
            lists the known ones), a negative ``grid_margin_m`` or a
            ``standing_drift_m`` that is not positive.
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
        outside_grid: str = "const-vel",
        grid_margin_m: float = 2.0,
        standing: str = "const-vel",
        standing_drift_m: float = 2.0,
        lanes: str = "keep",
        exits: str = "model",
        goal_temperature: float = 1.0,
        latent_scale: float = LOOP_LATENT_SCALE,
    ) -> None:
        from drogon.predictor import DrogonPredictor

        self.bev_kind = check_frame_source(bev)
        if outside_grid not in OUTSIDE_GRID:
            raise ValueError(f"unknown outside_grid {outside_grid!r}; known: {list(OUTSIDE_GRID)}")
        if standing not in STANDING:
            raise ValueError(f"unknown standing {standing!r}; known: {list(STANDING)}")
        if lanes not in LANES:
            raise ValueError(f"unknown lanes {lanes!r}; known: {list(LANES)}")
        self.lanes = lanes
        if exits not in EXITS:
            raise ValueError(f"unknown exits {exits!r}; known: {list(EXITS)}")
        self.exits = exits
        if not grid_margin_m >= 0.0:
            raise ValueError(f"grid_margin_m={grid_margin_m!r}: expected a distance >= 0")
        if not 0.0 < standing_drift_m < float("inf"):
            raise ValueError(f"standing_drift_m={standing_drift_m!r}: expected a distance > 0")
        self.standing_drift_m = float(standing_drift_m)
        self.outside_grid = outside_grid
        self.standing = standing
        self.grid_margin_m = float(grid_margin_m)
        self.last_handed_over: tuple[str, ...] = ()
        self.last_model_prediction: WorldPrediction | None = None
        sampling = {"goal_temperature": goal_temperature, "latent_scale": latent_scale}
        if model is not None:
            self.impl = DrogonPredictor(model, mode=mode, seed=seed, **sampling)
        elif checkpoint is not None:
            self.impl = DrogonPredictor.from_checkpoint(
                checkpoint, mode=mode, seed=seed, **sampling
            )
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
        if not ids:  # nothing to ask the model: its own output is empty too
            empty = WorldPrediction.empty(ids, num_samples, horizon_steps, now)
            self.last_model_prediction, self.last_handed_over = empty, ()
            return empty
        sample = self.renderer(env).scene_sample(env, ids, self.cfg.tau)
        p = self.impl.predict(sample, k=num_samples).to_world(sample.world_from_local)
        xy, _covered = resample_time(p.trajectories_m, p.dt_s, horizon_steps)
        model = WorldPrediction(
            ids,
            xy.astype(np.float32),
            p.weights.astype(np.float32),
            pad_intention(p.intention),
            p.valid.copy(),
            now,
        )
        self.last_model_prediction, self.last_handed_over = model, ()
        leaves = np.zeros(len(ids), bool)
        if self.outside_grid == "const-vel" or self.standing != "model":
            cv = const_vel_prediction(env, ids, num_samples, horizon_steps)
            if self.outside_grid == "const-vel":
                leaves |= self.leaves_grid(cv.xy_m[:, 0], sample.world_from_local)
            if self.standing == "const-vel":
                leaves |= self.stands(cv.xy_m[:, 0])
            leaves &= cv.valid
        if self.lanes != "model":  # the agents handed over keep Const-Vel's future
            model = self.keep_lanes(env, model, skip=leaves, through=self.lanes == "through")
        if self.exits == "lane":
            model = self.lane_exits(env, model, skip=leaves)
        if self.outside_grid == "model" and self.standing == "model":
            return model
        snap = np.zeros(len(ids), bool)
        if self.standing == "snap":
            snap = self.stands(cv.xy_m[:, 0]) & cv.valid & model.valid & ~leaves
        if not leaves.any() and not snap.any():
            return model
        xy, weights, valid = model.xy_m.copy(), model.weights.copy(), model.valid.copy()
        xy[leaves], weights[leaves], valid[leaves] = cv.xy_m[leaves], cv.weights[leaves], True
        if snap.any():
            xy[snap] = snap_drift(xy[snap], cv.xy_m[snap, 0, :1], self.standing_drift_m)
        self.last_handed_over = tuple(v for v, o in zip(ids, leaves, strict=True) if o)
        return WorldPrediction(ids, xy, weights, model.intention, valid, now)

    @staticmethod
    def _vehicles(env, pred: WorldPrediction, skip: np.ndarray | None):
        """``(row j of pred, agent row i, edge)`` of each valid, unskipped vehicle of
        :data:`LANE_KEEP_CLASSES` on an edge of the env's road map; nothing for an env
        without ``agents`` and ``road``."""
        ag, road = getattr(env, "agents", None), getattr(env, "road", None)
        if ag is None or road is None:  # an env without a road map
            return
        row = {v: i for i, v in enumerate(ag.ids)}
        for j, vid in enumerate(pred.agent_ids):
            i = row.get(vid)
            if (
                i is None
                or not pred.valid[j]
                or (skip is not None and skip[j])
                or int(ag.agent_class[i]) not in LANE_KEEP_CLASSES
            ):
                continue
            edge = road.net.edges.get(ag.road_ids[i])
            if edge is not None:
                yield j, i, edge

    @staticmethod
    def _lanes_of(env, pred: WorldPrediction, skip: np.ndarray | None):
        """``(row j of pred, agent row i, lane, lane path, lateral offset now)`` of each
        valid, unskipped vehicle of :data:`LANE_KEEP_CLASSES` on a normal edge, within the
        lane of it nearest to it, heading within :data:`LANE_KEEP_MAX_ANGLE_RAD` of it;
        nothing for an env without ``agents`` and ``road``."""
        road = getattr(env, "road", None)
        for j, i, edge in DrogonEnvPredictor._vehicles(env, pred, skip):
            if edge.function != "" or not edge.lanes:
                continue
            lanes = ((ln, road.lane_path(ln.id), ln.width_m) for ln in edge.lanes)
            found = _nearest_aligned(lanes, env.agents.xy_m[i], env.agents.yaw_rad[i])
            if found is not None:
                ln, path, lat0, _ = found
                yield j, i, ln, path, lat0

    @staticmethod
    def _connections_of(env, pred: WorldPrediction, skip: np.ndarray | None):
        """``(row j of pred, agent row i, connection, lane width)`` of each valid, unskipped
        vehicle of :data:`LANE_KEEP_CLASSES` on an internal edge of the junction: the
        connection along that edge (:meth:`envs.road.RoadMap.connections_via`) whose path
        is nearest to it, within half its lane's width and its heading within
        :data:`LANE_KEEP_MAX_ANGLE_RAD` of the path's; nothing for an env without
        ``agents`` and a ``road`` with ``connections_via``."""
        road = getattr(env, "road", None)
        via = getattr(road, "connections_via", None)
        if via is None:
            return
        for j, i, edge in DrogonEnvPredictor._vehicles(env, pred, skip):
            if edge.function != "internal":
                continue
            ag = env.agents
            conns = ((c, c.path, road.lane_width_m(c.from_lane)) for c in via(ag.road_ids[i]))
            found = _nearest_aligned(conns, ag.xy_m[i], ag.yaw_rad[i])
            if found is not None:
                c, _, _, width = found
                yield j, i, c, float(width)

    @staticmethod
    def keep_lanes(
        env, pred: WorldPrediction, skip: np.ndarray | None = None, through: bool = False
    ) -> WorldPrediction:
        """``pred`` with the drift within their lane removed from the samples of the
        vehicles that drive along a lane (not in the junction) in its direction: the
        vehicles of :data:`LANE_KEEP_CLASSES` on a normal edge, within the lane of it
        nearest to them, heading within :data:`LANE_KEEP_MAX_ANGLE_RAD` of it
        (:func:`envs.road.keep_to_lane`; the env's ``agents`` and ``road``; an env
        without them gets ``pred`` back). With ``through``, the samples that go on
        along a connection of their lane keep to it through the junction
        (:func:`envs.road.keep_through_junction`), and so do those of the vehicles
        inside the junction along their connection (:func:`envs.road.keep_in_junction`,
        :meth:`_connections_of`). Rows where ``skip`` is True are left alone."""
        from envs.road import keep_in_junction, keep_through_junction, keep_to_lane

        xy = None
        road = getattr(env, "road", None)
        conns_of = getattr(road, "connections_from_edge", None) if through else None
        for j, i, ln, path, _ in DrogonEnvPredictor._lanes_of(env, pred, skip):
            if xy is None:
                xy = pred.xy_m.copy()
            now = env.agents.xy_m[i]
            if conns_of is not None:
                conns = conns_of(ln.id.rsplit("_", 1)[0])
                kept = keep_through_junction(path, ln.width_m, conns, pred.xy_m[j], now)
            else:
                kept = keep_to_lane(path, ln.width_m, pred.xy_m[j], now)
            xy[j] = kept.astype(xy.dtype)
        if through:
            for j, i, c, width in DrogonEnvPredictor._connections_of(env, pred, skip):
                if xy is None:
                    xy = pred.xy_m.copy()
                xy[j] = keep_in_junction(c, width, pred.xy_m[j], env.agents.xy_m[i]).astype(
                    xy.dtype
                )
        if xy is None:
            return pred
        return WorldPrediction(
            pred.agent_ids, xy, pred.weights, pred.intention, pred.valid, pred.time_s
        )

    @staticmethod
    def lane_exits(env, pred: WorldPrediction, skip: np.ndarray | None = None) -> WorldPrediction:
        """``pred`` with weight 0 on the samples of the vehicles on a lane (those of
        :meth:`keep_lanes`) that keep to it up to its end and then leave the junction by
        an arm none of the lane's connections leads to (:func:`envs.road.sample_exits`);
        the agent's other samples share its weight (in their proportions). An agent whose
        judged samples all leave that way, or whose lane leads to no arm, is left alone,
        and so are rows where ``skip`` is True. The intentions are unchanged."""
        from envs.road import sample_exits

        weights = None
        connections = getattr(getattr(env, "road", None), "connections_from_edge", None)
        if connections is None:  # a road map without the net's connections
            return pred
        for j, _, ln, path, _ in DrogonEnvPredictor._lanes_of(env, pred, skip):
            conns = connections(ln.id.rsplit("_", 1)[0])
            allowed = {c.exit_arm for c in conns if c.from_lane == ln.id and c.exit_arm >= 1}
            if not allowed:
                continue
            arms = sample_exits(path, ln.width_m, conns, pred.xy_m[j])
            bad = (arms >= 1) & ~np.isin(arms, list(allowed))
            w = pred.weights[j].astype(np.float64)
            kept = float(w[~bad].sum())
            if not bad.any() or kept <= 0.0:
                continue
            if weights is None:
                weights = pred.weights.copy()
            weights[j] = np.where(bad, 0.0, w * (float(w.sum()) / kept)).astype(weights.dtype)
        if weights is None:
            return pred
        return WorldPrediction(
            pred.agent_ids, pred.xy_m, weights, pred.intention, pred.valid, pred.time_s
        )

    @staticmethod
    def stands(cv_paths_xy_m: np.ndarray) -> np.ndarray:
        """``(N,)`` True where a constant-velocity path ``(N, T, 2)`` at 10 Hz moves
        slower than :data:`STANDING_MPS` (False for paths of one step)."""
        p = np.asarray(cv_paths_xy_m, np.float64)
        if p.shape[1] < 2:
            return np.zeros(p.shape[0], bool)
        speed = np.linalg.norm(p[:, -1] - p[:, 0], axis=-1) / ((p.shape[1] - 1) * DT_S)
        return speed < STANDING_MPS

    def leaves_grid(self, paths_xy_m: np.ndarray, world_from_local: np.ndarray) -> np.ndarray:
        """``(N,)`` True where a world-frame path ``(N, T, 2)`` comes within
        ``grid_margin_m`` of the edge of the grid (the sample's local frame) or beyond."""
        local = apply(invert_se2(world_from_local), np.asarray(paths_xy_m, np.float64))
        half = 0.5 * float(self.cfg.extent_m) - self.grid_margin_m
        return (np.abs(local) >= half).any(axis=(-1, -2))
