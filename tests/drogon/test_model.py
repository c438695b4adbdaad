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


PLAIN = {
    "kinematic_context": False,
    "conv3d_time_stride": 1,
    "offset_head": False,
    "anchor_head": False,
}  # the paper-literal decoder
KINEMATIC = {"offset_head": False, "anchor_head": False}  # kinematic context, parabola read-out


@pytest.mark.parametrize(
    "options", [PLAIN, KINEMATIC, {}], ids=["plain", "kinematic", "kinematic-offset"]
)
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_shapes_of_every_variant(variant, options, batch):
    torch.manual_seed(0)
    run = make_config("small", variant, options)
    cfg = run.model
    model = Drogon(cfg, run.loss)
    out, terms = model(batch)
    a = int(batch.targets.sum())
    assert out["heat_logits"].shape == (a, cfg.delta_out, cfg.out_size_px, cfg.out_size_px)
    assert out["y_m"].shape == (a, cfg.delta_out, 2)
    expect = {"recon", "total", "coarse_ade_m"}
    if cfg.use_intention:
        expect |= {"intention", "kl", "kl_free_bits"}
        assert out["goal_logits"].shape == (a, cfg.num_goals)
    if run.loss.use_penalty:
        expect |= {"penetration", "inconsistency", "dispersion"}
    if cfg.offset_head:
        expect.add("offset")
    assert set(terms) == expect
    assert all(bool(torch.isfinite(v)) for v in terms.values())
    terms["total"].backward()
    unused = [n for n, p in model.named_parameters() if p.grad is None]
    assert unused == []  # DDP needs every parameter in the graph
    pred = model.predict(batch, k=6, mode="prob")
    assert pred["trajectories_m"].shape == (a, 6, cfg.delta, 2)
    assert pred["intention"].shape == (a, cfg.num_goals)
    torch.testing.assert_close(pred["weights"].sum(-1), torch.ones(a))


def single_mode_outputs(model: Drogon, batch) -> dict[str, torch.Tensor]:
    """The continuous quantities behind ``predict(batch, mode="single")``.

    An untrained model's heatmaps are nearly flat, so the arg-max that turns them into
    trajectories flips on a last-bit difference between CPU kernels; tests compare these
    instead: ``feat`` F ``(A, f)``, ``q`` ``(A, m)``, ``goal_logits`` ``(A, G)`` and the
    decoder's ``phase`` logits ``(A, T, 2, 2, S/2, S/2)`` (and ``offsets`` where the model
    regresses them) for z = 0 and goal 0 (a fixed goal: the arg-max of untrained goal
    logits may flip the same way).
    """
    with torch.no_grad():
        ag = model.gather_agents(batch)
        s1, q, feat, goal_logits = model.encode(batch, ag)
        goal = torch.zeros(len(q), dtype=torch.long) if model.cfg.use_intention else None
        z = torch.zeros(len(q), model.cfg.z_dim) if model.cfg.use_intention else None
        u = model.conditioning(q, feat, goal, z)
        skips = model.decoder.scene_skips(s1.scene_ctx)
        context = model.decoder.agent_context(ag.last_xy_m, ag.vel0_mps, skips, ag.scene)
        decoded = model.decoder(u, context, 1)
    # the decoder gives the logits, or (logits, offsets or None) with a per-cell offset head
    phase, offsets = decoded if isinstance(decoded, tuple) else (decoded, None)
    out = {"q": q, "feat": feat, "phase": phase}
    if offsets is not None:
        out["offsets"] = offsets
    if goal_logits is not None:
        out["goal_logits"] = goal_logits
    return out


