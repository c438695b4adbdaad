"""Dataset generation: plan seeded episodes, run them in parallel, write shards, resume.

``generate(...)`` is what ``drogon-sim generate`` calls. Every episode is a pure
function of (scenario folder, episode index, dataset seed, config), so the same
command gives the same content hash, whichever backend or worker count ran it,
and an interrupted run resumes with the same command.

Failures keep what was written (see :mod:`sim.workers`): a failed episode is
reported by index, scenario and seed after the others ran, a dead worker's
episode is retried alone, a full disk stops the run at once; no partial shard
is ever left to pass for a valid one, and the same command resumes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenarios.atomic import TMP_SUFFIX, atomic_write_bytes, atomic_write_text
from scenarios.dictio import check_fields
from scenarios.files import MANIFEST, ScenarioFiles
from scenarios.zones import Zones
from sim.conventions import BevGrid
from sim.dataset import (
    DATASET_JSON,
    INDEX_JSON,
    SCENARIO_DIR,
    SCHEMA_VERSION,
    SHARD_DIR,
    DatasetError,
    StoredSample,
    check_name,
    check_shard,
    shard_name,
    write_shard,
)
from sim.parallel import (
    episode_seed,
    folder_bytes,
    run_ray,
    single_threaded_children,
    unpack_folder,
)
from sim.recorder import RecordConfig, record_episode
from sim.windows import WindowConfig, ego_windows
from sim.workers import (
    PID_SUFFIX,
    DiskFullError,
    GenerateError,
    episode_failed,
    is_disk_full,
    run_pool,
)

log = logging.getLogger(__name__)

RASTERIZERS = ("lidar", "analytic", "none")
LOG_NAME = "generate.log"
"""Per-run log beside the data: one JSON line per episode (its timings) and per run.
The only file of a dataset whose bytes vary between runs; no hash covers it."""
TIMING_KEY = "timing"
"""Key of the timings in what :func:`run_episode` returns (never written to a sidecar)."""


@dataclass(frozen=True)
class GenerateConfig:
    """Everything that determines a dataset's content besides seeds and scenarios.

    Attributes:
        record: SUMO warm-up, duration and ego choice.
        windows: tau, delta, stride, grid and target classes of the samples.
        rasterizer: "lidar" (ray-cast HDL-64E-like scans, the default and the
            reference), "analytic" (fast, no rays), or "none" (tracks only).
        lidar: overrides of ``sim.lidar.LidarConfig`` fields (e.g. azimuth step).
    """

    record: RecordConfig = field(default_factory=RecordConfig)
    windows: WindowConfig = field(default_factory=WindowConfig)
    rasterizer: str = "lidar"
    lidar: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.rasterizer not in RASTERIZERS:
            raise ValueError(f"unknown rasterizer {self.rasterizer!r}; known: {list(RASTERIZERS)}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict, where: str | None = None) -> GenerateConfig:
        """Build from a JSON-like dict, rejecting unknown keys by name, in every section
        (``lidar`` included); ``where`` (a file, ``--set``) prefixes the message."""
        from sim.lidar_scene import LidarConfig

        def section(name: str) -> str:
            return f"{where}: {name}" if where else name

        def build(cls, sub: dict, name: str | None = None):
            check_fields(cls, sub, where=section(name) if name else where)
            kw = dict(sub)
            if cls is WindowConfig and "grid" in kw:
                kw["grid"] = BevGrid(**kw["grid"])
            for k in ("target_classes", "ego_classes"):
                if k in kw:
                    kw[k] = tuple(kw[k])
            return cls(**kw)

        top = build(
            GenerateConfig,
            {k: v for k, v in d.items() if k not in ("record", "windows")},
        )
        check_fields(LidarConfig, top.lidar, where=section("lidar"))
        return dataclasses.replace(
            top,
            record=build(RecordConfig, d.get("record", {}), "record"),
            windows=build(WindowConfig, d.get("windows", {}), "windows"),
        )


@dataclass(frozen=True)
class EpisodeTask:
    """One planned episode: which scenario, which seed."""

    episode: int
    scenario: str
    seed: int


def plan_episodes(scenario_names: list[str], episodes: int, seed: int) -> list[EpisodeTask]:
    """Round-robin episodes over scenarios, each with its own derived seed."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not scenario_names:
        raise ValueError("no scenarios to run")
    return [
        EpisodeTask(i, scenario_names[i % len(scenario_names)], episode_seed(seed, i))
        for i in range(episodes)
    ]


