"""Training loop: resumable, logged, single process or torch DDP (``torchrun``).

``train(cfg, samples, out_dir)`` trains on the ``train`` split (by intersection,
:mod:`drogon.splits`) of any ``Sequence[SceneSample]`` and writes to ``out_dir``.
It is :class:`Trainer` in four parts: set-up (data, model, optimiser, resume),
one optimiser step, validation (with the best checkpoint), and checkpointing;
``Trainer.fit`` runs them in a loop. Outputs:

* ``state.pt`` every ``ckpt_every`` steps and at the end (resume state),
* ``model.safetensors`` at the same times (weights + config + meta),
* ``tb/`` TensorBoard scalars (every loss term, learning rate, samples/s, validation),
* ``config.json`` and ``splits.json`` (the scenarios of each split).

Running the same command again after a kill resumes from ``state.pt``: the
step count, optimiser, scheduler, RNG and the position in the data order all
continue (the data order is a pure function of seed, epoch and rank). A resumed
run may change only its :class:`~drogon.config.RunConfig` (steps, cadences,
loader); a change to the model, loss, training or data sections is refused by name.

Under ``torchrun`` (``WORLD_SIZE > 1``) each process trains on its own shard
of every epoch through :class:`torch.nn.parallel.DistributedDataParallel`
(NCCL on CUDA, gloo on CPU); rank 0 writes the outputs.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader
from tqdm import tqdm

from drogon.batching import TrainCollate
from drogon.checkpoint import STATE_FILE, load_state, save_model, save_state
from drogon.config import FIELD_SECTION, RESUMABLE_SECTIONS, SECTIONS, DrogonConfig
from drogon.model import Drogon, num_parameters
from drogon.samples import CachedSamples, scenario_of
from drogon.selection import select_samples
from drogon.splits import SubsetSequence, split_indices
from drogon.stages import freeze_stages, train_mode, trainable_parameters
from scenarios.atomic import atomic_write_text

log = logging.getLogger(__name__)

BEST_DIR = "best"
"""Run sub-folder with the checkpoint of the lowest validation FDE so far."""


class TrainError(ValueError):
    """Training cannot start (bad data, mismatching resume, ...)."""


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def dist_from_env() -> DistInfo:
    """Rank/world from torchrun's environment (1 process without it)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return DistInfo(
        rank=int(os.environ.get("RANK", "0")),
        world=world,
        local_rank=int(os.environ.get("LOCAL_RANK", "0")),
    )


