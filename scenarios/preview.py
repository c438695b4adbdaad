"""A top-down picture of a built scenario (matplotlib, Agg backend).

Shows the ground (drivable asphalt, paint, sidewalks, lay-bys), lane centre
lines with their driving direction, crossings, zone outlines with their ids,
and the static objects coloured by kind.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scenarios.files import ScenarioFiles
from scenarios.netgeom import read_net
from scenarios.scene import Material, StaticScene
from scenarios.zones import Zones

_GROUND_COLOURS = {
    Material.GRASS: "#dfe8d0",
    Material.SIDEWALK: "#c9c3b8",
    Material.ASPHALT: "#5b5d61",
    Material.CURB: "#a8a29a",
    Material.LANE_PAINT: "#f4f4f0",
}
_OBJECT_COLOURS = {
    "building": "#b5653f",
    "parked_car": "#2f6db5",
    "pole": "#222222",
    "tree_crown": "#3f8f3a",
    "tree_trunk": "#6b4a2b",
}
_ZONE_COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6"]


def preview(
    files: ScenarioFiles,
    png_path: str | Path,
    dpi: int = 110,
    show_lanes: bool = True,
    half_extent_m: float | None = None,
) -> Path:
    """Draw ``files`` to ``png_path``.

    Args:
        files: a built scenario.
        png_path: output PNG (parent folders are created).
        dpi: resolution.
        show_lanes: draw lane centre lines with direction arrows.
        half_extent_m: show only a square of this half-size around the junction
            (None: the whole scene and all zones).

    Returns:
        The PNG path.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Polygon

    scene = StaticScene.load(files.static_scene)
    zones = Zones.load(files.zones)
    net = read_net(files.net)
    lo, hi = np.asarray(scene.bounds_xy_m, dtype=np.float64)
    if half_extent_m is not None:
        lo = zones.centre_xy_m - half_extent_m
        hi = zones.centre_xy_m + half_extent_m
    else:
        sectors = np.concatenate([zones.sector_polygon(a.zone) for a in zones.arms])
        lo = np.minimum(lo, sectors.min(axis=0) - 3.0)
        hi = np.maximum(hi, sectors.max(axis=0) + 3.0)
    span = hi - lo
    w = 9.0
    h = float(np.clip(w * span[1] / max(span[0], 1e-6), 5.0, 14.0))
    fig, ax = plt.subplots(figsize=(w, h))
    for g in sorted(scene.ground, key=lambda g: g.priority):
        colour = _GROUND_COLOURS.get(g.material, "#888888")
        if g.material == Material.SIDEWALK and g.z_m < 0.05:
            colour = "#b3b8bf"  # lay-by at road level
        ax.add_patch(
            Polygon(g.polygon_xy_m, closed=True, fc=colour, ec="none", lw=0, zorder=1 + g.priority)
        )
    for e in net.edges.values():
        if e.function == "crossing":
            for ln in e.lanes:
                s = ln.shape_xy_m
                ax.plot(s[:, 0], s[:, 1], color="#ffd400", lw=1.0, ls="--", zorder=8)
    if show_lanes:
        for e in net.normal_edges():
            for ln in e.vehicle_lanes():
                s = ln.shape_xy_m
                ax.plot(s[:, 0], s[:, 1], color="#9ad0ff", lw=0.5, zorder=7)
                if len(s) >= 2 and np.linalg.norm(s[-1] - s[0]) > 8.0:
                    m = len(s) // 2
                    a, b = (s[m - 1], s[m]) if len(s) > 2 else (s[0], s[1])
                    mid = 0.5 * (a + b) if len(s) > 2 else s[0] + 0.5 * (s[1] - s[0])
                    d = (b - a) / max(np.linalg.norm(b - a), 1e-9) * 2.5
                    ax.annotate(
                        "", xy=mid + d, xytext=mid, zorder=7,
                        arrowprops=dict(arrowstyle="->", color="#9ad0ff", lw=0.8),
                    )  # fmt: skip
    for o in scene.objects:
        colour = _OBJECT_COLOURS.get(o.kind, "#777777")
        ax.add_patch(
            Polygon(o.polygon_xy_m, closed=True, fc=colour, ec="black", lw=0.3, alpha=0.9, zorder=9)
        )
    for a in zones.arms:
        c = _ZONE_COLOURS[(a.zone - 1) % len(_ZONE_COLOURS)]
        poly = zones.sector_polygon(a.zone)
        ax.add_patch(Polygon(poly, closed=True, fc="none", ec=c, lw=1.4, ls="-", zorder=10))
        t = np.radians(a.bearing_deg)
        r = min(a.radius_m * 0.55, 60.0)
        if half_extent_m is not None:
            r = min(r, 0.8 * half_extent_m)
        p = zones.centre_xy_m + r * np.array([np.cos(t), np.sin(t)])
        ax.text(
            p[0], p[1], str(a.zone), color="white", fontsize=13, fontweight="bold", ha="center",
            va="center", zorder=11, bbox=dict(boxstyle="circle", fc=c, ec="white", lw=1.0),
            clip_on=True,
        )  # fmt: skip
    ax.add_patch(
        Polygon(zones.middle_polygon_xy_m, closed=True, fc="none", ec="#ffffff", lw=1.6, zorder=10)
    )
    ax.text(
        *zones.centre_xy_m, "0", color="black", fontsize=12, fontweight="bold", ha="center",
        va="center", zorder=11, bbox=dict(boxstyle="circle", fc="white", ec="black", lw=0.8),
    )  # fmt: skip
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    n_tls = len(net.tls_ids)
    ax.set_title(
        f"{files.name}  (junction {files.junction_id}, {zones.num_arms} arms, "
        f"{len(scene.ground)} ground patches, {len(scene.objects)} objects"
        f"{', signals' if n_tls else ''})",
        fontsize=10,
    )
    handles = [
        Patch(fc=_GROUND_COLOURS[Material.ASPHALT], label="drivable (lanes + junction)"),
        Patch(fc=_GROUND_COLOURS[Material.SIDEWALK], label="sidewalk"),
        Patch(fc="#b3b8bf", label="parking lay-by"),
        Patch(fc="none", ec="#ffd400", ls="--", label="pedestrian crossing"),
        Patch(fc=_OBJECT_COLOURS["building"], label="building"),
        Patch(fc=_OBJECT_COLOURS["parked_car"], label="parked car"),
        Patch(fc=_OBJECT_COLOURS["tree_crown"], label="tree"),
        Patch(fc=_OBJECT_COLOURS["pole"], label="pole"),
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.85).set_zorder(20)
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(png_path, dpi=dpi)
    plt.close(fig)
    return png_path