# ---------------------------------------------------------------------- scenarios
@dataclass(frozen=True)
class ScenarioItem:
    """One item of a ``--scenarios`` spec.

    Attributes:
        kind: "folder" (a built scenario, or a folder of them), "preset" or "random".
        value: the folder path, the preset name, or N of ``random:N``.
    """

    kind: str
    value: str | int


def parse_scenario_spec(spec: str) -> list[ScenarioItem]:
    """Split a ``--scenarios`` spec into its items, checking each; nothing is built.

    SPEC is a comma-separated list whose items are preset names, ``random:N`` (at
    most one), and folders holding a built scenario (``scenario.json``) or several
    of them, in any mix and order. A SPEC that is itself a folder is one item (its
    name may hold a comma).

    Raises:
        DatasetError: an item that is none of these, a bad ``random:N``, or two
            ``random:N`` items; the message names the item and the presets.
    """
    from scenarios import presets

    if Path(spec).is_dir():
        return [ScenarioItem("folder", spec)]
    items: list[ScenarioItem] = []
    parts = [s.strip() for s in spec.split(",") if s.strip()]
    if not parts:
        raise DatasetError(f"empty scenario spec {spec!r}: give presets, random:N or folders")
    for part in parts:
        if part.startswith("random:"):
            try:
                n = int(part.split(":", 1)[1])
            except ValueError:
                raise DatasetError(f"bad scenario spec {part!r}: expected random:N") from None
            if n < 1:
                raise DatasetError(f"bad scenario spec {part!r}: N must be >= 1")
            if any(it.kind == "random" for it in items):
                raise DatasetError(
                    f"scenario spec {spec!r} has two random:N items; give one (random:N "
                    "with the total N)"
                )
            items.append(ScenarioItem("random", n))
        elif Path(part).is_dir():
            items.append(ScenarioItem("folder", part))
        elif part in presets.preset_names():
            items.append(ScenarioItem("preset", part))
        else:
            raise DatasetError(
                f"unknown scenario {part!r}: not a preset, random:N or a folder; "
                f"presets: {presets.preset_names()}"
            )
    return items


def _stale_build_dirs(out_root: Path) -> list[Path]:
    """Temporary folders a killed build or copy left in ``out_root`` (``.NAME.tmp-*``,
    ``.NAME.old-*``); never a finished scenario."""
    return [
        p for p in out_root.glob(".*") if p.is_dir() and (".tmp-" in p.name or ".old-" in p.name)
    ]


def _copy_scenario(src: Path, dst: Path) -> None:
    """Copy a scenario folder to ``dst`` atomically (a temporary folder, then a rename), so
    a run killed half-way never leaves a folder that looks complete."""
    from scenarios.build import commit_out_dir, prepare_out_dir

    tmp = prepare_out_dir(dst, overwrite=True)
    try:
        shutil.copytree(src, tmp, dirs_exist_ok=True, symlinks=True)
        commit_out_dir(tmp, dst)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _folder_scenarios(path: Path) -> list[Path]:
    dirs = (
        [path]
        if (path / MANIFEST).is_file()
        else sorted(p for p in path.iterdir() if (p / MANIFEST).is_file())
    )
    if not dirs:
        raise DatasetError(
            f"{path} is not a scenario folder (no {MANIFEST} in it or its sub-folders)"
        )
    return dirs


