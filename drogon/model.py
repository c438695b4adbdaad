"""The DROGON model (Choi et al., CoRL 2020), read top to bottom.

Building blocks first, then the three stages, then the model:

1. Relational inference: a per-frame 2D conv stem over the tau BEV images (plus a
   stem over the map M, dropped in w/o Map), two stride-2 3D convs over
   time x space -> a 5x5 grid of d-dim nodes (n = 25); all n^2 ordered pairs
   v_i || v_j -> phi -> r_ij; theta(r_ij, q^k) -> f_ij^k; F^k = mean_ij f_ij^k.
   Everything up to r_ij runs once per scene; only theta depends on the agent.
2. Intention estimation: FC + ReLU + FC over F^k -> logits over G goals.
3. Behaviour reasoning (CVAE): c = q || onehot(g); encoder Q(z | H, c) over
   the ground-truth future heatmaps at training; z ~ N(0, I) at test; z is
   masked (element-wise) by a projection of F^k in both; a conv predictor turns
   [z * P(F), c, F] into delta_out heatmaps; Y = the arg-max of each, refined
   below the cell by a regressed per-cell offset (``offset_head``) or a parabola.

Documented choices the paper leaves open (see also ``drogon.config``):

* Nodes get their normalised (x, y) grid coordinate appended before phi.
* phi's first layer on v_i || v_j is computed as W_a v_i + W_b v_j (the same
  linear map, split), so the n^2 pair inputs are never materialised.
* theta(r, q) = ReLU(W_2 ReLU(W_r r + W_q q + b_1) + b_2): W_r r is computed once
  per scene and shared by its agents. F^k averages f_ij^k over the n^2 pairs
  (the paper's sum divided by the constant n^2, to keep activations O(1)).
* q^k is an MLP over the flattened past: per frame the position / (extent/2),
  the velocity / 20 m/s and the valid flag (invalid frames are zero).
* The predictor also sees, at each decoder level, relative-coordinate channels
  (cell centre minus the agent's position at t0, / (extent/2)) and a 1x1 conv of
  the time-averaged Stage-1 stem features (the scene, shared by its agents).
* Teacher forcing: the decoder is conditioned on the ground-truth goal while
  training (on the estimate where the label is unknown), on the estimate at test.
* The single-modal prediction uses z = 0 (the prior's mean) on the arg-max goal.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from drogon import losses
from drogon.batching import SceneBatch
from drogon.config import LossConfig, ModelConfig
from drogon.heatmaps import (
    argmax_offset,
    cell_centres_m,
    downsample_mask,
    offset_loss,
    subcell_argmax,
    subcell_argmax_phase,
    target_distributions,
)
from drogon.sampling import allot_goals, check_latent_scale

SPEED_SCALE_MPS = 20.0
"""Velocities are divided by this before entering the past-motion encoder."""

KINEMATIC_SCALE_M = 10.0
"""Offsets from the constant-velocity points are divided by this (and clipped to +-4)."""

ANCHOR_SCALE_MPS = 2.0
"""The anchor MLP's output times this and the step time is its shift from the CV point (m)."""

# ----------------------------------------------------------------------------- blocks


class Stem2d(nn.Module):
    """Strided 2D convs: first layer kernel = stride = ``first_stride`` (3x3 s2 if 2)."""

    def __init__(self, in_ch: int, channels: tuple[int, ...], first_stride: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        if first_stride == 2:
            layers += [nn.Conv2d(in_ch, channels[0], 3, stride=2, padding=1), nn.ReLU()]
        else:
            layers += [nn.Conv2d(in_ch, channels[0], first_stride, stride=first_stride), nn.ReLU()]
        for c_in, c_out in zip(channels[:-1], channels[1:], strict=True):
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.ReLU()]
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Pointwise(nn.Module):
    """A 1x1 convolution computed as a batched matmul.

    Same maths as ``nn.Conv2d(in_ch, out_ch, 1, bias=bias)``; oneDNN's 1x1
    convolution with few channels is several times slower on CPUs than a matmul
    when the output is large (``K * N`` decoder samples).
    """

    def __init__(self, in_ch: int, out_ch: int, bias: bool = True) -> None:
        super().__init__()
        conv = nn.Conv2d(in_ch, out_ch, 1, bias=bias)  # for its default initialisation
        self.weight = nn.Parameter(conv.weight.detach().reshape(out_ch, in_ch).clone())
        self.bias = nn.Parameter(conv.bias.detach().clone()) if bias else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        m, c, h, w = x.shape
        w_b = self.weight.expand(m, -1, -1)  # (M, out, c), a view (matmul would copy)
        x3 = x.reshape(m, c, h * w)  # (M, c, h*w)
        if self.bias is None:
            y = torch.bmm(w_b, x3)  # (M, out, h*w)
        else:
            y = torch.baddbmm(self.bias[None, :, None], w_b, x3)  # (M, out, h*w)
        return y.reshape(m, -1, h, w)  # (M, out, h, w)


