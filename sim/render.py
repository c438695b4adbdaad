"""Pictures of samples and episodes, in the look of the paper's figures.

``render_sample_png``: the three BEV channels, the static map ``M``, the
drivable mask ``D`` with the zones (relative to the ego), and a composite in
the paper's style (LiDAR map with the gray non-drivable mask, past tracks solid,
future tracks dashed, optional predicted samples).
``render_episode_gif``: a top-down animation of a recorded episode over the
scenario's ground, with zones and agent boxes.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from scenarios.files import ScenarioFiles  # noqa: E402
from scenarios.scene import Material, StaticScene  # noqa: E402
from scenarios.zones import Zones  # noqa: E402
from sim.conventions import AgentClass, BevGrid, invert_se2, transform_points  # noqa: E402
from sim.dataset import SCENARIO_DIR, SHARD_DIR, SyntheticDataset, read_tracks, shard_name  # noqa: E402
from sim.sample import SceneSample  # noqa: E402

ZONE_COLOURS = ["#ffd166", "#06d6a0", "#118ab2", "#ef476f", "#8338ec"]
GRAY_MASK_RGBA = (0.55, 0.55, 0.55, 0.55)


def _extent(grid: BevGrid) -> tuple[float, float, float, float]:
    h = 0.5 * grid.extent_m
    return (-h, h, -h, h)


def lidar_composite(sample: SceneSample) -> np.ndarray:
    """``(H, W)`` grayscale LiDAR picture: max of the static map and the last frame's intensity."""
    last = sample.bev[-1]
    return np.maximum(sample.static_map[0], np.maximum(last[1], 0.6 * last[2]))


def draw_paper_style(
    ax,
    sample: SceneSample,
    grid: BevGrid,
    predictions: np.ndarray | None = None,
    title: str | None = None,
) -> None:
    """The paper's figure look on ``ax``: LiDAR map, gray non-drivable mask, tracks.

    Args:
        predictions: optional ``(N, K, T, 2)`` predicted trajectories in the sample's
            local frame (drawn thin, one colour per agent).
    """
    ext = _extent(grid)
    ax.imshow(lidar_composite(sample), cmap="gray", vmin=0, vmax=1, extent=ext, origin="upper")
    mask = np.zeros((*sample.nondrivable.shape[1:], 4))
    mask[sample.nondrivable[0] > 0.5] = GRAY_MASK_RGBA
    ax.imshow(mask, extent=ext, origin="upper")
    cmap = plt.get_cmap("tab10")
    for k in range(sample.num_agents):
        c = cmap(k % 10)
        pv, fv = sample.past_valid[k], sample.future_valid[k]
        p, f = sample.past_xy_m[k][pv], sample.future_xy_m[k][fv]
        if predictions is not None:
            for traj in predictions[k]:
                ax.plot(traj[:, 0], traj[:, 1], "-", color=c, lw=0.6, alpha=0.55)
        ax.plot(p[:, 0], p[:, 1], "-", color=c, lw=2.0)
        if len(f):
            ax.plot(f[:, 0], f[:, 1], "--", color="white", lw=1.6)
            ax.plot(f[-1, 0], f[-1, 1], "o", color="white", ms=3)
        if len(p):
            ax.plot(p[-1, 0], p[-1, 1], "s", color=c, ms=4)
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)


def _zones_local(zones: Zones, sample: SceneSample, ego_arm: int) -> list[tuple[int, np.ndarray]]:
    lfw = invert_se2(sample.world_from_local)
    out = [(0, transform_points(lfw, zones.middle_polygon_xy_m))]
    for a in zones.arms:
        rel = int(zones.relabel(a.zone, ego_arm))
        out.append((rel, transform_points(lfw, zones.sector_polygon(a.zone))))
    return out


def _ego_arm(zones: Zones, sample: SceneSample) -> int:
    """Recover the absolute arm that is relative zone 1 from the ego's position."""
    origin_world = sample.world_from_local[:2, 2]
    z = int(zones.zone_of(origin_world[None])[0])
    return z if z >= 1 else 1


