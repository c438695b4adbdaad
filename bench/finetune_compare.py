"""The value of pretraining: pretrain + finetune vs training from scratch on a held-out family.

The target domain is the ``all_way_stop`` junction family, which pretraining never
sees, exported in the H3D layout and read back through the H3D reader:

1. ``target``: sample scenario specs (seed 1, names ``aws-NNNN``), keep the first
   8 whose control kind is ``all_way_stop``, build them, split them by
   intersection (4 train, 4 test), generate each half with the recording settings
   of ``data/synth48`` and export it with ``drogon-sim export --format h3d`` to
   ``data/target_aws_h3d/{train,test}``.
2. ``pretrain``: ``small`` with the shipped settings on ``data/synth48`` minus its
   ``all_way_stop`` scenarios (``--set exclude_controls=all_way_stop``).
3. ``finetune``: ``drogon-sim finetune`` from that checkpoint on the target train
   intersections; ``scratch``: the same config from random weights, same steps.
4. ``evaluate``: ``drogon-sim evaluate`` of both, the pretrained model zero-shot and
   Const-Vel on the target test intersections; ``table``: the comparison as
   ``bench/results/finetune_compare.{json,md}``.

Every stage is resumable (run the same command again after a kill) and skipped
once its output is complete. All of it is CPU-heavy: run it through the queue lock,
e.g. ``flock runs/cpu.lock .venv/bin/python bench/finetune_compare.py``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = [str(ROOT / ".venv" / "bin" / "drogon-sim")]
WORK = ROOT / "runs" / "ft_aws"
TARGET = ROOT / "data" / "target_aws_h3d"
PRETRAIN = ROOT / "runs" / "ft-pretrain-noaws"
FINETUNE = ROOT / "runs" / "ft-aws-finetune"
FROZEN = ROOT / "runs" / "ft-aws-finetune-frozen"
SCRATCH = ROOT / "runs" / "ft-aws-scratch"
RESULTS = ROOT / "bench" / "results"
STAGES = ("target", "pretrain", "finetune", "scratch", "frozen", "evaluate", "table")
SHIPPED = ["--set", "kinematic_context=true", "--set", "conv3d_time_stride=2"]

log = logging.getLogger("finetune_compare")


def _repo_relative(spec: str | None) -> str | None:
    """``kind:/abs/repo/path`` -> ``kind:path``: results JSON must not depend on where the repo lies."""
    if spec is None:
        return None
    return str(spec).replace(str(ROOT) + "/", "")


def run(cmd: list[str], logfile: Path, time_limit_s: float | None = None) -> None:
    """Run a command with its output in ``logfile``; raise on failure.

    With ``time_limit_s`` the command gets SIGINT when the time is up (training then
    saves a checkpoint and stops; the same command later resumes it).
    """
    logfile.parent.mkdir(parents=True, exist_ok=True)
    log.info("$ %s  (log %s)", " ".join(cmd), logfile)
    t0 = time.perf_counter()
    with logfile.open("a") as f:
        # a background job inherits an ignored SIGINT: restore it so training can save
        proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdout=f,
            stderr=subprocess.STDOUT,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        try:
            rc = proc.wait(timeout=time_limit_s)
        except subprocess.TimeoutExpired:
            log.warning("time is up after %.0f s: interrupting (resumable)", time_limit_s)
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=120)
            except subprocess.TimeoutExpired:  # the last periodic checkpoint remains
                proc.terminate()
                proc.wait()
            return
    if rc:
        raise SystemExit(f"command failed (rc {rc}), see {logfile}: {' '.join(cmd)}")
    log.info("done in %.0f s", time.perf_counter() - t0)


def target_specs(n: int = 8, seed: int = 1, pool: int = 200) -> list:
    """The first ``n`` sampled specs (seed ``seed``) whose control is all_way_stop."""
    from scenarios.sampler import sample_specs

    specs = [s for s in sample_specs(pool, seed, prefix="aws") if s.control.kind == "all_way_stop"]
    if len(specs) < n:
        raise SystemExit(f"only {len(specs)} all_way_stop specs among {pool}; raise the pool")
    return specs[:n]


def stage_target(args: argparse.Namespace) -> None:
    from scenarios.build import build

    specs = target_specs(args.target_scenarios)
    halves = {"train": specs[0::2], "test": specs[1::2]}
    synth = json.loads((ROOT / "data" / "synth48" / "dataset.json").read_text())["config"]
    for half, chosen in halves.items():
        scen_root = WORK / "scenarios" / half
        for s in chosen:
            if not (scen_root / s.name / "scenario.json").is_file():
                build(s, scen_root / s.name, overwrite=True)
        log.info("%s intersections: %s", half, [s.name for s in chosen])
        gen = WORK / f"gen_{half}"
        cfg_file = WORK / "generate_config.json"
        cfg_file.write_text(json.dumps(synth, indent=1))
        cmd = [*CLI, "generate", "--scenarios", str(scen_root), "--episodes", str(len(chosen))]
        cmd += ["--out", str(gen), "--seed", "1", "--workers", "2", "--config", str(cfg_file)]
        if not (gen / "index.json").is_file():
            run(cmd, WORK / f"generate_{half}.log")
        out = TARGET / half
        if not out.is_dir():
            tmp = TARGET / f".{half}.partial"
            shutil.rmtree(tmp, ignore_errors=True)
            cmd = [*CLI, "export", str(gen), "--format", "h3d", "--out", str(tmp)]
            run([*cmd, "--max-frames", str(args.max_frames)], WORK / f"export_{half}.log")
            os.replace(tmp, out)


def stage_pretrain(args: argparse.Namespace) -> None:
    cmd = [*CLI, "-v", "train", "--data", "data/synth48", "--config", "small"]
    cmd += ["--out", str(PRETRAIN), "--threads", "2", "--no-progress"]
    cmd += ["--set", f"max_steps={args.pretrain_steps}", "--set", "ckpt_every=100", *SHIPPED]
    limit = None
    if args.deadline_utc:
        # leave time for the finetune, scratch and evaluate stages after it
        hh, mm = (int(x) for x in args.deadline_utc.split(":"))
        now = datetime.now(timezone.utc)
        end = now.replace(hour=hh, minute=mm, second=0, microsecond=0)
        limit = max((end - now).total_seconds() - 60 * args.reserve_min, 60.0)
        log.info("pretraining gets at most %.0f s (deadline %s UTC)", limit, args.deadline_utc)
    cmd += ["--set", "exclude_controls=all_way_stop"]
    run(cmd, ROOT / "runs" / "ft_pretrain_noaws.log", limit)


def _target_train_sets(steps: int) -> list[str]:
    # every target-train intersection trains (the test intersections are a folder apart)
    return ["--set", f"max_steps={steps}", "--set", "split_fractions=[1,0,0]"]


def stage_finetune(args: argparse.Namespace, out: Path = FINETUNE, freeze: str = "") -> None:
    cmd = [*CLI, "-v", "finetune", "--from", str(PRETRAIN), "--data", f"h3d:{TARGET / 'train'}"]
    cmd += ["--out", str(out), "--threads", "2", "--no-progress", "--lr", str(args.finetune_lr)]
    cmd += ["--warmup-steps", "20", "--schedule", "cosine", *_target_train_sets(args.steps)]
    cmd += ["--set", "ckpt_every=100"]
    if freeze:
        cmd += ["--freeze", freeze]
    from drogon.checkpoint import read_metadata

    # a finetuning run from an earlier (cut short) pretraining is redone from the new one
    step = read_metadata(PRETRAIN)[1].get("step")
    marker = out / "pretrain_step.json"
    if out.is_dir() and (not marker.is_file() or json.loads(marker.read_text()) != step):
        log.info("%s was finetuned from another pretraining step: redoing it", out)
        shutil.rmtree(out)
    run(cmd, ROOT / "runs" / f"{out.name}.log")
    marker.write_text(json.dumps(step))


def stage_scratch(args: argparse.Namespace) -> None:
    cmd = [*CLI, "-v", "train", "--data", f"h3d:{TARGET / 'train'}", "--config", "small"]
    cmd += ["--out", str(SCRATCH), "--threads", "2", "--no-progress", *SHIPPED]
    cmd += [*_target_train_sets(args.steps), "--set", "ckpt_every=100"]
    run(cmd, ROOT / "runs" / f"{SCRATCH.name}.log")


def stage_frozen(args: argparse.Namespace) -> None:
    stage_finetune(args, FROZEN, freeze="relational")


def _ckpts() -> list[tuple[str, Path]]:
    rows = [("finetune", FINETUNE), ("scratch", SCRATCH), ("zero-shot", PRETRAIN)]
    if (FROZEN / "model.safetensors").is_file():
        rows.insert(1, ("finetune-frozen", FROZEN))
    return rows


def stage_evaluate(args: argparse.Namespace) -> None:
    cmd = [*CLI, "evaluate", "--data", f"h3d:{TARGET / 'test'}", "--split", "all"]
    cmd += ["--split-seed", "0", "--threads", "2", "--json", str(WORK / "evaluate.json")]
    for _, path in _ckpts():
        cmd += ["--ckpt", str(path)]
    run(cmd, WORK / "evaluate.log")


def stage_table(args: argparse.Namespace) -> None:
    """Rename evaluate's rows after the runs and write the JSON and Markdown table."""
    raw = json.loads((WORK / "evaluate.json").read_text())
    names = {"Const-Vel": "Const-Vel"}
    for i, (label, path) in enumerate(_ckpts()):
        base = "DROGON" if i == 0 else f"DROGON ({path.name})"
        for suffix in ("", f"-Best-{args.k}", f"-Prob-{args.k}"):
            names[base + suffix] = f"{label}{suffix}"
    rows = {names.get(k, k): v for k, v in raw.items()}
    meta = {}
    for label, path in _ckpts():
        from drogon.checkpoint import read_metadata

        _, m = read_metadata(path)
        run = m.get("config", {})
        meta[label] = {
            "run": str(path.relative_to(ROOT)),
            "step": m.get("step"),
            "init_from": m.get("init_from"),
            "frozen": m.get("frozen", []),
            "train_samples": m.get("num_train_samples"),
            "data": _repo_relative(m.get("data")),
            "lr": run.get("train", {}).get("lr"),
            "exclude_controls": list(run.get("data", {}).get("exclude_controls", [])),
        }
    out = {"target": "all_way_stop (held out of pretraining)", "runs": meta, "results": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "finetune_compare.json").write_text(json.dumps(out, indent=1, sort_keys=True))
    (RESULTS / "finetune_compare.md").write_text(markdown(out, args.k))
    print(markdown(out, args.k))