def resolve_scenarios(spec: str, out_root: Path, seed: int) -> list[ScenarioFiles]:
    """Build or copy the scenarios a SPEC names into ``out_root``, in the SPEC's order.

    SPEC is what :func:`parse_scenario_spec` reads: preset names, ``random:N`` (N
    sampled specs from ``seed``, named ``random-0000`` ...) and scenario folders,
    comma-separated, in any mix. Scenarios already in ``out_root`` (a resumed run)
    are used as they are.

    Raises:
        DatasetError: a bad item, a scenario folder that is unusable, or two
            scenarios of the same name.
    """
    from scenarios import presets
    from scenarios.build import build

    out_root.mkdir(parents=True, exist_ok=True)
    for stale in _stale_build_dirs(out_root):
        shutil.rmtree(stale, ignore_errors=True)
    found: list[ScenarioFiles] = []
    for item in parse_scenario_spec(spec):
        if item.kind == "folder":
            for d in _folder_scenarios(Path(str(item.value))):
                try:
                    src = ScenarioFiles.load(d)
                except ValueError as exc:
                    raise DatasetError(str(exc)) from None
                check_name(src.name, "scenario name", d / MANIFEST)
                check_sumocfg_paths(src.sumocfg, src.root)
                dst = out_root / src.name
                if not (dst / MANIFEST).is_file():
                    _copy_scenario(d, dst)
                found.append(ScenarioFiles.load(dst))
                check_sumocfg_paths(found[-1].sumocfg, found[-1].root)
            continue
        if item.kind == "random":
            from scenarios.sampler import sample_specs

            specs = [
                (f"random-{i:04d}", s) for i, s in enumerate(sample_specs(int(item.value), seed))
            ]
        else:
            specs = [(str(item.value), presets.get_preset(str(item.value)))]
        for name, s in specs:
            dst = out_root / name
            if not (dst / MANIFEST).is_file():
                build(s, dst)
            found.append(ScenarioFiles.load(dst))
    names = [f.name for f in found]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DatasetError(
            f"scenario spec {spec!r} names scenarios {dup} more than once (two folders with "
            "the same scenario name, or a folder holding a preset's name); rename one"
        )
    return found


# SUMO options whose values are file names SUMO reads or writes (the rest are numbers/flags).
_FILE_OPTION_SUFFIXES = ("-file", "-files", "-output", "-prefix", "-log", "-input")
_FILE_OPTION_NAMES = {"log", "message-log", "error-log", "output-prefix"}


def check_sumocfg_paths(sumocfg: Path, root: Path) -> None:
    """Refuse a ``.sumocfg`` that makes SUMO read or write a file outside ``root``.

    A scenario folder handed to ``generate`` (or copied inside a dataset) is data:
    its config may only name files inside the folder (relative paths, no ``..``
    out of it, no absolute paths). Checked: every option of the ``<input>`` and
    ``<output>`` sections and every option named like a file (``*-file(s)``,
    ``*-output``, ``*-prefix``, ``*-log``).

    Raises:
        DatasetError: the config is not XML, or names a path outside ``root``.
    """
    import xml.etree.ElementTree as ET

    root = Path(root).resolve()
    try:
        tree = ET.parse(sumocfg)
    except (ET.ParseError, OSError) as exc:
        raise DatasetError(f"{sumocfg}: not a readable SUMO config: {exc}") from None
    for section in tree.getroot():
        for opt in section:
            tag = str(opt.tag)
            is_file = (
                section.tag in ("input", "output")
                or tag in _FILE_OPTION_NAMES
                or tag.endswith(_FILE_OPTION_SUFFIXES)
            )
            value = opt.attrib.get("value", "")
            if not is_file or not value:
                continue
            for part in value.split(","):
                part = part.strip()
                if not part:
                    continue
                target = (root / part).resolve()
                if Path(part).is_absolute() or (target != root and root not in target.parents):
                    raise DatasetError(
                        f"{sumocfg}: option <{tag}> names {part!r}, outside the scenario "
                        f"folder {root}; a scenario may only name files inside its folder"
                    )


