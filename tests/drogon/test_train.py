from __future__ import annotations

import json

import pytest
import torch

from drogon.checkpoint import load_model, load_state
from drogon.train import EpochBatchSampler, TrainError, train

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tiny_data(tiny):
    _, scene = tiny
    return [scene(s, n_scenarios=4) for s in range(12)]


def test_sampler_resumes_the_same_order_and_shards_ranks():
    full = list(EpochBatchSampler(10, 3, seed=5, start_step=0, stop_step=7))
    assert len(full) == 7 and all(len(b) == 3 for b in full)
    assert list(EpochBatchSampler(10, 3, seed=5, start_step=4, stop_step=7)) == full[4:]
    r0 = list(EpochBatchSampler(10, 2, seed=1, start_step=0, stop_step=2, rank=0, world=2))
    r1 = list(EpochBatchSampler(10, 2, seed=1, start_step=0, stop_step=2, rank=1, world=2))
    assert not set(sum(r0, [])) & set(sum(r1, []))


def test_resume_continues_the_step_count_and_matches_one_run(tmp_path, tiny, tiny_data):
    cfg_fn, _ = tiny
    cfg = cfg_fn(split_fractions=(0.75, 0.25, 0.0), ckpt_every=2, max_steps=6, eval_every=2)
    # a session that ends after 3 steps (as if killed after its last checkpoint)
    a = train(cfg, tiny_data, tmp_path / "a", device="cpu", progress=False, stop_after_steps=3)
    assert (a["step"], a["finished"]) == (3, False)
    assert load_state(tmp_path / "a" / "state.pt")["step"] == 3
    b = train(cfg, tiny_data, tmp_path / "a", device="cpu", progress=False)
    assert (b["step"], b["finished"]) == (6, True)
    train(cfg, tiny_data, tmp_path / "c", device="cpu", progress=False)
    wa, _ = load_model(tmp_path / "a")
    wc, meta = load_model(tmp_path / "c")
    assert meta["step"] == 6 and meta["num_train_samples"] > 0
    for (name, p), q in zip(wa.state_dict().items(), wc.state_dict().values(), strict=True):
        torch.testing.assert_close(p, q, msg=name, atol=1e-6, rtol=1e-5)
    assert list((tmp_path / "a" / "tb").glob("events.*"))
    splits = json.loads((tmp_path / "a" / "splits.json").read_text())
    assert not set(splits["train"]) & set(splits["val"])
    assert "val/ade_m_full" in b["validation"]


def test_resume_refuses_another_config(tmp_path, tiny, tiny_data):
    cfg_fn, _ = tiny
    train(
        cfg_fn(max_steps=1, split_fractions=(1.0, 0.0, 0.0)),
        tiny_data,
        tmp_path / "r",
        device="cpu",
        progress=False,
    )
    with pytest.raises(TrainError, match="lr: 0.002 -> 0.1"):
        train(
            cfg_fn(max_steps=2, lr=0.1, split_fractions=(1.0, 0.0, 0.0)),
            tiny_data,
            tmp_path / "r",
            device="cpu",
            progress=False,
        )


def test_empty_train_split_is_an_error(tmp_path, tiny, tiny_data):
    cfg_fn, _ = tiny
    with pytest.raises(TrainError, match="train split is empty"):
        train(
            cfg_fn(split_fractions=(0.0, 0.0, 1.0)),
            tiny_data,
            tmp_path / "e",
            device="cpu",
            progress=False,
        )


def test_init_from_starts_a_new_run_from_weights(tmp_path, tiny, tiny_data):
    from drogon.checkpoint import save_model
    from drogon.model import Drogon

    cfg_fn, _ = tiny
    torch.manual_seed(123)
    src = Drogon(cfg_fn().model)
    path = save_model(tmp_path / "src.safetensors", src)
    cfg = cfg_fn(max_steps=1, lr=0.0, split_fractions=(1.0, 0.0, 0.0))
    train(cfg, tiny_data, tmp_path / "ft", device="cpu", progress=False, init_from=path)
    tuned, meta = load_model(tmp_path / "ft")
    assert meta["init_from"] == str(path)
    for (name, p), q in zip(src.state_dict().items(), tuned.state_dict().values(), strict=True):
        torch.testing.assert_close(p, q, msg=name)  # lr = 0: the weights are the source's
    other = save_model(tmp_path / "other.safetensors", Drogon(cfg_fn(d=8).model))
    with pytest.raises(TrainError, match="architecture differs"):
        train(cfg, tiny_data, tmp_path / "ft2", device="cpu", progress=False, init_from=other)
