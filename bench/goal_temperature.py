"""DROGON-E's goal temperature picked on the ETH/UCY validation splits, never on a test scene.

    python bench/goal_temperature.py --ckpt runs/ethucy-ft --values 1,2,4,8 \
        --json bench/results/ethucy_goal_temperature.json

DROGON-Prob-K allots its K samples to the intentions in proportion to their
probabilities S_g. With ETH/UCY's 25 grid goals and a confident intention head, most of
the 20 samples then go to one or two goals, and best-of-20 pays for every pedestrian who
heads elsewhere. A goal temperature T allots them in proportion to S_g^(1/T) instead,
the weights staying S_g's (``drogon.sampling.allot_goals``): T = 1 is the paper's
allotment, larger T gives less likely goals samples of their own.

Each fold's checkpoint (``RUNS/<scene>/model.safetensors``, one per left-out scene) is
scored, for every T, on that fold's validation windows (held out of its training scenes,
every ``--every``-th window), with the same z seed. The JSON holds every fold's
minADE/minFDE per T, the folds' checkpoints and training steps, and the T with the lowest
mean minFDE over the folds, which is the value to pass to ``drogon-sim evaluate
--goal-temperature`` on the test scenes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def pick(by_t: dict[str, list[dict]]) -> float:
    """The temperature with the lowest mean minFDE over the folds (ties: the smaller T)."""
    mean = {float(t): sum(r["fde_m"] for r in rows) / len(rows) for t, rows in by_t.items()}
    return min(sorted(mean), key=lambda t: mean[t])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--ckpt", type=Path, required=True, help="folder of RUNS/<scene>/ folds")
    ap.add_argument("--data", default="../shared/data/ethucy/datasets")
    ap.add_argument("--values", default="1,2,4,8", help="goal temperatures")
    ap.add_argument("--every", type=int, default=5, help="every N-th validation window")
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0, help="seed of the z samples")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    try:
        values = [float(v) for v in args.values.split(",") if v.strip()]
    except ValueError:
        ap.error(f"--values {args.values!r}: expected comma-separated numbers")
    if not values or any(not v > 0.0 for v in values):
        ap.error(f"--values {args.values!r}: expected temperatures > 0")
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
    by_t: dict[str, list[dict]] = {f"{t:g}": [] for t in values}
    t0 = time.monotonic()
    for sc in scenes:
        windows = load_ethucy(args.data, sc, "val")[:: args.every]
        for t in values:
            pred = DrogonPredictor.from_checkpoint(
                folds[sc], mode="prob", seed=args.seed, goal_temperature=t
            )
            res = evaluate_samples(
                windows, lambda s, p=pred: p.predict(s, args.k).trajectories_m,
                k=args.k, scene=sc, progress=False,
            )  # fmt: skip
            by_t[f"{t:g}"].append(
                {"fold": sc, "ade_m": res.ade_m, "fde_m": res.fde_m, "num_peds": res.num_peds}
            )
            print(
                f"{sc} (validation, {res.num_peds} peds) T = {t:g}: "
                f"minADE {res.ade_m:.3f} minFDE {res.fde_m:.3f}",
                flush=True,
            )
    best = pick(by_t)
    out = {
        "protocol": "ETH/UCY leave-one-out folds, each on its own validation split, best-of-K",
        "k": args.k,
        "every": args.every,
        "seed": args.seed,
        "checkpoints": {sc: str(folds[sc]) for sc in scenes},
        "steps": {sc: read_metadata(folds[sc])[1].get("step") for sc in scenes},
        "values": by_t,
        "picked": best,
        "wall_s": round(time.monotonic() - t0, 1),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.json, json.dumps(out, indent=1, sort_keys=True))
    print(f"picked T = {best:g} (lowest mean validation minFDE); wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
