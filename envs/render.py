"""Top-down pictures of the closed loop: road, agents, the ego and predicted samples.

An ego-centred RGB image (x to the right = world +x, y up = world +y) with the
drivable area light gray, the rest dark gray, agents blue (pedestrians and
cyclists orange), the ego red, its route ahead green and the latest predicted
samples as thin lines (brighter = more probable). Pure numpy + OpenCV.
"""

from __future__ import annotations

import cv2
import numpy as np

from envs.geometry import box_corners
from envs.traffic import VULNERABLE

SIZE_PX = 480
EXTENT_M = 90.0
COLORS = {
    "road": (205, 205, 205),
    "off": (90, 90, 90),
    "agent": (40, 90, 220),
    "vulnerable": (240, 150, 30),
    "ego": (220, 30, 30),
    "path": (40, 170, 60),
    "pred": (250, 200, 0),
}


def _to_px(xy: np.ndarray, centre: np.ndarray, size_px: int, extent_m: float) -> np.ndarray:
    scale = size_px / extent_m
    rel = (np.asarray(xy, np.float64) - centre) * scale
    return np.stack([rel[..., 0] + size_px / 2, size_px / 2 - rel[..., 1]], -1)


def render_topdown(env, size_px: int = SIZE_PX, extent_m: float = EXTENT_M) -> np.ndarray:
    """``(size_px, size_px, 3)`` uint8 picture of an env (its unwrapped base) now."""
    u = env.unwrapped
    st = u.ego.state
    centre = np.asarray(st.xy_m, np.float64)
    # Drivable area: sample the env's raster at the picture's pixel centres.
    idx = (np.arange(size_px) + 0.5) * extent_m / size_px - extent_m / 2
    gx, gy = np.meshgrid(centre[0] + idx, centre[1] - idx)
    on_road = u.road.drivable.distance_outside_m(np.stack([gx, gy], -1)) <= 0.0
    img = np.where(
        on_road[..., None], np.array(COLORS["road"], np.uint8), np.array(COLORS["off"], np.uint8)
    ).astype(np.uint8)
    shift = 4
    k = 1 << shift

    def poly(points: np.ndarray, color, closed=True, thickness=-1) -> None:
        pix = (
            np.round(_to_px(points, centre, size_px, extent_m) * k)
            .astype(np.int32)
            .reshape(-1, 1, 2)
        )
        if thickness < 0:
            cv2.fillPoly(img, [pix], color, cv2.LINE_AA, shift)
        else:
            cv2.polylines(img, [pix], closed, color, thickness, cv2.LINE_AA, shift)

    path = u.ego.lane_path
    s = np.linspace(u.ego.lane_s_m, u.ego.lane_s_m + 60.0, 30)
    poly(path.point_at(s), COLORS["path"], closed=False, thickness=2)
    pred = u.render_overlays.get("prediction")
    if pred is not None and len(pred.agent_ids):
        for i in np.flatnonzero(pred.valid):
            w = pred.weights[i]
            for j in range(pred.xy_m.shape[1]):
                c = tuple(
                    int(v * (0.35 + 0.65 * w[j] / max(w.max(), 1e-9))) for v in COLORS["pred"]
                )
                poly(pred.xy_m[i, j], c, closed=False, thickness=1)
    ag = u.agents
    if ag is not None and ag.ids:
        corners = box_corners(ag.xy_m, ag.yaw_rad, ag.length_m, ag.width_m)
        for i in range(len(ag.ids)):
            col = COLORS["vulnerable"] if int(ag.agent_class[i]) in VULNERABLE else COLORS["agent"]
            poly(corners[i], col)
    poly(
        box_corners(st.xy_m, st.yaw_rad, u.config.ego_length_m, u.config.ego_width_m), COLORS["ego"]
    )
    return img
