"""`drogon-sim train/evaluate --data ethucy:PATH`: per-fold training and evaluation.

The fold fixture is written here: scenes ``hotel`` and ``zara1``, each with
``train/val/test`` files of three pedestrians walking straight at constant speed
for 30 frames (11 protocol windows a file), so Const-Vel is exact (0 m).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from app.cli import main
from drogon.checkpoint import read_metadata

ETHUCY = Path(__file__).resolve().parents[3] / "shared" / "data" / "ethucy" / "datasets"

# tiny and fast: 2 steps of 2 windows
FAST = ["--set", "max_steps=2", "--set", "batch_size=2", "--set", "val_batches=1"]
FAST += ["--set", "warmup_steps=1", "--threads", "1", "--no-progress"]


def _write_file(path: Path, seed: int) -> None:
    rng = __import__("numpy").random.default_rng(seed)
    lines = []
    for ped in range(3):
        x0, y0 = rng.uniform(-5, 5, 2)
        vx, vy = rng.uniform(-0.5, 0.5, 2)  # metres per 0.4 s step
        for t in range(30):
            lines.append(f"{t * 10}\t{ped + 1}\t{x0 + vx * t:.4f}\t{y0 + vy * t:.4f}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(sorted(lines, key=lambda s: int(s.split()[0]))) + "\n")


@pytest.fixture(scope="module")
def folds(tmp_path_factory):
    """ETH/UCY layout plus one trained run per fold: (data root, runs folder)."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("ethucy") / "datasets"
    for j, scene in enumerate(("hotel", "zara1")):
        for k, split in enumerate(("train", "val", "test")):
            _write_file(root / scene / split / f"{scene}_{split}.txt", 10 * j + k)
    runs = root.parent / "runs"
    for scene in ("hotel", "zara1"):
        args = ["train", "--data", f"ethucy:{root}", "--scene", scene, "--variant", "drogon-e"]
        res = CliRunner().invoke(main, [*args, "--out", str(runs / scene), *FAST])
        assert res.exit_code == 0, res.output
    return root, runs


def test_train_fold_follows_the_data_layout(folds):
    root, runs = folds
    cfg, meta = read_metadata(runs / "zara1")
    assert (cfg.tau, cfg.delta, cfg.dt_s) == (8, 12, 0.4)
    assert (cfg.grid_size_px, cfg.grid_res_m, cfg.extent_m) == (160, 0.25, 40.0)
    assert (cfg.variant, cfg.num_goals, cfg.goal_anchor, cfg.goal_cell_m) == (
        "drogon-e",
        25,
        "agent",
        2.0,
    )
    assert meta["config"]["run"]["max_steps"] == 2 and meta["step"] == 2
    assert meta["data"] == f"ethucy:{root}#zara1"
    assert (meta["num_train_samples"], meta["num_val_samples"]) == (11, 11)
    splits = json.loads((runs / "zara1" / "splits.json").read_text())
    assert splits == {"test": [], "train": ["train/zara1_train.txt"], "val": ["val/zara1_val.txt"]}


