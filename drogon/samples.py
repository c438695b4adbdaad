"""Where training and evaluation samples come from: ``load_samples(path)``.

``path`` may be

* ``KIND:PATH`` -- any source of :mod:`drogon.data.sources` (``synthetic:``,
  ``ethucy:``, ``hid:`` ...);
* a folder written by ``drogon-sim generate`` (it holds ``dataset.json``):
  :class:`sim.dataset.SyntheticDataset`;
* a folder of ``*.npz`` files, one :class:`~sim.sample.SceneSample` each
  (:func:`save_sample_npz`), a light format for fixtures and quick experiments.

The training code needs only ``len`` and ``__getitem__`` (a
``Sequence[SceneSample]``); if the sequence also has ``scenario_of(i)`` the
by-intersection split reads scenario names without loading rasters.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from scenarios.atomic import atomic_open, atomic_write_text
from sim.sample import ARRAY_FIELDS, SceneSample


class SampleFileError(ValueError):
    """A sample file is damaged or not a SceneSample ``.npz`` (the message names it)."""


def save_sample_npz(path: str | Path, sample: SceneSample) -> None:
    """Write one sample to ``path`` (``.npz``, compressed) atomically."""
    arrays = {name: np.asarray(getattr(sample, name)) for name in ARRAY_FIELDS}
    with atomic_open(path, "wb", fsync=False) as f:  # a file object: no ".npz" appended
        np.savez_compressed(f, meta=np.array(json.dumps(sample.meta)), **arrays)


def read_sample_npz(path: str | Path) -> SceneSample:
    """Read a sample written by :func:`save_sample_npz`.

    Nothing is unpickled (``allow_pickle=False``): an ``.npz`` holding object
    arrays is refused.

    Raises:
        SampleFileError: damaged, truncated, pickle-bearing, or missing arrays.
    """
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise SampleFileError(f"{path} is a bare .npy array, not a SceneSample .npz")
        with z:
            missing = [n for n in (*ARRAY_FIELDS, "meta") if n not in z.files]
            if missing:
                raise SampleFileError(f"{path} is not a SceneSample .npz: missing {missing}")
            arrays = {n: z[n] for n in ARRAY_FIELDS}
            meta = json.loads(str(z["meta"]))
    except SampleFileError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise SampleFileError(f"{path} cannot be read as a SceneSample .npz: {exc}") from None
    if not isinstance(meta, dict):
        raise SampleFileError(f"{path}: meta must be a JSON object, got {type(meta).__name__}")
    try:
        return SceneSample(meta=meta, **arrays)
    except (ValueError, TypeError) as exc:
        raise SampleFileError(f"{path}: not a valid SceneSample: {exc}") from None


class NpzSceneDataset(Sequence):
    """A folder of one-sample ``.npz`` files, in sorted file-name order."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.files = sorted(p for p in self.root.glob("*.npz") if ".tmp" not in p.name)
        if not self.files:
            raise FileNotFoundError(f"no .npz samples in {self.root}")
        index = self.root / "scenarios.json"
        self._scenarios: list[str] | None = None
        if index.is_file():
            try:
                names = json.loads(index.read_text())
            except (OSError, ValueError) as exc:
                raise SampleFileError(f"{index} is unreadable: {exc}") from None
            if isinstance(names, dict):
                self._scenarios = [str(names.get(p.name, "")) for p in self.files]

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int) -> SceneSample:  # type: ignore[override]
        return read_sample_npz(self.files[i])

    def scenario_of(self, i: int) -> str:
        if self._scenarios is not None and self._scenarios[i]:
            return self._scenarios[i]
        return str(self[i].meta.get("scenario", ""))


def write_npz_dataset(root: str | Path, samples: Sequence[SceneSample]) -> Path:
    """Write samples as ``root/sample_000000.npz ...`` plus a scenario index."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    index = {}
    for i, s in enumerate(samples):
        name = f"sample_{i:06d}.npz"
        save_sample_npz(root / name, s)
        index[name] = str(s.meta.get("scenario", ""))
    atomic_write_text(root / "scenarios.json", json.dumps(index, indent=0, sort_keys=True))
    return root


def load_samples(path: str | Path) -> Sequence[SceneSample]:
    """Open a sample source (see the module docstring).

    Raises:
        FileNotFoundError: the path does not exist or holds no samples.
        ValueError: an unknown ``KIND:`` prefix (the message lists the known kinds).
    """
    spec = str(path)
    kind, sep, rest = spec.partition(":")
    if sep and len(kind) > 1 and not Path(spec).exists():
        from drogon.data.sources import load_source

        return load_source(spec)
    p = Path(spec)
    if not p.exists():
        raise FileNotFoundError(f"data path {p} does not exist")
    if (p / "dataset.json").is_file():
        from sim.dataset import SyntheticDataset

        return SyntheticDataset(p)
    if p.is_dir() and any(p.glob("*.npz")):
        return NpzSceneDataset(p)
    raise FileNotFoundError(
        f"{p} holds no samples: expected a `drogon-sim generate` folder (dataset.json), "
        "a folder of SceneSample .npz files, or a KIND:PATH source spec"
    )


def scenario_of(dataset: Sequence[SceneSample], i: int) -> str:
    """Scenario (intersection) name of sample ``i``, cheaply when the dataset allows."""
    fn = getattr(dataset, "scenario_of", None)
    if callable(fn):
        return str(fn(i))
    return str(dataset[i].meta.get("scenario", ""))


def _quantize(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(x, np.float32) * 255.0), 0, 255).astype(np.uint8)


class CachedSamples(Sequence):
    """Keeps every sample read once in memory, rasters as uint8 (value / 255).

    The dataset shards store rasters as uint8 / 255, so for them the cache is
    lossless; float rasters from elsewhere are rounded to 1/255. About 0.8 MB per
    160x160, tau = 10 scene. Used by training (with ``num_workers = 0``) so every
    epoch after the first skips decompression.
    """

    def __init__(self, base: Sequence[SceneSample]) -> None:
        self.base = base
        self._store: dict[int, tuple] = {}

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> SceneSample:  # type: ignore[override]
        hit = self._store.get(i)
        if hit is None:
            s = self.base[i]
            raster = (_quantize(s.bev), _quantize(s.static_map), _quantize(s.nondrivable))
            rest = {
                n: getattr(s, n)
                for n in ARRAY_FIELDS
                if n not in ("bev", "static_map", "nondrivable")
            }
            hit = (raster, rest, s.meta)
            self._store[i] = hit
        (bev, sm, nd), rest, meta = hit
        return SceneSample(
            bev=bev.astype(np.float32) / 255.0,
            static_map=sm.astype(np.float32) / 255.0,
            nondrivable=nd.astype(np.float32) / 255.0,
            meta=meta,
            **rest,
        )

    def scenario_of(self, i: int) -> str:
        return scenario_of(self.base, i)
