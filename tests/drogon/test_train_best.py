"""The best-validation checkpoint and patience-based stopping of ``drogon.train``."""

from __future__ import annotations

import pytest
import torch

from drogon.checkpoint import load_model, load_state
from drogon.train import BEST_DIR, train

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tiny_data(tiny):
    _, scene = tiny
    return [scene(s, n_scenarios=4) for s in range(12)]


def test_best_checkpoint_is_the_lowest_validation_fde(tmp_path, tiny, tiny_data):
    cfg_fn, _ = tiny
    cfg = cfg_fn(split_fractions=(0.75, 0.25, 0.0), max_steps=6, eval_every=1, ckpt_every=2)
    out = train(cfg, tiny_data, tmp_path / "r", device="cpu", progress=False)
    best = load_state(tmp_path / "r" / "state.pt")["best"]
    assert best == {k: out["best"][k] for k in best}
    _, meta = load_model(tmp_path / "r" / BEST_DIR)
    assert meta["step"] == best["step"] >= 1
    assert meta[best["metric"]] == pytest.approx(best["fde_m"])
    assert "val/cv_fde_m_full" in out["validation"]


def test_patience_stops_a_run_that_stopped_improving_and_resume_keeps_it(tmp_path, tiny, tiny_data):
    cfg_fn, _ = tiny
    # lr 0: the validation error never improves after the first pass
    cfg = cfg_fn(
        split_fractions=(0.75, 0.25, 0.0),
        max_steps=50,
        eval_every=1,
        early_stop_patience=2,
        lr=0.0,
    )
    out = train(cfg, tiny_data, tmp_path / "p", device="cpu", progress=False)
    assert out["converged"] and out["finished"]
    assert out["step"] == 3  # best at step 1, then two passes without improvement
    again = train(cfg, tiny_data, tmp_path / "p", device="cpu", progress=False)
    assert again["converged"] and again["step"] == 3