def test_evaluate_each_scene_with_its_fold(folds):
    root, runs = folds
    out = root.parent / "eval.json"
    args = ["evaluate", "--data", f"ethucy:{root}", "--ckpt", str(runs), "--json", str(out)]
    res = CliRunner().invoke(main, [*args, "--threads", "1"])
    assert res.exit_code == 0, res.output
    assert "DROGON-E Prob-20" in res.output and "average" in res.output
    doc = json.loads(out.read_text())
    assert doc["checkpoints"] == {
        "hotel": str(runs / "hotel" / "model.safetensors"),
        "zara1": str(runs / "zara1" / "model.safetensors"),
    }
    cv = doc["columns"]["Const-Vel"]
    assert [r["scene"] for r in cv] == ["hotel", "zara1", "average"]
    assert all(r["ade_m"] < 2e-3 and r["fde_m"] < 2e-3 for r in cv)  # 4-decimal files
    model = doc["columns"]["DROGON-E Prob-20"]
    assert [(r["scene"], r["num_peds"], r["num_windows"]) for r in model] == [
        ("hotel", 33, 11),
        ("zara1", 33, 11),
        ("average", 66, 22),
    ]
    assert all(0 < r["ade_m"] < 40 for r in model)
    # SCENE=CKPT entries give the same numbers as the folder
    pairs = ["--ckpt", f"hotel={runs / 'hotel'}", "--ckpt", f"zara1={runs / 'zara1'}"]
    res2 = CliRunner().invoke(
        main, ["evaluate", "--data", f"ethucy:{root}", *pairs, "--threads", "1"]
    )
    assert res2.exit_code == 0, res2.output

    def avg(text):
        return [ln for ln in text.splitlines() if ln.startswith("average")]

    assert avg(res2.output) == avg(res.output) and len(avg(res.output)) == 1
    # a goal temperature: its own column name, recorded in the JSON; refused when not > 0
    out_t = root.parent / "eval_t.json"
    res3 = CliRunner().invoke(
        main, [*args[:-1], str(out_t), "--threads", "1", "--goal-temperature", "4"]
    )
    assert res3.exit_code == 0, res3.output
    doc_t = json.loads(out_t.read_text())
    assert doc_t["goal_temperature"] == 4.0 and doc["goal_temperature"] == 1.0
    assert [r["num_peds"] for r in doc_t["columns"]["DROGON-E Prob-20 (T = 4)"]] == [33, 33, 66]
    res4 = CliRunner().invoke(main, [*args, "--goal-temperature", "0"])
    assert res4.exit_code == 2 and "Invalid value for '--goal-temperature'" in res4.output
    # a latent scale as well: both in the column name and the JSON; refused when not > 0
    res5 = CliRunner().invoke(
        main,
        [*args[:-1], str(out_t), "--threads", "1", "--goal-temperature", "4",
         "--latent-scale", "3"],
    )  # fmt: skip
    assert res5.exit_code == 0, res5.output
    doc_s = json.loads(out_t.read_text())
    assert doc_s["latent_scale"] == 3.0 and doc_t["latent_scale"] == 1.0
    col = doc_s["columns"]["DROGON-E Prob-20 (T = 4, z scale 3)"]
    assert [r["num_peds"] for r in col] == [33, 33, 66]
    res6 = CliRunner().invoke(main, [*args, "--latent-scale", "-1"])
    assert res6.exit_code == 2 and "Invalid value for '--latent-scale'" in res6.output


def test_evaluate_refuses_a_checkpoint_on_its_training_scenes(folds):
    root, runs = folds
    args = ["evaluate", "--data", f"ethucy:{root}", "--ckpt", f"hotel={runs / 'zara1'}"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2
    assert "leaves zara1 out" in res.output and "hotel is in its training data" in res.output
    res = CliRunner().invoke(
        main, ["evaluate", "--data", f"ethucy:{root}", "--ckpt", str(runs), "--scene", "eth"]
    )
    assert res.exit_code == 2 and "no checkpoint for scene(s) ['eth']" in res.output


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--set", "tau=10"], "tau=10 (the samples have 8)"),
        (["--set", "grid_res_m=0.5"], "grid_res_m=0.5 (the samples have 0.25)"),
        (["--set", "dt_s=0.1"], "dt_s=0.1 (the samples have 0.4)"),
        (["--variant", "drogon"], "use --variant drogon-e"),
        (["--set", "goal_anchor=scene"], "goal_anchor='scene'"),
    ],
)
def test_train_rejects_a_config_that_does_not_fit(folds, tmp_path, extra, needle):
    root, _ = folds
    args = ["train", "--data", f"ethucy:{root}", "--scene", "zara1", "--out", str(tmp_path / "r")]
    if "--variant" not in extra:
        args += ["--variant", "drogon-e"]
    res = CliRunner().invoke(main, [*args, *extra])
    assert res.exit_code == 2, res.output
    assert needle in res.output
    assert not (tmp_path / "r").exists()


def test_train_needs_a_known_scene(folds, tmp_path):
    root, _ = folds
    base = ["train", "--data", f"ethucy:{root}", "--variant", "drogon-e", "--out", str(tmp_path)]
    res = CliRunner().invoke(main, base)
    assert res.exit_code == 2 and "needs --scene NAME" in res.output
    res = CliRunner().invoke(main, [*base, "--scene", "atlantis"])
    assert res.exit_code == 2 and "unknown ETH/UCY scene 'atlantis'" in res.output


