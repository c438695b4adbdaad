from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
import torch

from drogon.batching import collate_scenes
from drogon.config import VARIANTS, make_config
from drogon.model import Drogon, goal_cell_labels, interpolation_matrix
from drogon.sampling import allot_counts

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def batch(scenes):
    return collate_scenes(scenes[:3], targets_only=True)


PLAIN = {"kinematic_context": False, "conv3d_time_stride": 1}  # the paper-literal decoder


@pytest.mark.parametrize("options", [PLAIN, {}], ids=["plain", "kinematic"])
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_shapes_of_every_variant(variant, options, batch):
    torch.manual_seed(0)
    cfg = make_config("small", variant, options)
    model = Drogon(cfg)
    out, terms = model(batch)
    a = int(batch.targets.sum())
    assert out["heat_logits"].shape == (a, cfg.delta_out, cfg.out_size_px, cfg.out_size_px)
    assert out["y_m"].shape == (a, cfg.delta_out, 2)
    expect = {"recon", "total", "coarse_ade_m"}
    if cfg.use_intention:
        expect |= {"intention", "kl", "kl_free_bits"}
        assert out["goal_logits"].shape == (a, cfg.num_goals)
    if cfg.use_penalty:
        expect |= {"penetration", "inconsistency", "dispersion"}
    assert set(terms) == expect
    assert all(bool(torch.isfinite(v)) for v in terms.values())
    terms["total"].backward()
    unused = [n for n, p in model.named_parameters() if p.grad is None]
    assert unused == []  # DDP needs every parameter in the graph
    pred = model.predict(batch, k=6, mode="prob")
    assert pred["trajectories_m"].shape == (a, 6, cfg.delta, 2)
    assert pred["intention"].shape == (a, cfg.num_goals)
    torch.testing.assert_close(pred["weights"].sum(-1), torch.ones(a))


def test_without_map_ignores_the_map(batch):
    torch.manual_seed(0)
    other = dataclasses.replace(batch, static_map=torch.rand_like(batch.static_map))
    wo = Drogon(make_config("small", "wo-map")).eval()
    assert not any("map_stem" in n for n, _ in wo.named_parameters())
    a = wo.predict(batch, mode="single")["trajectories_m"]
    torch.testing.assert_close(a, wo.predict(other, mode="single")["trajectories_m"])
    full = Drogon(make_config("small", "drogon")).eval()
    b = full.predict(batch, mode="single")["trajectories_m"]
    assert not torch.allclose(b, full.predict(other, mode="single")["trajectories_m"])


@pytest.mark.parametrize("options", [PLAIN, {}], ids=["plain", "kinematic"])
def test_stage1_shared_equals_per_agent(scenes, options):
    torch.manual_seed(0)
    model = Drogon(make_config("small", "drogon", options)).eval()
    scene = scenes[0]
    together = model.predict(collate_scenes([scene]), mode="single")["trajectories_m"]
    for k in range(scene.num_agents):
        one = scene.select_agents(slice(k, k + 1))
        alone = model.predict(collate_scenes([one]), mode="single")["trajectories_m"]
        torch.testing.assert_close(alone[0], together[k], atol=1e-4, rtol=1e-4)


def test_prob_k_allots_samples_by_intention(batch):
    torch.manual_seed(0)
    model = Drogon(make_config("small")).eval()
    probs = torch.tensor([0.45, 0.3, 0.15, 0.1, 0.0]) + 1e-12
    last = model.intent[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.log(probs))
    out = model.predict(batch, k=20, mode="prob")
    expect = allot_counts(probs[None], 20)[0]  # [9, 6, 3, 2, 0]
    assert expect.tolist() == [9, 6, 3, 2, 0]
    for goals in out["goals"]:
        assert torch.bincount(goals, minlength=5).tolist() == expect.tolist()
    torch.testing.assert_close(out["weights"][0, 0], torch.tensor(0.45 / 9), atol=1e-5, rtol=1e-4)
    best = model.predict(batch, k=20, mode="best")
    assert bool((best["goals"] == 0).all())
    # K samples differ (z ~ N(0, I)) in best mode, single mode is K identical copies
    single = model.predict(batch, k=3, mode="single")["trajectories_m"]
    torch.testing.assert_close(single[:, 0], single[:, 2])