def test_without_map_ignores_the_map(batch):
    torch.manual_seed(0)
    other = dataclasses.replace(batch, static_map=torch.rand_like(batch.static_map))
    wo = Drogon(make_config("small", "wo-map").model).eval()
    assert not any("map_stem" in n for n, _ in wo.named_parameters())
    a, b = single_mode_outputs(wo, batch), single_mode_outputs(wo, other)
    for name in a:
        torch.testing.assert_close(a[name], b[name], msg=name)
    full = Drogon(make_config("small", "drogon").model).eval()
    a, b = single_mode_outputs(full, batch), single_mode_outputs(full, other)
    assert (a["feat"] - b["feat"]).abs().max() > 1e-5  # the map reaches F ...
    assert (a["phase"] - b["phase"]).abs().max() > 1e-5  # ... and the decoder (noise ~1e-7)


@pytest.mark.parametrize("options", [PLAIN, {}], ids=["plain", "kinematic"])
def test_stage1_shared_equals_per_agent(scenes, options):
    """Stage 1 once per scene gives each agent the features and logits it gets alone."""
    torch.manual_seed(0)
    model = Drogon(make_config("small", "drogon", options).model).eval()
    scene = scenes[0]
    together = single_mode_outputs(model, collate_scenes([scene]))
    assert scene.num_agents > 1
    for k in range(scene.num_agents):
        one = scene.select_agents(slice(k, k + 1))
        alone = single_mode_outputs(model, collate_scenes([one]))
        for name, value in alone.items():
            torch.testing.assert_close(
                value[0], together[name][k], atol=1e-4, rtol=1e-4, msg=f"agent {k}: {name}"
            )


def test_prob_k_allots_samples_by_intention(batch):
    torch.manual_seed(0)
    model = Drogon(make_config("small").model).eval()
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


def test_latent_scale_scales_z_and_nothing_else(batch, monkeypatch):
    torch.manual_seed(0)
    model = Drogon(make_config("small").model).eval()
    seen: list[torch.Tensor] = []
    conditioning = model.conditioning

    def spy(q, feat, goals, z):
        seen.append(z.clone())
        return conditioning(q, feat, goals, z)

    monkeypatch.setattr(model, "conditioning", spy)
    outs = {}
    for s in (1.0, 2.5):
        gen = torch.Generator().manual_seed(7)
        outs[s] = model.predict(batch, k=6, mode="prob", generator=gen, latent_scale=s)
    torch.testing.assert_close(seen[1], 2.5 * seen[0])  # the same draws, spread 2.5x
    assert torch.equal(outs[1.0]["goals"], outs[2.5]["goals"])
    assert torch.equal(outs[1.0]["weights"], outs[2.5]["weights"])
    assert not torch.allclose(outs[1.0]["trajectories_m"], outs[2.5]["trajectories_m"])
    # single-modal keeps z = 0 whatever the scale
    one = model.predict(batch, k=3, mode="single", latent_scale=4.0)["trajectories_m"]
    torch.testing.assert_close(one, model.predict(batch, k=3, mode="single")["trajectories_m"])
    with pytest.raises(ValueError, match="latent scale must be a positive number"):
        model.predict(batch, k=6, mode="best", latent_scale=0.0)


def train_tiny(tiny, options: dict, steps: int = 100) -> tuple[float, float, float]:
    """``steps`` AdamW steps on two tiny scenes: (first loss, last loss, wall seconds)."""
    cfg_fn, scene = tiny
    torch.manual_seed(0)
    batch = collate_scenes([scene(0), scene(1)], targets_only=True)
    model = Drogon(cfg_fn(**options).model)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    start = time.perf_counter()
    losses = []
    for _ in range(steps):
        _, terms = model(batch)
        opt.zero_grad()
        terms["total"].backward()
        opt.step()
        losses.append(float(terms["total"].detach()))
    return losses[0], losses[-1], time.perf_counter() - start


@pytest.mark.parametrize("options", [PLAIN, {}], ids=["plain", "kinematic"])
def test_tiny_batch_overfits(tiny, options):
    first, last, _ = train_tiny(tiny, options)
    assert last < 0.45 * first, (first, last)