@pytest.mark.skipif(not ETHUCY.is_dir(), reason="ETH/UCY data not beside the checkout")
def test_const_vel_zara1_table(tmp_path):
    out = tmp_path / "r.json"
    res = CliRunner().invoke(
        main,
        [
            "evaluate",
            "--predictor",
            "const-vel",
            "--data",
            f"ethucy:{ETHUCY}",
            "--scene",
            "zara1",
            "--json",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "zara1" in res.output and "0.431 / 0.960" in res.output
    rows = json.loads(out.read_text())["columns"]["Const-Vel"]
    assert rows[0]["scene"] == "zara1" and abs(rows[0]["ade_m"] - 0.431) < 1e-3


def test_unknown_scene_is_a_usage_error(tmp_path):
    res = CliRunner().invoke(
        main,
        [
            "evaluate",
            "--predictor",
            "const-vel",
            "--data",
            f"ethucy:{tmp_path}",
            "--scene",
            "atlantis",
        ],
    )
    assert res.exit_code == 2 and "unknown ETH/UCY scene" in res.output


def test_sampling_settings_are_picked_on_the_validation_splits(folds, tmp_path):
    from tests.conftest import load_bench_script

    sw = load_bench_script("sampling_sweep")
    root, runs = folds
    out = tmp_path / "t.json"
    args = ["--ckpt", str(runs), "--data", str(root), "--temperatures", "1,4", "--every", "1"]
    assert sw.main([*args, "--scales", "1,2", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    settings = [(c["goal_temperature"], c["latent_scale"]) for c in doc["grid"]]
    assert settings == [(1.0, 1.0), (1.0, 2.0), (4.0, 1.0), (4.0, 2.0)]
    assert doc["steps"] == {"hotel": 2, "zara1": 2}  # FAST trains 2 steps
    for cell in doc["grid"]:  # every fold on its validation file (11 windows)
        assert [(r["fold"], r["num_peds"]) for r in cell["folds"]] == [("hotel", 33), ("zara1", 33)]
        assert cell["mean_fde_m"] == pytest.approx(sum(r["fde_m"] for r in cell["folds"]) / 2)
    best = min(doc["grid"], key=lambda c: c["mean_fde_m"])
    assert doc["picked"] == {k: best[k] for k in ("goal_temperature", "latent_scale")}
    # the lowest mean minFDE wins; ties go to the paper's side: smaller T, then smaller s
    cell = lambda t, s, m: {"goal_temperature": t, "latent_scale": s, "mean_fde_m": m}  # noqa: E731
    grid = [cell(1, 1, 0.9), cell(4, 1, 0.7), cell(4, 2, 0.8)]
    assert sw.pick(grid) == {"goal_temperature": 4, "latent_scale": 1}
    assert sw.pick([cell(2, 1, 0.5), cell(1, 3, 0.5), cell(1, 2, 0.5)]) == {
        "goal_temperature": 1, "latent_scale": 2,
    }  # fmt: skip
    for bad in (["--temperatures", "0,2"], ["--scales", "1,x"], ["--scales", "-1"]):
        with pytest.raises(SystemExit):
            sw.main([*args[:4], *bad, "--json", str(out)])
    with pytest.raises(ValueError, match="--scales '1,inf': expected positive numbers"):
        sw.parse_values("1,inf", "--scales")


def test_samples_figure_with_sampling_settings(folds, tmp_path):
    from click.testing import CliRunner as Runner

    from tests.conftest import load_bench_script

    fig = load_bench_script("ethucy_figure")
    root, runs = folds
    out = tmp_path / "fig.png"
    res = Runner().invoke(
        fig.main,
        ["--data", str(root), "--ckpt", str(runs), "--out", str(out), "--goal-temperature", "4",
         "--latent-scale", "2"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = Runner().invoke(
        fig.main,
        ["--data", str(root), "--ckpt", str(runs), "--out", str(out), "--goal-temperature", "0"],
    )
    assert bad.exit_code == 2 and "--goal-temperature" in bad.output
