"""Grid goals for DROGON-E (G = 25): where an agent ends up, relative to itself.

The paper's DROGON-E replaces the intersection's 5 zones by a 5x5 grid of goal
regions for pedestrians in open space. Here the grid is anchored on each agent:
it is centred on the agent's last observed position (t0), axis-aligned with the
sample's local frame, with ``GRID_GOAL_CELL_M`` cells; displacements beyond the
grid fall into its border cells. So the centre cell (label 12) means "within
+-1 m of where it stands now", the inner ring "1 to 3 m away", the outer ring
"more than 3 m away" in one of 16 directions (ETH/UCY pedestrians walk about
5-6 m in 4.8 s, so most fall in the outer ring, split by direction).

Label layout follows the raster (row 0 = +y, column 0 = -x):
``label = row * 5 + col`` with ``col = clip(floor(dx / cell + 2.5), 0, 4)`` and
``row = clip(floor(-dy / cell + 2.5), 0, 4)``, ``(dx, dy)`` = final minus
last observed position in the sample frame.
"""

from __future__ import annotations

import numpy as np

GRID_GOAL_SIDE = 5
"""Goal cells per side (G = 25)."""

GRID_GOAL_CELL_M = 2.0
"""Goal cell size, metres."""


def grid_goal_label(
    past_xy_m: np.ndarray,
    past_valid: np.ndarray,
    future_xy_m: np.ndarray,
    future_valid: np.ndarray,
    cell_m: float = GRID_GOAL_CELL_M,
    side: int = GRID_GOAL_SIDE,
) -> np.ndarray:
    """DROGON-E goal label: the grid cell of the final position relative to the agent.

    Uses the last valid past position and the last valid future position.

    Args:
        past_xy_m: ``(N, tau, 2)`` positions in the sample's local frame, metres.
        past_valid: ``(N, tau)`` bool.
        future_xy_m: ``(N, delta, 2)`` positions in the same frame.
        future_valid: ``(N, delta)`` bool.
        cell_m: goal cell size, metres.
        side: cells per side (G = side**2).

    Returns:
        ``(N,)`` int64 label in ``[0, side**2)``, -1 where the agent has no valid
        past or no valid future position.
    """
    if not cell_m > 0:
        raise ValueError(f"grid_goal_label: cell_m must be > 0, got {cell_m}")
    if side < 1:
        raise ValueError(f"grid_goal_label: side must be >= 1, got {side}")
    disp, ok = _displacement(past_xy_m, past_valid, future_xy_m, future_valid)
    return np.where(ok, grid_goal_from_displacement(disp, cell_m, side), -1).astype(np.int64)


def grid_goal_from_displacement(
    disp_xy_m: np.ndarray, cell_m: float = GRID_GOAL_CELL_M, side: int = GRID_GOAL_SIDE
) -> np.ndarray:
    """Goal label of displacements ``(..., 2)`` (metres, sample frame) -> ``(...)`` int64."""
    disp_xy_m = np.asarray(disp_xy_m, np.float64)
    half = 0.5 * side
    col = np.clip(np.floor(disp_xy_m[..., 0] / cell_m + half), 0, side - 1)
    row = np.clip(np.floor(-disp_xy_m[..., 1] / cell_m + half), 0, side - 1)
    return (row * side + col).astype(np.int64)


def grid_goal_centres(cell_m: float = GRID_GOAL_CELL_M, side: int = GRID_GOAL_SIDE) -> np.ndarray:
    """Displacement (metres, sample frame) at the centre of each goal cell.

    Returns:
        ``(side**2, 2)`` float64; border cells are open-ended, their centre is
        the centre of the bounded cell.
    """
    idx = np.arange(side * side)
    row, col = idx // side, idx % side
    half = 0.5 * side
    return np.stack([(col + 0.5 - half) * cell_m, -(row + 0.5 - half) * cell_m], axis=-1)


def _displacement(
    past_xy_m: np.ndarray, past_valid: np.ndarray, future_xy_m: np.ndarray, future_valid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    past_valid = np.asarray(past_valid, bool)
    future_valid = np.asarray(future_valid, bool)
    n = past_valid.shape[0]
    ip = _last_true(past_valid)
    jf = _last_true(future_valid)
    ok = (ip >= 0) & (jf >= 0)
    rows = np.arange(n)
    last_past = np.asarray(past_xy_m, np.float64)[rows, np.maximum(ip, 0)]
    last_fut = np.asarray(future_xy_m, np.float64)[rows, np.maximum(jf, 0)]
    return last_fut - last_past, ok


def _last_true(mask: np.ndarray) -> np.ndarray:
    """Index of the last True along the last axis, -1 where none."""
    t = mask.shape[-1]
    idx = np.where(mask, np.arange(t), -1)
    return idx.max(axis=-1) if t else np.full(mask.shape[:-1], -1)
