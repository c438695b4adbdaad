from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from app.cli import main
from drogon.checkpoint import load_model, save_model
from drogon.config import make_config
from drogon.model import Drogon
from drogon.samples import write_npz_dataset

torch.set_num_threads(1)
HORIZONS = ["1.0", "2.0", "3.0", "4.0"]
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def npz_data(tmp_path_factory, scene_factory):
    root = tmp_path_factory.mktemp("npz")
    return write_npz_dataset(root, [scene_factory(s) for s in range(4)])


def test_evaluate_prints_both_tables_and_writes_the_json_layout(tmp_path, npz_data):
    torch.manual_seed(0)
    ckpt = save_model(
        tmp_path / "model.safetensors", Drogon(make_config("small").model), {"step": 0}
    )
    out = tmp_path / "res" / "eval.json"
    r = CliRunner().invoke(
        main,
        [
            "evaluate",
            "--ckpt",
            str(ckpt),
            "--data",
            str(npz_data),
            "--split",
            "all",
            "--json",
            str(out),
            "--threads",
            "1",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "| Single-modal | 1.0 s | 2.0 s | 3.0 s | 4.0 s |" in r.output
    assert "| Multi-modal (best of 20) |" in r.output
    res = json.loads(out.read_text())
    assert set(res) == {"Const-Vel", "DROGON", "DROGON-Best-20", "DROGON-Prob-20", "DROGON-Mean-20"}
    for name, entry in res.items():
        assert sorted(entry["ade_m"]) == HORIZONS and sorted(entry["fde_m"]) == HORIZONS
        assert all(isinstance(v, float) for v in entry["ade_m"].values()), name
    assert res["Const-Vel"]["tables"] == ["single", "multi"] and res["Const-Vel"]["k"] == 1
    assert {e["agents"] for e in res.values()} == {"in-grid"}
    assert res["DROGON-Prob-20"]["tables"] == ["multi"] and res["DROGON-Prob-20"]["k"] == 20
    assert 0.0 <= res["DROGON"]["intention_accuracy"] <= 1.0
    assert res["Const-Vel"]["intention_map"] is None
    # best-of-20 can only be as good or better than the first sample's error
    assert res["DROGON-Best-20"]["ade_m"]["4.0"] <= res["DROGON"]["ade_m"]["4.0"] + 1e-6


def test_evaluate_const_vel_alone(npz_data):
    r = CliRunner().invoke(
        main, ["evaluate", "--predictor", "const-vel", "--data", str(npz_data), "--split", "all"]
    )
    assert r.exit_code == 0, r.output
    assert "| Const-Vel |" in r.output and "DROGON" not in r.output


def test_cli_errors_are_messages_not_tracebacks(tmp_path, npz_data):
    r = CliRunner().invoke(
        main, ["train", "--data", str(npz_data), "--out", str(tmp_path / "x"), "--set", "bogus=1"]
    )
    assert r.exit_code == 2 and "--set: unknown config key(s) ['bogus']; known: [" in r.output
    r = CliRunner().invoke(
        main, ["evaluate", "--predictor", "const-vel", "--data", str(tmp_path / "nowhere")]
    )
    assert r.exit_code == 2 and "does not exist" in r.output
    r = CliRunner().invoke(main, ["evaluate", "--data", str(npz_data)])
    assert r.exit_code == 2 and "--ckpt" in r.output


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_ddp_two_cpu_processes(tmp_path, tiny):
    """torchrun with two gloo processes trains one model; the step count is shared."""
    cfg_fn, scene = tiny
    data = write_npz_dataset(tmp_path / "data", [scene(s, n_scenarios=4) for s in range(12)])
    sets = []
    for k, v in {
        **cfg_fn().flat(),
        "max_steps": 4,
        "ckpt_every": 2,
        "split_fractions": [1.0, 0.0, 0.0],
    }.items():
        if k not in ("name", "variant"):
            sets += ["--set", f"{k}={json.dumps(v)}"]
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc-per-node=2",
        f"--master-port={_free_port()}",
        "-m",
        "app.cli",
        "train",
        "--data",
        str(data),
        "--out",
        str(tmp_path / "run"),
        "--device",
        "cpu",
        "--threads",
        "1",
        "--no-progress",
        *sets,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    model, meta = load_model(tmp_path / "run")
    assert meta["world_size"] == 2 and meta["step"] == 4
    assert sum(p.numel() for p in model.parameters()) > 0
