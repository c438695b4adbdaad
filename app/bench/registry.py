"""Every benchmark of the project, as rows of one table.

Each registered benchmark (:data:`BENCHMARKS`, name -> function) runs the measuring
function of one module of :mod:`app.bench` (imported on first use, so listing the
benchmarks imports none of them) at the sizes of a :class:`BenchSizes` (:data:`FULL`
for the README figures, :data:`QUICK` for a smoke test), and returns
:class:`~app.bench.table.BenchRow` s with the baseline measured in the same run and
the goal it is held to.
"""

from __future__ import annotations

import dataclasses
import importlib
import logging
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from app.bench.sizes import FULL, BenchSizes
from app.bench.table import BenchRow, Goal

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
"""The source checkout this package sits in (``checkpoints/``), if it is one."""

CHECKPOINT = ROOT / "checkpoints/drogon-small/model.safetensors"
"""The shipped DROGON checkpoint timed by the ``inference`` benchmark (random-init
weights are timed where it is not there)."""

RECORD_GOAL_FPS = 2000.0
LIDAR_GOAL_FPS = 100.0
INFERENCE_GOAL_MS = 50.0
INFERENCE_GOAL_SPEEDUP = 5.0
ENV_GOAL_VS_HIGHWAY = 10.0
ENV_PREDICTION_GOAL_VS_HIGHWAY = 6.0
ENV_CASE_GOALS = {"idm": ENV_GOAL_VS_HIGHWAY, "prediction": ENV_PREDICTION_GOAL_VS_HIGHWAY}
"""The env bench's cases held to a goal (x highway-env's simulated seconds per wall second)."""
DROGON_GOAL_REALTIME = 1.0
HID_FRAMES = 59_400
ETHUCY_CONST_VEL_M = (0.52, 1.14)
"""ETH/UCY Const-Vel average (minADE, minFDE) in metres that the benchmark expects."""
ETHUCY_TOL_M = 0.01


def _module(name: str) -> ModuleType:
    """The measuring module ``app.bench.<name>``."""
    return importlib.import_module(f"app.bench.{name}")


THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""BLAS/OpenMP thread variables the one-thread benchmarks default to 1 (for the processes
they start, e.g. the vector env's workers; set before numpy loads when run as scripts)."""


def _one_thread_default() -> None:
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")


def _threads(n: int) -> None:
    import torch

    torch.set_num_threads(n)


BenchResult = tuple[list[BenchRow], dict]
"""Rows for the table, and the raw measurements for the JSON."""


def bench_scenarios(sz: BenchSizes) -> BenchResult:
    """Sampled scenario specs built through netconvert."""
    m = _module("builds").measure_builds(sz.scenario_count, seed=0, progress=False)
    failures = sum(c for k, c in m["reasons"].items() if k.startswith("build:"))
    rejected = sum(c for k, c in m["reasons"].items() if k.startswith("spec:"))
    times = m["build_s"]
    row = BenchRow(
        bench="scenarios",
        measures=(
            f"build time per sampled scenario ({m['count']} specs, seed 0: {m['built']} built, "
            f"{rejected} rejected by the sampler's checks, {failures} build failures)"
        ),
        value=statistics.median(times) if times else None,
        unit="s",
        goal="every spec builds or is rejected with a reason (0 build failures)",
        goals=(Goal("build_failures", "<=", 0),),
        runs=tuple(times),
        extra={"build_failures": float(failures), "built": float(m["built"])},
    )
    return [row], {k: v for k, v in m.items() if k not in ("by_kind", "by_arms")}


def bench_record(sz: BenchSizes) -> BenchResult:
    """Recorded frames/s per worker vs the bare SUMO step."""
    rows = _module("record").measure_recording(
        sz.record_presets, sz.record_seconds, sz.record_repeats, sz.record_warmup_s
    )
    out = []
    for r in rows:
        out.append(
            BenchRow(
                bench="record",
                measures=(
                    f"recorded frames/s per worker, {r['scenario']} "
                    f"({r['mean_agents_per_frame']:.0f} agents/frame, {sz.record_seconds:.0f} s "
                    "per run, no LiDAR)"
                ),
                value=r["record_fps"],
                unit="frames/s",
                baseline="bare SUMO step, no subscriptions",
                baseline_value=r["sumo_only_fps"],
                ratio=r["record_fps"] / r["sumo_only_fps"],
                goal=f">= {RECORD_GOAL_FPS:,.0f} frames/s per worker",
                goals=(Goal("value", ">=", RECORD_GOAL_FPS),),
                runs=tuple(r["record_fps_runs"]),
            )
        )
    return out, {"recording": rows}


def bench_hid(sz: BenchSizes) -> BenchResult:
    """Wall time of a HID-scale tracks-only generation run."""
    s = _module("record").measure_hid_scale(sz.hid_count, sz.hid_workers, False)
    wall, frames = s["total_wall_s"], s["frames"]
    row = BenchRow(
        bench="hid",
        measures=(
            f"HID-scale generation: {sz.hid_count} sampled scenarios, {frames:,} frames, "
            f"tracks only, {sz.hid_workers} workers, builds included "
            f"({frames / wall:,.0f} frames/s overall)"
        ),
        value=wall,
        unit="s wall",
        goal=f"HID scale: >= {HID_FRAMES:,} frames (213 scenarios)",
        goals=(Goal("frames", ">=", HID_FRAMES),),
        extra={"frames": float(frames)},
    )
    return [row], s


def bench_generate(sz: BenchSizes) -> BenchResult:
    """HID-scale generation with LiDAR samples, extrapolated from N episodes."""
    mod = _module("generate")
    quick = sz.name == "quick"
    episodes = 2 if quick else 8
    record = {"duration_s": 5.0, "warmup_s": 5.0, "max_egos": 1, "min_ego_frames": 5}
    m = mod.measure_generation(episodes, sz.hid_workers, record=record if quick else None)
    row = BenchRow(
        bench="generate",
        measures=(
            f"HID-scale generation with LiDAR BEV samples: {mod.HID_FRAMES:,} frames on "
            f"{m['workers']} workers, extrapolated from {m['episodes']} sampled intersections "
            f"({m['frames']:,} frames, {m['samples']:,} samples, builds included, "
            f"{m['frames_per_s']:.1f} frames/s; load average {m['load_avg_start']:.1f} at the "
            f"start; {m['hid_quiet_min']:.1f} min from the workers' CPU time)"
        ),
        value=m["hid_wall_min"],
        unit="min wall",
        goal=f"<= {mod.GOAL_MIN:.0f} min on 2 cores",
        goals=(Goal("value", "<=", mod.GOAL_MIN),),
        extra={
            "hid_quiet_min": m["hid_quiet_min"],
            "frames_per_s": m["frames_per_s"],
            "cpu_ms_per_frame": m["cpu_ms_per_frame"],
        },
        note="quick sizes: 5 s episodes, not representative" if quick else "",
    )
    return [row], m


def bench_lidar(sz: BenchSizes) -> BenchResult:
    """LiDAR scan + BEV projection frames/s per core vs the analytic rasterizer."""
    _one_thread_default()
    mod = _module("lidar")
    from sim.lidar import LidarConfig, LidarScene

    scene, scene_name = mod.load_scene(False)
    agents = mod.demo_agents()
    step = LidarConfig().azimuth_step_deg
    med = mod.measure_step(scene, agents, step, sz.lidar_frames, sz.lidar_repeats)
    window = min(sz.lidar_window, sz.lidar_frames)
    cmp = mod.analytic_comparison(LidarScene.build(scene), agents, sz.lidar_frames, window)
    fps, analytic = 1.0 / med["cpu"], 1.0 / cmp["analytic_cpu_s"]
    row = BenchRow(
        bench="lidar",
        measures=(
            f"LiDAR scan + BEV projection, frames/s per core (CPU time), HDL-64E-like "
            f"{step} deg, {med['points']:,.0f} points/frame, {scene_name}, "
            f"{len(agents) - 1} agents, 1 thread"
        ),
        value=fps,
        unit="frames/s",
        baseline=f"analytic rasterizer, same frames; occupied-cell IoU {cmp['iou']:.2f}",
        baseline_value=analytic,
        ratio=fps / analytic,
        goal=f">= {LIDAR_GOAL_FPS:.0f} frames/s per core",
        goals=(Goal("value", ">=", LIDAR_GOAL_FPS),),
        runs=tuple(1.0 / c for c in med["cpu_runs"]),
        extra={"points_per_frame": med["points"], "wall_fps": 1.0 / med["wall"]},
    )
    return [row], {"lidar": med, "analytic": cmp}


def bench_inference(sz: BenchSizes) -> BenchResult:
    """DROGON latency for a scene, Stage 1 shared vs a per-agent loop."""
    mod = _module("inference")
    ckpt = str(CHECKPOINT) if CHECKPOINT.is_file() else None
    rows, details = [], {"checkpoint": ckpt, "threads": {}}
    for i, n in enumerate(sz.inference_threads):
        _threads(n)
        pred = mod.make_predictor("small", ckpt)
        agents = list(sz.inference_agents) if i == 0 else [max(sz.inference_agents)]
        meas = mod.measure_latency(pred, agents, 20, sz.inference_repeats)
        details["threads"][str(n)] = meas
        r = max(meas, key=lambda m: m["agents"])
        what = "shipped checkpoint" if ckpt else "random-init `small` (no checkpoint)"
        rows.append(
            BenchRow(
                bench="inference",
                measures=(
                    f"DROGON predict latency, {r['agents']} agents K=20 ({what}), "
                    f"Stage 1 shared, {n} thread{'s' if n > 1 else ''}"
                ),
                value=r["shared_ms"],
                unit="ms",
                baseline="per-agent loop",
                baseline_value=r["per_agent_loop_ms"],
                ratio=r["speedup"],
                ratio_note="baseline / value (speed-up)",
                goal=f"<= {INFERENCE_GOAL_MS:.0f} ms and >= {INFERENCE_GOAL_SPEEDUP:.0f}x the loop",
                goals=(
                    Goal("value", "<=", INFERENCE_GOAL_MS),
                    Goal("ratio", ">=", INFERENCE_GOAL_SPEEDUP),
                ),
                runs=tuple(r["shared_runs_ms"]),
                extra={"shared_min_ms": r["shared_min_ms"], "speedup_min": r["speedup_min"]},
            )
        )
    _threads(1)
    return rows, details


def _env_row(measures: str, r: dict, hw: dict, goal: float | None) -> BenchRow:
    return BenchRow(
        bench="env",
        measures=measures,
        value=r["sim_s_per_wall_s"],
        unit="sim s/s",
        baseline="highway-env intersection-v0",
        baseline_value=hw["sim_s_per_wall_s"],
        ratio=r["sim_s_per_wall_s"] / hw["sim_s_per_wall_s"],
        goal=f">= {goal:.0f}x highway-env" if goal else "reference (no goal)",
        goals=(Goal("ratio", ">=", goal),) if goal else (),
        runs=tuple(x["sim_s_per_wall_s"] for x in r["runs"]),
        extra={
            "sim_s_per_cpu_s": r["sim_s_per_cpu_s"],
            "episodes": float(r["episodes"]),
            **({"sumo_share": r["sumo_share"]} if "sumo_share" in r else {}),
        },
    )


def bench_env(sz: BenchSizes) -> BenchResult:
    """Env simulated seconds per wall second with Const-Vel vs highway-env."""
    _one_thread_default()
    mod = _module("env")
    _threads(1)
    sc, s, seed = "urban-4way-signal", sz.env_seconds, 0
    cases: dict[str, Callable[[], dict]] = {
        "idm": lambda: mod.run_sumo(sc, "idm", "const-vel", 2.0, s, seed),
        "prediction": lambda: mod.run_sumo(sc, "prediction", "const-vel", 2.0, s, seed),
    }
    if sz.env_ceiling:
        cases["idm_2hz"] = lambda: mod.run_sumo(sc, "idm", "const-vel", 2.0, s, seed, period=5)
        cases["runner"] = lambda: mod.run_runner(sc, s, seed)
        cases["runner_traci"] = lambda: mod.run_runner(sc, s, seed, "traci")
    if sz.env_ceiling:  # the full size also times the vector env
        cases["vector1"] = lambda: mod.run_vector(sc, "idm", 1, 2.0, s, seed)
        cases["vector2"] = lambda: mod.run_vector(sc, "idm", 2, 2.0, s, seed)
    cases["highway"] = lambda: mod.run_highway(s, seed)
    res = mod.measure_cases(cases, sz.env_repeats, baseline="highway")
    hw = res["highway"]
    text = {
        "idm": "env sim s per wall s, IDM planner + Const-Vel at 2 Hz, 10 Hz decisions",
        "prediction": "env sim s per wall s, prediction-aware planner + Const-Vel at 2 Hz",
        "idm_2hz": (
            "env sim s per wall s, IDM planner + Const-Vel at 2 Hz, 2 Hz decisions "
            "(policy_period_steps=5; highway-env's policy runs at 1 Hz)"
        ),
        "runner": "SUMO + sim.runner alone, no env (the ceiling of any env on this runner)",
        "runner_traci": "SUMO + sim.runner alone on traci (a second env in a process), no env",
        "vector1": "env sim s per wall s, IDM + Const-Vel, gymnasium AsyncVectorEnv, 1 worker",
        "vector2": "env sim s per wall s, IDM + Const-Vel, gymnasium AsyncVectorEnv, 2 workers",
    }
    rows = [
        _env_row(f"{text[k]}, {sc}, 1 thread", res[k], hw, goal=ENV_CASE_GOALS.get(k))
        for k in text
        if k in res
    ]
    if "vector1" in res and "vector2" in res:
        v1, v2 = res["vector1"], res["vector2"]
        rows.append(
            BenchRow(
                bench="env",
                measures=(
                    f"AsyncVectorEnv scaling from 1 to 2 workers (sim s per wall s), IDM + "
                    f"Const-Vel, {sc}, on {os.cpu_count()} CPUs"
                ),
                value=v2["sim_s_per_wall_s"],
                unit="sim s/s",
                baseline="AsyncVectorEnv, 1 worker",
                baseline_value=v1["sim_s_per_wall_s"],
                ratio=v2["sim_s_per_wall_s"] / v1["sim_s_per_wall_s"],
                goal="reference (no goal)",
                runs=tuple(x["sim_s_per_wall_s"] for x in v2["runs"]),
                extra={"sim_s_per_cpu_s": v2["sim_s_per_cpu_s"]},
            )
        )
    return rows, res


def bench_drogon(sz: BenchSizes) -> BenchResult:
    """The env with DROGON predictions at 2 Hz replanning vs real time."""
    from envs.bev import DEFAULT_FRAME_SOURCE

    _one_thread_default()
    mod = _module("env")
    sc, s = "urban-4way-signal", sz.drogon_seconds
    rows, details = [], {}
    for n in sz.drogon_threads:
        _threads(n)
        cases = {
            "drogon": lambda: mod.run_sumo(sc, "prediction", "drogon", 2.0, s, 0, cut_episode=True)
        }
        res = mod.measure_cases(cases, sz.drogon_repeats, baseline=None)["drogon"]
        details[str(n)] = res
        v = res["sim_s_per_wall_s"]
        rows.append(
            BenchRow(
                bench="drogon",
                measures=(
                    f"env sim s per wall s, prediction-aware planner + DROGON (shipped "
                    f"checkpoint, {DEFAULT_FRAME_SOURCE} BEV frames) replanning at 2 Hz, {sc}, "
                    f"torch {n} "
                    f"thread{'s' if n > 1 else ''}, resets included"
                ),
                value=v,
                unit="sim s/s",
                baseline="real time",
                baseline_value=1.0,
                ratio=v,
                goal=f">= {DROGON_GOAL_REALTIME:.0f}x real time on 2 cores",
                goals=(Goal("ratio", ">=", DROGON_GOAL_REALTIME),),
                runs=tuple(x["sim_s_per_wall_s"] for x in res["runs"]),
                extra={"sim_s_per_cpu_s": res["sim_s_per_cpu_s"]},
            )
        )
    _threads(1)
    return rows, details


def bench_ethucy(sz: BenchSizes) -> BenchResult:
    """ETH/UCY Const-Vel (best-of-20) reproduces the expected figures."""
    mod = _module("ethucy")
    data = Path(os.environ.get("DROGON_ETHUCY", mod.DEFAULT_DATA))
    goal = (
        f"within {ETHUCY_TOL_M} m of {ETHUCY_CONST_VEL_M[0]} / {ETHUCY_CONST_VEL_M[1]} "
        "(minADE / minFDE)"
    )
    if not data.is_dir():
        row = BenchRow(
            bench="ethucy",
            measures="ETH/UCY Const-Vel average minADE (m), best-of-20, leave-one-out",
            value=None,
            unit="m",
            goal=goal,
            note=f"skipped: no data at {data} (set DROGON_ETHUCY)",
        )
        return [row], {"skipped": str(data)}
    m = mod.measure_ethucy(data, sz.ethucy_windows)
    avg = m["rows"][-1]
    ms = statistics.median(t["sample_ms"] for t in m["timings"].values())
    (a0, f0), tol = ETHUCY_CONST_VEL_M, ETHUCY_TOL_M
    row = BenchRow(
        bench="ethucy",
        measures=(
            f"ETH/UCY Const-Vel average minADE, best-of-20, 5 scenes leave-one-out "
            f"(minFDE {avg.fde_m:.3f} m; {avg.num_peds:,} pedestrians; read + predict "
            f"{m['eval_s']:.1f} s; window -> SceneSample with BEV {ms:.2f} ms)"
        ),
        value=avg.ade_m,
        unit="m",
        goal=goal,
        goals=(
            Goal("value", ">=", a0 - tol),
            Goal("value", "<=", a0 + tol),
            Goal("fde_m", ">=", f0 - tol),
            Goal("fde_m", "<=", f0 + tol),
        ),
        extra={"fde_m": avg.fde_m, "sample_ms": ms},
    )
    return [row], {
        "rows": [dataclasses.asdict(r) for r in m["rows"]],
        "eval_s": m["eval_s"],
        "timings": m["timings"],
    }


BENCHMARKS: dict[str, Callable[[BenchSizes], BenchResult]] = {
    "scenarios": bench_scenarios,
    "record": bench_record,
    "hid": bench_hid,
    "lidar": bench_lidar,
    "generate": bench_generate,
    "inference": bench_inference,
    "env": bench_env,
    "drogon": bench_drogon,
    "ethucy": bench_ethucy,
}
"""name -> benchmark, in the order of the table."""


def resolve_names(names: list[str] | tuple[str, ...] | None) -> list[str]:
    """Registered names to run, in table order; all of them for an empty selection.

    Raises:
        KeyError: an unknown name (the message lists the known ones).
    """
    if not names:
        return list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise KeyError(f"unknown benchmark(s) {unknown}; known: {list(BENCHMARKS)}")
    return [n for n in BENCHMARKS if n in set(names)]


@dataclass(frozen=True)
class BenchReport:
    """What :func:`run_benchmarks` measured.

    Attributes:
        sizes: the sizes used.
        rows: table rows, in table order.
        details: benchmark name -> raw measurements (JSON-able).
        wall_s: benchmark name -> its wall time in seconds.
        errors: benchmark name -> error message, for benchmarks that raised.
    """

    sizes: BenchSizes
    rows: list[BenchRow]
    details: dict[str, object]
    wall_s: dict[str, float]
    errors: dict[str, str]


def run_benchmarks(
    names: list[str] | tuple[str, ...] | None = None,
    sizes: BenchSizes = FULL,
    progress: bool = True,
) -> BenchReport:
    """Run the selected benchmarks one after the other (never in parallel: they time things).

    A benchmark that raises gets a row saying so and the others still run.

    Raises:
        KeyError: an unknown benchmark name.
    """
    from tqdm import tqdm

    selected = resolve_names(names)
    rows: list[BenchRow] = []
    details: dict[str, object] = {}
    wall: dict[str, float] = {}
    errors: dict[str, str] = {}
    bar = tqdm(selected, desc="bench", unit="benchmark", disable=not progress)
    for name in bar:
        bar.set_postfix_str(name)
        t = time.perf_counter()
        try:
            got, raw = BENCHMARKS[name](sizes)
        except Exception as exc:  # noqa: BLE001 - one failing benchmark must not lose the rest
            log.exception("benchmark %s failed", name)
            errors[name] = f"{type(exc).__name__}: {exc}"
            got = [BenchRow(name, f"benchmark {name}", None, "", note=f"failed: {errors[name]}")]
            raw = {"error": errors[name]}
        wall[name] = time.perf_counter() - t
        rows += got
        details[name] = raw
        log.info("benchmark %s: %.1f s", name, wall[name])
    return BenchReport(sizes, rows, details, wall, errors)