@pytest.mark.parametrize("options", [PLAIN, {}], ids=["plain", "kinematic"])
def test_tiny_batch_overfits(tiny, options):
    cfg_fn, scene = tiny
    torch.manual_seed(0)
    batch = collate_scenes([scene(0), scene(1)], targets_only=True)
    model = Drogon(cfg_fn(**options))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    start = time.perf_counter()
    first = None
    for _ in range(100):
        _, terms = model(batch)
        opt.zero_grad()
        terms["total"].backward()
        opt.step()
        first = float(terms["total"].detach()) if first is None else first
    last = float(terms["total"].detach())
    assert last < 0.45 * first, (first, last)
    assert time.perf_counter() - start < 30.0


def test_goal_cell_labels_scene_and_agent_anchor():
    cfg = make_config("small", "drogon-e")  # 80 m extent, 16 m cells
    fut = torch.zeros(3, 4, 2)
    fut[0, -1] = torch.tensor([-39.0, 39.0])  # top-left -> 0
    fut[1, -1] = torch.tensor([0.0, 0.0])  # centre -> 12
    fut[2, 1] = torch.tensor([100.0, -100.0])  # clipped bottom-right, last valid is frame 1
    valid = torch.ones(3, 4, dtype=torch.bool)
    valid[2, 2:] = False
    last = torch.zeros(3, 2)
    assert goal_cell_labels(fut, valid, last, cfg).tolist() == [0, 12, 24]
    assert goal_cell_labels(fut, torch.zeros_like(valid), last, cfg).tolist() == [-1] * 3
    agent = dataclasses.replace(cfg, goal_anchor="agent", goal_cell_m=2.0)
    fut2 = torch.tensor([[[11.0, 10.5]]])  # displacement (1, 0.5) from (10, 10): col 3, row 2
    assert goal_cell_labels(
        fut2, torch.ones(1, 1, dtype=torch.bool), torch.tensor([[10.0, 10.0]]), agent
    ).tolist() == [13]


def test_interpolation_back_to_10hz():
    w = interpolation_matrix(10, 5)
    anchors = torch.tensor([[0.0, 0.0], [5.0, 0.0], [5.0, 10.0]])
    xy = w @ anchors
    np.testing.assert_allclose(xy[4].numpy(), [5.0, 0.0])
    np.testing.assert_allclose(xy[9].numpy(), [5.0, 10.0])
    np.testing.assert_allclose(xy[1].numpy(), [2.0, 0.0])
    np.testing.assert_allclose(interpolation_matrix(3, 1).numpy(), np.c_[np.zeros(3), np.eye(3)])


def test_fast_paths_equal_the_plain_ops():
    """Pointwise == 1x1 conv; the decoder's split context conv == conv over the concatenation."""
    import torch.nn as nn

    from drogon.model import Pointwise

    torch.manual_seed(0)
    pw = Pointwise(5, 7)
    conv = nn.Conv2d(5, 7, 1)
    with torch.no_grad():
        conv.weight.copy_(pw.weight[:, :, None, None])
        conv.bias.copy_(pw.bias)
    x = torch.randn(3, 5, 4, 4)
    torch.testing.assert_close(pw(x), conv(x))
    both = nn.Conv2d(5 + 3, 4, 3, padding=1)
    a_part, b_part = nn.Conv2d(5, 4, 3, padding=1), nn.Conv2d(3, 4, 3, padding=1, bias=False)
    with torch.no_grad():
        a_part.weight.copy_(both.weight[:, :5])
        a_part.bias.copy_(both.bias)
        b_part.weight.copy_(both.weight[:, 5:])
    y = torch.randn(3, 3, 4, 4)
    torch.testing.assert_close(
        both(torch.cat([x, y], 1)), a_part(x) + b_part(y), atol=1e-5, rtol=1e-5
    )


def test_paper_config_runs(scenes):
    torch.manual_seed(0)
    cfg = make_config("paper")
    model = Drogon(cfg)
    batch = collate_scenes(scenes[:1], targets_only=True)
    out, terms = model(batch)
    a = int(batch.targets.sum())
    assert out["heat_logits"].shape == (a, 40, 160, 160)
    assert bool(torch.isfinite(terms["total"]))
    pred = model.predict(batch, k=2, mode="best")
    assert pred["trajectories_m"].shape == (a, 2, 40, 2)