# ---------------------------------------------------------------------- one episode
def run_episode(
    files: ScenarioFiles, task: EpisodeTask, config: GenerateConfig, shard_path: Path
) -> dict:
    """Simulate, record, window, render and write one episode's shard. Returns its sidecar."""
    t_start = time.perf_counter()
    tracks, events = record_episode(files, task.seed, config.record)
    t_rec = time.perf_counter() - t_start
    stored: list[StoredSample] = []
    if config.rasterizer != "none":
        from sim.samples import make_renderer, render_ego_samples

        zones = Zones.load(files.zones)
        renderer = make_renderer(config.rasterizer, files, tracks, config, task.seed)
        for ego in np.flatnonzero(tracks.is_ego):
            windows = ego_windows(tracks, int(ego), config.windows)
            samples = render_ego_samples(
                tracks, int(ego), windows, zones, config.windows, renderer, files.name
            )
            for w, sample in zip(windows, samples, strict=True):
                stored.append(StoredSample(sample, int(ego), w.start, w.agents))
    attrs = {
        "scenario": files.name,
        "episode": task.episode,
        "seed": task.seed,
        "collisions": len(events.collisions),
        "teleports": len(events.teleports),
    }
    side = write_shard(shard_path, tracks, stored, attrs)
    # Wall times vary run to run: they go to the log (LOG_NAME), never into the files.
    timing = {
        "record_wall_s": round(t_rec, 3),
        "record_fps": round(tracks.num_frames / max(events.wall_s, 1e-9), 1),
        "wall_s": round(time.perf_counter() - t_start, 3),
    }
    return {**side, TIMING_KEY: timing}


def _worker(args: tuple[str, dict, dict, str]) -> dict:
    scen_root, task_d, cfg_d, shard = args
    claim = Path(shard).with_suffix(PID_SUFFIX)
    claim.write_text(str(os.getpid()))  # tells the parent which episode a dead worker ran
    try:
        return run_episode(
            ScenarioFiles.load(scen_root),
            EpisodeTask(**task_d),
            GenerateConfig.from_dict(cfg_d),
            Path(shard),
        )
    finally:
        claim.unlink(missing_ok=True)


def _ray_worker(scen_files: dict[str, bytes], name: str, task_d: dict, cfg_d: dict) -> tuple:
    """Run an episode on a Ray worker with no shared filesystem: files in, bytes out."""
    with tempfile.TemporaryDirectory() as tmp:
        root = unpack_folder(scen_files, Path(tmp) / name)
        shard = Path(tmp) / (shard_name(task_d["episode"]) + ".h5")
        side = _worker((str(root), task_d, cfg_d, str(shard)))
        return shard.read_bytes(), side


