"""Learning curves from a run's TensorBoard log, as numbers and as a PNG."""

from __future__ import annotations

from pathlib import Path

CURVES: tuple[tuple[str, str], ...] = (
    ("train/total", "training loss"),
    ("val/total", "validation loss"),
    ("val/fde_m_full", "val. FDE 4 s, all agents, single-modal"),
    ("val/cv_fde_m_full", "val. FDE 4 s, all agents, Const-Vel"),
    ("val/fde_m_ingrid", "val. FDE 4 s, in-grid agents, single-modal"),
    ("val/cv_fde_m_ingrid", "val. FDE 4 s, in-grid agents, Const-Vel"),
)
"""Scalar tags drawn (when the log has them) and their labels."""


def read_scalars(run: str | Path) -> dict[str, list[list[float]]]:
    """``{tag: [[step, value], ...]}`` of every scalar in ``run/tb`` (or ``run`` itself).

    Raises:
        FileNotFoundError: no TensorBoard event file under the run.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = Path(run)
    tb = run / "tb" if (run / "tb").is_dir() else run
    if not list(tb.glob("events.*")):
        raise FileNotFoundError(f"no TensorBoard event file in {tb}")
    acc = EventAccumulator(str(tb), size_guidance={"scalars": 0})
    acc.Reload()
    out: dict[str, list[list[float]]] = {}
    for tag in acc.Tags()["scalars"]:
        last: dict[int, float] = {}
        for e in acc.Scalars(tag):  # a resumed run may log a step twice: keep the last
            last[int(e.step)] = float(e.value)
        out[tag] = [[s, v] for s, v in sorted(last.items())]
    return out


def plot_curves(runs: dict[str, dict[str, list[list[float]]]], path: str | Path) -> Path:
    """One panel for the losses, one for the validation FDE against Const-Vel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_l, ax_f) = plt.subplots(1, 2, figsize=(11, 4))
    for name, sc in runs.items():
        label = Path(name).name
        for tag, title in CURVES:
            pts = sc.get(tag)
            if not pts:
                continue
            steps, vals = zip(*pts, strict=True)
            ax = ax_l if tag.endswith("total") else ax_f
            style = "--" if "cv_" in tag else "-"
            if tag == "train/total" and len(vals) > 50:  # smooth the noisy training loss
                w = max(1, len(vals) // 50)
                vals = [
                    sum(vals[max(0, i - w) : i + 1]) / len(vals[max(0, i - w) : i + 1])
                    for i in range(len(vals))
                ]
            ax.plot(steps, vals, style, label=f"{label}: {title}")
    ax_l.set_xlabel("step")
    ax_l.set_ylabel("loss")
    ax_l.set_yscale("log")
    ax_f.set_xlabel("step")
    ax_f.set_ylabel("FDE at 4 s (m)")
    for ax in (ax_l, ax_f):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
