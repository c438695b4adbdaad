"""Closed-loop suites: planners x predictors over seeded episodes of scenarios.

Every (scenario, episode) pair has one seed, the same for every planner and
predictor (a paired comparison). Episodes run on local worker processes (one
SUMO per process) or on Ray; an episode's result depends only on its task, so
both backends and any worker count give the same rows.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from envs import metrics as M
from scenarios.atomic import atomic_path, atomic_write_text
from sim.parallel import folder_bytes, keyed_seed, run_ray, unpack_folder

log = logging.getLogger(__name__)

TABLE_COLUMNS = (
    ("collision", "collision", "{:.1%}"),
    ("at_fault_collision", "at-fault", "{:.1%}"),
    ("route_progress", "progress", "{:.2f}"),
    ("route_completion", "completed", "{:.1%}"),
    ("time_to_goal_s", "time to goal s", "{:.1f}"),
    ("min_ttc_s", "min TTC s (median)", "{:.2f}"),
    ("drivable_area_compliance", "drivable", "{:.1%}"),
    ("comfort", "comfort", "{:.1%}"),
    ("red_light", "red lights /ep", "{:.3f}"),
    ("stop_sign", "stop signs /ep", "{:.3f}"),
    ("junction_blocking", "blocking /ep", "{:.3f}"),
    ("wrong_way", "wrong way", "{:.1%}"),
    ("score", "score", "{:.3f}"),
    ("driving_score", "driving score", "{:.3f}"),
)
"""Suite table columns: (metric, header, format). ``score`` is nuPlan-like,
``driving_score`` the CARLA Leaderboard's form (``docs/closed_loop_metrics.md``)."""


MULTI_EGO_PREDICTORS = ("none", "const-vel")
"""Predictors that read only what each ego of the multi-ego env offers (the oracle
rolls the single-ego env forward; DROGON renders the single ego's BEV)."""
FAILED_TERMINATIONS = ("sumo_error", "reset_error")
"""Terminations of episodes SUMO failed in (counted as ``failed_episodes``)."""


class SuiteError(ValueError):
    """A suite argument is invalid; the message names it."""


@dataclass(frozen=True)
class SuiteConfig:
    """What a suite runs.

    Attributes:
        planners: planner names (:data:`envs.planners.PLANNERS`).
        predictors: predictor names (:data:`envs.predictors.ENV_PREDICTORS`).
        scenarios: scenario strings (preset, ``random:SEED`` or folder).
        episodes: episodes per scenario.
        seed: suite seed (episode seeds derive from it).
        replan_hz, num_samples, horizon_steps: the prediction wrapper's settings.
        env: config overrides for every env (:class:`envs.config.IntersectionConfig`).
        predictor_kwargs: per predictor name, builder keyword arguments
            (e.g. ``{"drogon": {"checkpoint": PATH}}``).
        planner_kwargs: per planner name, constructor keyword arguments
            (e.g. ``{"policy": {"path": "ppo.zip"}}``).
        video_dir: write a video of the first ``video_episodes`` episodes of each
            (planner, predictor) pair here.
        video_episodes: how many episodes get a video.
        egos: egos on the road at once, each driven by its own instance of the
            planner (1: the single-ego env; 2..8: :mod:`envs.multi_agent`, one row
            per ego, predictors :data:`MULTI_EGO_PREDICTORS` only, no videos).
    """

    planners: tuple[str, ...]
    predictors: tuple[str, ...]
    scenarios: tuple[str, ...]
    episodes: int = 10
    seed: int = 0
    replan_hz: float = 2.0
    num_samples: int = 6
    horizon_steps: int = 40
    env: dict = field(default_factory=dict)
    predictor_kwargs: dict = field(default_factory=dict)
    planner_kwargs: dict = field(default_factory=dict)
    video_dir: str | None = None
    video_episodes: int = 1
    egos: int = 1

    def __post_init__(self) -> None:
        from envs.planners import PLANNERS
        from envs.predictors import ENV_PREDICTORS

        for p in self.planners:
            if p not in PLANNERS:
                raise SuiteError(f"unknown planner {p!r}; known: {sorted(PLANNERS)}")
        for q in self.predictors:
            if q not in ENV_PREDICTORS:
                raise SuiteError(f"unknown predictor {q!r}; known: {sorted(ENV_PREDICTORS)}")
        if not self.planners or not self.predictors or not self.scenarios:
            raise SuiteError("a suite needs at least one planner, one predictor and one scenario")
        if self.episodes < 1:
            raise SuiteError(f"episodes={self.episodes}: expected >= 1")
        from envs.multi_agent import MAX_EGOS

        if not isinstance(self.egos, int) or not 1 <= self.egos <= MAX_EGOS:
            raise SuiteError(f"egos={self.egos!r}: expected an integer in [1, {MAX_EGOS}]")
        if self.egos > 1:
            bad = [q for q in self.predictors if q not in MULTI_EGO_PREDICTORS]
            if bad:
                raise SuiteError(
                    f"predictor(s) {bad} cannot run with egos={self.egos}; "
                    f"known for several egos: {list(MULTI_EGO_PREDICTORS)}"
                )


