"""The demo's closed-loop stage: a small planners x predictors suite with a video."""

from __future__ import annotations

import logging
import time
from pathlib import Path

log = logging.getLogger(__name__)


def closed_loop_stage(out: Path, cfg, rep, checkpoint: Path) -> dict:
    """Run blind IDM and the prediction-aware planner (Const-Vel, Oracle and, if the
    checkpoint exists, DROGON) on the demo's scenarios; add the table and a video
    to the report ``rep``. Returns the suite result."""
    from envs.suite import SuiteConfig, markdown_table, run_suite, write_json

    predictors = ["const-vel", "oracle"] + (["drogon"] if Path(checkpoint).exists() else [])
    suite = SuiteConfig(
        planners=("idm", "prediction"),
        predictors=tuple(predictors),
        scenarios=tuple(
            str(Path(out) / "scenarios" / s) if (Path(out) / "scenarios" / s).is_dir() else s
            for s in cfg.scenarios
        ),
        episodes=cfg.closed_loop_episodes,
        seed=cfg.seed,
        env={"time_limit_s": 40.0},
        predictor_kwargs={"drogon": {"checkpoint": str(checkpoint)}},
        video_dir=str(Path(out) / "figures" / "closed_loop"),
        video_episodes=1,
    )
    t = time.perf_counter()
    result = run_suite(suite, workers=max(1, getattr(cfg, "workers", 1)))
    write_json(result, Path(out) / "closed_loop.json")
    text = (
        "## 5. Closed loop\n\n"
        f"`drogon-sim closed-loop --planner idm,prediction --predictor {','.join(predictors)} "
        f"--scenarios {','.join(cfg.scenarios)} --episodes {cfg.closed_loop_episodes} --seed {cfg.seed}` "
        f"took {time.perf_counter() - t:.0f} s (the blind IDM planner runs with no predictor).\n\n"
        + markdown_table(result["table"])
        + "\n"
    )
    if "drogon" not in predictors:
        text += f"\nNo DROGON checkpoint at `{checkpoint}`: DROGON was left out.\n"
    rep.add(text)
    from envs.plots import plot_suite

    png = plot_suite(
        result["table"],
        Path(out) / "figures" / "closed_loop.png",
        title=f"closed loop on {', '.join(cfg.scenarios)}",
    )
    rep.image(
        f"figures/{png.name}",
        "collision rate (95 % Wilson interval), route completion and score per planner/predictor",
    )
    for row in result["rows"]:
        if row.get("video"):
            rel = Path(row["video"]).relative_to(Path(out))
            rep.image(
                str(rel),
                f"{row['planner']} + {row['predictor']} on {row['scenario']}, episode {row['episode']}",
            )
    return result
