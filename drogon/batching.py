"""Batches of scenes: SceneSamples padded per scene to a common agent count."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import torch

from sim.sample import SceneSample


@dataclass
class SceneBatch:
    """``B`` scenes with their agents padded to ``N`` (the largest scene in the batch).

    All positions are in each scene's own local frame (metres).

    Attributes:
        bev: ``(B, tau, 3, H, W)`` float32 BEV frames.
        static_map: ``(B, 1, H, W)`` float32 map M.
        nondrivable: ``(B, 1, H, W)`` float32 mask D (1 off the road).
        past_xy_m: ``(B, N, tau, 2)`` float32.
        past_valid: ``(B, N, tau)`` bool.
        future_xy_m: ``(B, N, delta, 2)`` float32.
        future_valid: ``(B, N, delta)`` bool.
        zone: ``(B, N)`` int64 intention label (-1 unknown or padding).
        agent_class: ``(B, N)`` int64.
        agent_mask: ``(B, N)`` bool, True for real (non-padding) agents.
    """

    bev: torch.Tensor
    static_map: torch.Tensor
    nondrivable: torch.Tensor
    past_xy_m: torch.Tensor
    past_valid: torch.Tensor
    future_xy_m: torch.Tensor
    future_valid: torch.Tensor
    zone: torch.Tensor
    agent_class: torch.Tensor
    agent_mask: torch.Tensor

    def to(self, device: torch.device | str) -> SceneBatch:
        """The batch moved to ``device``."""
        return SceneBatch(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    @property
    def num_scenes(self) -> int:
        return int(self.bev.shape[0])

    @property
    def targets(self) -> torch.Tensor:
        """``(B, N)`` bool: agents to predict (real and observed at t0)."""
        return self.agent_mask & self.past_valid[..., -1]


def _select_agents(sample: SceneSample, max_agents: int | None, targets_only: bool) -> np.ndarray:
    n = sample.num_agents
    idx = np.arange(n)
    if targets_only:
        idx = idx[np.asarray(sample.past_valid)[:, -1].astype(bool)]
    if max_agents is not None and len(idx) > max_agents:
        idx = idx[:max_agents]
    return idx


def collate_scenes(
    samples: Sequence[SceneSample],
    max_agents: int | None = None,
    targets_only: bool = False,
) -> SceneBatch:
    """Stack scenes into a :class:`SceneBatch`, padding agents per scene.

    Args:
        samples: scene samples with equal ``tau``, ``delta`` and raster size.
        max_agents: keep at most this many agents per scene (the first ones
            after filtering), bounding memory in training.
        targets_only: drop agents that are not observed at t0 (they cannot be
            predicted and carry no training signal).

    Raises:
        ValueError: empty input or samples with mismatched shapes (named).
    """
    if len(samples) == 0:
        raise ValueError("collate_scenes needs at least one sample")
    ref = samples[0]
    for i, s in enumerate(samples):
        for name in ("bev", "static_map", "nondrivable"):
            if np.shape(getattr(s, name)) != np.shape(getattr(ref, name)):
                raise ValueError(
                    f"sample {i}: {name} shape {np.shape(getattr(s, name))} differs from "
                    f"{np.shape(getattr(ref, name))}"
                )
        if s.past_xy_m.shape[1:] != ref.past_xy_m.shape[1:] or (
            s.future_xy_m.shape[1:] != ref.future_xy_m.shape[1:]
        ):
            raise ValueError(
                f"sample {i}: past/future shapes {s.past_xy_m.shape}/{s.future_xy_m.shape} "
                f"differ from {ref.past_xy_m.shape}/{ref.future_xy_m.shape} in tau/delta"
            )
    picks = [_select_agents(s, max_agents, targets_only) for s in samples]
    b = len(samples)
    n = max(1, max(len(p) for p in picks))
    tau = ref.past_xy_m.shape[1]
    delta = ref.future_xy_m.shape[1]
    past = np.zeros((b, n, tau, 2), np.float32)
    past_valid = np.zeros((b, n, tau), bool)
    fut = np.zeros((b, n, delta, 2), np.float32)
    fut_valid = np.zeros((b, n, delta), bool)
    zone = np.full((b, n), -1, np.int64)
    cls = np.zeros((b, n), np.int64)
    mask = np.zeros((b, n), bool)
    for i, (s, p) in enumerate(zip(samples, picks, strict=True)):
        k = len(p)
        past[i, :k] = s.past_xy_m[p]
        past_valid[i, :k] = s.past_valid[p]
        fut[i, :k] = s.future_xy_m[p]
        fut_valid[i, :k] = s.future_valid[p]
        zone[i, :k] = s.zone[p]
        cls[i, :k] = s.agent_class[p]
        mask[i, :k] = True
    past_valid &= mask[..., None]
    fut_valid &= mask[..., None]
    return SceneBatch(
        bev=torch.from_numpy(np.stack([np.asarray(s.bev, np.float32) for s in samples])),
        static_map=torch.from_numpy(
            np.stack([np.asarray(s.static_map, np.float32) for s in samples])
        ),
        nondrivable=torch.from_numpy(
            np.stack([np.asarray(s.nondrivable, np.float32) for s in samples])
        ),
        past_xy_m=torch.from_numpy(past),
        past_valid=torch.from_numpy(past_valid),
        future_xy_m=torch.from_numpy(fut),
        future_valid=torch.from_numpy(fut_valid),
        zone=torch.from_numpy(zone),
        agent_class=torch.from_numpy(cls),
        agent_mask=torch.from_numpy(mask),
    )


class TrainCollate:
    """Picklable collate for DataLoader workers (targets only, agent cap)."""

    def __init__(self, max_agents: int | None) -> None:
        self.max_agents = max_agents

    def __call__(self, samples: Sequence[SceneSample]) -> SceneBatch:
        return collate_scenes(samples, max_agents=self.max_agents, targets_only=True)