@dataclass(frozen=True)
class Task:
    """One episode to run."""

    planner: str
    predictor: str
    scenario: str
    scenario_root: str
    episode: int
    seed: int
    video: bool = False


def episode_seed(suite_seed: int, scenario: str, episode: int) -> int:
    """A stable 31-bit seed per (suite seed, scenario name, episode)."""
    return keyed_seed(suite_seed, scenario, episode)


def combos(cfg: SuiteConfig) -> list[tuple[str, str]]:
    """(planner, predictor) pairs; a planner that ignores predictions runs once, with 'none'."""
    from envs.planners import make_planner

    out = []
    for p in cfg.planners:
        needs = getattr(make_planner(p), "needs_predictions", False) if p != "policy" else True
        for q in cfg.predictors if needs else ("none",):
            if (p, q) not in out:
                out.append((p, q))
    return out


def plan_tasks(cfg: SuiteConfig, roots: dict[str, str]) -> list[Task]:
    tasks = []
    for p, q in combos(cfg):
        n_video = 0
        for name, root in roots.items():
            for e in range(cfg.episodes):
                video = cfg.video_dir is not None and n_video < cfg.video_episodes
                n_video += int(video)
                tasks.append(Task(p, q, name, root, e, episode_seed(cfg.seed, name, e), video))
    return tasks


# ---------------------------------------------------------------------- one worker
_WORKER: dict = {}


def _env_for(task: Task, cfg: SuiteConfig):
    import gymnasium as gym

    import envs  # noqa: F401 - registers the ids

    key = (task.scenario_root, json.dumps(cfg.env, sort_keys=True, default=str))
    if _WORKER.get("env_key") != key:
        if "env" in _WORKER:
            _WORKER.pop("env").close()
        _WORKER["env"] = gym.make(
            "drogon_sim/Intersection-v0",
            config={**cfg.env, "scenario": task.scenario_root},
            render_mode="rgb_array",
        )
        _WORKER["env_key"] = key
    return _WORKER["env"]


def _predictor_for(name: str, cfg: SuiteConfig):
    from envs.predictors import make_env_predictor

    kwargs = cfg.predictor_kwargs.get(name, {})
    cache = _WORKER.setdefault("predictors", {})
    key = (
        name,
        json.dumps(kwargs, sort_keys=True, default=str),
    )  # a suite's options, not the last's
    if key not in cache:
        cache[key] = make_env_predictor(name, **kwargs)
    return cache[key]


def close_worker_env() -> None:
    """Close the env this process keeps between the episodes of a suite (if any)."""
    if "env" in _WORKER:
        _WORKER.pop("env").close()
    _WORKER.pop("env_key", None)


def _failed_row(task: Task, t0: float, reason: str, exc: Exception) -> dict:
    """The row of an episode SUMO could not run: every metric None, the reason named."""
    if "env" in _WORKER:  # start the next episode on a fresh env
        try:
            _WORKER.pop("env").close()
        except Exception:  # noqa: BLE001 - the env is broken already
            pass
        _WORKER.pop("env_key", None)
    log.warning("episode %s/%d of %s failed: %s", task.scenario, task.episode, task.planner, exc)
    return {
        "planner": task.planner,
        "predictor": task.predictor,
        "frames": _frames_of(task),
        "scenario": task.scenario,
        "episode": task.episode,
        "seed": task.seed,
        "route": [],
        "termination": reason,
        "error": f"{type(exc).__name__}: {exc}",
        "sim_s": 0.0,
        "steps": 0,
        "wall_s": round(time.perf_counter() - t0, 3),
        **{m: None for m in M.METRICS},
    }


