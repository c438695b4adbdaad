"""The offset read-out and the kinematic anchor of the DROGON decoder."""

from __future__ import annotations

import pytest
import torch

from drogon.config import make_config
from drogon.heatmaps import (
    argmax_offset,
    argmax_offset_phase,
    cell_centres_m,
    offset_loss,
)
from drogon.model import Drogon, phase_to_grid


def test_argmax_offset_reads_the_offset_of_the_arg_max_cell():
    s, res = 8, 2.0
    logits = torch.full((1, s, s), -5.0)
    logits[0, 2, 5] = 3.0  # cell centre x = (5.5) * 2 - 8 = 3, y = 8 - 2.5 * 2 = 3
    offsets = torch.zeros(1, 2, s, s)
    offsets[0, :, 2, 5] = torch.tensor([0.25, -0.4])
    xy = argmax_offset(logits, offsets, res)
    torch.testing.assert_close(xy, torch.tensor([[3.0 + 0.5, 3.0 - 0.8]]))


def test_phase_read_out_equals_the_grid_read_out():
    torch.manual_seed(0)
    phase = torch.randn(3, 4, 2, 2, 5, 5)
    off = torch.randn(3, 4, 2, 2, 2, 5, 5)
    grid = argmax_offset(phase_to_grid(phase), phase_to_grid(off), 1.5)
    torch.testing.assert_close(argmax_offset_phase(phase, off, 1.5), grid)


def test_offset_loss_is_zero_for_the_exact_offsets_and_positive_otherwise():
    s, res = 10, 2.0
    pts = torch.tensor([[[1.3, -2.7], [-6.1, 4.4]]])  # (A=1, T=2, 2)
    cc = cell_centres_m(s, res)  # (S, S, 2)
    exact = ((pts[:, :, None, None, :] - cc) / res).permute(0, 1, 4, 2, 3)  # (A, T, 2, S, S)
    valid = torch.ones(1, 2, dtype=torch.bool)
    assert float(offset_loss(exact, pts, valid, res)[0]) == pytest.approx(0.0, abs=1e-7)
    assert float(offset_loss(exact + 0.3, pts, valid, res)[0]) > 0.01
    assert float(offset_loss(exact + 0.3, pts, torch.zeros_like(valid), res)[0]) == 0.0


def _decode(model, batch, k=1):
    ag = model.gather_agents(batch)
    s1, q, feat, _ = model.encode(batch, ag)
    n = len(q)
    goal = torch.zeros(n * k, dtype=torch.long)
    z = torch.randn(n * k, model.cfg.z_dim)
    idx = torch.arange(n).repeat_interleave(k)
    u = model.conditioning(q[idx], feat[idx], goal, z)
    skips = model.decoder.scene_skips(s1.scene_ctx)
    ctx = model.decoder.agent_context(ag.last_xy_m, ag.vel0_mps, skips, ag.scene)
    return u, ctx


