"""Running independent seeded jobs in parallel: seeds, worker threads, Ray.

Shared by dataset generation (:mod:`sim.generate`) and the closed-loop suite
(:mod:`envs.suite`); each keeps its own local process pool (generation's has to
survive dying workers, see :mod:`sim.workers`), and both run on Ray through
:func:`run_ray`.

* Seeds: a job's seed is a pure function of the run's seed and the job's key, so a
  job gives the same result whichever worker, backend or order runs it.
  :func:`episode_seed` keys by episode index (dataset episodes);
  :func:`keyed_seed` keys by any parts (suite episodes: scenario name and index).
  The two schemes stay apart because the seeds they gave are part of published
  datasets and results.
* Threads: :func:`single_threaded_children` gives each worker process one
  BLAS/OpenMP thread, so W workers use W cores.
* Ray: :func:`run_ray` starts Ray (or joins ``address``), puts shared payloads
  (scenario folders as bytes, via :func:`folder_bytes`) once into the object
  store, runs one task per job on one CPU each, and hands each result to the
  caller as it arrives. Workers without a shared filesystem unpack folders with
  :func:`unpack_folder`.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Environment variables that set the BLAS/OpenMP thread count of a new process."""

RAY_MISSING = "--backend ray needs Ray: pip install 'drogon-sim[ray]'"


def episode_seed(dataset_seed: int, episode: int) -> int:
    """Seed of a dataset episode: a pure function of the dataset seed and the index.

    Returns:
        A non-negative 31-bit int (``SeedSequence([seed, episode])``, top bit dropped).
    """
    return int(np.random.SeedSequence([int(dataset_seed), int(episode)]).generate_state(1)[0] >> 1)


def keyed_seed(*parts: object) -> int:
    """A stable 31-bit seed of any key: sha256 of the parts joined by ``/``.

    ``keyed_seed(seed, "t-junction", 3)`` hashes ``"<seed>/t-junction/3"``.
    """
    h = hashlib.sha256("/".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """One BLAS/OpenMP thread per worker process: W workers use W cores, not W x cores.

    Spawned children read these at start-up; the parent's own settings come back after.
    """
    old = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: "1" for k in THREAD_VARS})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def folder_bytes(root: str | Path) -> dict[str, bytes]:
    """Every file under ``root`` as ``relative path -> bytes`` (sorted; for Ray workers)."""
    root = Path(root)
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def unpack_folder(files: dict[str, bytes], root: str | Path) -> Path:
    """Write a :func:`folder_bytes` payload under ``root``; returns ``root``.

    Raises:
        ValueError: a relative path that leaves ``root`` (absolute, or with ``..``).
    """
    root = Path(root)
    base = root.resolve()
    for rel, data in files.items():
        dst = (root / rel).resolve()
        if Path(rel).is_absolute() or (dst != base and base not in dst.parents):
            raise ValueError(f"folder payload names {rel!r}, outside {root}")
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(data)
    return root


def run_ray(
    fn: Callable[..., Any],
    jobs: list,
    args_of: Callable[[Any, dict[str, Any]], tuple],
    done: Callable[[Any, Any], None],
    workers: int,
    address: str | None = None,
    shared: dict[str, Any] | None = None,
    error: type[Exception] = RuntimeError,
) -> None:
    """Run ``fn(*args_of(job, refs))`` for every job as a Ray task (one CPU each).

    Args:
        fn: the task (a module-level function, importable by the workers).
        jobs: the jobs, any objects.
        args_of: a job and the object-store references of ``shared`` (same keys)
            -> the task's arguments.
        done: called in this process with ``(job, result)`` as each task finishes.
        workers: CPUs of a local Ray started here (ignored with ``address``).
        address: a running Ray cluster to join instead.
        shared: payloads put once into the object store (e.g. scenario folders).
        error: the exception raised when Ray is not installed.

    A Ray started here gets one BLAS/OpenMP thread per worker (:data:`THREAD_VARS`)
    and is shut down at the end; one that was running already is left running.
    """
    try:
        import ray
    except ImportError as exc:
        raise error(RAY_MISSING) from exc
    started = False
    if not ray.is_initialized():
        kw = {"address": address} if address else {"num_cpus": workers}
        env = {"env_vars": {k: "1" for k in THREAD_VARS}}
        ray.init(log_to_driver=False, include_dashboard=False, runtime_env=env, **kw)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(fn)
        refs = {k: ray.put(v) for k, v in (shared or {}).items()}
        pending = {remote.remote(*args_of(job, refs)): job for job in jobs}
        waiting = list(pending)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            done(pending[ready[0]], ray.get(ready[0]))
    finally:
        if started:
            ray.shutdown()


__all__ = [
    "RAY_MISSING",
    "THREAD_VARS",
    "episode_seed",
    "folder_bytes",
    "keyed_seed",
    "run_ray",
    "single_threaded_children",
    "unpack_folder",
]
