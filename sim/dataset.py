"""On-disk synthetic dataset: one compressed HDF5 shard per episode, JSON metadata apart.

Layout of a dataset folder::

    DIR/dataset.json             schema version, config, scenarios, episode plan
    DIR/index.json               written last: totals and the dataset content hash
    DIR/scenarios/<name>/        the built scenario folders the episodes ran on
    DIR/shards/ep_000123.h5      tracks + samples of episode 123 (chunked, gzip)
    DIR/shards/ep_000123.json    sidecar: sha256 of the .h5, content hash, counts

A shard counts as written only when its sidecar exists and the sidecar's
sha256 matches the file: shards are written to ``*.tmp`` and renamed, then the
sidecar is written the same way, so a run killed at any point leaves either a
complete shard or one that is detected, reported and regenerated. HDF5 chunks
carry Fletcher-32 checksums too, so a shard corrupted after the fact fails on
read instead of returning garbage.

Inside a shard (``S`` samples, ``N_all`` target-agent rows over all samples)::

    tracks/<field>               the episode's sim.tracks.Tracks arrays
    tracks/agent_ids             (A,) utf-8 strings
    samples/bev                  (S, tau, 3, H, W) uint8, value / 255; one chunk per sample
    samples/static_map           (S, 1, H, W) uint8, value / 255
    samples/nondrivable          (S, 1, H, W) uint8 {0, 1}
    samples/world_from_local     (S, 3, 3) float64
    samples/ego_row, start       (S,) int64 rows/frames into tracks
    samples/agent_offset         (S + 1,) int64: sample s owns rows offset[s]:offset[s+1]
    samples/agent_row            (N_all,) int64 rows into tracks
    samples/past_xy_m ...        (N_all, tau, 2) float32, and the other per-agent arrays

Sample content is deterministic from the seeds; :func:`content_hash` hashes the
arrays (not the HDF5 bytes), so two runs of the same command compare equal.
"""

from __future__ import annotations

import hashlib
import json
import logging
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from scenarios.atomic import atomic_path, atomic_write_text
from sim.sample import PER_AGENT_FIELDS, SceneSample
from sim.tracks import Tracks

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
DATASET_JSON = "dataset.json"
INDEX_JSON = "index.json"
SHARD_DIR = "shards"
SCENARIO_DIR = "scenarios"

_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True, "fletcher32": True}


class DatasetError(ValueError):
    """A folder is not a dataset, or its metadata is unusable."""


class CorruptShardError(DatasetError, RuntimeError):
    """A shard failed its checksum or could not be read (the message names the file)."""


def check_name(name: object, what: str, source: str | Path) -> str:
    """A name read from metadata that becomes a path component: one plain component only.

    Dataset metadata (``dataset.json``, shard sidecars, ``scenario.json``) is data
    and may come from elsewhere; a name like ``../../etc`` or ``/tmp/x`` must not
    make a reader or writer leave the dataset's folder.

    Raises:
        DatasetError: not a string, empty, ``.``/``..``, absolute, or holding a
            path separator or NUL; the message names ``source``.
    """
    ok = (
        isinstance(name, str)
        and name not in ("", ".", "..")
        and not any(c in name for c in ("/", "\\", "\0"))
        and not Path(name).is_absolute()
    )
    if not ok:
        raise DatasetError(
            f"{source}: {what} {name!r} is not a plain name (it must be one path component: "
            "no '/', '\\', '..' or absolute path)"
        )
    return name  # type: ignore[return-value]


_H5_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError)
"""What h5py raises on a damaged file: OSError (checksums, truncation), KeyError
(a missing object), ValueError/RuntimeError/TypeError (damaged metadata)."""


def shard_name(episode: int) -> str:
    return f"ep_{episode:06d}"


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class StoredSample:
    """A sample to store: the rendered sample plus where it came from in the tracks."""

    sample: SceneSample
    ego_row: int
    start: int
    agent_rows: np.ndarray


def _dataset(group: h5py.Group, name: str, data: np.ndarray, chunks=True) -> None:
    data = np.ascontiguousarray(data)
    if data.size == 0:
        group.create_dataset(name, data=data, track_times=False)
    else:
        group.create_dataset(name, data=data, chunks=chunks, track_times=False, **_COMPRESSION)


def _quantize(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(x, np.float32) * 255.0), 0, 255).astype(np.uint8)


