"""Is the CVAE latent used? KL per latent dimension and the spread of samples.

Two measurements on held-out samples, for a checkpoint with a CVAE:

* ``kl_per_dim_nats``: the batch-mean ``KL(Q(z | H, c) || N(0, I))`` of each latent
  dimension, with the posterior conditioned on the ground-truth future and
  intention, as in training. A dimension near 0 carries no information about the
  future: the decoder cannot have learnt to use it.
* ``spread_m``: per horizon, the mean distance of K samples of z on one intention
  (the arg-max, as DROGON-Best-K) from their centroid, averaged over agents; and
  ``best_of_k_gain``: how much closer the best of those K samples gets to the
  ground truth than the z = 0 single-modal prediction (FDE ratio). A collapsed
  latent gives ``spread_m`` near 0 and a gain near 1.

:func:`spread_figure` draws the K samples of a few agents beside the truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch

from drogon.batching import collate_scenes
from drogon.heatmaps import target_distributions
from drogon.losses import kl_per_dim
from drogon.metrics import HORIZONS_S, horizon_key
from drogon.model import Drogon


@torch.no_grad()
def posterior_kl(model: Drogon, batch) -> tuple[torch.Tensor, torch.Tensor]:
    """``(A, Z)`` KL of each agent's posterior per latent dimension, and ``(A,)`` which
    agents have a future on the grid (the ones training counts)."""
    cfg = model.cfg
    ag = model.gather_agents(batch)
    _, q, _, goal_logits = model.encode(batch, ag)
    step = cfg.out_step
    gt = ag.future_xy_m[:, step - 1 :: step]  # (A, T, 2)
    target, inside = target_distributions(gt, cfg.out_size_px, cfg.out_res_m, cfg.heatmap_sigma_m)
    has = (ag.future_valid[:, step - 1 :: step] & inside).any(-1)  # (A,)
    goal = torch.where(ag.label >= 0, ag.label, goal_logits.argmax(-1))
    peak = target / target.amax(dim=(-2, -1), keepdim=True).clamp_min(1e-12)
    c = torch.cat([q, torch.nn.functional.one_hot(goal, cfg.num_goals).float()], dim=-1)
    mu, logvar = model.posterior(peak, c)
    return kl_per_dim(mu, logvar), has


def latent_report(
    model: Drogon,
    samples: Sequence,
    k: int = 20,
    batch_size: int = 8,
    seed: int = 0,
    max_batches: int | None = None,
) -> dict:
    """KL per latent dimension and the spread of K samples on one intention.

    Returns:
        ``{"kl_per_dim_nats": [Z], "kl_total_nats", "active_dims" (KL > 0.05 nats),
        "spread_m": {h: m}, "best_of_k_gain": {h: FDE best-of-K / FDE single},
        "num_agents", "k"}``.
    """
    if not model.cfg.generative:
        raise ValueError("the checkpoint has no CVAE (w/o Intention): nothing to measure")
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    kl_sum = torch.zeros(model.cfg.z_dim, dtype=torch.float64)
    n_kl = 0
    horizons = [h for h in HORIZONS_S if round(h / model.cfg.dt_s) <= model.cfg.delta]
    spread = {h: 0.0 for h in horizons}
    best = {h: 0.0 for h in horizons}
    single = {h: 0.0 for h in horizons}
    n = 0
    for b, start in enumerate(range(0, len(samples), batch_size)):
        if max_batches is not None and b >= max_batches:
            break
        scenes = [samples[i] for i in range(start, min(start + batch_size, len(samples)))]
        batch = collate_scenes(scenes, targets_only=True)
        kl, has = posterior_kl(model, batch)
        kl_sum += kl[has].double().sum(0)
        n_kl += int(has.sum())
        one = model.predict(batch, k=1, mode="single")
        many = model.predict(batch, k=k, mode="best", generator=gen)
        traj = many["trajectories_m"]  # (A, K, delta, 2)
        gt = batch.future_xy_m[many["scene"], many["slot"]]  # (A, delta, 2)
        fv = batch.future_valid[many["scene"], many["slot"]]
        for h in horizons:
            f = int(round(h / model.cfg.dt_s)) - 1
            ok = fv[:, f]
            if not ok.any():
                continue
            pts = traj[ok, :, f]  # (A', K, 2)
            centre = pts.mean(1, keepdim=True)
            spread[h] += float(torch.linalg.norm(pts - centre, dim=-1).mean(1).sum())
            err = torch.linalg.norm(pts - gt[ok, None, f], dim=-1)  # (A', K)
            best[h] += float(err.min(1).values.sum())
            single[h] += float(
                torch.linalg.norm(one["trajectories_m"][ok, 0, f] - gt[ok, f], dim=-1).sum()
            )
            if h == horizons[-1]:
                n += int(ok.sum())
    kl_mean = (kl_sum / max(n_kl, 1)).tolist()
    counts = {h: n for h in horizons}
    return {
        "k": k,
        "num_agents": n,
        "kl_per_dim_nats": kl_mean,
        "kl_total_nats": float(sum(kl_mean)),
        "active_dims": int(sum(v > 0.05 for v in kl_mean)),
        "spread_m": {horizon_key(h): spread[h] / max(counts[h], 1) for h in horizons},
        "best_of_k_gain": {
            horizon_key(h): best[h] / single[h] if single[h] > 0 else None for h in horizons
        },
    }


def spread_figure(
    model: Drogon,
    samples: Sequence,
    path: str | Path,
    k: int = 20,
    agents: int = 6,
    seed: int = 0,
    scan: int = 60,
) -> Path:
    """PNG: K samples on the arg-max intention (thin) and z = 0 (thick), with the observed
    past and the ground truth, of the moving agents (of the first ``scan`` samples) whose
    samples spread the most."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model.eval()
    gen = torch.Generator().manual_seed(seed)
    found = []  # (spread at the last step, past, truth, samples, z = 0) of moving agents
    for i in range(min(len(samples), scan)):
        s = samples[i]
        batch = collate_scenes([s], targets_only=True)
        many = model.predict(batch, k=k, mode="best", generator=gen)
        one = model.predict(batch, k=1, mode="single")
        fut = batch.future_xy_m[many["scene"], many["slot"]]
        fv = batch.future_valid[many["scene"], many["slot"]]
        past = batch.past_xy_m[many["scene"], many["slot"]]
        moved = torch.linalg.norm(fut[:, -1] - past[:, -1], dim=-1) * fv[:, -1]
        end = many["trajectories_m"][:, :, -1]  # (A, K, 2)
        spread = torch.linalg.norm(end - end.mean(1, keepdim=True), dim=-1).mean(1)  # (A,)
        for a in torch.nonzero(moved > 5.0).flatten().tolist():
            found.append(
                (
                    float(spread[a]),
                    past[a],
                    fut[a],
                    many["trajectories_m"][a],
                    one["trajectories_m"][a, 0],
                )
            )
    found.sort(key=lambda r: -r[0])  # the agents whose samples spread the most
    picked = [r[1:] for r in found[:agents]]
    cols = min(3, max(1, len(picked)))
    rows = max(1, (len(picked) + cols - 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), squeeze=False)
    for ax, (past, fut, many, one) in zip(axes.flat, picked, strict=False):
        for j in range(many.shape[0]):
            ax.plot(many[j, :, 0], many[j, :, 1], color="tab:blue", lw=0.7, alpha=0.6)
        ax.plot(one[:, 0], one[:, 1], color="tab:red", lw=2, label="z = 0")
        ax.plot(fut[:, 0], fut[:, 1], "k--", lw=1.5, label="truth")
        ax.plot(past[:, 0], past[:, 1], color="gray", lw=3, label="past")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(picked) :]:
        ax.axis("off")
    axes.flat[0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{k} samples of z on the most likely intention (blue), local frame, metres")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