def pixel_shuffle2(x: torch.Tensor) -> torch.Tensor:
    """``F.pixel_shuffle(x, 2)`` as one permuted copy (several times faster on CPU):
    ``(M, 4C, r, r) -> (M, C, 2r, 2r)``, channel ``4c + 2i + j`` to cell ``(2a + i, 2b + j)``."""
    m, c4, r, _ = x.shape
    y = x.view(m, c4 // 4, 2, 2, r, r).permute(0, 1, 4, 2, 5, 3)  # (M, C, a, i, b, j)
    return y.reshape(m, c4 // 4, 2 * r, 2 * r)


def mlp(sizes: list[int], last_relu: bool = False) -> nn.Sequential:
    """Linear layers with ReLU between them (and after the last if asked)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def goal_cell_labels(
    future_xy_m: torch.Tensor,
    future_valid: torch.Tensor,
    last_xy_m: torch.Tensor,
    cfg: ModelConfig,
) -> torch.Tensor:
    """DROGON-E goals: the grid cell (``row * g + col``) of the last valid future point.

    ``goal_anchor="scene"``: g x g cells tiling the BEV extent. ``"agent"``:
    ``goal_cell_m`` cells centred on the t0 position, applied to the displacement
    (the math of :func:`drogon.data.goals.grid_goal_from_displacement`). Rows
    count from +y down, columns from -x, as the raster; outside points clip to
    the border cells.

    Args:
        future_xy_m: ``(A, delta, 2)``; future_valid: ``(A, delta)``; last_xy_m: ``(A, 2)``.

    Returns:
        ``(A,)`` int64 in ``0 .. g*g - 1``, -1 where no future point is valid.
    """
    g = cfg.node_grid
    t = torch.arange(future_valid.shape[1], device=future_valid.device)
    last = torch.where(future_valid, t, -1).amax(-1)  # (A,)
    xy = future_xy_m[torch.arange(len(last)), last.clamp_min(0)]  # (A, 2)
    if cfg.goal_anchor == "agent":
        xy, half, cell = xy - last_xy_m, 0.5 * g * cfg.goal_cell_m, cfg.goal_cell_m
    else:
        half, cell = 0.5 * cfg.extent_m, cfg.extent_m / g
    col = torch.floor((xy[:, 0] + half) / cell).long().clamp(0, g - 1)
    row = torch.floor((half - xy[:, 1]) / cell).long().clamp(0, g - 1)
    return torch.where(last >= 0, row * g + col, -1)


def interpolation_matrix(delta: int, out_step: int) -> torch.Tensor:
    """``(delta, T + 2)`` weights mapping ``[X_t0, Y_1..Y_T, V_t0 * out_step * dt]`` to the
    10 Hz frames ``t0 + 1 .. t0 + delta`` (``T = delta / out_step``).

    Between t0 (anchor 0, the observed position) and the first read-out point, a cubic
    Hermite segment that leaves t0 at the observed velocity and arrives along the chord;
    between later anchors, straight lines. The frames before the first heatmap thus
    continue the agent's own motion instead of jumping onto the chord to the first
    predicted point; every anchor is passed through.
    """
    t_out = delta // out_step
    v = t_out + 1  # column of the t0 velocity term
    w = torch.zeros(delta, t_out + 2)
    for f in range(1, delta + 1):
        s = (f - 1) // out_step
        a = (f - s * out_step) / out_step
        if s > 0:
            w[f - 1, s], w[f - 1, s + 1] = 1.0 - a, a
            continue
        h00, h10 = 2 * a**3 - 3 * a**2 + 1, a**3 - 2 * a**2 + a
        h01, h11 = -2 * a**3 + 3 * a**2, a**3 - a**2
        # p = h00 X0 + h10 V + h01 Y1 + h11 (Y1 - X0)
        w[f - 1, 0] = h00 - h11
        w[f - 1, 1] = h01 + h11
        w[f - 1, v] = h10
    return w


@dataclass
class Stage1Out:
    """Per-scene features shared by all agents of the scene.

    Attributes:
        rel: ``(B, n*n, theta_hidden)`` W_r r_ij (theta's agent-free half).
        scene_ctx: ``(B, C, S1, S1)`` time-averaged stem features (decoder skips).
    """

    rel: torch.Tensor
    scene_ctx: torch.Tensor


# ----------------------------------------------------------------------------- stage 1


class RelationalInference(nn.Module):
    """Stage 1: BEV (+ map) -> nodes -> phi over all pairs -> W_r r_ij; theta per agent."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.bev_stem = Stem2d(3, cfg.stem_channels, cfg.stem_first_stride)
        c_in = cfg.stem_channels[-1]
        if cfg.use_map:
            self.map_stem = Stem2d(
                1, (*cfg.stem_channels[:-1], cfg.map_channels), cfg.stem_first_stride
            )
            c_in += cfg.map_channels
        self.ctx_channels = c_in
        self.conv3d = nn.Sequential(
            nn.Conv3d(
                c_in, cfg.conv3d_channels, 3, stride=(cfg.conv3d_time_stride, 2, 2), padding=1
            ),
            nn.ReLU(),
            nn.Conv3d(cfg.conv3d_channels, cfg.d, 3, stride=(2, 2, 2), padding=1),
            nn.ReLU(),
        )
        g = cfg.node_grid
        ys, xs = torch.meshgrid(torch.arange(g), torch.arange(g), indexing="ij")
        coords = torch.stack([(xs + 0.5) / g * 2 - 1, 1 - (ys + 0.5) / g * 2], -1)  # (g, g, 2)
        self.register_buffer("node_xy", coords.reshape(g * g, 2).float(), persistent=False)
        node_dim = cfg.d + 2
        # phi(v_i || v_j): first layer split into its v_i and v_j halves
        self.phi_i = nn.Linear(node_dim, cfg.rel_dim)
        self.phi_j = nn.Linear(node_dim, cfg.rel_dim, bias=False)
        self.phi_out = nn.Linear(cfg.rel_dim, cfg.rel_dim)
        # theta(r, q): W_r r + W_q q -> ReLU -> W_2 -> ReLU
        self.theta_r = nn.Linear(cfg.rel_dim, cfg.theta_hidden)
        self.theta_q = nn.Linear(cfg.m, cfg.theta_hidden, bias=False)
        self.theta_out = nn.Linear(cfg.theta_hidden, cfg.f_dim)

    def scene(self, bev: torch.Tensor, static_map: torch.Tensor) -> Stage1Out:
        """The agent-free part, once per scene.

        Args:
            bev: ``(B, tau, 3, H, W)``; static_map: ``(B, 1, H, W)``.
        """
        b, tau = bev.shape[:2]
        x = self.bev_stem(bev.flatten(0, 1))  # (B*tau, C, S1, S1)
        x = x.reshape(b, tau, *x.shape[1:]).transpose(1, 2)  # (B, C, tau, S1, S1)
        if self.cfg.use_map:
            mfeat = self.map_stem(static_map)  # (B, Cm, S1, S1)
            mfeat = mfeat[:, :, None].expand(-1, -1, tau, -1, -1)  # (B, Cm, tau, S1, S1)
            x = torch.cat([x, mfeat], dim=1)  # (B, C+Cm, tau, S1, S1)
        scene_ctx = x.mean(dim=2)  # (B, C', S1, S1)
        v = self.conv3d(x).mean(dim=2)  # (B, d, g, g)
        v = v.flatten(2).transpose(1, 2)  # (B, n, d)
        v = torch.cat([v, self.node_xy.expand(b, -1, -1)], dim=-1)  # (B, n, d+2)
        h = self.phi_i(v)[:, :, None] + self.phi_j(v)[:, None, :]  # (B, n, n, rel)
        r = self.phi_out(F.relu(h)).flatten(1, 2)  # (B, n*n, rel)
        return Stage1Out(rel=self.theta_r(F.relu(r)), scene_ctx=scene_ctx)

    def agents(self, s1: Stage1Out, scene_idx: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """F^k for each agent: ``scene_idx (A,)``, ``q (A, m)`` -> ``(A, f_dim)``."""
        h = s1.rel[scene_idx] + self.theta_q(q)[:, None, :]  # (A, n*n, theta_hidden)
        f = F.relu(self.theta_out(F.relu(h)))  # (A, n*n, f_dim)
        return f.mean(dim=1)  # (A, f_dim)


class PastEncoder(nn.Module):
    """q^k: an MLP over the target's past positions, velocities and valid flags."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = mlp([cfg.tau * 5, cfg.q_hidden, cfg.m], last_relu=True)

    def forward(self, past_xy_m: torch.Tensor, past_valid: torch.Tensor) -> torch.Tensor:
        """``(A, tau, 2)``, ``(A, tau)`` -> ``(A, m)``."""
        v = past_valid.float()[..., None]  # (A, tau, 1)
        pos = past_xy_m / (0.5 * self.cfg.extent_m) * v  # (A, tau, 2)
        step = past_xy_m[:, 1:] - past_xy_m[:, :-1]  # (A, tau-1, 2)
        both = v[:, 1:] * v[:, :-1]
        vel = step / (self.cfg.dt_s * SPEED_SCALE_MPS) * both  # (A, tau-1, 2)
        vel = torch.cat([torch.zeros_like(vel[:, :1]), vel], dim=1)  # (A, tau, 2)
        x = torch.cat([pos, vel, v], dim=-1)  # (A, tau, 5)
        return self.net(x.flatten(1))  # (A, m)


# ----------------------------------------------------------------------------- stage 3


class PosteriorEncoder(nn.Module):
    """Q(z | H, c): convs over the future heatmaps, then [features, c] -> (mu, logvar)."""

    def __init__(self, cfg: ModelConfig, c_dim: int) -> None:
        super().__init__()
        e0, e1 = cfg.enc_channels
        self.conv = nn.Sequential(
            nn.Conv2d(cfg.delta_out, e0, 4, stride=4),
            nn.ReLU(),
            nn.Conv2d(e0, e1, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(5),
        )
        self.head = mlp([e1 * 25 + c_dim, 2 * cfg.z_dim * 2, 2 * cfg.z_dim])

    def forward(self, heat: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``heat (A, T, S, S)`` (peak-normalised targets), ``c (A, c_dim)`` -> mu, logvar ``(A, z)``."""
        h = self.conv(heat).flatten(1)  # (A, e1*25)
        mu, logvar = self.head(torch.cat([h, c], dim=-1)).chunk(2, dim=-1)  # (A, z) x2
        return mu, logvar.clamp(-8.0, 8.0)


class PerStepMLP(nn.Sequential):
    """One ``2 -> hidden -> out`` MLP per step, applied to points: ``(T, N, 2) -> (T, N, out)``.

    Stored as the grouped 1x1 convolutions ``Conv2d(2T, hidden*T, groups=T)``, ReLU,
    ``Conv2d(hidden*T, out*T, groups=T)`` (the state-dict layout of checkpoints), and
    computed as two batched matmuls: oneDNN's grouped convolution with two input
    channels per group, and the ReLU on its blocked output, cost several times more.
    """

    def __init__(self, steps: int, hidden: int, out: int) -> None:
        super().__init__(
            nn.Conv2d(2 * steps, hidden * steps, 1, groups=steps),
            nn.ReLU(),
            nn.Conv2d(hidden * steps, out * steps, 1, groups=steps),
        )
        self.steps, self.hidden, self.out = steps, hidden, out

    def forward(self, pts: torch.Tensor) -> torch.Tensor:
        first, _, last = self
        t, hid = self.steps, self.hidden
        w1 = first.weight.view(t, hid, 2).transpose(1, 2)  # (T, 2, hidden)
        # bmm then the bias added in place: the same values as baddbmm(bias, ...), without
        # baddbmm's slow broadcast copy of the bias into its output
        h = torch.bmm(pts, w1).add_(first.bias.view(t, 1, hid))  # (T, N, hidden)
        h = F.relu(h) if torch.is_grad_enabled() else h.relu_()
        w2 = last.weight.view(t, self.out, hid).transpose(1, 2)  # (T, hidden, out)
        return torch.bmm(h, w2).add_(last.bias.view(t, 1, self.out))  # (T, N, out)


class HeatmapDecoder(nn.Module):
    """P(H | z, c): a seed grid from the conditioning vector, upsampled to the heatmaps.

    Level i (resolution ``r_i = s0 * 2**i``) applies a 3x3 conv to the features
    concatenated with the agent's relative-coordinate channels and the scene
    skips, then a sub-pixel conv (to 4x the next width, pixel shuffle) doubles
    the grid; the last level emits the ``delta_out`` heatmap logits.

    Two exact rearrangements keep K samples per agent cheap:

    * The 3x3 conv over the concatenation is the sum of its two channel
      groups: the context group is computed once per *agent*
      (:meth:`agent_context`), the feature group once per *sample*.
    * The last pixel shuffle is left to the caller: :meth:`forward` returns the
      logits in *phase layout* ``(M, T, 2, 2, S/2, S/2)`` where fine cell
      ``(2h + i, 2w + j)`` is ``[..., i, j, h, w]``; :func:`phase_to_grid` turns
      it into ``(M, T, S, S)`` and :func:`drogon.heatmaps.subcell_argmax_phase`
      finds the maxima without the copy.
    """

    def __init__(self, cfg: ModelConfig, u_dim: int, ctx_channels: int) -> None:
        super().__init__()
        self.cfg = cfg
        chans = cfg.dec_channels
        self.s0 = cfg.out_size_px // 2 ** len(chans)
        self.seed = nn.Linear(u_dim, chans[0] * self.s0**2)
        self.skips = nn.ModuleList(nn.Conv2d(ctx_channels, cfg.skip_channels, 1) for _ in chans)
        self.conv_x = nn.ModuleList(nn.Conv2d(c, c, 3, padding=1) for c in chans)
        t = cfg.delta_out
        self.kin = 2 * t if cfg.kinematic_context else 0  # constant-velocity offset channels
        self.conv_ctx = nn.ModuleList(
            nn.Conv2d(2 + self.kin + cfg.skip_channels, c, 3, padding=1, bias=False) for c in chans
        )
        # per output step: 1 logit, plus (dx, dy) offset channels with offset_head
        self.per_step = 3 if cfg.offset_head else 1
        if cfg.kinematic_context:
            # per step, a per-cell MLP of the offset from the constant-velocity point
            # (grouped 1x1 convs, one group per heatmap), added to the logits (and
            # to the raw offsets: a cell's offset to the CV point is a function of it)
            self.fine = PerStepMLP(t, 8 * self.per_step, self.per_step)
        times = torch.arange(1, t + 1, dtype=torch.float32) * cfg.out_step * cfg.dt_s
        self.register_buffer("times_s", times, persistent=False)
        outs = [*chans[1:], self.per_step * cfg.delta_out]
        # the last layer has no bias: a constant per heatmap changes neither the
        # spatial softmax nor the arg-max (the offsets get theirs from ``offset_bias``)
        self.ups = nn.ModuleList(
            Pointwise(c, 4 * o, bias=i < len(chans) - 1)
            if cfg.dec_up_kernel == 1
            else nn.Conv2d(c, 4 * o, 3, padding=1, bias=i < len(chans) - 1)
            for i, (c, o) in enumerate(zip(chans, outs, strict=True))
        )
        if cfg.offset_head:
            self.offset_bias = nn.Parameter(torch.zeros(t, 2))
        if cfg.anchor_head:
            self.anchor = mlp([u_dim, 64, 2 * t])
            nn.init.zeros_(self.anchor[-1].weight)  # starts on the constant-velocity point
            nn.init.zeros_(self.anchor[-1].bias)
            self.anchor_weight = nn.Parameter(torch.zeros(t))  # softplus -> bump weight
            self.anchor_log_sigma = nn.Parameter(
                torch.full((t,), float(torch.log(torch.tensor(2.0))))
            )
            if cfg.offset_head:
                self.anchor_gain = nn.Parameter(torch.ones(t))
        self.levels = [self.s0 * 2**i for i in range(len(chans))]

    def scene_skips(self, scene_ctx: torch.Tensor) -> list[torch.Tensor]:
        """Per-scene skip maps, one per level: ``(B, skip, r_i, r_i)``."""
        out = []
        for conv, r in zip(self.skips, self.levels, strict=True):
            ctx = F.interpolate(scene_ctx, size=(r, r), mode="bilinear", align_corners=False)
            out.append(conv(ctx))
        return out

    def _cv_offsets(self, r: int, last_xy_m: torch.Tensor, vel_mps: torch.Tensor) -> torch.Tensor:
        """``(A, T, r, r, 2)``: cell centre minus each step's constant-velocity point / 10 m."""
        cc = cell_centres_m(r, self.cfg.extent_m / r, last_xy_m.device)  # (r, r, 2)
        cv = last_xy_m[:, None] + vel_mps[:, None] * self.times_s[None, :, None]  # (A, T, 2)
        off = (cc[None, None] - cv[:, :, None, None, :]) / KINEMATIC_SCALE_M  # (A, T, r, r, 2)
        return off.clamp(-4.0, 4.0)

    def kinematic_offsets(
        self, r: int, last_xy_m: torch.Tensor, vel_mps: torch.Tensor
    ) -> torch.Tensor:
        """``(A, 2T, r, r)``: :meth:`_cv_offsets` as conv channels ``2t + d``."""
        off = self._cv_offsets(r, last_xy_m, vel_mps).permute(0, 1, 4, 2, 3)  # (A, T, 2, r, r)
        return off.reshape(len(last_xy_m), -1, r, r)  # (A, 2T, r, r)

    def fine_term(self, last_xy_m: torch.Tensor, vel_mps: torch.Tensor) -> torch.Tensor:
        """``(A, P*T, 2, 2, S/2, S/2)``: the per-cell MLP of the CV offsets, in phase layout
        and in the output's channel order (``T`` logits, then ``(T, 2)`` offsets)."""
        s, t, p = self.cfg.out_size_px, self.cfg.delta_out, self.per_step
        off = self._cv_offsets(s, last_xy_m, vel_mps)  # (A, T, S, S, 2)
        a = len(off)
        y = self.fine(off.transpose(0, 1).reshape(t, -1, 2))  # (T, A*S*S, P)
        y = y.view(t, a, s // 2, 2, s // 2, 2, p)  # (T, A, h, i, w, j, P): cell (2h+i, 2w+j)
        logit = y[..., 0].permute(1, 0, 3, 5, 2, 4)  # (A, T, i, j, h, w)
        if p == 1:
            return logit.contiguous()
        off_ch = y[..., 1:].permute(1, 0, 6, 3, 5, 2, 4).reshape(a, 2 * t, 2, 2, s // 2, s // 2)
        return torch.cat([logit, off_ch], dim=1)  # (A, 3T, 2, 2, h, w)

    def agent_context(
        self,
        last_xy_m: torch.Tensor,
        vel_mps: torch.Tensor,
        skips: list[torch.Tensor],
        scene_of_agent: torch.Tensor,
    ) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """Per-agent context terms, computed once per agent.

        The context is the relative coordinates (cell centre minus the agent's t0
        position, / (extent/2)), with ``kinematic_context`` the offsets from the
        constant-velocity point of every step, and the scene skips.

        Returns:
            ``(levels, fine, cv)``: per level ``(A, C_i, r_i, r_i)``, the
            ``(A, P*T, 2, 2, S/2, S/2)`` phase-layout output term (P = 1 logit, or 3
            with the offset channels; None without ``kinematic_context``), and the
            ``(A, T, 2)`` constant-velocity points of the steps.
        """
        out = []
        half = 0.5 * self.cfg.extent_m
        for conv, skip, r in zip(self.conv_ctx, skips, self.levels, strict=True):
            cc = cell_centres_m(r, self.cfg.extent_m / r, last_xy_m.device)  # (r, r, 2)
            rel = (cc[None] - last_xy_m[:, None, None, :]) / half  # (A, r, r, 2)
            parts = [rel.permute(0, 3, 1, 2), skip[scene_of_agent]]  # (A, 2, r, r), (A, k, r, r)
            if self.kin:
                parts.append(self.kinematic_offsets(r, last_xy_m, vel_mps))  # (A, 2T, r, r)
            out.append(conv(torch.cat(parts, dim=1)))  # (A, C_i, r, r)
        fine = self.fine_term(last_xy_m, vel_mps) if self.kin else None
        cv = last_xy_m[:, None] + vel_mps[:, None] * self.times_s[None, :, None]  # (A, T, 2)
        return out, fine, cv

    def forward(
        self,
        u: torch.Tensor,
        context: tuple[list[torch.Tensor], torch.Tensor | None],
        per_agent: int,
        points_only: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Decode ``M = A * per_agent`` samples at once.

        Args:
            u: ``(M, u_dim)`` conditioning vectors, the samples of each agent contiguous
                (rows ``a * per_agent .. (a + 1) * per_agent - 1`` belong to agent ``a``).
            context: :meth:`agent_context`'s output.
            per_agent: samples per agent.

        Returns:
            ``(logits, offsets)``: ``(M, T, 2, 2, S/2, S/2)`` heatmap logits and, with
            ``offset_head``, ``(M, T, 2, 2, 2, S/2, S/2)`` offsets in cells
            (``[..., d, i, j, a, b]``, bounded by ``offset_max_cells``), else None;
            both in phase layout. With ``points_only`` (inference, no grad): the
            ``(M, T, 2)`` read-out points instead (:meth:`_read_points`), and None.
        """
        levels, fine, cv = context
        m = len(u)
        a = m // per_agent
        x = self.seed(u).reshape(m, -1, self.s0, self.s0)  # (M, C0, s0, s0)
        last = len(self.ups) - 1
        for i, (conv, up) in enumerate(zip(self.conv_x, self.ups, strict=True)):
            x = conv(x)  # (M, C_i, r, r)
            r = x.shape[-1]
            x = x.view(a, per_agent, -1, r, r) + levels[i][:, None]  # (A, K, C_i, r, r)
            x = F.relu_(x).view(m, -1, r, r)  # (M, C_i, r, r)
            if i == last and points_only and isinstance(up, Pointwise):
                return self._read_points(u, x, fine, cv, per_agent)
            x = up(x)  # (M, 4*C_next, r, r)
            if i < last:
                x = F.relu_(pixel_shuffle2(x))  # (M, C_next, 2r, 2r)
        r = x.shape[-1]
        t = self.cfg.delta_out
        c = self.per_step * t
        x = x.reshape(a, per_agent, c, 2, 2, r, r)  # (A, K, P*T, 2, 2, h, w)
        if fine is not None:
            x = x + fine[:, None] if torch.is_grad_enabled() else x.add_(fine[:, None])
        x = x.reshape(m, c, 2, 2, r, r)  # (M, P*T, 2, 2, S/2, S/2)
        if points_only:
            flat = x.view(m, c, -1)  # (M, P*T, 4*h*w), a view
            return self._points_from(
                u,
                x[:, :t],
                (lambda best: self._gather_rows(flat, best)) if c > t else None,
                cv,
                per_agent,
            )
        logits = x[:, :t]
        pull = None
        if self.cfg.anchor_head:
            bump, pull = self._anchor_terms(u, cv, per_agent, r)
            logits = logits + bump
        if self.per_step == 1:
            return logits, None
        raw = x[:, t:].reshape(m, t, 2, 2, 2, r, r)  # (M, T, d, 2, 2, h, w)
        raw = raw + self.offset_bias[None, :, :, None, None, None, None]
        if pull is not None:
            raw = raw + pull
        bound = self.cfg.offset_max_cells
        offsets = bound * torch.tanh(raw / bound)  # slope 1 at 0: near-linear inside a cell
        return logits, offsets

    def _phase_centres(self, h: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Output-grid cell centres in phase layout: ``xs (2, h)`` by ``[j, b]`` (column
        ``2b + j``) and ``ys (2, h)`` by ``[i, a]`` (row ``2a + i``), metres."""
        res, half = self.cfg.out_res_m, 0.5 * self.cfg.extent_m
        idx = torch.arange(h, device=like.device, dtype=like.dtype)
        ph = torch.arange(2, device=like.device, dtype=like.dtype)
        fine_idx = 2 * idx[None, :] + ph[:, None]  # (2, h): [phase, coarse] -> fine index
        return (fine_idx + 0.5) * res - half, half - (fine_idx + 0.5) * res

    def _anchor_points(self, u: torch.Tensor, cv: torch.Tensor, per_agent: int) -> torch.Tensor:
        """``(M, T, 2)`` each sample's anchor: its CV point moved by the anchor MLP."""
        m, t = len(u), self.cfg.delta_out
        shift = self.anchor(u).reshape(m, t, 2) * (ANCHOR_SCALE_MPS * self.times_s)[None, :, None]
        return cv.repeat_interleave(per_agent, dim=0) + shift

    @torch.no_grad()
    def _read_points(
        self,
        u: torch.Tensor,
        feat: torch.Tensor,
        fine: torch.Tensor | None,
        cv: torch.Tensor,
        per_agent: int,
    ) -> tuple[torch.Tensor, None]:
        """The read-out points from the last level's features ``(M, C, h, h)``: the same
        values as ``argmax_offset_phase`` on :meth:`forward`'s outputs (or the parabola
        read-out), without the dense offset maps.

        The last (bias-free) 1x1 layer is evaluated on its logit rows only; its offset
        rows, and the ``fine`` term's offset channels, only at each heatmap's arg-max cell.
        """
        m, c, h, _ = feat.shape
        t, a = self.cfg.delta_out, m // per_agent
        w = self.ups[-1].weight  # (4*P*T, C): row 4 * channel + phase
        f3 = feat.reshape(m, c, h * h)
        logits = torch.bmm(w[: 4 * t].expand(m, -1, -1), f3)  # (M, 4T, h*h)
        logits = logits.view(a, per_agent, t, 2, 2, h, h)
        if fine is not None:
            logits.add_(fine[:, None, :t])
        logits = logits.view(m, t, 2, 2, h, h)
        if self.per_step == 1:
            return self._points_from(u, logits, None, cv, per_agent)

        def offsets_at(best: torch.Tensor) -> torch.Tensor:
            ph, rem = best // (h * h), best % (h * h)  # (M, T) phase i*2+j, coarse cell
            g = f3.gather(2, rem[:, None, :].expand(m, c, t))  # (M, C, T)
            ch = t + 2 * torch.arange(t, device=u.device)[None, :, None]  # (1, T, 1) dx rows
            d = torch.arange(2, device=u.device)[None, None, :]  # (1, 1, 2)
            rows = 4 * (ch + d) + ph[..., None]  # (M, T, 2)
            raw = torch.einsum("mtdc,mct->mtd", w[rows], g)  # (M, T, 2)
            if fine is not None:
                flat = fine.view(len(fine), fine.shape[1], -1)  # (A, 3T, 4*h*h)
                rep = torch.arange(m, device=u.device) // per_agent
                raw = raw + self._gather_rows(flat, best, rep)
            return raw

        return self._points_from(u, logits, offsets_at, cv, per_agent)

    def _gather_rows(
        self, flat: torch.Tensor, best: torch.Tensor, rows: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``(M, T, 2)``: the (dx, dy) channels of step t at ``best[m, t]``, from
        ``flat (R, 3T, 4*h*h)`` (row ``rows[m]``, default ``m``)."""
        m, t = best.shape
        if rows is None:
            rows = torch.arange(m, device=best.device)
        ch = t + 2 * torch.arange(t, device=best.device)[None, :]  # (1, T) dx channels
        r = rows[:, None]
        return torch.stack([flat[r, ch, best], flat[r, ch + 1, best]], dim=-1)

    @torch.no_grad()
    def _points_from(
        self,
        u: torch.Tensor,
        logits: torch.Tensor,
        offsets_at: Callable[[torch.Tensor], torch.Tensor] | None,
        cv: torch.Tensor,
        per_agent: int,
    ) -> tuple[torch.Tensor, None]:
        """``(M, T, 2)`` points from the logits ``(M, T, 2, 2, h, h)`` (phase layout, changed
        in place) and ``offsets_at(best) -> (M, T, 2)``, the raw offsets at the arg-max
        cells (None without ``offset_head``: the parabola read-out).

        The logits get the anchor bump in place, as two separable broadcast adds.
        """
        m, t = len(u), self.cfg.delta_out
        res = self.cfg.out_res_m
        half = 0.5 * self.cfg.extent_m
        h = logits.shape[-1]
        anchor = None
        if self.cfg.anchor_head:
            anchor = self._anchor_points(u, cv, per_agent)  # (M, T, 2)
            xs, ys = self._phase_centres(h, u)
            inv = 0.5 * torch.exp(-2.0 * self.anchor_log_sigma)
            scale = (F.softplus(self.anchor_weight) * inv)[None, :, None, None]  # (1, T, 1, 1)
            dy2 = (anchor[..., 1, None, None] - ys).pow_(2).mul_(scale)  # (M, T, 2i, h)
            dx2 = (anchor[..., 0, None, None] - xs).pow_(2).mul_(scale)  # (M, T, 2j, w)
            logits.sub_(dy2[:, :, :, None, :, None]).sub_(dx2[:, :, None, :, None, :])
        if offsets_at is None:
            return subcell_argmax_phase(logits, res), None
        # (M, T) index into (i, j, a, b); max(...).indices = argmax (the first maximum), faster on CPU
        best = logits.reshape(m, t, 4 * h * h).max(dim=-1).indices
        raw = offsets_at(best) + self.offset_bias[None]  # (M, T, 2)
        ph_idx, rem = best // (h * h), best % (h * h)
        row = (2 * (rem // h) + ph_idx // 2).to(u.dtype)  # (M, T)
        col = (2 * (rem % h) + ph_idx % 2).to(u.dtype)
        cx = (col + 0.5) * res - half  # (M, T) the arg-max cells' centres
        cy = half - (row + 0.5) * res
        if anchor is not None:
            g = self.anchor_gain[None, :] / res
            raw = raw + torch.stack([g * (anchor[..., 0] - cx), g * (anchor[..., 1] - cy)], -1)
        bound = self.cfg.offset_max_cells
        off = bound * torch.tanh(raw / bound)  # (M, T, 2) cells
        return torch.stack([cx + off[..., 0] * res, cy + off[..., 1] * res], dim=-1), None

    def _anchor_terms(
        self, u: torch.Tensor, cv: torch.Tensor, per_agent: int, h: int
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The anchor's logit bump ``(M, T, 2, 2, h, h)`` and offset pull
        ``(M, T, 2, 2, 2, h, h)`` (None without ``offset_head``), in phase layout.

        Cell x depends only on the column and y only on the row, so both are sums of
        separable terms: nothing of size ``S x S x 2`` is built per sample.
        """
        m, t = len(u), self.cfg.delta_out
        res = self.cfg.out_res_m
        anchor = self._anchor_points(u, cv, per_agent)  # (M, T, 2)
        xs, ys = self._phase_centres(h, u)
        dx = anchor[..., 0, None, None] - xs  # (M, T, 2j, w)
        dy = anchor[..., 1, None, None] - ys  # (M, T, 2i, h)
        inv = 0.5 * torch.exp(-2.0 * self.anchor_log_sigma)[None, :, None, None]  # 1 / (2 s^2)
        w = F.softplus(self.anchor_weight)[None, :, None, None]
        # fine cell (2a + i, 2b + j) at [..., i, j, a, b]
        scale = (w * inv)[..., None, None]  # (1, T, 1, 1, 1, 1)
        bump = -scale * (dy.pow(2)[:, :, :, None, :, None] + dx.pow(2)[:, :, None, :, None, :])
        pull = None
        if self.cfg.offset_head:
            g = self.anchor_gain[None, :, None, None] / res
            px = (g * dx)[:, :, None, :, None, :].expand(m, t, 2, 2, h, h)  # (M, T, i, j, a, b)
            py = (g * dy)[:, :, :, None, :, None].expand(m, t, 2, 2, h, h)
            pull = torch.stack([px, py], dim=2)  # (M, T, d, i, j, a, b)
        return bump, pull


def phase_to_grid(phase: torch.Tensor) -> torch.Tensor:
    """Phase layout ``(..., 2, 2, h, w)`` -> grid ``(..., 2h, 2w)`` (the pixel shuffle)."""
    *lead, _, _, h, w = phase.shape
    x = phase.permute(*range(len(lead)), -2, -4, -1, -3)  # (..., h, 2, w, 2)
    return x.reshape(*lead, 2 * h, 2 * w)


# ----------------------------------------------------------------------------- model


@dataclass
class AgentSet:
    """The flattened target agents of a batch (``A`` rows).

    Attributes:
        scene: ``(A,)`` scene index in the batch; slot: ``(A,)`` agent index in the scene.
        past_xy_m, past_valid, future_xy_m, future_valid: per agent, as in SceneBatch.
        last_xy_m: ``(A, 2)`` position at t0; speed0_mps: ``(A,)`` observed speed at t0;
        vel0_mps: ``(A, 2)`` observed velocity at t0 (0 without two valid frames).
        label: ``(A,)`` goal label in ``0..G-1`` or -1.
    """

    scene: torch.Tensor
    slot: torch.Tensor
    past_xy_m: torch.Tensor
    past_valid: torch.Tensor
    future_xy_m: torch.Tensor
    future_valid: torch.Tensor
    last_xy_m: torch.Tensor
    speed0_mps: torch.Tensor
    vel0_mps: torch.Tensor
    label: torch.Tensor


class Drogon(nn.Module):
    """DROGON: relational inference, intention estimation and CVAE behaviour reasoning."""

    def __init__(self, cfg: ModelConfig, loss: LossConfig | None = None) -> None:
        """``cfg``: the architecture (a run config's ``.model``); ``loss``: the terms of
        :meth:`forward`'s loss (default :class:`~drogon.config.LossConfig`)."""
        if not isinstance(cfg, ModelConfig):
            raise TypeError(
                f"Drogon takes a ModelConfig (a run config's .model), got {type(cfg).__name__}"
            )
        super().__init__()
        self.cfg = cfg
        self.loss_cfg = loss or LossConfig()
        self.stage1 = RelationalInference(cfg)
        self.past = PastEncoder(cfg)
        g = cfg.num_goals if cfg.use_intention else 0
        c_dim = cfg.m + g
        if cfg.use_intention:
            self.intent = mlp([cfg.f_dim, cfg.intent_hidden, cfg.num_goals])
            self.posterior = PosteriorEncoder(cfg, c_dim)
            self.f_mask = nn.Linear(cfg.f_dim, cfg.z_dim)
        u_dim = c_dim + (cfg.z_dim if cfg.use_intention else 0)
        u_dim += cfg.f_dim if cfg.decoder_uses_f else 0
        self.decoder = HeatmapDecoder(cfg, u_dim, self.stage1.ctx_channels)
        self.register_buffer(
            "interp", interpolation_matrix(cfg.delta, cfg.out_step), persistent=False
        )

    # -- shared pieces ---------------------------------------------------------
    def gather_agents(self, batch: SceneBatch) -> AgentSet:
        """Flatten the batch's target agents (observed at t0) into rows."""
        scene, slot = torch.nonzero(batch.targets, as_tuple=True)  # (A,), (A,)
        past = batch.past_xy_m[scene, slot]  # (A, tau, 2)
        pv = batch.past_valid[scene, slot]  # (A, tau)
        fut = batch.future_xy_m[scene, slot]  # (A, delta, 2)
        fv = batch.future_valid[scene, slot]  # (A, delta)
        last = past[:, -1]  # (A, 2)
        both = pv[:, -1] & pv[:, -2] if pv.shape[1] > 1 else pv[:, -1] & False
        vel0 = (past[:, -1] - past[:, -2]) / self.cfg.dt_s * both[:, None]  # (A, 2)
        speed0 = torch.linalg.norm(vel0, dim=-1)  # (A,)
        if self.cfg.goal_grid:
            label = goal_cell_labels(fut, fv, last, self.cfg)
        else:
            label = batch.zone[scene, slot]
            label = torch.where((label >= 0) & (label < self.cfg.num_goals), label, -1)
        return AgentSet(scene, slot, past, pv, fut, fv, last, speed0, vel0, label)

    def encode(self, batch: SceneBatch, ag: AgentSet):
        """Stage 1 and 2: (stage1 output, q (A, m), F (A, f), goal logits (A, G) or None)."""
        s1 = self.stage1.scene(batch.bev, batch.static_map)
        q = self.past(ag.past_xy_m, ag.past_valid)  # (A, m)
        feat = self.stage1.agents(s1, ag.scene, q)  # (A, f)
        logits = self.intent(feat) if self.cfg.use_intention else None
        return s1, q, feat, logits

    def conditioning(
        self, q: torch.Tensor, feat: torch.Tensor, goal: torch.Tensor | None, z: torch.Tensor | None
    ) -> torch.Tensor:
        """u = [z * P(F), q, onehot(g), F] for ``M`` samples (already expanded to M rows)."""
        parts = []
        if self.cfg.use_intention:
            assert z is not None and goal is not None
            parts += [z * self.f_mask(feat), q, F.one_hot(goal, self.cfg.num_goals).float()]
        else:
            parts.append(q)
        if self.cfg.decoder_uses_f:
            parts.append(feat)
        return torch.cat(parts, dim=-1)  # (M, u_dim)

    def trajectories(
        self, y_m: torch.Tensor, last_xy_m: torch.Tensor, vel_mps: torch.Tensor
    ) -> torch.Tensor:
        """Read-out points ``(..., T, 2)``, t0 positions and velocities ``(..., 2)`` ->
        ``(..., delta, 2)`` at 10 Hz (:func:`interpolation_matrix`)."""
        seg = vel_mps * (self.cfg.out_step * self.cfg.dt_s)  # the t0 tangent per segment
        anchors = torch.cat([last_xy_m[..., None, :], y_m, seg[..., None, :]], dim=-2)
        return torch.einsum("ft,...tc->...fc", self.interp, anchors)  # (..., delta, 2)

    # -- training ----------------------------------------------------------------
    def forward(self, batch: SceneBatch) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Training pass: posterior z, teacher-forced goal; predictions and losses.

        Returns:
            ``(outputs, losses)``; outputs has ``heat_logits (A, T, S, S)``,
            ``y_m (A, T, 2)``, ``goal_logits (A, G)`` (if any) and the AgentSet
            indices ``scene``/``slot``; losses has ``total`` and every term.
        """
        cfg = self.cfg
        ag = self.gather_agents(batch)
        s1, q, feat, goal_logits = self.encode(batch, ag)
        a = len(ag.scene)
        step = cfg.out_step
        gt = ag.future_xy_m[:, step - 1 :: step]  # (A, T, 2)
        target, inside = target_distributions(
            gt, cfg.out_size_px, cfg.out_res_m, cfg.heatmap_sigma_m
        )
        gt_valid = ag.future_valid[:, step - 1 :: step] & inside  # (A, T)
        has_future = gt_valid.any(-1)  # (A,)
        zero = feat.sum() * 0.0
        terms: dict[str, torch.Tensor] = {}
        if cfg.use_intention:
            assert goal_logits is not None
            known = ag.label >= 0
            terms["intention"] = (
                F.cross_entropy(goal_logits[known], ag.label[known]) if known.any() else zero
            )
            guess = goal_logits.argmax(-1)
            goal = torch.where(known & self.loss_cfg.teacher_forcing, ag.label, guess)  # (A,)
            peak = target / target.amax(dim=(-2, -1), keepdim=True).clamp_min(1e-12)
            c = torch.cat([q, F.one_hot(goal, cfg.num_goals).float()], dim=-1)
            mu, logvar = self.posterior(peak, c)  # (A, z) x2
            z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)  # (A, z)
            kl_dims = losses.kl_per_dim(mu, logvar)  # (A, z)
            terms["kl"] = masked_mean(kl_dims.sum(-1), has_future)
            w = has_future.float()[:, None]
            batch_kl = (kl_dims * w).sum(0) / w.sum().clamp_min(1.0)  # (z,)
            terms["kl_free_bits"] = batch_kl.clamp_min(self.loss_cfg.kl_free_bits).sum()
        else:
            goal, z = None, None
        u = self.conditioning(q, feat, goal, z)  # (A, u_dim)
        skips = self.decoder.scene_skips(s1.scene_ctx)
        context = self.decoder.agent_context(ag.last_xy_m, ag.vel0_mps, skips, ag.scene)
        phase, off_phase = self.decoder(u, context, 1)
        logits = phase_to_grid(phase)  # (A, T, S, S)
        if off_phase is not None:
            offsets = phase_to_grid(off_phase)  # (A, T, 2, S, S)
            y = argmax_offset(logits, offsets, cfg.out_res_m)  # (A, T, 2)
            terms["offset"] = masked_mean(
                offset_loss(offsets, gt, gt_valid, cfg.out_res_m), has_future
            )
        else:
            y = subcell_argmax(logits, cfg.out_res_m)  # (A, T, 2)
        terms["recon"] = masked_mean(
            losses.heatmap_reconstruction(logits, target, gt_valid), has_future
        )
        if self.loss_cfg.use_penalty:
            d_out = downsample_mask(batch.nondrivable, cfg.out_size_px)[ag.scene]  # (A, 1, S, S)
            terms["penetration"] = (
                losses.penetration_penalty(
                    logits, d_out, self.loss_cfg.epsilon_b, self.loss_cfg.penetration_sharpness
                ).mean()
                if a
                else zero
            )
            dt_out = cfg.dt_s * step
            terms["inconsistency"] = (
                losses.inconsistency_penalty(y, ag.last_xy_m, ag.speed0_mps, dt_out).mean()
                if a
                else zero
            )
            terms["dispersion"] = masked_mean(
                losses.dispersion_penalty(y, gt, gt_valid), has_future
            )
        total = terms["recon"] + zero
        total = total + self.loss_cfg.kl_weight * terms.get("kl_free_bits", zero)
        total = total + self.loss_cfg.offset_weight * terms.get("offset", zero)
        total = total + terms.get("intention", zero)
        total = total + self.loss_cfg.zeta * terms.get("penetration", zero)
        total = total + self.loss_cfg.eta * terms.get("inconsistency", zero)
        total = total + self.loss_cfg.mu * terms.get("dispersion", zero)
        terms["total"] = total
        with torch.no_grad():
            err = torch.linalg.norm(y - gt, dim=-1)  # (A, T)
            v = gt_valid.float()
            terms["coarse_ade_m"] = (err * v).sum() / v.sum().clamp_min(1.0)
        outputs = {"heat_logits": logits, "y_m": y, "scene": ag.scene, "slot": ag.slot}
        if goal_logits is not None:
            outputs["goal_logits"] = goal_logits
        return outputs, terms

    # -- inference ---------------------------------------------------------------
    @torch.no_grad()
    def predict(
        self,
        batch: SceneBatch,
        k: int = 1,
        mode: str = "single",
        generator: torch.Generator | None = None,
        goal_temperature: float = 1.0,
        latent_scale: float = 1.0,
    ) -> dict[str, torch.Tensor]:
        """K trajectories per target agent, Stage 1 once per scene, all samples in one decode.

        Args:
            batch: scenes (futures are not used).
            k: samples per agent (``single`` ignores it and returns K copies of z = 0).
            mode: ``single`` / ``best`` / ``prob`` (see :mod:`drogon.sampling`).
            generator: optional RNG for z.
            goal_temperature: ``prob``: allot the samples in proportion to
                ``S_g^(1/T)`` (:func:`drogon.sampling.allot_goals`); 1 = the paper's.
            latent_scale: ``best``/``prob``: z is drawn from ``N(0, s^2 I)`` instead of the
                prior ``N(0, I)``: s > 1 spreads the samples of one intention wider (the
                test-time "truncation trick" of PECNet, Mangalam et al. 2020, who draw
                best-of-20 samples with s = 1.3); 1 = the paper's.

        Returns:
            dict with ``scene``/``slot`` ``(A,)``, ``trajectories_m (A, K, delta, 2)``
            (local frame, 10 Hz), ``weights (A, K)``, ``intention (A, G)`` and
            ``goals (A, K)`` (the intention each sample was conditioned on).
        """
        cfg = self.cfg
        ag = self.gather_agents(batch)
        s1, q, feat, goal_logits = self.encode(batch, ag)
        a = len(ag.scene)
        g = cfg.num_goals
        if goal_logits is not None:
            probs = F.softmax(goal_logits, dim=-1)  # (A, G)
        else:
            probs = torch.full((a, g), 1.0 / g, device=q.device)
        kk = 1 if (mode == "single" or not cfg.generative) else k
        goals, weights = allot_goals(  # (A, kk) x2
            probs, kk, "single" if kk == 1 else mode, goal_temperature
        )
        agent_idx = torch.arange(a, device=q.device).repeat_interleave(kk)  # (A*kk,)
        if cfg.use_intention:
            if kk == 1:
                z = torch.zeros(a * kk, cfg.z_dim, device=q.device)
            else:
                z = torch.randn(a * kk, cfg.z_dim, device=q.device, generator=generator)
                if latent_scale != 1.0:
                    z = z * check_latent_scale(latent_scale)
            u = self.conditioning(q[agent_idx], feat[agent_idx], goals.reshape(-1), z)
        else:
            u = self.conditioning(q[agent_idx], feat[agent_idx], None, None)
        skips = self.decoder.scene_skips(s1.scene_ctx)
        context = self.decoder.agent_context(ag.last_xy_m, ag.vel0_mps, skips, ag.scene)
        y, _ = self.decoder(u, context, kk, points_only=True)  # (A*kk, T, 2)
        traj = self.trajectories(y, ag.last_xy_m[agent_idx], ag.vel0_mps[agent_idx])
        traj = traj.reshape(a, kk, cfg.delta, 2)  # (A, kk, delta, 2)
        if kk != k:
            traj = traj.expand(a, k, cfg.delta, 2).contiguous()
            weights = torch.full((a, k), 1.0 / k, device=q.device)
            goals = goals.expand(a, k).contiguous()
        return {
            "scene": ag.scene,
            "slot": ag.slot,
            "trajectories_m": traj,
            "weights": weights,
            "intention": probs,
            "goals": goals,
        }


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` over ``mask`` (0 if the mask is empty, keeping the graph)."""
    m = mask.float()
    return (x * m).sum() / m.sum().clamp_min(1.0)


def num_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
