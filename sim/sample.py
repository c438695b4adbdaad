"""One training/evaluation sample: a scene window in one ego's local frame.

A sample holds *all* target agents of a scene window together so the model's
Stage 1 (relational inference over the BEV) runs once per scene.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

PER_AGENT_FIELDS: tuple[str, ...] = (
    "past_xy_m",
    "past_valid",
    "future_xy_m",
    "future_valid",
    "zone",
    "dest_zone",
    "agent_class",
)
"""The :class:`SceneSample` arrays with one row per target agent (axis 0)."""

ARRAY_FIELDS: tuple[str, ...] = (
    "bev",
    "static_map",
    "nondrivable",
    *PER_AGENT_FIELDS,
    "world_from_local",
)
"""Every array field of :class:`SceneSample` (all but ``meta``), in declaration order."""


@dataclass(frozen=True)
class SceneSample:
    """A window of ``tau`` past and ``delta`` future frames around t0.

    Frame: the ego's local frame at ``t = t0 - tau + 1`` (origin = ego centre,
    +x = ego heading), metres, as the paper's preprocessing prescribes. Rasters
    follow :class:`sim.conventions.BevGrid`.

    Attributes:
        bev: ``(tau, 3, H, W)`` float32 in [0, 1]: max height, max intensity,
            density ``log(N+1)/log(64)``.
        static_map: ``(1, H, W)`` float32 in [0, 1]: intensity of the registered
            static point cloud (dynamic agents removed).
        nondrivable: ``(1, H, W)`` float32 {0, 1}: the paper's ``D``, 0 inside the
            drivable road, 1 outside.
        past_xy_m: ``(N, tau, 2)`` float32 agent centres at t0-tau+1 .. t0.
        past_valid: ``(N, tau)`` bool.
        future_xy_m: ``(N, delta, 2)`` float32 agent centres at t0+1 .. t0+delta.
        future_valid: ``(N, delta)`` bool.
        zone: ``(N,)`` int64 intention label: zone occupied at t0+delta, relative
            to the ego (0 = middle, 1 = ego's approach arm, then clockwise).
        dest_zone: ``(N,)`` int64 route destination arm, relative to the ego (-1 unknown).
        agent_class: ``(N,)`` int64 :class:`sim.conventions.AgentClass`.
        world_from_local: ``(3, 3)`` float64 transform of the local frame.
        meta: small JSON-able dict (scenario, episode, ego id, t0, agent ids).
    """

    bev: np.ndarray
    static_map: np.ndarray
    nondrivable: np.ndarray
    past_xy_m: np.ndarray
    past_valid: np.ndarray
    future_xy_m: np.ndarray
    future_valid: np.ndarray
    zone: np.ndarray
    dest_zone: np.ndarray
    agent_class: np.ndarray
    world_from_local: np.ndarray
    meta: dict

    @property
    def num_agents(self) -> int:
        return int(self.past_xy_m.shape[0])

    def select_agents(self, idx) -> SceneSample:
        """The same scene with only the target agents ``idx`` (a slice, indices or a mask)."""
        return replace(self, **{f: getattr(self, f)[idx] for f in PER_AGENT_FIELDS})