def write_shard(
    path_h5: Path, tracks: Tracks, samples: Sequence[StoredSample], attrs: dict
) -> dict:
    """Write one episode shard atomically, then its sidecar. Returns the sidecar dict."""
    path_h5 = Path(path_h5)
    with atomic_path(path_h5) as tmp:  # e.g. ENOSPC half-way: no partial shard stays behind
        chash = _write_h5(tmp, tracks, samples, attrs)
    side = {
        "schema_version": SCHEMA_VERSION,
        "file": path_h5.name,
        "sha256": sha256_file(path_h5),
        "content_hash": chash,
        "num_samples": len(samples),
        "num_agent_samples": int(sum(x.sample.num_agents for x in samples)),
        "num_frames": tracks.num_frames,
        "num_agents": tracks.num_agents,
        **attrs,
    }
    atomic_write_text(path_h5.with_suffix(".json"), json.dumps(side, indent=1, sort_keys=True))
    return side


def _write_h5(tmp: Path, tracks: Tracks, samples: Sequence[StoredSample], attrs: dict) -> str:
    """Write the shard's HDF5 to ``tmp`` and return its content hash.

    The bytes are a function of the content alone: no object modification times
    (``track_times=False``), the oldest file format (``libver="earliest"``), no
    creation-order tracking, so the same episode gives the same file.
    """
    with h5py.File(tmp, "w", libver="earliest", track_order=False) as f:
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["meta"] = json.dumps(attrs, sort_keys=True)
        g = f.create_group("tracks")
        for name, arr in tracks.arrays().items():
            _dataset(g, name, arr)
        g.create_dataset(
            "agent_ids",
            data=np.array([s.encode() for s in tracks.agent_ids], dtype=object),
            dtype=h5py.string_dtype(),
            track_times=False,
        )
        s = f.create_group("samples")
        n = len(samples)
        if n:
            bev = np.stack([_quantize(x.sample.bev) for x in samples])
            _dataset(s, "bev", bev, chunks=(1, *bev.shape[1:]))
            sm = np.stack([_quantize(x.sample.static_map) for x in samples])
            _dataset(s, "static_map", sm, chunks=(1, *sm.shape[1:]))
            nd = np.stack([(x.sample.nondrivable > 0.5).astype(np.uint8) for x in samples])
            _dataset(s, "nondrivable", nd, chunks=(1, *nd.shape[1:]))
            _dataset(s, "world_from_local", np.stack([x.sample.world_from_local for x in samples]))
            counts = np.array([x.sample.num_agents for x in samples], np.int64)
            _dataset(s, "agent_offset", np.concatenate([[0], np.cumsum(counts)]))
            _dataset(s, "ego_row", np.array([x.ego_row for x in samples], np.int64))
            _dataset(s, "start", np.array([x.start for x in samples], np.int64))
            _dataset(s, "agent_row", np.concatenate([x.agent_rows for x in samples]))
            for name in PER_AGENT_FIELDS:
                _dataset(s, name, np.concatenate([getattr(x.sample, name) for x in samples]))
        s.attrs["num_samples"] = n
    return content_hash(tmp)


def content_hash(path_h5: Path) -> str:
    """SHA-256 over every array (name, dtype, shape, bytes) and attribute, in name order."""
    h = hashlib.sha256()
    with h5py.File(path_h5, "r") as f:
        names: list[str] = []
        f.visit(names.append)
        h.update(json.dumps({k: str(v) for k, v in sorted(f.attrs.items())}).encode())
        for name in sorted(names):
            obj = f[name]
            h.update(name.encode())
            if isinstance(obj, h5py.Dataset):
                arr = obj[()]
                if arr.dtype == object:
                    h.update(b"\0".join(x if isinstance(x, bytes) else x.encode() for x in arr))
                else:
                    h.update(f"{arr.dtype.str}{arr.shape}".encode())
                    h.update(np.ascontiguousarray(arr).tobytes())
            h.update(json.dumps({k: str(v) for k, v in sorted(obj.attrs.items())}).encode())
    return h.hexdigest()