def pick_device(device: str, info: DistInfo) -> torch.device:
    """``auto`` -> CUDA (this rank's GPU) when available, else CPU."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda":
        return torch.device("cuda", info.local_rank % max(torch.cuda.device_count(), 1))
    return torch.device(device)


class EpochBatchSampler:
    """Batches of indices: a fresh permutation per epoch, sharded by rank, resumable.

    Epoch ``e``'s order is ``randperm(n)`` from a generator seeded with
    ``seed * 1000003 + e``; rank ``r`` of ``w`` takes every ``w``-th index from
    ``r`` (the tail is dropped so all ranks see the same number of batches).
    Global step ``s`` is batch ``s % batches_per_epoch`` of epoch
    ``s // batches_per_epoch``, so starting at ``start_step`` reproduces the
    uninterrupted order.
    """

    def __init__(
        self,
        n: int,
        batch_size: int,
        seed: int,
        start_step: int,
        stop_step: int,
        rank: int = 0,
        world: int = 1,
    ) -> None:
        if n < world:
            raise TrainError(f"{n} training samples cannot be shared by {world} processes")
        self.n, self.seed, self.rank, self.world = n, seed, rank, world
        per_rank = n // world
        self.batch_size = min(batch_size, per_rank)
        self.batches_per_epoch = per_rank // self.batch_size
        self.start, self.stop = start_step, stop_step

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def epoch_batches(self, epoch: int) -> list[list[int]]:
        gen = torch.Generator().manual_seed(self.seed * 1000003 + epoch)
        perm = torch.randperm(self.n, generator=gen).tolist()
        mine = perm[self.rank :: self.world][: self.n // self.world]
        b = self.batch_size
        return [mine[i * b : (i + 1) * b] for i in range(self.batches_per_epoch)]

    def __iter__(self) -> Iterator[list[int]]:
        step = self.start
        while step < self.stop:
            epoch, within = divmod(step, self.batches_per_epoch)
            batches = self.epoch_batches(epoch)
            for batch in batches[within:]:
                if step >= self.stop:
                    return
                yield batch
                step += 1


def lr_factor(step: int, cfg: DrogonConfig) -> float:
    """Linear warm-up over ``warmup_steps``, then ``lr_schedule``.

    ``cosine``: from 1 to ``lr_min_ratio`` at ``max_steps``; ``step``: times
    ``lr_step_gamma`` every ``lr_step_every`` steps (0: a third of the rest);
    ``constant``: 1.
    """
    tc = cfg.train
    if step < tc.warmup_steps:
        return (step + 1) / tc.warmup_steps
    span = max(cfg.run.max_steps - tc.warmup_steps, 1)
    if tc.lr_schedule == "constant":
        return 1.0
    if tc.lr_schedule == "step":
        every = tc.lr_step_every or max(span // 3, 1)
        return tc.lr_step_gamma ** ((step - tc.warmup_steps) // every)
    prog = min((step - tc.warmup_steps) / span, 1.0)
    return tc.lr_min_ratio + (1 - tc.lr_min_ratio) * 0.5 * (1 + math.cos(math.pi * prog))


def check_resume(saved: DrogonConfig, cfg: DrogonConfig) -> None:
    """Raise if a resumed run changes a field outside :data:`RESUMABLE_SECTIONS`,
    naming each field and its section (``model``: the architecture)."""
    a, b = saved.flat(), cfg.flat()
    diff = sorted(k for k in a if a[k] != b[k] and FIELD_SECTION[k] not in RESUMABLE_SECTIONS)
    if diff:
        changes = ", ".join(f"{FIELD_SECTION[k]}.{k}: {a[k]!r} -> {b[k]!r}" for k in diff)
        keep = sorted(set(SECTIONS) - RESUMABLE_SECTIONS)
        raise TrainError(
            f"the run folder holds a run with another config ({changes}); use a new --out, "
            f"or keep the {', '.join(keep)} sections and change only "
            f"{', '.join(sorted(RESUMABLE_SECTIONS))} fields "
            f"({sorted(k for k, v in FIELD_SECTION.items() if v in RESUMABLE_SECTIONS)})"
        )


def rng_state(device: torch.device) -> dict[str, Any]:
    out: dict[str, Any] = {"torch": torch.get_rng_state()}
    if device.type == "cuda":
        out["cuda"] = torch.cuda.get_rng_state(device)
    return out


def set_rng_state(state: dict[str, Any], device: torch.device) -> None:
    torch.set_rng_state(state["torch"])
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)


@torch.no_grad()
def validate(model: Drogon, loader: DataLoader, device: torch.device, max_batches: int) -> dict:
    """Mean loss terms and single-modal ADE/FDE at the full horizon on ``max_batches``."""
    model.eval()
    sums: dict[str, float] = {}
    n = 0
    ade = fde = cv_ade = cv_fde = fde_g = cv_fde_g = 0.0
    agents = agents_g = 0
    for i, batch in enumerate(loader):
        if i >= max_batches:
            break
        batch = batch.to(device)
        _, terms = model(batch)
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + float(v)
        n += 1
        pred = model.predict(batch, k=1, mode="single")
        gt = batch.future_xy_m[pred["scene"], pred["slot"]]
        fv = batch.future_valid[pred["scene"], pred["slot"]]
        err = torch.linalg.norm(pred["trajectories_m"][:, 0] - gt, dim=-1)
        ok = fv[:, -1]
        half = 0.5 * model.cfg.extent_m
        inside = ((gt.abs() < half).all(-1) | ~fv).all(-1)  # the grid can hold the future
        v = fv.float()
        ade += float(((err * v).sum(-1) / v.sum(-1).clamp_min(1))[ok].sum())
        fde += float(err[ok, -1].sum())
        agents += int(ok.sum())
        # the constant-velocity reference on the same agents (t0 velocity, 10 Hz)
        past = batch.past_xy_m[pred["scene"], pred["slot"]]  # (A, tau, 2)
        pv = batch.past_valid[pred["scene"], pred["slot"]]
        vel = (past[:, -1] - past[:, -2]) * (pv[:, -1] & pv[:, -2])[:, None].float()  # per frame
        steps = torch.arange(1, gt.shape[1] + 1, device=gt.device, dtype=gt.dtype)
        cv = past[:, -1, None] + vel[:, None] * steps[None, :, None]  # (A, delta, 2)
        cv_err = torch.linalg.norm(cv - gt, dim=-1)
        cv_ade += float(((cv_err * v).sum(-1) / v.sum(-1).clamp_min(1))[ok].sum())
        cv_fde += float(cv_err[ok, -1].sum())
        okg = ok & inside
        fde_g += float(err[okg, -1].sum())
        cv_fde_g += float(cv_err[okg, -1].sum())
        agents_g += int(okg.sum())
    model.train()
    out = {f"val/{k}": v / max(n, 1) for k, v in sums.items()}
    if agents:
        out["val/ade_m_full"] = ade / agents
        out["val/fde_m_full"] = fde / agents
        out["val/cv_ade_m_full"] = cv_ade / agents
        out["val/cv_fde_m_full"] = cv_fde / agents
    if agents_g:  # agents whose future stays on the grid, as `evaluate` counts them
        out["val/fde_m_ingrid"] = fde_g / agents_g
        out["val/cv_fde_m_ingrid"] = cv_fde_g / agents_g
    return out


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=True))


class Trainer:
    """One training run in four parts: set-up (:meth:`__init__`), :meth:`step`,
    :meth:`validate` and :meth:`checkpoint`; :meth:`fit` loops over them.

    Args:
        cfg: the run config (model, loss, training, data and run sections).
        samples: all samples; the train/val split is taken by scenario.
        out_dir: run folder (created; resumed if it holds ``state.pt``).
        device: ``auto``, ``cpu`` or ``cuda``.
        data_spec: where the samples came from (stored in the checkpoint meta).
        command: the command line that started the run (stored in the meta).
        progress: show a tqdm bar (rank 0).
        init_from: start a new run from these weights (a model checkpoint with the
            same architecture), e.g. to finetune; ignored when resuming.
        splits: explicit ``{"train": [...], "val": [...]}`` indices into ``samples``
            (a dataset's own split, e.g. an ETH/UCY fold) instead of the split by scenario.

    Raises:
        TrainError: an empty train split, everything frozen, a resume with another
            config, or ``init_from`` of another architecture.
    """

    def __init__(
        self,
        cfg: DrogonConfig,
        samples: Sequence,
        out_dir: str | Path,
        device: str = "auto",
        data_spec: str = "",
        command: str = "",
        progress: bool = True,
        init_from: str | Path | None = None,
        splits: dict[str, Sequence[int]] | None = None,
    ) -> None:
        self.cfg, self.progress = cfg, progress
        self.info = info = dist_from_env()
        self.dev = dev = pick_device(device, info)
        self.out = out = Path(out_dir)
        if info.world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
        if dev.type == "cuda":
            torch.cuda.set_device(dev)
        if info.is_main:
            out.mkdir(parents=True, exist_ok=True)
        train_set, val_set, splits, samples = self._split(samples, splits)

        torch.manual_seed(cfg.train.seed)
        self.model = model = Drogon(cfg.model, cfg.loss).to(dev)
        self.frozen = freeze_stages(model, cfg.train.freeze)
        params = trainable_parameters(model)
        if not params:
            raise TrainError(f"freeze={list(cfg.train.freeze)} leaves no parameter to train")
        self.opt = torch.optim.AdamW(params, lr=cfg.train.lr, weight_decay=cfg.train.weight_decay)
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, lambda s: lr_factor(s, cfg))
        self.step_count = 0
        self.best: dict[str, Any] = {"fde_m": float("inf"), "step": 0, "evals_since": 0}
        self.state_path = out / STATE_FILE
        self._resume_or_init(init_from)

        self.net: torch.nn.Module = model
        if info.world > 1:
            self.net = torch.nn.parallel.DistributedDataParallel(
                model, device_ids=[dev.index] if dev.type == "cuda" else None
            )
        self.sampler = EpochBatchSampler(
            len(train_set),
            cfg.train.batch_size,
            cfg.train.seed,
            self.step_count,
            cfg.run.max_steps,
            info.rank,
            info.world,
        )
        collate = TrainCollate(cfg.train.max_agents)
        self.loader = DataLoader(
            train_set,
            batch_sampler=self.sampler,
            collate_fn=collate,
            num_workers=cfg.run.num_workers,
            pin_memory=dev.type == "cuda",
            persistent_workers=False,
            # its own generator, so creating the iterator does not draw from the global
            # RNG (which would shift the z samples of a resumed run)
            generator=torch.Generator().manual_seed(cfg.train.seed + self.step_count),
        )
        self.val_loader = (
            DataLoader(
                val_set,
                batch_size=self.sampler.batch_size,
                shuffle=False,
                collate_fn=collate,
                num_workers=0,
            )
            if len(val_set)
            else None
        )
        self.meta = {
            "data": data_spec,
            "init_from": str(init_from) if init_from else None,
            "command": command,
            "config": cfg.to_dict(),
            "split_seed": cfg.data.split_seed,
            "split_fractions": list(cfg.data.split_fractions),
            "num_train_samples": len(train_set),
            "num_val_samples": len(val_set),
            "world_size": info.world,
            "parameters": num_parameters(model),
            "trainable_parameters": sum(p.numel() for p in params),
            "frozen": list(cfg.train.freeze),
        }
        self.writer = None
        self.val_result: dict[str, float] = {}
        if info.is_main:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(out / "tb"))
            _write_json(out / "config.json", cfg.to_dict())
            names = {s: sorted({scenario_of(samples, i) for i in idx}) for s, idx in splits.items()}
            _write_json(out / "splits.json", names)
            log.info(
                "training %s/%s (%d parameters) on %d samples (%d val) from %s, %s x%d",
                cfg.model.name,
                cfg.model.variant,
                self.meta["parameters"],
                len(train_set),
                len(val_set),
                data_spec or "memory",
                dev,
                info.world,
            )

    # -- set-up ------------------------------------------------------------------
    def _split(self, samples: Sequence, splits: dict[str, Sequence[int]] | None) -> tuple:
        cfg = self.cfg
        if splits is None:
            samples = select_samples(samples, cfg.data)
            splits = split_indices(samples, cfg.data.split_seed, cfg.data.split_fractions)
        splits = {k: list(splits.get(k, ())) for k in ("train", "val", "test")}
        if not splits["train"]:
            raise TrainError(
                f"the train split is empty ({len(samples)} samples): the by-scenario split "
                f"(seed {cfg.data.split_seed}, fractions {cfg.data.split_fractions}) put every "
                "scenario elsewhere; add scenarios or change split_seed/split_fractions"
            )
        train_set: Sequence = SubsetSequence(samples, splits["train"])
        val_set: Sequence = SubsetSequence(samples, splits["val"])
        if cfg.run.cache_samples and cfg.run.num_workers == 0:
            train_set, val_set = CachedSamples(train_set), CachedSamples(val_set)
        return train_set, val_set, splits, samples

    def _resume_or_init(self, init_from: str | Path | None) -> None:
        """Continue ``state.pt`` if the run folder has one (the config must match
        outside the run section), else start fresh, optionally from ``init_from``."""
        if self.state_path.is_file():
            state = load_state(self.state_path)
            check_resume(DrogonConfig.from_stored(state["config"]), self.cfg)
            self.model.load_state_dict(state["model"])
            self.opt.load_state_dict(state["optimizer"])
            self.sched.load_state_dict(state["scheduler"])
            self.step_count = int(state["step"])
            self.best = {**self.best, **state.get("best", {})}
            rngs = state["rng"]
            set_rng_state(rngs[min(self.info.rank, len(rngs) - 1)], self.dev)
            log.info("resuming %s at step %d", self.out, self.step_count)
            return
        if init_from is not None:
            from drogon.checkpoint import load_model

            init, _ = load_model(init_from)
            try:
                self.model.load_state_dict(init.state_dict())
            except RuntimeError as exc:
                raise TrainError(
                    f"cannot start from {init_from}: its architecture differs from the config "
                    f"({str(exc).splitlines()[0]})"
                ) from exc
            log.info("initialised from %s", init_from)
        torch.manual_seed(self.cfg.train.seed + 7919 * self.info.rank)

    # -- the four parts ----------------------------------------------------------
    def step(self, batch) -> dict[str, float]:
        """One optimiser step on ``batch``; returns its loss terms."""
        batch = batch.to(self.dev)
        _, terms = self.net(batch)
        self.opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        if self.cfg.train.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.train.grad_clip)
        self.opt.step()
        self.sched.step()
        self.step_count += 1
        return {k: float(v.detach()) for k, v in terms.items()}

    def validate(self) -> bool:
        """A validation pass (rank 0): logged, kept in ``best/`` if the best so far;
        True once ``early_stop_patience`` passes in a row have not improved."""
        if self.val_loader is None or not self.info.is_main:
            return False
        self.val_result = validate(self.model, self.val_loader, self.dev, self.cfg.run.val_batches)
        train_mode(self.model, self.frozen)
        for k, v in self.val_result.items():
            self.writer.add_scalar(k, v, self.step_count)  # type: ignore[union-attr]
        log.info("step %d validation %s", self.step_count, self.val_result)
        return self._track_best(self.val_result)

    def _track_best(self, val: dict) -> bool:
        """Keep ``best/model.safetensors`` at the lowest validation FDE (in-grid agents,
        as ``evaluate`` counts them); True to stop early."""
        best, step = self.best, self.step_count
        metric = "val/fde_m_ingrid" if "val/fde_m_ingrid" in val else "val/fde_m_full"
        fde = val.get(metric)
        if fde is None or not self.info.is_main:
            return False
        if best.get("metric", "val/fde_m_full") != metric:  # a run that selected by another
            best.update(fde_m=float("inf"), evals_since=0)
        best["metric"] = metric
        if fde < best["fde_m"]:
            best.update(fde_m=float(fde), step=step, evals_since=0)
            save_model(
                self.out / BEST_DIR / "model.safetensors",
                self.model,
                {**self.meta, "step": step, **val},
            )
            _write_json(self.out / BEST_DIR / "config.json", self.cfg.to_dict())
        else:
            best["evals_since"] += 1
        if self.writer is not None:
            self.writer.add_scalar("val/best_fde_m_full", best["fde_m"], step)
        patience = self.cfg.run.early_stop_patience
        return bool(patience and best["evals_since"] >= patience)

    def checkpoint(self) -> None:
        """Write ``state.pt`` and ``model.safetensors`` (rank 0; every rank takes part
        in gathering the RNG states under DDP)."""
        info = self.info
        if not info.is_main:
            if info.world > 1:
                dist.all_gather_object([None] * info.world, rng_state(torch.device("cpu")))
            return
        rngs = [rng_state(self.dev)]
        if info.world > 1:
            gathered: list[Any] = [None] * info.world
            dist.all_gather_object(gathered, rng_state(torch.device("cpu")))
            rngs = gathered
        save_state(
            self.state_path,
            {
                "model": self.model.state_dict(),
                "optimizer": self.opt.state_dict(),
                "scheduler": self.sched.state_dict(),
                "step": self.step_count,
                "rng": rngs,
                "config": self.cfg.to_json(),
                "best": self.best,
            },
        )
        save_model(
            self.out / "model.safetensors",
            self.model,
            {**self.meta, "step": self.step_count, **self.val_result},
        )

    # -- the loop ----------------------------------------------------------------
    def fit(
        self, stop_after_steps: int | None = None, time_limit_s: float | None = None
    ) -> dict[str, Any]:
        """Train to ``max_steps``, early stopping, or the end of this session.

        Args:
            stop_after_steps: end this session after that many steps (checkpointed;
                the next run resumes), e.g. to fit a time-boxed session.
            time_limit_s: end this session after that many seconds (same).

        Returns:
            Summary: final step, last losses, validation metrics, output paths.
        """
        cfg, info, run = self.cfg, self.info, self.cfg.run
        if self.step_count >= run.max_steps:
            log.info(
                "run %s already at step %d >= max_steps %d",
                self.out,
                self.step_count,
                run.max_steps,
            )
        patience = run.early_stop_patience
        already = bool(patience and self.best["evals_since"] >= patience)
        if already:
            log.info("run %s already converged (best at step %d)", self.out, self.best["step"])
        bar = tqdm(
            total=run.max_steps,
            initial=self.step_count,
            disable=not (self.progress and info.is_main),
            desc=f"train {cfg.model.variant}",
            unit="step",
            dynamic_ncols=True,
        )
        last_terms: dict[str, float] = {}
        t_last, seen = time.perf_counter(), 0
        t_start, start_step = t_last, self.step_count
        stopped_early = converged = False
        train_mode(self.model, self.frozen)
        try:
            for batch in [] if already else self.loader:
                last_terms = self.step(batch)
                step = self.step_count
                seen += batch.num_scenes * info.world
                bar.update(1)
                bar.set_postfix(
                    loss=f"{last_terms['total']:.3f}", ade=f"{last_terms['coarse_ade_m']:.2f}"
                )
                if self.writer is not None and (step % run.log_every == 0 or step == run.max_steps):
                    now = time.perf_counter()
                    for k, v in last_terms.items():
                        self.writer.add_scalar(f"train/{k}", v, step)
                    self.writer.add_scalar("train/lr", self.sched.get_last_lr()[0], step)
                    self.writer.add_scalar(
                        "train/scenes_per_s", seen / max(now - t_last, 1e-9), step
                    )
                    t_last, seen = now, 0
                if run.eval_every and step % run.eval_every == 0 and self.validate():
                    log.info(
                        "validation FDE has not improved for %d evaluations (best %.3f m "
                        "at step %d): stopping",
                        patience,
                        self.best["fde_m"],
                        self.best["step"],
                    )
                    converged = True
                if step % run.ckpt_every == 0 and step < run.max_steps:
                    self.checkpoint()
                elapsed = time.perf_counter() - t_start
                out_of_time = time_limit_s is not None and elapsed > time_limit_s
                if info.world > 1 and time_limit_s is not None:
                    flag = torch.tensor([float(out_of_time)], device=self.dev)
                    dist.all_reduce(flag)  # every rank stops at the same step
                    out_of_time = bool(flag.item() > 0)
                enough = stop_after_steps is not None and step - start_step >= stop_after_steps
                if converged:
                    stopped_early = True
                    break
                if (enough or out_of_time) and step < run.max_steps:
                    log.info(
                        "stopping this session at step %d of %d (resume with the same command)",
                        step,
                        run.max_steps,
                    )
                    stopped_early = True
                    break
        except KeyboardInterrupt:
            log.warning("interrupted at step %d: saving a checkpoint", self.step_count)
            self.checkpoint()
            raise
        finally:
            bar.close()
        if not stopped_early:
            self.validate()
        self.checkpoint()
        if self.writer is not None:
            self.writer.close()
        if info.world > 1:
            dist.barrier()
        converged = converged or already
        return {
            "step": self.step_count,
            "finished": self.step_count >= run.max_steps or converged,
            "converged": converged,
            "best": dict(self.best),
            "losses": last_terms,
            "validation": self.val_result,
            "out": str(self.out),
            "model": str(self.out / "model.safetensors"),
        }


def train(
    cfg: DrogonConfig,
    samples: Sequence,
    out_dir: str | Path,
    device: str = "auto",
    data_spec: str = "",
    command: str = "",
    progress: bool = True,
    stop_after_steps: int | None = None,
    time_limit_s: float | None = None,
    init_from: str | Path | None = None,
    splits: dict[str, Sequence[int]] | None = None,
) -> dict[str, Any]:
    """Train (or resume) a DROGON model: :class:`Trainer` (same arguments) then
    :meth:`Trainer.fit` (``stop_after_steps``, ``time_limit_s``); returns its summary."""
    trainer = Trainer(
        cfg, samples, out_dir, device, data_spec, command, progress, init_from, splits
    )
    return trainer.fit(stop_after_steps, time_limit_s)
