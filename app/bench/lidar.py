"""Simulated LiDAR + BEV projection throughput, per core.

Casts HDL-64E-like sweeps from an ego driving through a four-way intersection with
parked cars, buildings, poles and moving agents, transforms each cloud into the ego's
local frame and projects it onto the paper's 160 x 160 x 0.5 m BEV. Single process,
one thread. Prints a Markdown table (median over repeats) with the CPU time per stage
(``time.process_time``: on a shared machine the wall time also counts other jobs):

* setup: pose, per-frame ray directions, range-image buffers;
* ground: ray/plane hits and material look-ups for every surface level;
* objects: static prisms and agent boxes, batched: ``prep`` (pieces in range and agent
  boxes), ``columns`` (azimuth and beam span of every piece, horizontal ray/prism test
  per azimuth column), ``beams`` (the hitting beams of each column and their packed hit
  keys), ``merge`` (first hit per ray against the ground, materials, incidence);
* returns: intensity, dropout, range noise, range image -> points;
* projection: sensor -> local transform and the three BEV channels.

The scene is the ``urban-4way-signal`` preset when ``scenarios.build`` can build it
(needs SUMO's netconvert), otherwise a four-way intersection built here in code.

A last row repeats the finest step with the ego alone (no other agents). With
``--analytic`` it also compares :mod:`sim.analytic` with the LiDAR path (speed and
per-channel similarity); ``--png`` saves a picture of the BEV channels, ``M`` and ``D``.

Usage:
    python -m app.bench.lidar [--frames 40] [--repeats 5] [--steps 0.17,0.35,0.7]
                              [--synthetic] [--analytic] [--png bev.png]

(``python bench/bench_lidar.py`` is the same.)
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # run as a script: one BLAS/OpenMP thread, set before numpy loads
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import sim.lidar as lidar  # noqa: E402
from scenarios.scene import GroundPatch, Material, Prism, StaticScene  # noqa: E402
from sim.bev import (  # noqa: E402
    PAPER_GRID,
    default_local_from_world,
    project_points,
    transform_cloud,
)
from sim.conventions import AgentClass  # noqa: E402


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def synthetic_intersection(half_road_m: float = 7.0, arm_m: float = 120.0) -> StaticScene:
    """A four-way intersection: two 4-lane roads crossing at the origin, sidewalks and
    curbs at +0.15 m, lane paint, zebra crossings, grass, corner buildings, parked
    cars, poles and trees."""
    r, a, sw = half_road_m, arm_m, 3.0
    g: list[GroundPatch] = [GroundPatch(Material.GRASS, 0.0, _rect(-a, -a, a, a), 0)]
    for q in (-1, 1):
        for _ in (-1, 1):  # sidewalk blocks at the four corners
            xs = sorted([q * r, q * (r + sw)])
            g.append(GroundPatch(Material.SIDEWALK, 0.15, _rect(xs[0], -a, xs[1], a), 1))
            g.append(GroundPatch(Material.SIDEWALK, 0.15, _rect(-a, xs[0], a, xs[1]), 1))
    g.append(GroundPatch(Material.ASPHALT, 0.0, _rect(-a, -r, a, r), 2))
    g.append(GroundPatch(Material.ASPHALT, 0.0, _rect(-r, -a, r, a), 2))
    for q in (-1, 1):  # curbs along the road edges, outside the junction
        for lo, hi in ((-a, -r - sw), (r + sw, a)):
            c = sorted([q * r, q * (r + 0.2)])
            g.append(GroundPatch(Material.CURB, 0.15, _rect(c[0], lo, c[1], hi), 3))
            g.append(GroundPatch(Material.CURB, 0.15, _rect(lo, c[0], hi, c[1]), 3))
    paint = []
    for lo, hi in ((-a, -r - 3.5), (r + 3.5, a)):
        for off in (-3.5, 0.0, 3.5):
            w = 0.1 if off == 0.0 else 0.075
            if off == 0.0:
                paint += [_rect(lo, -w, hi, w), _rect(-w, lo, w, hi)]
            else:  # dashed lane separators: 3 m on, 6 m off
                for s0 in np.arange(lo, hi - 3.0, 9.0):
                    paint += [
                        _rect(s0, off - w, s0 + 3, off + w),
                        _rect(off - w, s0, off + w, s0 + 3),
                    ]
    for sgn in (-1, 1):  # zebra crossings and stop lines
        for k in np.arange(-r + 0.5, r - 0.5, 1.0):
            paint.append(_rect(sgn * (r + 0.5), k, sgn * (r + 3.0), k + 0.5))
            paint.append(_rect(k, sgn * (r + 0.5), k + 0.5, sgn * (r + 3.0)))
    g += [GroundPatch(Material.LANE_PAINT, 0.0, p, 4) for p in paint]
    objs: list[Prism] = []
    for qx in (-1, 1):
        for qy in (-1, 1):
            for k in range(3):  # corner buildings
                x0 = qx * (r + sw + 4 + 22 * k)
                objs.append(
                    Prism(
                        "building",
                        Material.BUILDING,
                        _rect(
                            min(x0, x0 + qx * 18),
                            min(qy * (r + sw + 4), qy * (r + sw + 24)),
                            max(x0, x0 + qx * 18),
                            max(qy * (r + sw + 4), qy * (r + sw + 24)),
                        ),
                        0.0,
                        8.0 + 4 * k,
                    )
                )
            for k in range(4):  # poles and trees along the sidewalks
                x = qx * (r + 12 + 14 * k)
                y = qy * (r + 2.2)
                objs.append(
                    Prism(
                        "pole", Material.POLE, _rect(x - 0.1, y - 0.1, x + 0.1, y + 0.1), 0.15, 7.0
                    )
                )
                t = np.linspace(0, 2 * np.pi, 9)[:-1]
                crown = np.stack([x + 7 + 1.8 * np.cos(t), y + 1.8 * np.sin(t)], 1)
                objs.append(
                    Prism(
                        "tree",
                        Material.VEGETATION,
                        _rect(x + 6.85, y - 0.15, x + 7.15, y + 0.15),
                        0.15,
                        2.5,
                    )
                )
                objs.append(Prism("tree", Material.VEGETATION, crown, 2.5, 6.0))
    for k in range(6):  # parked cars along one arm
        x = 25 + 7 * k
        objs.append(
            Prism("parked_car", Material.VEHICLE, _rect(x, r - 2.3, x + 4.5, r - 0.5), 0.0, 1.5)
        )
    return StaticScene(tuple(g), tuple(objs), np.array([[-a, -a], [a, a]]))


def demo_agents(seed: int = 0, n_vehicles: int = 24, n_peds: int = 8) -> lidar.AgentBoxes:
    """Agent 0 is the ego (at the origin, replaced per frame); others on lanes and sidewalks."""
    rng = np.random.default_rng(seed)
    xyz, yaw, size, cls = [[0, 0, 0]], [0.0], [[4.6, 1.9, 1.5]], [int(AgentClass.CAR)]
    for _ in range(n_vehicles):
        arm = rng.integers(4)
        s = rng.uniform(10, 60) * (1 if arm < 2 else -1)
        lane = rng.choice([-5.25, -1.75, 1.75, 5.25])
        pos = [s, lane] if arm % 2 == 0 else [lane, s]
        h = 0.0 if arm % 2 == 0 else np.pi / 2
        truck = rng.random() < 0.2
        xyz.append([*pos, 0.0])
        yaw.append(h + (np.pi if lane < 0 else 0.0))
        size.append([9.0, 2.5, 3.4] if truck else [4.5, 1.85, 1.5])
        cls.append(int(AgentClass.TRUCK if truck else AgentClass.CAR))
    for _ in range(n_peds):
        s = rng.uniform(-40, 40)
        xyz.append([s, rng.choice([-8.5, 8.5]), 0.15])
        yaw.append(0.0)
        size.append([0.5, 0.5, 1.75])
        cls.append(int(AgentClass.PEDESTRIAN))
    return lidar.AgentBoxes(
        np.array(xyz, float), np.array(yaw), np.array(size, float), np.array(cls)
    )


def agents_subset(agents: lidar.AgentBoxes, n: int) -> lidar.AgentBoxes:
    return lidar.AgentBoxes(
        agents.xyz_m[:n], agents.yaw_rad[:n], agents.size_m[:n], agents.agent_class[:n]
    )


def load_scene(synthetic: bool) -> tuple[StaticScene, str]:
    if not synthetic:
        try:
            from scenarios import presets
            from scenarios.build import build

            with tempfile.TemporaryDirectory() as tmp:
                files = build(presets.get_preset("urban-4way-signal"), Path(tmp) / "s")
                return StaticScene.load(files.static_scene), "urban-4way-signal preset"
        except Exception as e:  # noqa: BLE001 - fall back to the code-built scene
            print(f"(preset unavailable: {e}; using the synthetic intersection)")
    return synthetic_intersection(), "synthetic intersection"


def ego_poses(frames: int, cfg: lidar.LidarConfig) -> list[np.ndarray]:
    """The ego drives east along y = -1.75 at 10 m/s (1 m per 10 Hz frame)."""
    return [lidar.sensor_pose(np.array([-30.0 + k, -1.75, 0.0]), 0.0, cfg) for k in range(frames)]


def run(ls: lidar.LidarScene, agents: lidar.AgentBoxes, frames: int, seed: int) -> dict[str, float]:
    """One repeat: returns seconds per frame per stage, total, and points per frame."""
    poses = ego_poses(frames, ls.config)
    rng = np.random.default_rng(seed)
    local_from_world = default_local_from_world(poses[0], ls.config.mount_height_m)
    lidar.PROFILE = {}
    proj, npts = 0.0, 0
    t_all, c_all = time.perf_counter(), time.process_time()
    for k, pose in enumerate(poses):
        xyz = agents.xyz_m.copy()
        xyz[0] = [-30.0 + k, -1.75, 0.0]
        ag = dataclasses.replace(agents, xyz_m=xyz)
        pts = lidar.scan(ls, ag, pose, rng, exclude=0)
        t0 = time.process_time()
        project_points(pts, PAPER_GRID, local_from_points=local_from_world @ pose)
        proj += time.process_time() - t0
        npts += len(pts)
    wall, cpu = time.perf_counter() - t_all, time.process_time() - c_all
    out = {k: v / frames for k, v in lidar.PROFILE.items()}
    lidar.PROFILE = None
    out.update(projection=proj / frames, cpu=cpu / frames, wall=wall / frames, points=npts / frames)
    return out


def measure_step(
    scene: StaticScene, agents: lidar.AgentBoxes, step_deg: float, frames: int, repeats: int
) -> dict[str, float]:
    """Median over ``repeats`` of :func:`run` at one azimuth step (seconds per frame per stage).

    Returns:
        The medians of :func:`run`'s keys, plus ``build_s`` (``LidarScene.build``),
        ``rays`` and ``cpu_runs`` (CPU seconds per frame of every repeat).
    """
    cfg = lidar.LidarConfig(azimuth_step_deg=step_deg)
    t = time.perf_counter()
    ls = lidar.LidarScene.build(scene, cfg)
    build_s = time.perf_counter() - t
    runs = [run(ls, agents, frames, seed=r) for r in range(repeats)]
    med = {k: statistics.median(r.get(k, 0.0) for r in runs) for k in runs[0]}
    med.update(
        build_s=build_s,
        rays=float(cfg.num_beams * cfg.num_azimuths),
        cpu_runs=[r["cpu"] for r in runs],
    )
    return med


def analytic_comparison(
    ls: lidar.LidarScene, agents: lidar.AgentBoxes, frames: int, window: int
) -> dict:
    """LiDAR path vs :class:`sim.analytic.AnalyticRasterizer` on the same frames.

    Returns:
        ``frames`` compared, CPU seconds per frame of each path (``lidar_cpu_s``,
        ``analytic_cpu_s``; the analytic per-window set-up included), per-channel
        ``mae`` and ``pearson_r`` on cells both occupy (height, intensity, density)
        and the occupied-cell ``iou``.
    """
    from sim.analytic import AnalyticRasterizer

    poses = ego_poses(frames, ls.config)
    rng = np.random.default_rng(0)
    t_lidar = t_an = 0.0
    iou, mae, corr = [], [[], [], []], [[], [], []]
    for w0 in range(0, frames - window + 1, window):
        lfw = default_local_from_world(poses[w0], ls.config.mount_height_m)
        t0 = time.process_time()
        rast = AnalyticRasterizer(ls, lfw, PAPER_GRID)
        t_an += time.process_time() - t0
        for k in range(w0, w0 + window):
            xyz = agents.xyz_m.copy()
            xyz[0] = [-30.0 + k, -1.75, 0.0]
            ag = dataclasses.replace(agents, xyz_m=xyz)
            t0 = time.process_time()
            pts = lidar.scan(ls, ag, poses[k], rng, exclude=0)
            ref = project_points(pts, PAPER_GRID, local_from_points=lfw @ poses[k])
            t1 = time.process_time()
            an = rast.frame(ag, poses[k], exclude=0)
            t2 = time.process_time()
            t_lidar += t1 - t0
            t_an += t2 - t1
            occ_l, occ_a = ref[2] > 0, an[2] > 0
            iou.append((occ_l & occ_a).sum() / max((occ_l | occ_a).sum(), 1))
            both = occ_l & occ_a
            for c in range(3):
                mae[c].append(np.abs(ref[c] - an[c])[both].mean())
                corr[c].append(np.corrcoef(ref[c][both], an[c][both])[0, 1])
    n = (frames // window) * window
    if n == 0:
        raise ValueError(f"analytic comparison needs frames >= window, got {frames} < {window}")
    return {
        "frames": n,
        "window": window,
        "lidar_cpu_s": t_lidar / n,
        "analytic_cpu_s": t_an / n,
        "mae": [float(np.mean(m)) for m in mae],
        "pearson_r": [float(np.mean(r)) for r in corr],
        "iou": float(np.mean(iou)),
    }


def compare_analytic(
    ls: lidar.LidarScene, agents: lidar.AgentBoxes, frames: int, window: int
) -> None:
    """Print :func:`analytic_comparison` as Markdown tables."""
    c = analytic_comparison(ls, agents, frames, window)
    n = c["frames"]
    print(
        f"\nLiDAR path vs analytic rasterizer, {n} frames in windows of {window} "
        "(the analytic per-window set-up is included):\n"
    )
    print("| path | CPU ms/frame | frames/s per core |")
    print("|---|---|---|")
    print(
        f"| LiDAR scan + projection | {1e3 * c['lidar_cpu_s']:.2f} | {1 / c['lidar_cpu_s']:.0f} |"
    )
    print(f"| analytic | {1e3 * c['analytic_cpu_s']:.2f} | {1 / c['analytic_cpu_s']:.0f} |")
    print("\n| similarity (mean over frames) | height | intensity | density |")
    print("|---|---|---|---|")
    print("| MAE on cells both occupy | " + " | ".join(f"{m:.3f}" for m in c["mae"]) + " |")
    print("| Pearson r on those cells | " + " | ".join(f"{r:.3f}" for r in c["pearson_r"]) + " |")
    print(f"\noccupied-cell IoU (density > 0): {c['iou']:.3f}")


def save_png(ls: lidar.LidarScene, agents: lidar.AgentBoxes, path: Path) -> None:
    """The three BEV channels of one frame, plus the static map and the drivable mask."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.bev import StaticMapAccumulator
    from sim.drivable import lidar_road_agreement, nondrivable_mask, road_polygons

    poses = ego_poses(20, ls.config)
    rng = np.random.default_rng(0)
    acc = StaticMapAccumulator(np.array([[-150, -150], [150, 150]]), PAPER_GRID)
    first = None
    for k, pose in enumerate(poses):
        xyz = agents.xyz_m.copy()
        xyz[0] = [-30.0 + k, -1.75, 0.0]
        s = lidar.scan_labeled(ls, dataclasses.replace(agents, xyz_m=xyz), pose, rng, exclude=0)
        world = transform_cloud(s.points, pose)
        acc.add(world[s.static_mask])
        if first is None:
            first = s
    local_from_world = np.linalg.inv(poses[0])
    local = transform_cloud(first.points, local_from_world @ poses[0])
    local[:, 2] += ls.config.mount_height_m
    bev = project_points(local, PAPER_GRID)
    lfw = local_from_world.copy()
    lfw[2, 3] += ls.config.mount_height_m
    m = acc.crop(lfw)
    d = nondrivable_mask(road_polygons(ls_scene_cache[0]), lfw, PAPER_GRID)
    agree = lidar_road_agreement(local, d, PAPER_GRID, material=first.material)
    inner = lidar_road_agreement(local, d, PAPER_GRID, material=first.material, border_cells=1)
    from sim.analytic import analytic_bev

    ag0 = dataclasses.replace(
        agents, xyz_m=np.concatenate([[[-30.0, -1.75, 0.0]], agents.xyz_m[1:]])
    )
    an = analytic_bev(ls, ag0, poses[0], lfw, PAPER_GRID, exclude=0)
    fig, axes = plt.subplots(2, 5, figsize=(25, 10.8))
    titles = [
        "max height",
        "max intensity",
        "density",
        "static map M (20 frames)",
        "non-drivable D",
    ]
    for ax, img, title in zip(axes[0], [bev[0], bev[1], bev[2], m[0], d[0]], titles, strict=True):
        ax.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title("LiDAR: " + title if title in titles[:3] else title)
    for ax, img, title in zip(axes[1, :3], [an[0], an[1], an[2]], titles[:3], strict=True):
        ax.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title("analytic: " + title)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.suptitle(
        f"{len(first.points)} points; LiDAR road vs D: IoU {agree['iou']:.3f} "
        f"(precision {agree['precision']:.3f}, recall {agree['recall']:.3f}); "
        f"without road-edge cells: IoU {inner['iou']:.3f}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    print(f"wrote {path}; road agreement {agree}; without road-edge cells {inner}")


ls_scene_cache: list[StaticScene] = []


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", default="0.17,0.35,0.7", help="azimuth steps (degrees)")
    ap.add_argument("--synthetic", action="store_true", help="skip the SUMO-built preset")
    ap.add_argument("--png", type=Path, default=None, help="also save a BEV picture here")
    ap.add_argument("--analytic", action="store_true", help="also compare the analytic rasterizer")
    args = ap.parse_args()
    scene, name = load_scene(args.synthetic)
    ls_scene_cache.append(scene)
    agents = demo_agents()
    print(
        f"scene: {name}: {len(scene.ground)} ground patches, {len(scene.objects)} objects, "
        f"{len(agents) - 1} agents + ego; {args.frames} frames x {args.repeats} repeats, 1 thread\n"
    )
    stages = [
        "setup",
        "ground",
        "objects.prep",
        "objects.columns",
        "objects.beams",
        "objects.merge",
        "returns",
        "projection",
    ]
    print(
        "| az step (deg) | rays | points/frame | "
        + " | ".join(f"{s} (ms)" for s in stages)
        + " | CPU total (ms) | frames/s per core (CPU) | frames/s (wall) |"
    )
    print("|" + "---|" * (len(stages) + 6))
    variants = [(float(s), agents, "") for s in args.steps.split(",")]
    variants.append((variants[0][0], agents_subset(agents, 1), " (ego only, no agents)"))
    for step, ag, note in variants:
        med = measure_step(scene, ag, step, args.frames, args.repeats)
        cells = " | ".join(f"{1e3 * med.get(s, 0.0):.2f}" for s in stages)
        print(
            f"| {step}{note} | {med['rays']:.0f} | {med['points']:.0f} | {cells} | "
            f"{1e3 * med['cpu']:.2f} | {1 / med['cpu']:.0f} | {1 / med['wall']:.0f} |"
        )
    print(f"\n(LidarScene.build: {med['build_s']:.2f} s per scene and config)")
    if args.analytic:
        compare_analytic(lidar.LidarScene.build(scene), agents, args.frames, window=10)
    if args.png:
        save_png(lidar.LidarScene.build(scene), agents, args.png)


if __name__ == "__main__":
    main()