def markdown(out: dict, k: int) -> str:
    hs = ("1.0", "2.0", "3.0", "4.0")
    lines = [
        "| Method | " + " | ".join(f"ADE/FDE {h} s" for h in hs) + " | Intention acc. (%) |",
        "|---" * (len(hs) + 2) + "|",
    ]
    order = ["Const-Vel"] + [
        f"{label}{s}" for label, _ in _ckpts() for s in ("", f"-Best-{k}", f"-Prob-{k}")
    ]
    for name in order:
        e = out["results"].get(name)
        if e is None:
            continue
        cells = [f"{e['ade_m'][h]:.2f} / {e['fde_m'][h]:.2f}" for h in hs]
        acc = e.get("intention_accuracy")
        lines.append(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {'-' if acc is None else f'{100 * acc:.1f}'} |"
        )
    first = next(iter(out["results"].values()))
    n = first["num_agents"].get("4.0", 0)
    lines += ["", f"ADE / FDE in metres on the target test intersections; {n} agents at 4 s.", ""]
    lines += ["| Run | Trained on | Start | Frozen | Steps | Train samples | Peak lr |"]
    lines += ["|---" * 7 + "|"]
    for label, m in out["runs"].items():
        start = "random" if not m["init_from"] else Path(m["init_from"]).name
        frozen = ", ".join(m["frozen"]) or "-"
        data = str(m["data"])
        if m["exclude_controls"]:
            data += " minus " + ", ".join(m["exclude_controls"])
        row = [label, data, start, frozen, m["step"], m["train_samples"], m["lr"]]
        lines.append("| " + " | ".join(str(c) for c in row) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stages", default=",".join(s for s in STAGES if s != "frozen"))
    p.add_argument("--pretrain-steps", type=int, default=2400)
    p.add_argument("--steps", type=int, default=600, help="finetune and scratch steps")
    p.add_argument("--finetune-lr", type=float, default=5e-4)
    p.add_argument("--target-scenarios", type=int, default=8)
    p.add_argument("--max-frames", type=int, default=120, help="exported frames per drive")
    p.add_argument("--k", type=int, default=20)
    p.add_argument(
        "--deadline-utc",
        default=None,
        help="HH:MM: cut pretraining short so the later stages end by then (the table "
        "then shows the pretraining step reached)",
    )
    p.add_argument("--reserve-min", type=float, default=14.0, help="minutes kept for the rest")
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    sys.path.insert(0, str(ROOT))
    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    bad = sorted(set(stages) - set(STAGES))
    if bad:
        raise SystemExit(f"unknown stage(s) {bad}; known: {list(STAGES)}")
    for s in stages:
        log.info("stage %s", s)
        globals()[f"stage_{s}"](args)


if __name__ == "__main__":
    main()