def render_sample_png(dataset: str | Path, index: int, png: str | Path) -> Path:
    """Draw sample ``index`` of a dataset into ``png``."""
    ds = SyntheticDataset(dataset)
    if not 0 <= index < len(ds):
        raise IndexError(f"--sample {index} out of range: the dataset has {len(ds)} samples")
    s = ds[index]
    grid = BevGrid(s.bev.shape[-1], float(ds.config["windows"]["grid"]["res_m"]))
    scen = ScenarioFiles.load(Path(dataset) / SCENARIO_DIR / s.meta["scenario"])
    zones = Zones.load(scen.zones)
    ext = _extent(grid)
    fig, axes = plt.subplots(2, 3, figsize=(12, 8.4), dpi=110)
    names = ["max height", "max intensity", "density log(N+1)/log(64)"]
    for c in range(3):
        ax = axes[0, c]
        ax.imshow(
            s.bev[-1, c],
            cmap="viridis" if c == 0 else "gray",
            vmin=0,
            vmax=1,
            extent=ext,
            origin="upper",
        )
        ax.set_title(f"BEV t0: {names[c]}", fontsize=9)
    axes[1, 0].imshow(s.static_map[0], cmap="gray", vmin=0, vmax=1, extent=ext, origin="upper")
    axes[1, 0].set_title("static map M (intensity)", fontsize=9)
    ax = axes[1, 1]
    ax.imshow(1.0 - s.nondrivable[0], cmap="gray", vmin=-0.3, vmax=1.3, extent=ext, origin="upper")
    for z, poly in _zones_local(zones, s, _ego_arm(zones, s)):
        colour = ZONE_COLOURS[z % len(ZONE_COLOURS)]
        ax.add_patch(MplPolygon(poly, closed=True, fc=colour, ec=colour, alpha=0.22, lw=1))
        c = poly.mean(axis=0) if z else poly.mean(axis=0)
        if z:
            c = poly[0] + 0.35 * (poly[len(poly) // 2] - poly[0])
        if abs(c[0]) < ext[1] and abs(c[1]) < ext[1]:
            ax.text(
                c[0],
                c[1],
                str(z),
                color="k",
                fontsize=12,
                ha="center",
                va="center",
                fontweight="bold",
            )
    ax.set_title("drivable mask D (gray = off-road) + zones (ego-relative)", fontsize=9)
    draw_paper_style(axes[1, 2], s, grid, title="past (solid) / future (dashed)")
    for ax in axes.flat:
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_xticks([])
        ax.set_yticks([])
    labels = ", ".join(
        f"{AgentClass(c).name.lower()}->{z}"
        for c, z in zip(s.agent_class[:6], s.zone[:6], strict=False)
    )
    fig.suptitle(
        f"{s.meta['scenario']} ep {s.meta['episode']} sample {index}: "
        f"{s.num_agents} agents; class->zone: {labels}",
        fontsize=10,
    )
    fig.tight_layout()
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    return png


_GROUND_COLOURS = {
    Material.ASPHALT: "#3a3a3a",
    Material.LANE_PAINT: "#f0f0f0",
    Material.SIDEWALK: "#9a9a9a",
    Material.CURB: "#b0b0b0",
    Material.GRASS: "#5d7a4a",
}


def draw_scene(ax, scene: StaticScene, zones: Zones | None = None) -> None:
    """Static ground, objects and zones in the world frame."""
    for g in sorted(scene.ground, key=lambda g: g.priority):
        ax.add_patch(
            MplPolygon(
                g.polygon_xy_m, closed=True, lw=0, fc=_GROUND_COLOURS.get(g.material, "#777777")
            )
        )
    for o in scene.objects:
        ax.add_patch(MplPolygon(o.polygon_xy_m, closed=True, lw=0.5, fc="#c2a878", ec="k"))
    if zones is not None:
        for a in zones.arms:
            p = zones.sector_polygon(a.zone)
            ax.add_patch(
                MplPolygon(p, closed=True, fill=False, ec=ZONE_COLOURS[a.zone % 5], lw=1.0, ls="--")
            )
        ax.add_patch(
            MplPolygon(
                zones.middle_polygon_xy_m, closed=True, fill=False, ec=ZONE_COLOURS[0], lw=1.2
            )
        )


def render_episode_gif(
    dataset: str | Path,
    episode: int,
    gif: str | Path,
    every: int = 5,
    fps: int = 10,
    view_m: float = 90.0,
) -> Path:
    """Animate episode ``episode`` of a dataset (every ``every``-th frame) into ``gif``."""
    import imageio.v2 as imageio

    root = Path(dataset)
    ds_meta = SyntheticDataset(root, verify=False).meta
    eps = {int(e["episode"]): e for e in ds_meta["episodes"]}
    if episode not in eps:
        raise IndexError(f"--episode {episode} not in the dataset (0..{len(eps) - 1})")
    tracks = read_tracks(root / SHARD_DIR / (shard_name(episode) + ".h5"))
    scen = ScenarioFiles.load(root / SCENARIO_DIR / eps[episode]["scenario"])
    scene = StaticScene.load(scen.static_scene)
    zones = Zones.load(scen.zones)
    cx, cy = zones.centre_xy_m
    frames = []
    cmap = plt.get_cmap("tab20")
    for f in range(0, tracks.num_frames, every):
        fig, ax = plt.subplots(figsize=(5, 5), dpi=90)
        ax.set_facecolor("#5d7a4a")
        draw_scene(ax, scene, zones)
        rows = np.flatnonzero(tracks.valid[:, f])
        for r in rows:
            x, y, _ = tracks.xyz_m[r, f]
            yaw = tracks.yaw_rad[r, f]
            length, width, _ = tracks.size_m[r]
            c, s_ = np.cos(yaw), np.sin(yaw)
            corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [length / 2, width / 2]
            pts = corners @ np.array([[c, s_], [-s_, c]]) + [x, y]
            colour = "red" if tracks.is_ego[r] else cmap(r % 20)
            ax.add_patch(MplPolygon(pts, closed=True, fc=colour, ec="k", lw=0.4))
        ax.set_xlim(cx - view_m / 2, cx + view_m / 2)
        ax.set_ylim(cy - view_m / 2, cy + view_m / 2)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{scen.name} ep {episode}  t = {tracks.t_s[f]:.1f} s  (egos red)", fontsize=8)
        fig.tight_layout()
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    gif = Path(gif)
    gif.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(gif, frames, duration=1.0 / fps, loop=0)
    return gif
