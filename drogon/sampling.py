"""Allotting K samples over intentions: DROGON-Best-K and DROGON-Prob-K."""

from __future__ import annotations

import torch

SAMPLING_MODES = ("single", "best", "prob")
"""``single``: one prediction, z = 0 (the prior mean) on the arg-max intention.
``best``: K samples of z on the arg-max intention (DROGON-Best-K).
``prob``: K samples with the intentions allotted in proportion to S_g (DROGON-Prob-K; with a
goal temperature T, in proportion to S_g^(1/T), see :func:`allot_goals`)."""


def allot_counts(probs: torch.Tensor, k: int) -> torch.Tensor:
    """Split ``k`` samples over classes in proportion to ``probs`` (largest remainder).

    Each class first gets ``floor(k * p_g)``; the samples left over go one each to
    the classes with the largest remainders ``k * p_g - floor(k * p_g)``; ties go
    to the lower class index. Deterministic.

    Args:
        probs: ``(A, G)`` probabilities (rows summing to 1).
        k: samples per row (>= 1).

    Returns:
        ``(A, G)`` int64 counts, each row summing to ``k``.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    probs = probs.double().clamp_min(0.0)
    probs = probs / probs.sum(-1, keepdim=True).clamp_min(1e-12)
    quota = probs * k
    base = torch.floor(quota + 1e-9).long()  # (A, G)
    left = k - base.sum(-1)  # (A,)
    rem = quota - base.double()
    g = probs.shape[-1]
    # stable rank by remainder desc, then index asc
    tie = torch.arange(g, dtype=torch.float64, device=probs.device) * 1e-12
    order = torch.argsort(-(rem - tie), dim=-1, stable=True)  # (A, G)
    rank = torch.empty_like(order)
    rank.scatter_(-1, order, torch.arange(g, device=probs.device).expand_as(order))
    extra = (rank < left[:, None]).long()
    counts = base + extra
    assert bool((counts.sum(-1) == k).all()), "allotment must sum to k"
    return counts


def _positive(value: float, what: str) -> float:
    if not (isinstance(value, (int, float)) and 0.0 < value < float("inf")):
        raise ValueError(f"{what} must be a positive number, got {value!r}")
    return float(value)


def check_goal_temperature(temperature: float) -> float:
    """``temperature`` as a float.

    Raises:
        ValueError: it is not a positive finite number.
    """
    return _positive(temperature, "goal temperature")


def check_latent_scale(scale: float) -> float:
    """``scale`` as a float (the spread of z, :meth:`drogon.model.Drogon.predict`).

    Raises:
        ValueError: it is not a positive finite number.
    """
    return _positive(scale, "latent scale")


def sampling_label(goal_temperature: float = 1.0, latent_scale: float = 1.0) -> str:
    """`` (T = 4, z scale 1.5)``: the sampling settings that differ from the paper's, for a
    row name; ``""`` when both are 1."""
    parts = [f"T = {goal_temperature:g}"] if goal_temperature != 1.0 else []
    parts += [f"z scale {latent_scale:g}"] if latent_scale != 1.0 else []
    return f" ({', '.join(parts)})" if parts else ""


def tempered(probs: torch.Tensor, temperature: float) -> torch.Tensor:
    """``probs ** (1 / T)``, renormalised per row: T > 1 flattens, T < 1 sharpens, T = 1
    returns ``probs`` unchanged; an intention of probability 0 keeps 0.

    Raises:
        ValueError: ``temperature`` is not a positive finite number.
    """
    if check_goal_temperature(temperature) == 1.0:
        return probs
    q = probs.double().clamp_min(0.0)
    p = torch.where(q > 0.0, q ** (1.0 / temperature), torch.zeros_like(q))  # 0 stays 0
    return (p / p.sum(-1, keepdim=True).clamp_min(1e-300)).to(probs.dtype)


def allot_goals(
    probs: torch.Tensor, k: int, mode: str, temperature: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """The intention each of ``k`` samples is conditioned on, and the sample weights.

    Args:
        probs: ``(A, G)`` intention probabilities S_g.
        k: samples per agent.
        mode: ``single`` / ``best`` (all samples on the arg-max) or ``prob``.
        temperature: ``prob`` only: the samples are allotted in proportion to
            :func:`tempered` ``(probs, temperature)`` (T > 1 gives less likely
            intentions samples of their own, for best-of-K coverage), while the
            weights stay those of ``probs``: an intention's probability is shared by
            the samples it got. T = 1 is the paper's DROGON-Prob-K.

    Returns:
        ``(goals (A, k) int64, weights (A, k) float32)``. ``best``/``single``:
        uniform weights. ``prob``: each intention's probability is shared
        equally by its samples, renormalised over the intentions that got any.
    """
    if mode not in SAMPLING_MODES:
        raise ValueError(f"unknown sampling mode {mode!r}; known: {list(SAMPLING_MODES)}")
    proposal = tempered(probs, temperature)
    a, g = probs.shape
    if mode in ("single", "best"):
        goals = probs.argmax(-1, keepdim=True).expand(a, k).contiguous()
        weights = torch.full((a, k), 1.0 / k, device=probs.device)
        return goals, weights
    counts = allot_counts(proposal, k)  # (A, G)
    classes = torch.arange(g, device=probs.device).expand(a, g)
    goals = torch.repeat_interleave(classes.reshape(-1), counts.reshape(-1)).reshape(a, k)
    share = probs.double() / counts.clamp_min(1).double() * (counts > 0)  # (A, G)
    weights = torch.gather(share, 1, goals)  # (A, k)
    weights = weights / weights.sum(-1, keepdim=True).clamp_min(1e-12)
    return goals, weights.float()