def run_task(task: Task, cfg: SuiteConfig) -> list[dict]:
    """Run one episode; returns its rows (task fields, metrics, wall time): one row,
    or one per ego with ``cfg.egos > 1`` (``ego`` names it).

    A SUMO failure ends the episode: mid-episode the env terminates it with
    ``termination="sumo_error"`` (metrics of the part driven, ``error`` set); at
    reset (SUMO would not start, the ego found no room) the row has
    ``termination="reset_error"``, ``error`` and no metrics. The suite goes on.
    """
    from envs.ego import EgoInsertionError
    from envs.intersection_env import EnvError
    from sim.runner import SumoError

    t0 = time.perf_counter()
    try:
        if cfg.egos > 1:
            return _run_multi_task(task, cfg, t0)
        return [_run_task(task, cfg, t0)]
    except (SumoError, EnvError, EgoInsertionError) as exc:
        return [_failed_row(task, t0, "reset_error", exc)]


def _frames_of(task: Task) -> str:
    """What the task's predictor reads of the env (``EnvPredictor.frames``); ``-`` if the
    episode failed before its predictor was built."""
    built = [p for (name, _), p in _WORKER.get("predictors", {}).items() if name == task.predictor]
    return str(getattr(built[-1], "frames", "-")) if built else "-"


def _row(task: Task, ep, metrics: dict, steps: int, t0: float, error: str | None) -> dict:
    row = {
        "planner": task.planner,
        "predictor": task.predictor,
        "frames": _frames_of(task),
        "scenario": task.scenario,
        "episode": task.episode,
        "seed": task.seed,
        "route": list(ep.route),
        "termination": ep.termination,
        "sim_s": round(ep.duration_s, 3),
        "steps": steps,
        "wall_s": round(time.perf_counter() - t0, 3),
        **metrics,
    }
    if error:
        row["error"] = error
    return row


def _run_multi_task(task: Task, cfg: SuiteConfig, t0: float) -> list[dict]:
    """One episode of ``cfg.egos`` egos, each with its own planner and predictions."""
    from envs.multi_agent import MultiEgoIntersectionEnv
    from envs.planners import make_planner
    from envs.wrappers import PredictionObservation

    key = ("multi", task.scenario_root, cfg.egos, json.dumps(cfg.env, sort_keys=True, default=str))
    if _WORKER.get("env_key") != key:
        if "env" in _WORKER:
            _WORKER.pop("env").close()
        _WORKER["env"] = MultiEgoIntersectionEnv(
            {**cfg.env, "scenario": task.scenario_root}, num_egos=cfg.egos
        )
        _WORKER["env_key"] = key
    env = _WORKER["env"]
    predictor = _predictor_for(task.predictor, cfg)
    kw = cfg.planner_kwargs.get(task.planner, {})
    planners = {a: make_planner(task.planner, **kw) for a in env.possible_agents}
    # Each ego's predictions come from the single-ego wrapper around its slot; the
    # parallel env steps every ego at once, so the wrapper's augmentation is called
    # directly instead of through its step().
    wrap = {
        a: PredictionObservation(
            env.slots[a],
            predictor,
            replan_hz=cfg.replan_hz,
            num_samples=cfg.num_samples,
            horizon_steps=cfg.horizon_steps,
        )
        for a in env.possible_agents
    }
    obs, _ = env.reset(seed=task.seed)
    for a in env.agents:
        planners[a].reset()
        obs[a] = wrap[a]._augment(obs[a])
    rows, steps = [], 0
    while env.agents:
        obs, _, term, trunc, infos = env.step({a: planners[a].act(obs[a]) for a in env.agents})
        steps += 1
        for a in list(obs):
            if term[a] or trunc[a]:
                i = infos[a]
                row = _row(task, i["episode_log"], i["metrics"], steps, t0, i.get("error"))
                rows.append({**row, "ego": a, "egos": cfg.egos})
            else:
                obs[a] = wrap[a]._augment(obs[a])
    return sorted(rows, key=lambda r: r["ego"])


