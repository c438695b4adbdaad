"""``drogon-sim demo``: the main job end to end on embedded defaults, with a report.

Stages (each writes into ``OUT`` and adds a section to ``OUT/report.md``):

1. build two scenarios and draw their previews;
2. generate a small LiDAR-BEV dataset from them (SUMO -> tracks -> samples);
3. dataset statistics, sample pictures (BEV, M, D with zones, tracks) and an
   episode animation;
4. evaluate the shipped DROGON checkpoint against Const-Vel on that data, with
   pictures of the 20 predicted samples over the gray non-drivable mask;
5. a closed-loop comparison of planners and predictors.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

DEMO_SCENARIOS = ("urban-4way-signal", "t-junction")
SHIPPED_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "drogon-small"


@dataclass(frozen=True)
class DemoConfig:
    """Embedded defaults of the demo.

    Attributes:
        scenarios: presets to build and simulate.
        episodes: dataset episodes (round-robin over the scenarios).
        duration_s: recorded seconds per episode.
        seed: the seed of everything.
        workers: parallel SUMO processes.
        closed_loop_episodes: episodes per planner/predictor pair and scenario.
        sample_pictures: samples drawn (BEV panels, and with predictions).
    """

    scenarios: tuple[str, ...] = DEMO_SCENARIOS
    episodes: int = 4
    duration_s: float = 30.0
    seed: int = 0
    workers: int = 2
    closed_loop_episodes: int = 3
    sample_pictures: int = 3


class Report:
    """A Markdown report assembled section by section, rewritten after each one."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.parts: list[str] = ["# drogon-sim demo report\n"]

    def add(self, text: str) -> None:
        self.parts.append(text.rstrip() + "\n")
        (self.out / "report.md").write_text("\n".join(self.parts))

    def image(self, rel: str, caption: str) -> None:
        self.add(f"![{caption}]({rel})\n\n*{caption}*\n")


