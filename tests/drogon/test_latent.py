"""Latent diagnostics (KL per dimension, sample spread) and learning curves."""

from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner

from app.cli import main
from drogon.checkpoint import save_model
from drogon.config import make_config
from drogon.latent import latent_report
from drogon.model import Drogon
from drogon.samples import write_npz_dataset
from drogon.train import train

torch.set_num_threads(1)


def test_latent_report_sees_a_latent_the_decoder_uses_and_one_it_ignores(scenes):
    torch.manual_seed(0)
    model = Drogon(make_config("small").model).eval()
    rep = latent_report(model, scenes[:4], k=8)
    assert len(rep["kl_per_dim_nats"]) == model.cfg.z_dim
    assert all(v >= 0 for v in rep["kl_per_dim_nats"]) and rep["num_agents"] > 0
    used = rep["spread_m"]["4.0"]
    # a decoder that ignores z (its z mask zeroed): no spread, best-of-K == single
    with torch.no_grad():
        model.f_mask.weight.zero_()
        model.f_mask.bias.zero_()
    dead = latent_report(model, scenes[:4], k=8)
    assert dead["spread_m"]["4.0"] == pytest.approx(0.0, abs=1e-6)
    assert dead["best_of_k_gain"]["4.0"] == pytest.approx(1.0, abs=1e-6)
    assert used >= dead["spread_m"]["4.0"]


def test_latent_refuses_a_model_without_cvae(scenes):
    with pytest.raises(ValueError, match="no CVAE"):
        latent_report(Drogon(make_config("small", "wo-intention").model), scenes[:1])


def test_latent_and_curve_commands_write_json_and_png(tmp_path, tiny, scene_factory):
    cfg_fn, tiny_scene = tiny
    data = write_npz_dataset(tmp_path / "d", [scene_factory(s) for s in range(2)])
    ckpt = save_model(tmp_path / "m.safetensors", Drogon(make_config("small").model), {"step": 0})
    r = CliRunner().invoke(
        main,
        [
            "latent",
            "--ckpt",
            str(ckpt),
            "--data",
            str(data),
            "--k",
            "4",
            "--json",
            str(tmp_path / "l.json"),
            "--png",
            str(tmp_path / "l.png"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "KL per latent dimension" in r.output
    assert len(json.loads((tmp_path / "l.json").read_text())["kl_per_dim_nats"]) == 16
    assert (tmp_path / "l.png").stat().st_size > 1000
    cfg = cfg_fn(split_fractions=(0.75, 0.25, 0.0), max_steps=3, eval_every=1)
    train(cfg, [tiny_scene(s, n_scenarios=4) for s in range(8)], tmp_path / "run", progress=False)
    r = CliRunner().invoke(
        main,
        [
            "curve",
            str(tmp_path / "run"),
            "--png",
            str(tmp_path / "c.png"),
            "--json",
            str(tmp_path / "c.json"),
        ],
    )
    assert r.exit_code == 0, r.output
    curves = json.loads((tmp_path / "c.json").read_text())[str(tmp_path / "run")]
    assert [s for s, _ in curves["train/total"]] == [1, 2, 3]
    assert "val/cv_fde_m_full" in curves
    assert (tmp_path / "c.png").stat().st_size > 1000