def check_shard(path_h5: Path) -> tuple[dict | None, str]:
    """Return ``(sidecar, "")`` for a complete shard, else ``(None, reason)``."""
    path_h5 = Path(path_h5)
    side_path = path_h5.with_suffix(".json")
    if not path_h5.exists():
        return None, "missing"
    if not side_path.exists():
        return None, "no sidecar (interrupted write)"
    try:
        side = json.loads(side_path.read_text())
    except (OSError, ValueError) as exc:
        return None, f"unreadable sidecar: {exc}"
    if not isinstance(side, dict):
        return None, f"unreadable sidecar: a JSON {type(side).__name__}, expected an object"
    if side.get("schema_version") != SCHEMA_VERSION:
        return None, f"schema_version {side.get('schema_version')} != {SCHEMA_VERSION}"
    digest = sha256_file(path_h5)
    if digest != side.get("sha256"):
        return None, "checksum mismatch (corrupt or partial file)"
    return side, ""


def read_tracks(path_h5: Path) -> Tracks:
    """Read the episode's tracks from a shard."""
    with h5py.File(path_h5, "r") as f:
        g = f["tracks"]
        ids = tuple(x.decode() if isinstance(x, bytes) else str(x) for x in g["agent_ids"][()])
        return Tracks(agent_ids=ids, **{k: g[k][()] for k in g if k != "agent_ids"})


class ShardReader:
    """Random access to the samples of one shard (opened lazily, verified once)."""

    def __init__(self, path_h5: Path, verify: bool = True) -> None:
        self.path = Path(path_h5)
        if verify:
            side, why = check_shard(self.path)
            if side is None:
                raise CorruptShardError(f"shard {self.path} is not usable: {why}")
            self.meta = side
        else:
            side_path = self.path.with_suffix(".json")
            try:
                self.meta = json.loads(side_path.read_text())
            except (OSError, ValueError) as exc:
                raise CorruptShardError(f"shard {self.path}: unreadable sidecar: {exc}") from None
            if not isinstance(self.meta, dict):
                raise CorruptShardError(f"shard {self.path}: sidecar {side_path} is not an object")
        if self.meta.get("scenario") is not None:
            check_name(self.meta["scenario"], "scenario", self.path.with_suffix(".json"))
        n = self.meta.get("num_samples")
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise CorruptShardError(f"shard {self.path}: sidecar num_samples {n!r} is not a count")
        self._f: h5py.File | None = None
        self._offset: np.ndarray | None = None

    def _file(self) -> h5py.File:
        if self._f is None:
            try:
                f = h5py.File(self.path, "r")
                s = f["samples"]
                off = s["agent_offset"][()] if "agent_offset" in s else np.zeros(1, np.int64)
            except _H5_ERRORS as exc:
                raise CorruptShardError(f"shard {self.path} cannot be read: {exc}") from exc
            if len(self) and off.shape != (len(self) + 1,):
                f.close()
                raise CorruptShardError(
                    f"shard {self.path}: agent_offset has shape {off.shape}, its sidecar says "
                    f"{len(self)} samples"
                )
            self._f, self._offset = f, off
        return self._f

    def __len__(self) -> int:
        return int(self.meta["num_samples"])

    def __getitem__(self, i: int) -> SceneSample:
        if not 0 <= i < len(self):
            raise IndexError(f"sample {i} out of range for shard with {len(self)} samples")
        f = self._file()
        s = f["samples"]
        a, b = int(self._offset[i]), int(self._offset[i + 1])
        try:
            per = {name: s[name][a:b] for name in PER_AGENT_FIELDS}
            bev = s["bev"][i].astype(np.float32) / 255.0
            sm = s["static_map"][i].astype(np.float32) / 255.0
            nd = s["nondrivable"][i].astype(np.float32)
            wfl = s["world_from_local"][i]
            ego_row, start = int(s["ego_row"][i]), int(s["start"][i])
            agent_rows = s["agent_row"][a:b].tolist()
        except _H5_ERRORS as exc:  # OSError on Fletcher-32 failures, others on damaged metadata
            raise CorruptShardError(f"shard {self.path}, sample {i}: {exc}") from exc
        meta = {
            "scenario": self.meta.get("scenario"),
            "episode": self.meta.get("episode"),
            "sample": i,
            "ego_row": ego_row,
            "start": start,
            "agent_rows": agent_rows,
        }
        return SceneSample(
            bev=bev,
            static_map=sm,
            nondrivable=nd,
            world_from_local=wfl,
            meta=meta,
            **{k: (v.astype(np.int64) if v.dtype.kind == "i" else v) for k, v in per.items()},
        )

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