# ---------------------------------------------------------------------- the whole run
def _prepare_out(out: Path, meta: dict, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        existing = out / DATASET_JSON
        if existing.is_file():
            try:
                old = json.loads(existing.read_text())
            except (OSError, ValueError) as exc:
                raise DatasetError(
                    f"{existing} is unreadable ({exc}); pass --overwrite to replace the dataset, "
                    "or choose another --out"
                ) from None
            if not isinstance(old, dict):
                old = {}
            new = json.loads(json.dumps({k: meta[k] for k in ("config", "plan")}))
            same = {k: old.get(k) for k in ("config", "plan")} == new
            if same:
                log.info("resuming the dataset in %s", out)
                return
            if not overwrite:
                raise DatasetError(
                    f"{out} holds a dataset made with another config or plan; pass --overwrite "
                    "to replace it, or choose another --out"
                )
        elif not overwrite:
            raise DatasetError(
                f"{out} is not empty and is not a drogon-sim dataset; pass --overwrite to "
                "replace it, or choose another --out"
            )
        shutil.rmtree(out / SHARD_DIR, ignore_errors=True)
        for name in (DATASET_JSON, INDEX_JSON, LOG_NAME):
            (out / name).unlink(missing_ok=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise DatasetError(f"cannot write to --out {out}: {exc}") from exc


def dataset_hash(out: Path) -> str:
    """Content hash of a dataset: its config, plan and every shard's content hash."""
    meta = json.loads((out / DATASET_JSON).read_text())
    h = hashlib.sha256(
        json.dumps({k: meta[k] for k in ("config", "plan")}, sort_keys=True).encode()
    )
    for ep in meta["episodes"]:
        side, why = check_shard(out / SHARD_DIR / (shard_name(ep["episode"]) + ".h5"))
        if side is None:
            raise DatasetError(f"episode {ep['episode']}: {why}")
        h.update(side["content_hash"].encode())
    return h.hexdigest()


def generate(
    scenarios: str,
    episodes: int,
    out: str | Path,
    seed: int = 0,
    workers: int = 1,
    config: GenerateConfig | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> dict:
    """Generate (or resume) a dataset. Returns the summary written to ``index.json``."""
    from tqdm import tqdm

    config = config or GenerateConfig()
    if workers < 1:
        raise DatasetError(f"--workers must be >= 1, got {workers}")
    if backend not in ("local", "ray"):
        raise DatasetError(f"unknown --backend {backend!r}; known: ['local', 'ray']")
    if episodes < 1:
        raise DatasetError(f"--episodes must be >= 1, got {episodes}")
    out = Path(out)
    parse_scenario_spec(scenarios)  # validate the spec before touching the output folder
    plan_meta = {"scenarios": scenarios, "episodes": episodes, "seed": seed}
    meta = {
        "schema_version": SCHEMA_VERSION,
        "config": config.to_dict(),
        "plan": plan_meta,
    }
    _prepare_out(out, meta, overwrite)
    files = resolve_scenarios(scenarios, out / SCENARIO_DIR, seed)
    by_name = {f.name: f for f in files}
    tasks = plan_episodes([f.name for f in files], episodes, seed)
    meta["scenarios"] = [f.name for f in files]
    meta["episodes"] = [dataclasses.asdict(t) for t in tasks]
    _write_meta(out / DATASET_JSON, meta, out)
    shard_dir = out / SHARD_DIR
    shard_dir.mkdir(exist_ok=True)
    # Leftovers of a killed run: temporary files and claims (never a complete file).
    for stale in (
        *out.glob("*" + TMP_SUFFIX),
        *shard_dir.glob("*" + TMP_SUFFIX),
        *shard_dir.glob("*" + PID_SUFFIX),
    ):
        stale.unlink()

    todo = []
    for t in tasks:
        p = shard_dir / (shard_name(t.episode) + ".h5")
        side, why = check_shard(p)
        if side is None:
            if why != "missing":
                log.warning("episode %d: shard %s %s; regenerating it", t.episode, p.name, why)
                p.unlink(missing_ok=True)
                p.with_suffix(".json").unlink(missing_ok=True)
            todo.append(t)
    done_before = len(tasks) - len(todo)
    cfg_d = config.to_dict()
    t0 = time.perf_counter()
    frames = samples = 0
    bar = tqdm(
        total=len(tasks),
        initial=done_before,
        unit="ep",
        disable=not progress,
        desc="generate",
        dynamic_ncols=True,
    )

    run_log = RunLog(out / LOG_NAME)

    def _done(side: dict) -> None:
        nonlocal frames, samples
        frames += side["num_frames"]
        samples += side["num_samples"]
        run_log.write(
            {"episode": side.get("episode"), "scenario": side.get("scenario"),
             **side.get(TIMING_KEY, {})}
        )  # fmt: skip
        dt = max(time.perf_counter() - t0, 1e-9)
        bar.update(1)
        bar.set_postfix(frames=frames, samples=samples, fps=f"{frames / dt:.0f}")

    def _args(t: EpisodeTask) -> tuple[str, dict, dict, str]:
        shard = str(shard_dir / (shard_name(t.episode) + ".h5"))
        return (str(by_name[t.scenario].root), dataclasses.asdict(t), cfg_d, shard)

    failures: list[tuple[int, str, int, str]] = []
    try:
        if backend == "local" and workers == 1:
            for t in todo:
                try:
                    _done(_worker(_args(t)))
                except Exception as exc:  # noqa: BLE001 - reported per episode below
                    episode_failed(t, exc, failures, out, shard_dir)
        elif backend == "local":
            with single_threaded_children():
                run_pool(_worker, todo, _args, workers, _done, failures, out, shard_dir)
        else:
            _run_ray(todo, by_name, cfg_d, shard_dir, ray_address, workers, _done)
    finally:
        bar.close()
    if failures:
        lines = "\n".join(
            f"  episode {e} (scenario {sc}, seed {sd}): {why}" for e, sc, sd, why in failures
        )
        raise GenerateError(
            f"{len(failures)} of {len(tasks)} episodes failed; the shards of the other "
            f"{len(tasks) - len(failures)} are written in {shard_dir} and kept. Rerun the same "
            f"command to retry only the failed ones:\n{lines}",
            failures,
        )
    this_run = {
        "episodes_generated_now": len(todo),
        "frames_generated_now": frames,
        "samples_generated_now": samples,
        "wall_s": round(time.perf_counter() - t0, 2),
        "workers": workers,
        "backend": backend,
    }
    summary: dict = {"episodes": len(tasks)}
    totals = {"frames": 0, "samples": 0, "agent_samples": 0, "collisions": 0}
    for t in tasks:
        side, _ = check_shard(shard_dir / (shard_name(t.episode) + ".h5"))
        totals["frames"] += side["num_frames"]
        totals["samples"] += side["num_samples"]
        totals["agent_samples"] += side["num_agent_samples"]
        totals["collisions"] += side.get("collisions", 0)
    summary.update(totals)
    summary["content_hash"] = dataset_hash(out)
    # index.json holds what the data is, not how this run went (that is in the log), so
    # a fresh run and a resumed one write the same bytes.
    _write_meta(out / INDEX_JSON, summary, out)
    run_log.write({"run": this_run, "content_hash": summary["content_hash"]})
    return {**summary, **this_run}


class RunLog:
    """Append-only JSON-lines log of a generation run (timings), beside the data.

    Lines are written by the parent process only, flushed one by one; a line that
    cannot be written (a full disk) is logged as a warning and dropped: timings are
    never worth failing a run for.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def write(self, record: dict) -> None:
        line = json.dumps({"time": time.strftime("%Y-%m-%dT%H:%M:%S"), **record}, sort_keys=True)
        try:
            with open(self.path, "a") as f:
                f.write(line + "\n")
        except OSError as exc:
            log.warning("cannot write the run log %s: %s", self.path, exc)


def _write_meta(path: Path, data: dict, out: Path) -> None:
    try:
        atomic_write_text(path, json.dumps(data, indent=1, sort_keys=True))
    except OSError as exc:
        if is_disk_full(exc):
            raise DiskFullError(
                f"no space left on the device of {out} while writing {path.name} ({exc}); "
                "the shards written so far are intact: free some space and rerun the same "
                "command"
            ) from exc
        raise DatasetError(f"cannot write {path}: {exc}") from exc


def _run_ray(todo, by_name, cfg_d, shard_dir: Path, address, workers, done) -> None:
    def args_of(t: EpisodeTask, refs: dict) -> tuple:
        return (refs[t.scenario], t.scenario, dataclasses.asdict(t), cfg_d)

    def got(t: EpisodeTask, result: tuple) -> None:
        data, side = result
        path = shard_dir / (shard_name(t.episode) + ".h5")
        atomic_write_bytes(path, data)
        stored = {k: v for k, v in side.items() if k != TIMING_KEY}
        atomic_write_text(path.with_suffix(".json"), json.dumps(stored, indent=1, sort_keys=True))
        done(side)

    shared = {name: folder_bytes(f.root) for name, f in by_name.items()}
    run_ray(_ray_worker, todo, args_of, got, workers, address, shared, error=DatasetError)


__all__ = [
    "DiskFullError",
    "EpisodeTask",
    "GenerateError",
    "check_sumocfg_paths",
    "GenerateConfig",
    "dataset_hash",
    "episode_seed",
    "generate",
    "parse_scenario_spec",
    "plan_episodes",
    "resolve_scenarios",
    "run_episode",
    "single_threaded_children",
]