def run_demo(out: str | Path, config: DemoConfig | None = None) -> Path:
    """Run every stage; return the report's path."""
    from scenarios.build import build
    from scenarios.files import ScenarioFiles
    from scenarios.presets import get_preset
    from scenarios.preview import preview

    cfg = config or DemoConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig = out / "figures"
    fig.mkdir(exist_ok=True)
    rep = Report(out)
    t_all = time.perf_counter()

    # 1. scenarios
    rep.add("## 1. Scenarios\n")
    for name in cfg.scenarios:
        d = out / "scenarios" / name
        files = (
            ScenarioFiles.load(d) if (d / "scenario.json").is_file() else build(get_preset(name), d)
        )
        png = fig / f"scenario_{name}.png"
        preview(files, png)
        rep.image(f"figures/{png.name}", f"{name}: drivable area, lanes, zones, crossings, objects")

    # 2. dataset
    from sim.generate import GenerateConfig, generate
    from sim.recorder import RecordConfig

    gcfg = GenerateConfig(record=RecordConfig(warmup_s=30.0, duration_s=cfg.duration_s))
    data = out / "dataset"
    t = time.perf_counter()
    summary = generate(
        ",".join(cfg.scenarios), cfg.episodes, data, seed=cfg.seed, workers=cfg.workers, config=gcfg
    )
    rep.add(
        "## 2. Synthetic dataset (SUMO -> tracks -> simulated HDL-64E -> BEV)\n\n"
        f"`drogon-sim generate --scenarios {','.join(cfg.scenarios)} --episodes {cfg.episodes} "
        f"--seed {cfg.seed} --workers {cfg.workers} --set record.duration_s={cfg.duration_s:g}`"
        f" took {time.perf_counter() - t:.0f} s: {summary['frames']:,} frames, "
        f"{summary['samples']:,} samples, {summary['agent_samples']:,} agent samples; "
        f"content hash `{summary['content_hash'][:16]}`.\n"
    )

    # 3. stats and pictures
    from sim.render import render_episode_gif, render_sample_png
    from sim.stats import dataset_stats, stats_markdown

    st = dataset_stats(data)
    (out / "stats.json").write_text(json.dumps(st, indent=1))
    rep.add("## 3. Dataset statistics\n\n" + stats_markdown(st) + "\n")
    n = summary["samples"]
    for k in range(min(cfg.sample_pictures, n)):
        i = (k * max(n // max(cfg.sample_pictures, 1), 1)) % n
        png = render_sample_png(data, i, fig / f"sample_{i}.png")
        rep.image(f"figures/{png.name}", f"sample {i}: BEV channels, M, D with zones, tracks")
    gif = render_episode_gif(data, 0, fig / "episode_0.gif")
    rep.image(f"figures/{gif.name}", "episode 0, top-down (egos red)")

    ckpt = _checkpoint()
    predict_stage(out, data, cfg, rep, ckpt)
    from app.demo_stage import closed_loop_stage

    closed_loop_stage(out, cfg, rep, ckpt)
    rep.add(f"\n---\nTotal wall time {time.perf_counter() - t_all:.0f} s.\n")
    return out / "report.md"


def predict_stage(out: Path, data: Path, cfg: DemoConfig, rep: Report, checkpoint: Path) -> dict:
    """Evaluate the shipped checkpoint against Const-Vel on the demo data; draw predictions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from drogon.evaluate import checkpoint_methods, const_vel_method, evaluate, markdown_tables
    from drogon.predictor import DrogonPredictor
    from sim.conventions import BevGrid
    from sim.dataset import SyntheticDataset
    from sim.render import draw_paper_style

    ds = SyntheticDataset(data)
    t = time.perf_counter()
    methods = [const_vel_method(), *checkpoint_methods(checkpoint, k=20)]
    results = evaluate(methods, ds, progress=False)
    (out / "evaluation.json").write_text(json.dumps(results, indent=1))
    rep.add(
        "## 4. Prediction: the shipped DROGON checkpoint vs Const-Vel\n\n"
        f"`drogon-sim evaluate --ckpt {checkpoint} --data {data} --split all` "
        f"({len(ds)} scenes, {time.perf_counter() - t:.0f} s). These intersections were "
        "built for the demo; the checkpoint was trained on sampled intersections.\n\n"
        + markdown_tables(results, k=20)
    )
    pred = DrogonPredictor.from_checkpoint(checkpoint, mode="prob")
    grid = BevGrid(ds[0].bev.shape[-1], float(ds.config["windows"]["grid"]["res_m"]))
    picks = [i for i in range(len(ds)) if ds[i].num_agents >= 3][: cfg.sample_pictures]
    picks = picks or list(range(min(cfg.sample_pictures, len(ds))))
    fig, axes = plt.subplots(1, len(picks), figsize=(4.2 * len(picks), 4.4), dpi=110, squeeze=False)
    for ax, i in zip(axes[0], picks, strict=True):
        s = ds[i]
        p = pred.predict(s, 20)
        draw_paper_style(
            ax, s, grid, predictions=p.trajectories_m, title=f"sample {i}: DROGON-Prob-20"
        )
    fig.suptitle(
        "20 predicted trajectories per agent (thin), past (solid), ground truth "
        "future (white dashed); gray = non-drivable",
        fontsize=9,
    )
    fig.tight_layout()
    png = out / "figures" / "predictions.png"
    fig.savefig(png)
    plt.close(fig)
    rep.image(f"figures/{png.name}", "DROGON-Prob-20 on demo samples, in the paper's look")
    return results


def _checkpoint() -> Path:
    path = SHIPPED_CHECKPOINT / "model.safetensors"
    if not path.is_file():
        raise FileNotFoundError(
            f"the shipped checkpoint {path} is missing; see checkpoints/README.md for the "
            "command that makes it"
        )
    return path


def _click_command():
    import click

    @click.command("demo")
    @click.option("--out", type=click.Path(file_okay=False), default="demo_out", show_default=True)
    @click.option("--episodes", type=int, default=DemoConfig.episodes, show_default=True)
    @click.option("--workers", type=int, default=DemoConfig.workers, show_default=True)
    @click.option("--seed", type=int, default=DemoConfig.seed, show_default=True)
    def demo(out: str, episodes: int, workers: int, seed: int) -> None:
        """Run the main job end to end on embedded defaults and write a report.

        Example: drogon-sim demo --out demo_out
        """
        from sim.dataset import DatasetError

        try:
            path = run_demo(out, DemoConfig(episodes=episodes, workers=workers, seed=seed))
        except (DatasetError, FileNotFoundError, ValueError) as exc:
            raise click.ClickException(str(exc)) from exc
        click.echo(f"report: {path}")

    return demo


demo = _click_command()