@pytest.mark.timing
def test_tiny_batch_trains_quickly(tiny):
    _, _, wall_s = train_tiny(tiny, {})
    assert wall_s < 30.0, f"100 tiny training steps took {wall_s:.1f} s"


def test_goal_cell_labels_scene_and_agent_anchor():
    cfg = make_config("small", "drogon-e").model  # 80 m extent, 16 m cells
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
    w = interpolation_matrix(10, 5)  # (10 frames, [X_t0, Y_1, Y_2, V_t0 * 0.5 s])
    assert w.shape == (10, 4)
    anchors = torch.tensor([[0.0, 0.0], [5.0, 0.0], [5.0, 10.0], [0.0, 4.0]])
    xy = w @ anchors
    np.testing.assert_allclose(xy[4].numpy(), [5.0, 0.0], atol=1e-6)  # through every anchor
    np.testing.assert_allclose(xy[9].numpy(), [5.0, 10.0], atol=1e-6)
    assert xy[0, 1] > 0.0  # leaves t0 along the observed velocity (+y), not on the chord
    # constant velocity is reproduced exactly at every frame
    v = torch.tensor([3.0, -1.0])  # m per 0.5 s segment
    line = torch.stack([torch.zeros(2), v, 2 * v, v])
    np.testing.assert_allclose(
        (w @ line).numpy(), (torch.arange(1, 11)[:, None] * v / 5).numpy(), atol=1e-6
    )
    # constant acceleration from rest: before the first anchor closer to the truth than
    # the chord (straight lines after it)
    t = torch.arange(1, 11) * 0.1
    truth = 0.5 * 2.0 * t**2  # 2 m/s^2
    ramp = torch.tensor([0.0, float(truth[4]), float(truth[9]), 0.0])
    chords = torch.cat(
        [truth[4] * t[:5] / 0.5, truth[4] + (truth[9] - truth[4]) * (t[5:] - 0.5) / 0.5]
    )
    assert (w @ ramp - truth)[:5].abs().max() < (chords - truth)[:5].abs().max()
    torch.testing.assert_close((w @ ramp)[5:], chords[5:])
    np.testing.assert_allclose(interpolation_matrix(3, 1)[:, 1:4].numpy(), np.eye(3), atol=1e-6)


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
    model = Drogon(cfg.model)
    batch = collate_scenes(scenes[:1], targets_only=True)
    out, terms = model(batch)
    a = int(batch.targets.sum())
    assert out["heat_logits"].shape == (a, 40, 160, 160)
    assert bool(torch.isfinite(terms["total"]))
    pred = model.predict(batch, k=2, mode="best")
    assert pred["trajectories_m"].shape == (a, 2, 40, 2)


@pytest.mark.parametrize("grad", [False, True])
def test_per_step_mlp_equals_its_grouped_convolutions(grad):
    """PerStepMLP's batched matmuls compute what its stored layers (grouped 1x1
    convolutions, ReLU) define, and give the layers the same gradients."""
    from drogon.model import PerStepMLP

    torch.manual_seed(0)
    t, n = 4, 37
    mlp = PerStepMLP(t, 8, 3)
    for p in mlp.parameters():  # biases far from zero, so a lost or doubled bias shows
        torch.nn.init.normal_(p, std=0.5)
    pts = torch.randn(t, n, 2)
    conv_in = pts.permute(0, 2, 1).reshape(1, 2 * t, n, 1)  # channels 2t + d
    with torch.set_grad_enabled(grad):
        ref = torch.nn.Sequential.forward(mlp, conv_in)  # (1, 3T, N, 1)
        ref = ref.reshape(t, 3, n).permute(0, 2, 1)  # (T, N, 3)
        got = mlp(pts)
    torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-5)
    if grad:
        g_ref = torch.autograd.grad(ref.square().sum(), list(mlp.parameters()))
        g_got = torch.autograd.grad(got.square().sum(), list(mlp.parameters()))
        for a, b in zip(g_got, g_ref, strict=True):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)
