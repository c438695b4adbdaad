"""DROGON configuration: five frozen sections, two named sizes and five variants.

The paper (CoRL 2020, sections 3-4 and the supplement) fixes the structure of the
model, ``n = 25`` relation nodes, ``G = 5`` zones, the 160x160 BEV at 0.5 m and
the loss weights ``zeta = 1``, ``eta = 0.1``, ``mu = 0.01``. Everything else
(``tau``, ``delta``, layer sizes, heatmap sigma, optimiser, output resolution)
is left open; the values chosen here are documented field by field below and in
``docs``/README.

A run's :class:`DrogonConfig` is made of five sections, each a frozen dataclass:

* :class:`ModelConfig`: the architecture, the data layout it reads (tau, delta,
  grid) and its task (zones or grid goals). It is all a checkpoint needs to be
  rebuilt, and all ``model.safetensors`` stores (as nanoGPT keeps ``GPTConfig``).
* :class:`LossConfig`: the loss terms and weights.
* :class:`TrainConfig`: optimiser, schedule, batches, frozen stages, seed.
* :class:`DataConfig`: which samples, and the by-scenario split.
* :class:`RunConfig`: how long and how often (steps, logging, checkpoints,
  validation, loader workers): the only section a resumed run may change.

Field names are unique across sections, so ``--set KEY=VALUE``, variants and the
flat dicts of older checkpoints name fields without their section
(:meth:`DrogonConfig.replace`).

Two sizes:

* ``small``: trains on a 2-core CPU. Input rasters are patchified by a stride-4
  stem, heatmaps are predicted on a 40x40 grid (2 m cells) every 5th frame
  (2 Hz, 8 heatmaps for 4 s) and the trajectory is interpolated back to 10 Hz
  from the last observed position.
* ``paper``: GPU-sized: stride-2 stems, wider layers, heatmaps at the input
  resolution (160x160, 0.5 m) for every frame (10 Hz, 40 heatmaps).

Variants are field overrides applied through :func:`make_config`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any, ClassVar

from scenarios.dictio import check_fields, check_keys, unknown_keys_message

LR_SCHEDULES = ("cosine", "step", "constant")
"""Learning-rate schedules after the linear warm-up (``TrainConfig.lr_schedule``)."""

NAME_LIST_FIELDS = frozenset(
    {"include_scenarios", "exclude_scenarios", "include_controls", "exclude_controls", "freeze"}
)
"""Tuple-of-name fields; ``--set KEY=a,b`` gives ``("a", "b")``."""

# variant name -> field overrides (DROGON-E also sets num_goals = node_grid**2 = 25)
VARIANTS: dict[str, dict[str, Any]] = {
    "drogon": {},
    "wo-intention": {"use_intention": False},
    "wo-map": {"use_map": False},
    "wo-penalty": {"use_penalty": False},
    "drogon-e": {"goal_grid": True, "num_goals": 25},
}


class _Section:
    """(De)serialisation shared by the sections (frozen dataclasses)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict of all fields (tuples become lists)."""
        return {
            k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(self).items()  # type: ignore[call-overload]
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str | None = None) -> Any:
        """Build the section from a dict; unknown keys are rejected by name
        (:func:`scenarios.dictio.check_fields`; ``where`` names where the dict came from)."""
        fields = check_fields(cls, data, where=where)
        kwargs = {}
        for key, value in data.items():
            default = fields[key].default
            if key in NAME_LIST_FIELDS and isinstance(value, str):  # "a,b" from --set
                value = [v.strip() for v in value.split(",") if v.strip()]
            kwargs[key] = tuple(value) if isinstance(default, tuple) else value
        return cls(**kwargs)


def _positive(obj: Any, *names: str) -> None:
    for name in names:
        if getattr(obj, name) <= 0:
            raise ValueError(f"{name} must be > 0, got {getattr(obj, name)}")


def _names(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, tuple):
            raise ValueError(f"{name} must be a tuple of names, got {value!r}")
        bad = [v for v in value if not isinstance(v, str) or not v]
        if bad:
            raise ValueError(f"{name} must hold non-empty names, got {bad}")


@dataclass(frozen=True)
class ModelConfig(_Section):
    """The architecture of one DROGON model, the data layout it reads and its task.

    Attributes:
        name: size name (``small`` / ``paper`` / custom), for logs.
        variant: one of :data:`VARIANTS`.
        tau: observed frames (10 = 1 s at 10 Hz). The paper leaves tau open.
        delta: predicted frames (40 = 4 s at 10 Hz, the paper's longest horizon).
        dt_s: frame step of the data in seconds (10 Hz as HID).
        grid_size_px: input BEV cells per side (paper: 160).
        grid_res_m: input BEV cell size (paper: 0.5 m).
        out_size_px: heatmap grid cells per side; must divide ``grid_size_px``.
            ``small``: 40 (2 m cells), ``paper``: 160.
        out_step: predict a heatmap every ``out_step`` frames (``delta`` must be a
            multiple). ``small``: 5 (2 Hz), ``paper``: 1. The 10 Hz trajectory is
            rebuilt by linear interpolation from the last observed position.
        stem_channels: widths of the per-frame 2D conv stem. The first layer has
            kernel = stride = ``stem_first_stride`` (a patchify layer when 4);
            the rest are 3x3 stride 2. The stem output must be 4x the node grid.
        stem_first_stride: stride of the stem's first layer (small: 4, paper: 2).
        map_channels: width of the map (M) stem output, same layout as the BEV stem.
        conv3d_channels: width of the first of the two stride-2 3D convs (time x
            space) that turn the stem output into the 5x5 node grid; the second
            emits ``d`` channels.
        conv3d_time_stride: temporal stride of the first 3D conv (2 halves the
            heaviest layer of training; the nodes average over time anyway).
        node_grid: nodes per side (paper: 5, so n = 25).
        d: node feature size (after appending the node's 2 grid coordinates the
            pair input is ``2 * (d + 2)``).
        rel_dim: size of the relation feature r_ij = phi(v_i || v_j).
        theta_hidden: hidden width of theta(r_ij, q^k).
        f_dim: size of f_ij^k and of F^k.
        m: size of the past-motion context q^k.
        q_hidden: hidden width of the past-trajectory MLP.
        z_dim: CVAE latent size.
        intent_hidden: hidden width of the intention head (FC + ReLU + FC).
        enc_channels: widths of the CVAE encoder convs over the future heatmaps.
        dec_channels: decoder widths, one per decoder level from the seed grid
            (``out_size_px / 2**len(dec_channels)``) up to half the output grid;
            each level ends in a sub-pixel conv (conv to 4x channels + pixel
            shuffle) that doubles the grid; the last one emits the logits.
        dec_up_kernel: kernel of those sub-pixel convs (1 keeps ``small`` fast on
            a CPU: the last one writes ``K * N * delta_out * S * S`` values).
        skip_channels: per-level scene-context channels the decoder receives
            (1x1 conv of the time-averaged stem features, shared by all agents).
        decoder_uses_f: also give F^k itself to the predictor besides z*F and c
            (the paper's text only names z masked by F and c; with a N(0, I) z the
            masked term alone carries F only through noise, so default True).
        kinematic_context: give the predictor, per agent and heatmap, each cell's
            offset from the constant-velocity point (t0 position + observed
            velocity x step time): as context channels at every decoder level and
            through a small per-cell MLP added to the logits at the output grid.
            Not in the paper: it lets a coarse grid place the near-future maxima
            to a fraction of a cell (without it the 0.5-1 s error stays near a cell).
        offset_head: give every heatmap cell a regressed sub-cell offset (two more
            decoder output channels per step, CenterNet-style) and read each point
            as the arg-max cell's centre plus its offset, instead of the parabola
            through the arg-max's neighbours. With ``kinematic_context`` the offset
            also gets a per-cell MLP of the cell's offset from the constant-velocity
            point, so the coarse grid no longer floors the error at a fraction of a
            cell. False: the paper-literal read-out.
        offset_max_cells: bound of the offset (``b * tanh(raw / b)``), cells.
        anchor_head: per sample, an MLP of the conditioning vector u (z, q, the
            intention, F) moves an anchor away from the constant-velocity point of
            each step; a Gaussian bump of learnt weight and width around the anchor
            is added to the logits (and, with ``offset_head``, a pull of the offsets
            toward it). It gives z a direct, cheap lever on where each heatmap
            peaks, which the decoder's seed grid alone did not (the latent collapsed
            onto the prior: ~0.03 nats per dimension). Needs ``kinematic_context``.
        heatmap_sigma_m: std of the Gaussian target heatmaps, metres.
        num_goals: G: 5 zones (DROGON) or 25 grid cells (DROGON-E).
        use_intention: Stage 2 and intention conditioning (False: w/o Intention,
            deterministic: no intention head, no CVAE encoder, z = 0).
        use_map: feed the static map M to Stage 1 (False: w/o Map).
        goal_grid: goal labels from a node_grid x node_grid cell of the final
            position (DROGON-E).
        goal_anchor: ``scene``: the cells tile the BEV extent (16 m cells for
            80 m; suits vehicles crossing an intersection); ``agent``: the cells
            are ``goal_cell_m`` wide and centred on the agent's t0 position, the
            label being the cell of the displacement (``drogon.data.goals``, for
            pedestrians).
        goal_cell_m: goal cell size for ``goal_anchor="agent"``.
    """

    name: str = "small"
    variant: str = "drogon"
    tau: int = 10
    delta: int = 40
    dt_s: float = 0.1
    grid_size_px: int = 160
    grid_res_m: float = 0.5
    out_size_px: int = 40
    out_step: int = 5
    stem_channels: tuple[int, ...] = (16, 32)
    stem_first_stride: int = 4
    map_channels: int = 8
    conv3d_channels: int = 32
    conv3d_time_stride: int = 2
    node_grid: int = 5
    d: int = 48
    rel_dim: int = 64
    theta_hidden: int = 64
    f_dim: int = 64
    m: int = 32
    q_hidden: int = 64
    z_dim: int = 16
    intent_hidden: int = 64
    enc_channels: tuple[int, int] = (16, 32)
    dec_channels: tuple[int, ...] = (16, 8)
    dec_up_kernel: int = 1
    skip_channels: int = 6
    decoder_uses_f: bool = True
    kinematic_context: bool = True
    offset_head: bool = True
    offset_max_cells: float = 1.5
    anchor_head: bool = True
    heatmap_sigma_m: float = 2.0
    num_goals: int = 5
    use_intention: bool = True
    use_map: bool = True
    goal_grid: bool = False
    goal_anchor: str = "scene"
    goal_cell_m: float = 2.0

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; known: {sorted(VARIANTS)}")
        if self.grid_size_px % self.out_size_px:
            raise ValueError(
                f"out_size_px={self.out_size_px} must divide grid_size_px={self.grid_size_px}"
            )
        if self.delta % self.out_step:
            raise ValueError(f"delta={self.delta} must be a multiple of out_step={self.out_step}")
        if self.dec_up_kernel not in (1, 3):
            raise ValueError(f"dec_up_kernel must be 1 or 3, got {self.dec_up_kernel}")
        levels = len(self.dec_channels)
        if self.out_size_px % (2**levels):
            raise ValueError(
                f"out_size_px={self.out_size_px} must be divisible by 2**len(dec_channels)="
                f"{2**levels}"
            )
        stem_down = self.stem_first_stride * 2 ** (len(self.stem_channels) - 1)
        if self.grid_size_px // stem_down != 4 * self.node_grid:
            raise ValueError(
                f"the stem maps {self.grid_size_px} px to {self.grid_size_px // stem_down}; the "
                f"two stride-2 3D convs need 4 * node_grid = {4 * self.node_grid}: adjust "
                "stem_channels or stem_first_stride"
            )
        if self.goal_grid and self.num_goals != self.node_grid**2:
            raise ValueError(
                f"goal_grid needs num_goals = node_grid**2 = {self.node_grid**2}, "
                f"got {self.num_goals}"
            )
        if self.anchor_head and not self.kinematic_context:
            raise ValueError("anchor_head needs kinematic_context (it moves the CV point)")
        if self.goal_anchor not in ("scene", "agent"):
            raise ValueError(f"goal_anchor must be 'scene' or 'agent', got {self.goal_anchor!r}")
        _positive(self, "tau", "delta", "z_dim", "d", "m")

    # derived sizes -------------------------------------------------------
    @property
    def delta_out(self) -> int:
        """Number of predicted heatmaps (``delta / out_step``)."""
        return self.delta // self.out_step

    @property
    def out_res_m(self) -> float:
        """Heatmap cell size in metres."""
        return self.grid_size_px * self.grid_res_m / self.out_size_px

    @property
    def extent_m(self) -> float:
        """Side length of the BEV and heatmap grids, metres."""
        return self.grid_size_px * self.grid_res_m

    @property
    def generative(self) -> bool:
        """True when the model has a CVAE (every variant except w/o Intention)."""
        return self.use_intention

    @classmethod
    def from_json(cls, text: str) -> ModelConfig:
        return cls.from_dict(json.loads(text))

    @classmethod
    def from_stored(cls, text: str, where: str | None = None) -> ModelConfig:
        """The model config stored with a checkpoint, by this or an earlier version.

        Earlier versions stored the whole run config as one flat dict: the fields of
        the other sections are dropped. Architecture fields a version lacked take
        the value that rebuilds its model (:data:`LEGACY_DEFAULTS`)."""
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError(f"a stored model config is a JSON object, got {type(data).__name__}")
        if "model" in data and isinstance(data["model"], dict):  # a whole DrogonConfig
            data = data["model"]
        own = {f.name for f in dataclasses.fields(cls)}
        other = set(FIELD_SECTION) - own
        data = {k: v for k, v in data.items() if k not in other}
        return cls.from_dict({**LEGACY_DEFAULTS, **data}, where)


@dataclass(frozen=True)
class LossConfig(_Section):
    """The loss: the paper's terms, their weights, and the extra terms' weights.

    Attributes:
        use_penalty: add the three penalties to the loss (False: w/o Penalty).
        zeta: penetration weight (paper: 1).
        eta: inconsistency weight (paper: 0.1).
        mu: dispersion weight (paper: 0.01).
        kl_weight: weight of the KL term in -L_C (1 = the plain ELBO).
        kl_free_bits: "free bits" (Kingma et al. 2016): each latent dimension's
            batch-mean KL counts as at least this many nats, so the posterior does
            not collapse onto the prior (it does within ~100 steps without: the
            goal one-hot already tells the decoder most of the future, and then
            Best-K samples are all alike). 0 = the plain KL.
        offset_weight: weight of the offset regression (smooth L1 in cells, over the
            ground-truth cell and its 8 neighbours).
        epsilon_b: threshold of B(.) relative to each heatmap's peak.
        penetration_sharpness: slope of the sigmoid standing in for the step in B.
        teacher_forcing: condition the decoder on the ground-truth intention while
            training (the estimate is used at test time).
    """

    use_penalty: bool = True
    zeta: float = 1.0
    eta: float = 0.1
    mu: float = 0.01
    kl_weight: float = 1.0
    kl_free_bits: float = 0.1
    offset_weight: float = 1.0
    epsilon_b: float = 0.1
    penetration_sharpness: float = 50.0
    teacher_forcing: bool = True


@dataclass(frozen=True)
class TrainConfig(_Section):
    """How the weights are optimised.

    Attributes:
        optimizer: ``adamw`` (the only one implemented; the paper leaves it open).
        lr: peak learning rate (linear warm-up, then cosine to ``lr_min_ratio``).
        lr_schedule: after the warm-up: ``cosine`` (to ``lr_min_ratio``), ``step``
            (times ``lr_step_gamma`` every ``lr_step_every`` steps) or ``constant``.
        lr_min_ratio: final learning rate as a fraction of ``lr``.
        warmup_steps: linear warm-up length.
        lr_step_every: steps between decays of the ``step`` schedule (0: a third of
            the steps after the warm-up).
        lr_step_gamma: factor of each ``step`` decay.
        weight_decay: AdamW weight decay.
        grad_clip: max gradient norm (0 = off).
        batch_size: scenes per step and process (each scene holds all its agents).
        max_agents: at most this many target agents per scene in a training batch
            (a random subset beyond it), bounding memory.
        freeze: stages whose parameters are not trained (:data:`drogon.stages.STAGES`:
            ``stems``, ``relational``, ``past``, ``intention``, ``cvae``,
            ``decoder``); they are kept out of the optimiser and in eval mode.
        seed: seed of initialisation, data order and sampling.
    """

    optimizer: str = "adamw"
    lr: float = 2e-3
    lr_schedule: str = "cosine"
    lr_min_ratio: float = 0.05
    warmup_steps: int = 100
    lr_step_every: int = 0
    lr_step_gamma: float = 0.1
    weight_decay: float = 1e-4
    grad_clip: float = 5.0
    batch_size: int = 8
    max_agents: int = 32
    freeze: tuple[str, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        if self.optimizer != "adamw":
            raise ValueError(f"optimizer must be 'adamw', got {self.optimizer!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(
                f"unknown lr_schedule {self.lr_schedule!r}; known: {list(LR_SCHEDULES)}"
            )
        if self.lr_step_every < 0 or not 0 < self.lr_step_gamma <= 1:
            raise ValueError(
                f"lr_step_every must be >= 0 and 0 < lr_step_gamma <= 1, got "
                f"{self.lr_step_every} and {self.lr_step_gamma}"
            )
        _names(self, "freeze")
        _positive(self, "batch_size")


@dataclass(frozen=True)
class DataConfig(_Section):
    """Which samples a run trains on, and their split by scenario.

    Attributes:
        split_seed: seed of the by-scenario train/val/test split.
        split_fractions: (train, val, test) fractions of scenarios.
        include_scenarios: train only on samples of these scenario names (empty: all);
            applied before the split (:mod:`drogon.selection`).
        exclude_scenarios: leave these scenario names out of the run.
        include_controls: keep only scenarios whose junction control kind is one of
            these (``traffic_light``, ``priority``, ``all_way_stop``,
            ``right_before_left``; read from a generate folder's scenario specs).
        exclude_controls: leave out scenarios with these junction control kinds, e.g.
            to hold a scenario family out of pretraining.
    """

    split_seed: int = 0
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    include_scenarios: tuple[str, ...] = ()
    exclude_scenarios: tuple[str, ...] = ()
    include_controls: tuple[str, ...] = ()
    exclude_controls: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _names(
            self, "include_scenarios", "exclude_scenarios", "include_controls", "exclude_controls"
        )
        if len(self.split_fractions) != 3 or abs(sum(self.split_fractions) - 1.0) > 1e-6:
            raise ValueError(
                f"split_fractions must be 3 numbers summing to 1, got {self.split_fractions}"
            )


@dataclass(frozen=True)
class RunConfig(_Section):
    """How long a run trains and how often it logs, checkpoints and validates: the
    one section a resumed run may change.

    Attributes:
        max_steps: optimiser steps of the run.
        log_every: steps between TensorBoard scalars.
        ckpt_every: steps between checkpoints (atomic).
        eval_every: steps between validation passes (0 = only at the end). Each pass
            keeps the checkpoint of the lowest validation FDE in ``best/``.
        early_stop_patience: stop once this many validation passes in a row have not
            improved on the best validation FDE (0 = run to ``max_steps``).
        val_batches: validation batches per pass (bounds validation time).
        num_workers: DataLoader worker processes.
        cache_samples: keep the training samples in memory after their first read
            (rasters as uint8: ~0.8 MB of arrays, ~1.1 MB of process memory per
            160x160 scene; only with ``num_workers = 0``).
            Reading and decompressing a shard sample costs more than a training
            step of it on a 2-core CPU.
    """

    max_steps: int = 6000
    log_every: int = 20
    ckpt_every: int = 200
    eval_every: int = 1000
    early_stop_patience: int = 0
    val_batches: int = 20
    num_workers: int = 0
    cache_samples: bool = True

    def __post_init__(self) -> None:
        _positive(self, "max_steps")


SECTIONS: dict[str, type[_Section]] = {
    "model": ModelConfig,
    "loss": LossConfig,
    "train": TrainConfig,
    "data": DataConfig,
    "run": RunConfig,
}
"""The sections of :class:`DrogonConfig`, by attribute name."""

FIELD_SECTION: dict[str, str] = {
    f.name: s
    for s, cls in SECTIONS.items()
    for f in dataclasses.fields(cls)  # type: ignore[arg-type]
}
"""Section of every field (names are unique across sections)."""

RESUMABLE_SECTIONS = frozenset({"run"})
"""Sections whose fields may differ when a run is resumed (the rest must match)."""


@dataclass(frozen=True)
class DrogonConfig:
    """One DROGON training run: its model and how it is trained (see the module doc)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    data: DataConfig = field(default_factory=DataConfig)
    run: RunConfig = field(default_factory=RunConfig)

    what: ClassVar[str] = "DrogonConfig keys"

    def __post_init__(self) -> None:
        for name, cls in SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise TypeError(f"DrogonConfig.{name} must be a {cls.__name__}")

    def flat(self) -> dict[str, Any]:
        """Every field by its own name, JSON-able (the ``--set`` view)."""
        out: dict[str, Any] = {}
        for name in SECTIONS:
            out.update(getattr(self, name).to_dict())
        return out

    def replace(self, **changes: Any) -> DrogonConfig:
        """A copy with fields replaced by their flat names (routed to their sections).

        Raises:
            ValueError: an unknown field (named, with the known ones) or an invalid value.
        """
        check_keys(changes, FIELD_SECTION, self.what)
        by_section: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            by_section.setdefault(FIELD_SECTION[key], {})[key] = value
        parts = {}
        for name, values in by_section.items():
            parts[name] = SECTIONS[name].from_dict({**getattr(self, name).to_dict(), **values})
        return dataclasses.replace(self, **parts)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """``{section: {field: value}}``, JSON-able."""
        return {name: getattr(self, name).to_dict() for name in SECTIONS}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str | None = None) -> DrogonConfig:
        """Build a run config from ``{section: {field: value}}``, or from a flat
        ``{field: value}`` dict (as older versions stored it); fields left out take
        their defaults. Unknown sections or keys are rejected by name."""
        if not isinstance(data, dict):
            raise ValueError(f"{where + ': ' if where else ''}a config is a JSON object")
        if not any(k in SECTIONS for k in data):  # flat
            unknown = sorted(set(data) - set(FIELD_SECTION))
            if unknown:
                raise ValueError(unknown_keys_message(unknown, FIELD_SECTION, cls.what, where))
            return cls().replace(**data)
        check_keys(data, SECTIONS, "DrogonConfig sections", where)
        parts = {}
        for name, values in data.items():
            here = f"{where}: {name}" if where else name
            if not isinstance(values, dict):
                raise ValueError(f"{here}: a config section is a JSON object, got {values!r}")
            parts[name] = SECTIONS[name].from_dict(values, where=here)
        return cls(**parts)

    @classmethod
    def from_json(cls, text: str) -> DrogonConfig:
        return cls.from_dict(json.loads(text))

    @classmethod
    def from_stored(cls, text: str) -> DrogonConfig:
        """A run config saved by this or an earlier version (a flat dict); model fields
        an earlier version lacked take the value that reproduces its model
        (:data:`LEGACY_DEFAULTS`), others the default."""
        data = json.loads(text)
        if isinstance(data, dict) and not any(k in SECTIONS for k in data):  # flat, older
            data = {**LEGACY_DEFAULTS, **data}
        elif isinstance(data, dict) and isinstance(data.get("model"), dict):
            data = {**data, "model": {**LEGACY_DEFAULTS, **data["model"]}}
        return cls.from_dict(data)