def _run_task(task: Task, cfg: SuiteConfig, t0: float, observer=None) -> dict:
    """One single-ego episode; ``observer(env, obs, planner, action)``, if given, is
    called at every decision, before the action is stepped (:mod:`envs.explain`)."""
    from envs.planners import make_planner
    from envs.wrappers import PredictionObservation

    base = _env_for(task, cfg)
    env = PredictionObservation(
        base,
        _predictor_for(task.predictor, cfg),
        replan_hz=cfg.replan_hz,
        num_samples=cfg.num_samples,
        horizon_steps=cfg.horizon_steps,
    )
    planner = make_planner(task.planner, **cfg.planner_kwargs.get(task.planner, {}))
    planner.reset()
    obs, info = env.reset(seed=task.seed)
    frames = [base.render()] if task.video else []
    steps = 0
    while True:
        action = planner.act(obs)
        if observer is not None:
            observer(env, obs, planner, action)
        obs, _, term, trunc, info = env.step(action)
        steps += 1
        if task.video:
            frames.append(base.render())
        if term or trunc:
            break
    row = _row(task, info["episode_log"], info["metrics"], steps, t0, info.get("error"))
    if task.video and cfg.video_dir:
        row["video"] = str(
            write_video(
                frames,
                Path(cfg.video_dir),
                f"{task.planner}_{task.predictor}_{task.scenario}_{task.episode:03d}",
            )
        )
    return row


def _local_worker(args: tuple[Task, SuiteConfig]) -> list[dict]:
    return run_task(*args)


def _ray_worker(blob: dict[str, bytes], task_d: dict, cfg_d: dict) -> list[dict]:
    """A Ray task without a shared filesystem: scenario files in, a row out."""
    with tempfile.TemporaryDirectory() as tmp:
        root = unpack_folder(blob, Path(tmp) / task_d["scenario"])
        cfg = SuiteConfig(**{**cfg_d, "video_dir": None})
        task = Task(**{**task_d, "scenario_root": str(root), "video": False})
        try:
            return run_task(task, cfg)
        finally:
            if "env" in _WORKER:
                _WORKER.pop("env").close()
                _WORKER.pop("env_key", None)


def write_video(frames: list[np.ndarray], out_dir: Path, stem: str) -> Path:
    """Write frames as MP4 (if imageio's ffmpeg plugin is installed) or GIF; atomic."""
    import imageio.v2 as imageio

    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        import imageio_ffmpeg  # noqa: F401

        path, kw = out_dir / f"{stem}.mp4", {"fps": 10}
    except ImportError:
        path, kw = out_dir / f"{stem}.gif", {"duration": 0.1, "loop": 0}
    with atomic_path(path) as tmp:  # the temporary name ends in .tmp: name the format
        imageio.mimsave(tmp, frames, format=path.suffix, **kw)
    return path


# ---------------------------------------------------------------------- the suite
def resolve_roots(scenarios: tuple[str, ...], cache_dir: str | None) -> dict[str, str]:
    from envs.scenario_source import resolve_scenario

    roots = {}
    for s in scenarios:
        f = resolve_scenario(s, cache_dir)
        roots[f.name] = str(f.root)
    return roots


def _row_order(r: dict) -> tuple:
    """Rows sort by planner, predictor, scenario, episode and ego."""
    return (r["planner"], r["predictor"], r["scenario"], r["episode"], r.get("ego", ""))


