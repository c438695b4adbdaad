"""DROGON's loss terms: heatmap reconstruction, KL, and the three explicit penalties.

Every function returns one value per agent (shape ``(A,)``) so the caller can
mask and average; agents are the rows of the flattened target set.

Stand-ins where the paper's terms are not differentiable as written:

* Penetration: ``B`` (a hard threshold ``epsilon_B`` on the heatmap) is
  replaced by ``sigmoid(kappa * (P / max P - epsilon_B))`` on the spatial
  softmax ``P``, and the penalty is the share of the thresholded heatmap's mass
  that lies on ``D``: ``sum_j D_j P_j w_j / sum_j P_j w_j``. It is 1 for a
  heatmap fully off the road and 0 for one fully on it, as the hard version
  normalised by the number of active cells would be.
* Y (the maximum of each heatmap) is the sub-cell argmax of
  :func:`drogon.heatmaps.subcell_argmax`, differentiable through its offsets.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def heatmap_reconstruction(
    logits: torch.Tensor, target: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """``-E_Q[log P(H | z, c)]`` as a spatial-softmax cross-entropy to the Gaussian target.

    The target entropy is subtracted, so the value is ``KL(target || softmax(logits))``
    (0 for a perfect heatmap; same gradients as the cross-entropy).

    Args:
        logits: ``(A, T, S, S)`` predicted heatmap logits.
        target: ``(A, T, S, S)`` Gaussian targets, each summing to 1 (or 0 where invalid).
        valid: ``(A, T)`` bool, steps with a target on the grid.

    Returns:
        ``(A,)`` mean over the agent's valid steps (0 if it has none).
    """
    logp = F.log_softmax(logits.flatten(-2), dim=-1)  # (A, T, S*S)
    tgt = target.flatten(-2)  # (A, T, S*S)
    ent = torch.special.xlogy(tgt, tgt).sum(-1)  # (A, T)  = -H(target)
    per_step = ent - (tgt * logp).sum(-1)  # (A, T)
    v = valid.float()
    return (per_step * v).sum(-1) / v.sum(-1).clamp_min(1.0)


def kl_per_dim(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """``KL(N(mu, exp(logvar)) || N(0, 1))`` of each latent dimension: ``(A, Z) -> (A, Z)``."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar)


def kl_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """``KL(N(mu, exp(logvar)) || N(0, I))`` summed over latent dims: ``(A, Z) -> (A,)``."""
    return kl_per_dim(mu, logvar).sum(-1)


def penetration_penalty(
    logits: torch.Tensor,
    nondrivable: torch.Tensor,
    epsilon_b: float = 0.1,
    sharpness: float = 50.0,
) -> torch.Tensor:
    """L_P: how much of each thresholded heatmap lies outside the drivable road.

    Args:
        logits: ``(A, T, S, S)`` heatmap logits.
        nondrivable: ``(A, S, S)`` or ``(A, 1, S, S)`` D on the heatmap grid in
            [0, 1] (1 off the road; fractions where a cell is partly off).
        epsilon_b: threshold of B relative to each heatmap's peak.
        sharpness: slope of the sigmoid that stands in for the step.

    Returns:
        ``(A,)`` mean over the T heatmaps (the paper's ``1/delta * sum_t``).
    """
    if nondrivable.dim() == 4:
        nondrivable = nondrivable[:, 0]
    prob = F.softmax(logits.flatten(-2), dim=-1)  # (A, T, S*S)
    peak = prob.amax(dim=-1, keepdim=True)  # (A, T, 1)
    active = torch.sigmoid(sharpness * (prob / peak - epsilon_b))  # (A, T, S*S)
    mass = prob * active
    mass = mass / mass.sum(-1, keepdim=True).clamp_min(1e-12)
    d = nondrivable.flatten(-2)[:, None, :]  # (A, 1, S*S)
    return (mass * d).sum(-1).mean(-1)  # (A,)


def velocity_range_error(a: torch.Tensor, x: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The paper's ``E(a, x, b) = max(0, min(a, b) - x) + max(x - max(a, b), 0)``."""
    return F.relu(torch.minimum(a, b) - x) + F.relu(x - torch.maximum(a, b))


def speeds_mps(
    xy_m: torch.Tensor, last_xy_m: torch.Tensor, dt_s: float, eps: float = 1e-6
) -> torch.Tensor:
    """Speed of each predicted step from the previous point (the first from ``last_xy_m``).

    Args:
        xy_m: ``(A, T, 2)`` predicted positions.
        last_xy_m: ``(A, 2)`` last observed position (t0).
        dt_s: time between predicted steps.

    Returns:
        ``(A, T)`` speeds (smooth norm, differentiable at 0).
    """
    pts = torch.cat([last_xy_m[:, None], xy_m], dim=1)  # (A, T+1, 2)
    step = pts[:, 1:] - pts[:, :-1]  # (A, T, 2)
    return torch.sqrt((step**2).sum(-1) + eps) / dt_s


def inconsistency_penalty(
    xy_m: torch.Tensor, last_xy_m: torch.Tensor, speed0_mps: torch.Tensor, dt_s: float
) -> torch.Tensor:
    """L_I: each predicted speed should lie between its neighbours' speeds.

    ``v_0`` is the observed speed at t0 and ``v_1..v_T`` the predicted speeds, so
    ``L_I = 1/(T-1) sum_{t=1}^{T-1} E(v_{t-1}, v_t, v_{t+1})`` as in the paper.

    Args:
        xy_m: ``(A, T, 2)`` predicted positions.
        last_xy_m: ``(A, 2)`` observed position at t0.
        speed0_mps: ``(A,)`` observed speed at t0.
        dt_s: time between predicted steps.

    Returns:
        ``(A,)`` in m/s (0 when T < 2).
    """
    v = torch.cat([speed0_mps[:, None], speeds_mps(xy_m, last_xy_m, dt_s)], dim=1)  # (A, T+1)
    if v.shape[1] < 3:
        return torch.zeros_like(speed0_mps)
    e = velocity_range_error(v[:, :-2], v[:, 1:-1], v[:, 2:])  # (A, T-1)
    return e.mean(-1)


def dispersion_penalty(
    pred_xy_m: torch.Tensor, true_xy_m: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """L_D: variance over time of the Euclidean errors ``d_t`` (valid steps only).

    Args:
        pred_xy_m: ``(A, T, 2)``.
        true_xy_m: ``(A, T, 2)``.
        valid: ``(A, T)`` bool.

    Returns:
        ``(A,)`` population variance ``1/T' sum (d_t - mean d)^2`` over the
        agent's ``T'`` valid steps, in m^2 (0 with fewer than 2).
    """
    d = torch.sqrt(((pred_xy_m - true_xy_m) ** 2).sum(-1) + 1e-9)  # (A, T)
    v = valid.float()
    n = v.sum(-1).clamp_min(1.0)
    mean = (d * v).sum(-1) / n
    var = (((d - mean[:, None]) ** 2) * v).sum(-1) / n
    return torch.where(v.sum(-1) >= 2, var, torch.zeros_like(var))