SMALL = DrogonConfig()

PAPER = DrogonConfig().replace(
    name="paper",
    out_size_px=160,
    out_step=1,
    stem_channels=(32, 64, 64),
    stem_first_stride=2,
    map_channels=16,
    conv3d_channels=64,
    d=96,
    rel_dim=128,
    theta_hidden=128,
    f_dim=128,
    m=64,
    q_hidden=128,
    z_dim=32,
    intent_hidden=128,
    enc_channels=(32, 64),
    dec_channels=(64, 48, 32, 16),
    dec_up_kernel=3,
    skip_channels=8,
    heatmap_sigma_m=1.0,
    lr=1e-3,
    batch_size=16,
    max_steps=40000,
    ckpt_every=1000,
    eval_every=2000,
    num_workers=8,
    cache_samples=False,
)

CONFIGS: dict[str, DrogonConfig] = {"small": SMALL, "paper": PAPER}

# model fields added after checkpoints were first written, with the value that
# rebuilds those older checkpoints' architecture when the field is missing
LEGACY_DEFAULTS: dict[str, Any] = {
    "kinematic_context": False,
    "conv3d_time_stride": 1,
    "offset_head": False,
    "anchor_head": False,
}

# human-readable method names used in the result tables
VARIANT_TITLES: dict[str, str] = {
    "drogon": "DROGON",
    "wo-intention": "w/o Intention",
    "wo-map": "w/o Map",
    "wo-penalty": "w/o Penalty",
    "drogon-e": "DROGON-E",
}


def make_config(
    size: str = "small", variant: str = "drogon", overrides: dict[str, Any] | None = None
) -> DrogonConfig:
    """A named size with a variant and optional field overrides (flat names) applied.

    Raises:
        ValueError: unknown size, variant or override key.
    """
    if size not in CONFIGS:
        raise ValueError(f"unknown config {size!r}; known: {sorted(CONFIGS)}")
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; known: {sorted(VARIANTS)}")
    return CONFIGS[size].replace(variant=variant, **VARIANTS[variant], **(overrides or {}))


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Parse ``key=value`` strings (values as JSON, else strings) against the fields.

    Raises:
        ValueError: malformed item or unknown key (named).
    """
    raws: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        raws[key.strip()] = raw
    check_keys(raws, FIELD_SECTION, "config key(s)", "--set")
    out: dict[str, Any] = {}
    for key, raw in raws.items():
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out