def run_suite(
    cfg: SuiteConfig,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Run every task; returns ``{"config", "rows", "table", "by_scenario", "wall_s"}``.

    Raises:
        SuiteError: bad backend or worker count.
    """
    if backend not in ("local", "ray"):
        raise SuiteError(f"backend={backend!r}: expected 'local' or 'ray'")
    if workers < 1:
        raise SuiteError(f"workers={workers}: expected >= 1")
    t0 = time.perf_counter()
    roots = resolve_roots(cfg.scenarios, cfg.env.get("cache_dir"))
    tasks = plan_tasks(cfg, roots)
    rows: list[dict] = []
    done = 0

    def _got(task_rows: list[dict]) -> None:
        nonlocal done
        rows.extend(task_rows)
        done += 1
        if progress is not None:
            progress(done, len(tasks))

    if backend == "ray":
        _run_ray(tasks, cfg, roots, workers, ray_address, _got)
    elif workers == 1:
        try:
            for t in tasks:
                _got(run_task(t, cfg))
        finally:
            close_worker_env()
    else:
        import multiprocessing as mp

        from sim.generate import single_threaded_children

        ctx = mp.get_context("spawn")
        # Group tasks by scenario so a worker keeps its env; imap keeps the order.
        # One BLAS/torch thread per worker: W workers use W cores.
        with single_threaded_children(), ctx.Pool(workers, maxtasksperchild=None) as pool:
            for row in pool.imap_unordered(_local_worker, [(t, cfg) for t in tasks], chunksize=1):
                _got(row)
    rows.sort(key=_row_order)
    return {
        "config": {
            **dataclasses.asdict(cfg),
            "planner_settings": planner_settings(cfg),
            "predictor_settings": predictor_settings(cfg),
        },
        "rows": rows,
        "table": summarize(rows),
        "by_scenario": summarize(rows, by_scenario=True),
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def _run_ray(tasks, cfg, roots, workers, address, got) -> None:
    cfg_d = dataclasses.asdict(cfg)
    shared = {name: folder_bytes(root) for name, root in roots.items()}
    run_ray(
        _ray_worker,
        tasks,
        lambda t, refs: (refs[t.scenario], dataclasses.asdict(t), cfg_d),
        lambda t, row: got(row),
        workers,
        address,
        shared,
        error=SuiteError,
    )


def summarize(rows: list[dict], by_scenario: bool = False) -> list[dict]:
    """Aggregate rows per (planner, predictor) (and scenario): :func:`envs.metrics.aggregate`."""
    groups: dict[tuple, list[dict]] = {}

    def _key(r: dict) -> tuple:
        return (r["planner"], r["predictor"]) + ((r["scenario"],) if by_scenario else ())

    for r in rows:
        k = _key(r)
        groups.setdefault(k, []).append({m: r.get(m) for m in M.METRICS})
    out = []
    for k, g in groups.items():
        d = {"planner": k[0], "predictor": k[1]}
        d["frames"] = ",".join(sorted({str(r.get("frames", "-")) for r in rows if _key(r) == k}))
        if by_scenario:
            d["scenario"] = k[2]
        d.update(M.aggregate(g))
        d["failed_episodes"] = float(
            sum(r.get("termination") in FAILED_TERMINATIONS for r in rows if _key(r) == k)
        )
        out.append(d)
    return out


def markdown_table(table: list[dict], by_scenario: bool = False) -> str:
    """The planners x predictors table in Markdown."""
    head = ["planner", "predictor", "frames"] + (["scenario"] if by_scenario else [])
    head += ["episodes"]
    head += [h for _, h, _ in TABLE_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in table:
        cells = (
            [r["planner"], r["predictor"], r.get("frames", "-")]
            + ([r["scenario"]] if by_scenario else [])
            + [str(int(r["episodes"]))]
        )
        for key, _, fmt in TABLE_COLUMNS:
            v = r.get(key)
            cells.append(
                "-" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


MERGE_MUST_MATCH = (
    "scenarios",
    "episodes",
    "seed",
    "replan_hz",
    "num_samples",
    "horizon_steps",
    "env",
    "egos",
)
"""Suite settings two results must share to be merged (:func:`merge_results`)."""


def predictor_settings(cfg: SuiteConfig) -> dict:
    """Per predictor of ``cfg``, every setting it is built with (defaults resolved;
    :func:`envs.predictors.predictor_settings`)."""
    from envs.predictors import predictor_settings as settings

    return {n: settings(n, **cfg.predictor_kwargs.get(n, {})) for n in cfg.predictors}


def planner_settings(cfg: SuiteConfig) -> dict:
    """Per planner of ``cfg``, every setting it drives with (defaults resolved)."""
    from envs.planners import PLANNERS

    out = {}
    for n in cfg.planners:
        kw = cfg.planner_kwargs.get(n, {})
        factory = PLANNERS.get(n)
        # a registered factory that is not a Planner class: its keyword arguments
        out[n] = factory.settings(**kw) if hasattr(factory, "settings") else dict(kw)
    return out


def _unrecorded_planner_settings(name: str) -> dict:
    """What planner ``name`` drove with where a result lacks a setting, as stored: its
    default, except for the settings whose default changed after they were recorded
    (:data:`envs.planners.SETTINGS_BEFORE_RECORDED`); ``{}`` for one not registered or
    without ``settings``."""
    from envs.planners import PLANNERS, SETTINGS_BEFORE_RECORDED

    factory = PLANNERS.get(name)
    if not hasattr(factory, "settings"):
        return {}
    return _as_stored({**factory.settings(), **SETTINGS_BEFORE_RECORDED.get(name, {})})


def settings_differences(name: str, a: dict, b: dict) -> list[tuple[str, object, object]]:
    """``(setting, a's value, b's value)`` for every setting of planner ``name`` that two
    stored results drove with differently; a setting one of them lacks (it was run before
    the setting existed) is at the value the planner drove with then
    (:func:`_unrecorded_planner_settings`)."""
    dflt = _unrecorded_planner_settings(name)
    return [
        (k, a.get(k), b.get(k))
        for k in sorted(set(a) | set(b))
        if a.get(k, dflt.get(k)) != b.get(k, dflt.get(k))
    ]


def _as_stored(x):
    """``x`` as its JSON file holds it (tuples become lists, paths strings)."""
    return json.loads(json.dumps(x, default=str))


def config_differences(
    a: dict, b: dict, keys: tuple[str, ...] = MERGE_MUST_MATCH
) -> list[tuple[str, object, object]]:
    """``(setting, a's value, b's value)`` for each suite setting of ``keys`` and each
    setting of a planner both ran that two results' configs differ in (compared as
    stored: a result read back from JSON holds lists where a fresh one holds tuples)."""
    a, b = _as_stored(a), _as_stored(b)
    bad = [(k, a.get(k), b.get(k)) for k in keys if a.get(k) != b.get(k)]
    sa, sb = a.get("planner_settings"), b.get("planner_settings")
    if sa is None or sb is None:  # results from before settings were recorded
        if set(a["planners"]) & set(b["planners"]):
            bad.append(("planner_settings", sa, sb))
    else:
        for n in sorted(set(sa) & set(sb)):
            bad += [
                (f"planner_settings[{n}][{k}]", x, y)
                for k, x, y in settings_differences(n, sa[n], sb[n])
            ]
    return bad


def merge_results(old: dict, new: dict) -> dict:
    """``new``'s (planner, predictor) pairs replace theirs in ``old``; the others are kept.

    The episodes of a pair depend only on the settings in :data:`MERGE_MUST_MATCH` (the
    suite is reproducible), so a merged result equals one run of all pairs together.
    ``config`` keeps ``old``'s with the planners and predictors of both; ``merged``
    lists each merged run's config and pairs.

    Raises:
        SuiteError: a setting of :data:`MERGE_MUST_MATCH` differs (named).
    """
    a, b = _as_stored(old["config"]), _as_stored(new["config"])
    sa, sb = a.get("planner_settings"), b.get("planner_settings")
    bad = config_differences(a, b)
    if bad:
        raise SuiteError(
            "cannot merge suite results run with different settings: "
            + "; ".join(f"{k}: {x!r} -> {y!r}" for k, x, y in bad)
        )
    pairs = {(r["planner"], r["predictor"]) for r in new["rows"]}
    rows = [r for r in old["rows"] if (r["planner"], r["predictor"]) not in pairs] + new["rows"]
    rows.sort(key=_row_order)
    union = lambda k: sorted(set(a[k]) | set(b[k]), key=lambda x: (x not in a[k], x))  # noqa: E731
    config = {**a, "planners": union("planners"), "predictors": union("predictors")}
    if sa is not None and sb is not None:
        config["planner_settings"] = {**sa, **sb}
    if "predictor_settings" in a or "predictor_settings" in b:  # the merged pairs' are new's
        config["predictor_settings"] = {
            **a.get("predictor_settings", {}),
            **b.get("predictor_settings", {}),
        }
    merged = [*old.get("merged", []), {"pairs": sorted(map(list, pairs)), "config": b}]
    return {
        "config": config,
        "merged": merged,
        "rows": rows,
        "table": summarize(rows),
        "by_scenario": summarize(rows, by_scenario=True),
        "wall_s": round(float(old.get("wall_s", 0.0)) + float(new.get("wall_s", 0.0)), 2),
    }


def write_json(result: dict, path: str | Path) -> Path:
    """Write the suite result atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(result, indent=1, sort_keys=True, default=str))
    return path
