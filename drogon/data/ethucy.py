"""ETH/UCY pedestrian trajectories: reader, standard windows, SceneSamples.

File format: whitespace-separated ``frame_id ped_id x y`` (metres), one
observation a line; blank lines and ``#`` comments are skipped; ids may be
written as floats (``780.0``) but must be integral. Frame step 10 = 0.4 s.

Standard protocol (Social-GAN / Social-STGCNN, which produced these files):
windows of ``obs_len + pred_len = 20`` consecutive frames (consecutive frame
ids, ``frame_step`` apart), a new window at every frame; the targets of a window
are the pedestrians present in all 20 frames; a window counts only when it has
at least ``min_peds = 2`` such pedestrians (their ``num_peds_considered >
min_ped = 1``); leave-one-out scenes ``eth, hotel, univ, zara1, zara2`` with the
files under ``<root>/<scene>/{train,val,test}/*.txt``.

Each window becomes one :class:`sim.sample.SceneSample` holding all its
targets. Its local frame has no rotation (pedestrians have no ego): the origin
is the mean position of the targets at the first observed frame
(``t0 - tau + 1``), axes are the dataset's world axes. BEV frames (no LiDAR) are
rasterized from the tracks with :func:`drogon.data.raster.rasterize_discs`:
every pedestrian in the file present at that frame (targets and bystanders) is a
disc of radius ``ped_radius_m``, 160 x 160 cells of 0.25 m (40 m square, the
size of these scenes), in the same three channels and normalization as
:func:`sim.bev.project_points` (height of the top ``ped_height_m``, intensity
``ped_intensity`` = the simulated LiDAR's pedestrian reflectivity 0.22, density of
``ped_points_per_cell`` returns). No ground returns: empty cells are 0. No map: ``static_map`` and ``nondrivable``
are zeros (open space). The intention label ``zone`` is the DROGON-E grid goal
(G = 25) of :func:`drogon.data.goals.grid_goal_label`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drogon.data.errors import DataFormatError, DataNotFoundError
from drogon.data.goals import GRID_GOAL_CELL_M, GRID_GOAL_SIDE, grid_goal_label
from drogon.data.lazy import LazyScenes
from drogon.data.raster import channel_values, rasterize_discs
from sim.conventions import AgentClass, BevGrid, se2
from sim.sample import SceneSample

ETHUCY_SCENES: tuple[str, ...] = ("eth", "hotel", "univ", "zara1", "zara2")
"""The five leave-one-out scenes."""

ETHUCY_SPLITS: tuple[str, ...] = ("train", "val", "test")

ETHUCY_DT_S = 0.4
"""Time between annotated frames (frame step 10 at 25 fps), seconds."""


@dataclass(frozen=True)
class EthUcyConfig:
    """Windowing and rasterization of ETH/UCY samples.

    Attributes:
        obs_len: observed frames (the sample's ``tau``), including t0.
        pred_len: predicted frames (the sample's ``delta``).
        min_peds: a window counts only with at least this many complete pedestrians.
        frame_step: frame-id step between annotations; ``None`` infers it per
            file (the most common gap between consecutive frame ids).
        dt_s: seconds per annotation step.
        grid: BEV grid (default 160 x 160 at 0.25 m).
        rasterize: build BEV frames; ``False`` gives ``bev`` of shape
            ``(tau, 3, 0, 0)`` (trajectory-only use, e.g. Const-Vel).
        ped_radius_m: disc radius of a pedestrian in the BEV, metres.
        ped_height_m: pedestrian height for the height channel, metres.
        ped_intensity: intensity channel value of a pedestrian, [0, 1].
        ped_points_per_cell: LiDAR returns per cell assumed for the density channel.
        goal_cell_m: DROGON-E goal cell size, metres.
    """

    obs_len: int = 8
    pred_len: int = 12
    min_peds: int = 2
    frame_step: int | None = None
    dt_s: float = ETHUCY_DT_S
    grid: BevGrid = field(default_factory=lambda: BevGrid(size_px=160, res_m=0.25))
    rasterize: bool = True
    ped_radius_m: float = 0.3
    ped_height_m: float = 1.7
    ped_intensity: float = 0.22
    ped_points_per_cell: float = 15.0
    goal_cell_m: float = GRID_GOAL_CELL_M

    def __post_init__(self) -> None:
        for name in ("obs_len", "pred_len", "min_peds"):
            if getattr(self, name) < 1:
                raise ValueError(f"EthUcyConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.obs_len < 2:
            raise ValueError(
                f"EthUcyConfig.obs_len must be >= 2 for a velocity, got {self.obs_len}"
            )
        if self.frame_step is not None and self.frame_step < 1:
            raise ValueError(f"EthUcyConfig.frame_step must be >= 1 or None, got {self.frame_step}")
        if not self.dt_s > 0:
            raise ValueError(f"EthUcyConfig.dt_s must be > 0, got {self.dt_s}")

    @property
    def seq_len(self) -> int:
        return self.obs_len + self.pred_len


@dataclass(frozen=True)
class PedTracks:
    """All pedestrians of one ETH/UCY file on a dense frame grid. World frame, metres.

    Attributes:
        path: the file read.
        frame0: frame id of grid index 0.
        frame_step: frame-id step of the grid.
        frame_present: ``(F,)`` bool, grid frames that occur in the file.
        ped_ids: ``(P,)`` int64 pedestrian ids, ascending.
        xy_m: ``(P, F, 2)`` float64 positions (zero where not valid).
        valid: ``(P, F)`` bool.
    """

    path: str
    frame0: int
    frame_step: int
    frame_present: np.ndarray
    ped_ids: np.ndarray
    xy_m: np.ndarray
    valid: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.frame_present.shape[0])

    def frame_id(self, index: int) -> int:
        return self.frame0 + index * self.frame_step


def _integral(value: float, what: str, path: Path, line_no: int, line: str) -> int:
    if abs(value - round(value)) > 1e-6:
        raise DataFormatError(
            path, f"{what} must be an integer, got {value!r} in {line!r}", line_no
        )
    return int(round(value))


def parse_ethucy_text(text: str, path: str | Path = "<text>") -> np.ndarray:
    """Parse ``frame_id ped_id x y`` lines.

    Args:
        text: file content.
        path: name used in error messages.

    Returns:
        ``(R, 5)`` float64 rows ``frame_id, ped_id, x, y, line_no``.

    Raises:
        DataFormatError: a line without exactly 4 numeric columns, a non-finite
            value, a non-integral id, or a (frame, pedestrian) pair given twice;
            the message gives ``file:line``.
    """
    path = Path(path)
    rows: list[tuple[float, float, float, float, int]] = []
    seen: dict[tuple[int, int], int] = {}
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 4:
            raise DataFormatError(
                path,
                f"expected 4 whitespace-separated columns 'frame_id ped_id x y', "
                f"got {len(parts)}: {line!r}",
                line_no,
            )
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise DataFormatError(path, f"non-numeric value in {line!r}", line_no) from None
        if not all(math.isfinite(v) for v in vals):
            raise DataFormatError(path, f"non-finite value in {line!r}", line_no)
        frame = _integral(vals[0], "frame_id", path, line_no, line)
        ped = _integral(vals[1], "ped_id", path, line_no, line)
        first = seen.setdefault((frame, ped), line_no)
        if first != line_no:
            raise DataFormatError(
                path,
                f"pedestrian {ped} appears twice in frame {frame} (first at line {first})",
                line_no,
            )
        rows.append((frame, ped, vals[2], vals[3], line_no))
    return np.asarray(rows, dtype=np.float64).reshape(-1, 5)


def read_ethucy_file(path: str | Path, frame_step: int | None = None) -> PedTracks:
    """Read one ETH/UCY/TrajNet file into dense per-pedestrian tracks.

    Args:
        path: a ``frame_id ped_id x y`` text file.
        frame_step: frame-id step; ``None`` infers the most common gap between
            consecutive distinct frame ids (10 for ETH/UCY, 12 for TrajNet SDD).

    Raises:
        DataNotFoundError: the file does not exist.
        DataFormatError: malformed content (see :func:`parse_ethucy_text`), an
            empty file, or frame ids off the ``frame_step`` grid.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"ETH/UCY file not found: {path}")
    rows = parse_ethucy_text(path.read_text(encoding="utf-8", errors="strict"), path)
    if rows.shape[0] == 0:
        raise DataFormatError(path, "no observations (empty file or only blank/comment lines)")
    frames = rows[:, 0].astype(np.int64)
    uniq = np.unique(frames)
    if frame_step is None:
        gaps = np.diff(uniq)
        if gaps.size == 0:
            frame_step = 1
        else:
            vals, counts = np.unique(gaps, return_counts=True)
            frame_step = int(vals[np.argmax(counts)])
    frame0 = int(uniq[0])
    off = (frames - frame0) % frame_step
    if np.any(off):
        bad = int(np.flatnonzero(off)[0])
        raise DataFormatError(
            path,
            f"frame_id {frames[bad]} is not on the grid {frame0} + k*{frame_step}; "
            f"pass frame_step explicitly if the file mixes steps",
            int(rows[bad, 4]),
        )
    fidx = (frames - frame0) // frame_step
    n_frames = int(fidx.max()) + 1
    ped_ids, pidx = np.unique(rows[:, 1].astype(np.int64), return_inverse=True)
    xy = np.zeros((ped_ids.size, n_frames, 2), np.float64)
    valid = np.zeros((ped_ids.size, n_frames), bool)
    xy[pidx, fidx] = rows[:, 2:4]
    valid[pidx, fidx] = True
    present = np.zeros(n_frames, bool)
    present[fidx] = True
    return PedTracks(str(path), frame0, int(frame_step), present, ped_ids, xy, valid)


@dataclass(frozen=True)
class EthUcyWindow:
    """One protocol window: the complete pedestrians of 20 consecutive frames.

    Attributes:
        file_index: index into the dataset's files.
        start: grid index of the first observed frame.
        peds: ``(N,)`` rows in that file's :class:`PedTracks` of the targets.
    """

    file_index: int
    start: int
    peds: np.ndarray


def protocol_windows(
    tracks: PedTracks, config: EthUcyConfig, file_index: int = 0
) -> list[EthUcyWindow]:
    """The standard windows of one file (see module docstring)."""
    n = config.seq_len
    f = tracks.num_frames
    if f < n:
        return []
    present = np.concatenate([[0], np.cumsum(tracks.frame_present)])
    frames_ok = (present[n:] - present[:-n]) == n  # (S,) all 20 frames exist
    cs = np.concatenate(
        [np.zeros((tracks.valid.shape[0], 1), np.int64), np.cumsum(tracks.valid, 1)], 1
    )
    full = (cs[:, n:] - cs[:, :-n]) == n  # (P, S)
    counts = full.sum(axis=0)
    starts = np.flatnonzero(frames_ok & (counts >= config.min_peds))
    return [EthUcyWindow(file_index, int(s), np.flatnonzero(full[:, s])) for s in starts]


class EthUcyScenes(LazyScenes):
    """The protocol windows of some files as :class:`SceneSample` s, built on access.

    Args:
        tracks: the files, read.
        config: windowing and rasterization.
        scene: scene name recorded in ``meta``.
        split: split name recorded in ``meta``.
    """

    def __init__(
        self, tracks: Sequence[PedTracks], config: EthUcyConfig, scene: str = "", split: str = ""
    ) -> None:
        self.tracks = tuple(tracks)
        self.config = config
        self.scene = scene
        self.split = split
        self.windows: list[EthUcyWindow] = []
        for i, t in enumerate(self.tracks):
            self.windows.extend(protocol_windows(t, config, i))

    def __len__(self) -> int:
        return len(self.windows)

    def _item(self, i: int) -> SceneSample:
        return self.sample(self.windows[i])

    @property
    def num_pedestrians(self) -> int:
        """Total targets over all windows (the protocol's per-pedestrian count)."""
        return int(sum(w.peds.size for w in self.windows))

    def window_xy(self, index: int) -> np.ndarray:
        """World positions ``(N, obs_len + pred_len, 2)`` float64 of a window's targets."""
        w = self.windows[index]
        s = slice(w.start, w.start + self.config.seq_len)
        return self.tracks[w.file_index].xy_m[w.peds, s]

    def sample(self, w: EthUcyWindow) -> SceneSample:
        """Build the :class:`SceneSample` of one window."""
        cfg = self.config
        tr = self.tracks[w.file_index]
        tau, delta = cfg.obs_len, cfg.pred_len
        s = slice(w.start, w.start + cfg.seq_len)
        xy = tr.xy_m[w.peds, s]  # (N, tau+delta, 2) world
        origin = xy[:, 0].mean(axis=0)  # (2,)
        world_from_local = se2(float(origin[0]), float(origin[1]), 0.0)
        local = (xy - origin).astype(np.float32)
        past, fut = local[:, :tau], local[:, tau:]
        n = w.peds.size
        past_valid = np.ones((n, tau), bool)
        fut_valid = np.ones((n, delta), bool)
        h = cfg.grid.size_px if cfg.rasterize else 0
        if cfg.rasterize:
            obs = slice(w.start, w.start + tau)
            vis = tr.valid[:, obs].T  # (tau, P) every pedestrian of the file
            ctx = np.transpose(tr.xy_m[:, obs] - origin, (1, 0, 2))  # (tau, P, 2)
            any_vis = vis.any(axis=0)
            values = channel_values(
                np.array([cfg.ped_height_m]), np.array([cfg.ped_intensity]), cfg.ped_points_per_cell
            )[0]
            bev = rasterize_discs(
                ctx[:, any_vis], vis[:, any_vis], values, cfg.grid, cfg.ped_radius_m
            )
        else:
            bev = np.zeros((tau, 3, 0, 0), np.float32)
        zone = grid_goal_label(past, past_valid, fut, fut_valid, cfg.goal_cell_m, GRID_GOAL_SIDE)
        meta = {
            "source": "ethucy",
            "scene": self.scene,
            "split": self.split,
            "file": Path(tr.path).name,
            "start_frame": tr.frame_id(w.start),
            "t0_frame": tr.frame_id(w.start + tau - 1),
            "agent_ids": [int(p) for p in tr.ped_ids[w.peds]],
            "tau": tau,
            "delta": delta,
            "dt_s": cfg.dt_s,
            "num_goals": GRID_GOAL_SIDE**2,
            "goal_kind": "grid",
            "goal_cell_m": cfg.goal_cell_m,
            "zones_derived": True,
            "bev_res_m": cfg.grid.res_m,
            "bev_size_px": cfg.grid.size_px,
            "static_map": "none",
            "nondrivable": "none",
        }
        return SceneSample(
            bev=bev,
            static_map=np.zeros((1, h, h), np.float32),
            nondrivable=np.zeros((1, h, h), np.float32),
            past_xy_m=past,
            past_valid=past_valid,
            future_xy_m=fut,
            future_valid=fut_valid,
            zone=zone,
            dest_zone=np.full(n, -1, np.int64),
            agent_class=np.full(n, int(AgentClass.PEDESTRIAN), np.int64),
            world_from_local=world_from_local,
            meta=meta,
        )


def ethucy_split_files(path: str | Path, scene: str, split: str) -> list[Path]:
    """The ``.txt`` files of one scene's split.

    Args:
        path: the ``datasets`` folder (holding ``<scene>/<split>/``), its parent,
            a folder of ``.txt`` files, or one ``.txt`` file (then ``scene`` and
            ``split`` only label the samples).
        scene: one of :data:`ETHUCY_SCENES` (other names are accepted when the
            folder exists, e.g. a TrajNet SDD split).
        split: ``train``, ``val`` or ``test``.

    Raises:
        ValueError: an unknown split.
        DataNotFoundError: nothing found, with what was looked for.
    """
    if split not in ETHUCY_SPLITS:
        raise ValueError(f"unknown ETH/UCY split {split!r}; known: {list(ETHUCY_SPLITS)}")
    root = Path(path)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise DataNotFoundError(f"ETH/UCY path not found: {root}")
    tried = []
    for base in (root, root / "datasets"):
        d = base / scene / split
        tried.append(str(d))
        if d.is_dir():
            files = sorted(d.glob("*.txt"))
            if not files:
                raise DataNotFoundError(f"no .txt files in {d}")
            return files
    flat = sorted(root.glob("*.txt"))
    if flat:
        return flat
    scenes = sorted(
        p.name
        for base in (root, root / "datasets")
        if base.is_dir()
        for p in base.iterdir()
        if p.is_dir()
    )
    raise DataNotFoundError(
        f"ETH/UCY scene {scene!r} split {split!r} not found: looked for {tried}; "
        f"folders there: {scenes}; known scenes: {list(ETHUCY_SCENES)}"
    )


def load_ethucy(
    path: str | Path, scene: str, split: str = "test", config: EthUcyConfig | None = None
) -> EthUcyScenes:
    """Load one ETH/UCY leave-one-out fold split as lazily built SceneSamples.

    Args:
        path: see :func:`ethucy_split_files`.
        scene: left-out scene, one of :data:`ETHUCY_SCENES`.
        split: ``test`` is the left-out scene; ``train``/``val`` the others.
        config: protocol and rasterization (default: obs 8, pred 12, 0.4 s).

    Returns:
        A sequence of :class:`SceneSample`, one per protocol window, with
        ``meta["tau"] = 8``, ``meta["delta"] = 12``, ``meta["dt_s"] = 0.4``.
    """
    config = config or EthUcyConfig()
    files = ethucy_split_files(path, scene, split)
    tracks = [read_ethucy_file(f, config.frame_step) for f in files]
    return EthUcyScenes(tracks, config, scene=scene, split=split)