def load_dataset_json(root: Path) -> dict:
    root = Path(root)
    path = root / DATASET_JSON
    if not path.is_file():
        raise DatasetError(
            f"{root} is not a drogon-sim dataset: no {DATASET_JSON} (create one with "
            "`drogon-sim generate`)"
        )
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path} is unreadable: {exc}") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: a JSON {type(meta).__name__}, expected an object")
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(
            f"{path}: schema_version {meta.get('schema_version')!r}, this version reads "
            f"{SCHEMA_VERSION}"
        )
    episodes = meta.get("episodes")
    if not isinstance(episodes, list):
        raise DatasetError(f"{path}: 'episodes' must be a list, got {type(episodes).__name__}")
    for k, ep in enumerate(episodes):
        e = ep.get("episode") if isinstance(ep, dict) else None
        if not isinstance(e, int) or isinstance(e, bool) or e < 0:
            raise DatasetError(
                f"{path}: episodes[{k}] must be an object with a non-negative integer "
                f"'episode', got {ep!r}"
            )
        check_name(ep.get("scenario"), f"episodes[{k}].scenario", path)
    for k, name in enumerate(meta.get("scenarios", [])):
        check_name(name, f"scenarios[{k}]", path)
    return meta


class SyntheticDataset(Sequence):
    """All samples of a generated dataset, random access by global index.

    A shard that fails its check (missing, interrupted, corrupt) is left out with
    a warning naming it, or, with ``strict=True`` or when no shard is usable,
    raises :class:`CorruptShardError` naming every such file. A shard damaged
    after the check raises :class:`CorruptShardError` (file and sample) when read.

    Args:
        root: dataset folder written by ``drogon-sim generate``.
        scenarios: keep only samples of these scenario names (e.g. a split).
        verify: check each shard's sha256 before first use.
        strict: raise instead of leaving unusable shards out.
    """

    def __init__(
        self,
        root: str | Path,
        scenarios: set[str] | None = None,
        verify: bool = True,
        strict: bool = False,
    ) -> None:
        self.root = Path(root)
        self.meta = load_dataset_json(self.root)
        self.readers: list[ShardReader] = []
        missing = []
        for ep in self.meta["episodes"]:
            if scenarios is not None and ep["scenario"] not in scenarios:
                continue
            p = self.root / SHARD_DIR / (shard_name(int(ep["episode"])) + ".h5")
            side, why = check_shard(p) if verify else (True, "")
            if side is None:
                missing.append(f"{p.name} ({why})")
                continue
            r = ShardReader(p, verify=False)
            if (
                r.meta.get("scenario", ep["scenario"]) != ep["scenario"]
                or r.meta.get("episode", ep["episode"]) != ep["episode"]
            ):
                raise CorruptShardError(
                    f"shard {p}: its sidecar says scenario {r.meta.get('scenario')!r} episode "
                    f"{r.meta.get('episode')!r}, {DATASET_JSON} says {ep['scenario']!r} "
                    f"episode {ep['episode']}"
                )
            if len(r):
                self.readers.append(r)
        if missing and (strict or not self.readers):
            raise CorruptShardError(
                f"{len(missing)} shard(s) of {self.root} are not usable"
                + ("" if strict else " and no other shard is")
                + f": {', '.join(missing[:10])}; rerun the same `drogon-sim generate` command "
                "to regenerate them"
            )
        if missing:
            log.warning(
                "%d shard(s) of %s are not usable and were left out: %s (rerun the same "
                "`drogon-sim generate` command to regenerate them)",
                len(missing),
                self.root,
                ", ".join(missing[:5]),
            )
        self._cum = np.cumsum([len(r) for r in self.readers]).tolist()

    def __len__(self) -> int:
        return self._cum[-1] if self._cum else 0

    def __getitem__(self, i: int) -> SceneSample:  # type: ignore[override]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"sample {i} out of range for dataset with {len(self)} samples")
        k = bisect_right(self._cum, i)
        base = self._cum[k - 1] if k else 0
        return self.readers[k][i - base]

    def scenario_of(self, i: int) -> str:
        k = bisect_right(self._cum, i)
        return str(self.readers[k].meta["scenario"])

    @property
    def config(self) -> dict:
        return self.meta["config"]
