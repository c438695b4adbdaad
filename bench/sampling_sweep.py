"""DROGON-E's sampling settings picked on the ETH/UCY validation splits, never on a test scene.

    python bench/sampling_sweep.py --ckpt runs/ethucy-ft --temperatures 1,2,4,8 \
        --scales 1,2,4,8,12,16 --json bench/results/ethucy_sampling.json

Two settings of DROGON-Prob-K's sampling, both 1 in the paper:

- the goal temperature T. Prob-K allots its K samples to the intentions in proportion to
  their probabilities S_g. With ETH/UCY's 25 grid goals and a confident intention head,
  most of the 20 samples go to one or two goals, and best-of-20 pays for every pedestrian
  who heads elsewhere. With T they are allotted in proportion to S_g^(1/T), the weights
  staying S_g's (``drogon.sampling.allot_goals``).
- the latent scale s: z is drawn from N(0, s^2 I) instead of the prior N(0, I), which
  spreads the samples of one intention wider (PECNet's test-time "truncation trick",
  Mangalam et al. 2020, who use s = 1.3 for best-of-20).

Each fold's checkpoint (``RUNS/<scene>/model.safetensors``, one per left-out scene) is
scored, for every (T, s) of the grid, on that fold's validation windows (held out of its
training scenes, every ``--every``-th window), with the same z seed. The JSON holds every
fold's minADE/minFDE per setting, the folds' checkpoints and training steps, and the
setting with the lowest mean minFDE over the folds: the values to pass to ``drogon-sim
evaluate --goal-temperature T --latent-scale s`` on the test scenes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def pick(grid: list[dict]) -> dict[str, float]:
    """The setting with the lowest mean minFDE over the folds (ties: the one nearer the
    paper's, smaller T first, then smaller s)."""
    best = min(grid, key=lambda g: (g["mean_fde_m"], g["goal_temperature"], g["latent_scale"]))
    return {"goal_temperature": best["goal_temperature"], "latent_scale": best["latent_scale"]}


def parse_values(text: str, what: str) -> list[float]:
    """``"1,2,4"`` -> ``[1.0, 2.0, 4.0]``, each > 0 and finite.

    Raises:
        ValueError: naming ``what`` and the bad list.
    """
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{what} {text!r}: expected comma-separated numbers") from None
    if not values or any(not 0.0 < v < float("inf") for v in values):
        raise ValueError(f"{what} {text!r}: expected positive numbers")
    return values


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--ckpt", type=Path, required=True, help="folder of RUNS/<scene>/ folds")
    ap.add_argument("--data", default="../shared/data/ethucy/datasets")
    ap.add_argument("--temperatures", default="1,2,4,8", help="goal temperatures T")
    ap.add_argument("--scales", default="1", help="latent scales s")
    ap.add_argument("--every", type=int, default=5, help="every N-th validation window")
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0, help="seed of the z samples")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    try:
        temperatures = parse_values(args.temperatures, "--temperatures")
        scales = parse_values(args.scales, "--scales")
    except ValueError as exc:
        ap.error(str(exc))
    if args.every < 1:
        ap.error("--every: expected >= 1")

    import torch

    from drogon.checkpoint import read_metadata
    from drogon.data.ethucy import ETHUCY_SCENES, load_ethucy
    from drogon.data.protocol import evaluate_samples, fold_checkpoints
    from drogon.predictor import DrogonPredictor
    from scenarios.atomic import atomic_write_text

    torch.set_num_threads(args.threads)
    try:
        folds = fold_checkpoints([str(args.ckpt)], ())
    except (FileNotFoundError, ValueError) as exc:
        ap.error(str(exc))
    scenes = [sc for sc in ETHUCY_SCENES if sc in folds]
    if not scenes:
        ap.error(f"{args.ckpt}: no fold checkpoints (expected {args.ckpt}/<scene>/)")
    grid = [
        {"goal_temperature": t, "latent_scale": s, "folds": []}
        for t in temperatures
        for s in scales
    ]
    t0 = time.monotonic()
    for sc in scenes:
        windows = load_ethucy(args.data, sc, "val")[:: args.every]
        for cell in grid:
            t, s = cell["goal_temperature"], cell["latent_scale"]
            pred = DrogonPredictor.from_checkpoint(
                folds[sc], mode="prob", seed=args.seed, goal_temperature=t, latent_scale=s
            )
            res = evaluate_samples(
                windows, lambda w, p=pred: p.predict(w, args.k).trajectories_m,
                k=args.k, scene=sc, progress=False,
            )  # fmt: skip
            cell["folds"].append(
                {"fold": sc, "ade_m": res.ade_m, "fde_m": res.fde_m, "num_peds": res.num_peds}
            )
            print(
                f"{sc} (validation, {res.num_peds} peds) T = {t:g}, s = {s:g}: "
                f"minADE {res.ade_m:.3f} minFDE {res.fde_m:.3f}",
                flush=True,
            )
    for cell in grid:
        cell["mean_fde_m"] = sum(r["fde_m"] for r in cell["folds"]) / len(cell["folds"])
    best = pick(grid)
    out = {
        "protocol": "ETH/UCY leave-one-out folds, each on its own validation split, best-of-K",
        "k": args.k,
        "every": args.every,
        "seed": args.seed,
        "checkpoints": {sc: str(folds[sc]) for sc in scenes},
        "steps": {sc: read_metadata(folds[sc])[1].get("step") for sc in scenes},
        "grid": grid,
        "picked": best,
        "wall_s": round(time.monotonic() - t0, 1),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.json, json.dumps(out, indent=1, sort_keys=True))
    print(
        f"picked T = {best['goal_temperature']:g}, s = {best['latent_scale']:g} "
        f"(lowest mean validation minFDE); wrote {args.json}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