def test_anchor_bump_and_pull_match_a_dense_computation(scenes):
    from drogon.batching import collate_scenes

    torch.manual_seed(0)
    model = Drogon(make_config("small").model).eval()
    dec = model.decoder
    with torch.no_grad():
        dec.anchor[-1].bias.normal_()  # an anchor away from the CV point
        dec.anchor_weight.normal_()
        dec.anchor_gain.normal_()
        u, (_, _, cv) = _decode(model, collate_scenes(scenes[:2], targets_only=True), k=3)
        bump, pull = dec._anchor_terms(u, cv, 3, model.cfg.out_size_px // 2)
    cfg = model.cfg
    shift = dec.anchor(u).reshape(len(u), cfg.delta_out, 2) * (2.0 * dec.times_s)[None, :, None]
    anchor = cv.repeat_interleave(3, 0) + shift  # (M, T, 2)
    cc = cell_centres_m(cfg.out_size_px, cfg.out_res_m)  # (S, S, 2)
    d = anchor[:, :, None, None, :] - cc  # (M, T, S, S, 2)
    w = torch.nn.functional.softplus(dec.anchor_weight)[None, :, None, None]
    sig2 = torch.exp(2 * dec.anchor_log_sigma)[None, :, None, None]
    dense = -w * (d**2).sum(-1) / (2 * sig2)
    torch.testing.assert_close(phase_to_grid(bump), dense, atol=1e-4, rtol=1e-4)
    dense_pull = (
        dec.anchor_gain[None, :, None, None, None] * d.permute(0, 1, 4, 2, 3) / cfg.out_res_m
    )
    torch.testing.assert_close(phase_to_grid(pull), dense_pull, atol=1e-4, rtol=1e-4)


def test_a_fresh_anchor_model_peaks_at_the_constant_velocity_point(scenes):
    """With the decoder's learnt logits silenced, the read-out is the CV point."""
    from drogon.batching import collate_scenes

    torch.manual_seed(0)
    model = Drogon(make_config("small").model).eval()
    with torch.no_grad():
        model.decoder.anchor_weight.fill_(5.0)  # a sharp bump dominates the logits
        for p in model.decoder.ups[-1].parameters():
            p.zero_()
        for p in model.decoder.fine.parameters():
            p.zero_()
    batch = collate_scenes(scenes[:2], targets_only=True)
    out = model.predict(batch, k=1, mode="single")
    ag = model.gather_agents(batch)
    t = torch.arange(1, model.cfg.delta + 1) * model.cfg.dt_s
    cv = ag.last_xy_m[:, None] + ag.vel0_mps[:, None] * t[None, :, None]
    inside = (cv.abs() < 0.5 * model.cfg.extent_m - 2 * model.cfg.out_res_m).all(-1).all(-1)
    err = torch.linalg.norm(out["trajectories_m"][:, 0] - cv, dim=-1)[inside]
    assert inside.any() and float(err.max()) < 0.05


def test_anchor_needs_the_kinematic_context():
    with pytest.raises(ValueError, match="anchor_head needs kinematic_context"):
        make_config("small", overrides={"kinematic_context": False})


@pytest.mark.parametrize(
    "options",
    [{}, {"anchor_head": False}, {"offset_head": False}, {"dec_up_kernel": 3}],
    ids=["offset-anchor", "offset", "anchor-parabola", "3x3-last-layer"],
)
def test_point_read_out_equals_the_dense_read_out(scenes, options):
    """predict's read-out (offsets only at the arg-max) = the dense maps' read-out."""
    from drogon.batching import collate_scenes
    from drogon.heatmaps import subcell_argmax_phase

    torch.manual_seed(0)
    model = Drogon(make_config("small", overrides=options).model).eval()
    cfg = model.cfg
    with torch.no_grad():
        if cfg.anchor_head:  # a clear maximum: no near-ties for kernels to flip
            model.decoder.anchor_weight.fill_(3.0)
            model.decoder.anchor[-1].bias.normal_()
        u, ctx = _decode(model, collate_scenes(scenes[:2], targets_only=True), k=3)
        levels, fine, cv = ctx
        dense = model.decoder(u, (levels, None if fine is None else fine.clone(), cv), 3)
        phase, off = dense
        ref = (
            argmax_offset_phase(phase, off, cfg.out_res_m)
            if off is not None
            else subcell_argmax_phase(phase, cfg.out_res_m)
        )
        pts, _ = model.decoder(u, ctx, 3, points_only=True)
    assert pts.shape == ref.shape == (len(u), cfg.delta_out, 2)
    torch.testing.assert_close(pts, ref, atol=1e-3, rtol=1e-4)


@pytest.mark.parametrize("offset_head", [True, False])
def test_fine_term_equals_the_grouped_convolutions_it_is_stored_as(offset_head):
    torch.manual_seed(0)
    cfg = make_config("small", overrides={"offset_head": offset_head, "anchor_head": False}).model
    dec = Drogon(cfg).decoder
    for p in dec.fine.parameters():
        torch.nn.init.normal_(p)
    last, vel = torch.randn(3, 2) * 5, torch.randn(3, 2) * 3
    s, t, per = cfg.out_size_px, cfg.delta_out, dec.per_step
    # reference: the grouped 1x1 convs over the (A, 2T, S, S) offsets, channel t*P + k
    f = torch.nn.Sequential.forward(dec.fine, dec.kinematic_offsets(s, last, vel))
    f = f.reshape(3, t, per, s // 2, 2, s // 2, 2).permute(0, 1, 2, 4, 6, 3, 5)  # (A,T,P,i,j,h,w)
    ref = [f[:, :, 0]] + ([f[:, :, 1:].reshape(3, 2 * t, 2, 2, s // 2, s // 2)] if per > 1 else [])
    torch.testing.assert_close(dec.fine_term(last, vel), torch.cat(ref, dim=1))


def test_pixel_shuffle2_equals_pixel_shuffle():
    from drogon.model import pixel_shuffle2

    x = torch.randn(3, 8, 5, 5)
    torch.testing.assert_close(pixel_shuffle2(x), torch.nn.functional.pixel_shuffle(x, 2))
