"""Running episodes on worker processes, and what happens when one fails.

Used by :func:`sim.generate.generate`. Three kinds of failure, none of which
loses a shard written before:

* an episode raises (a SUMO error, bad data): it is recorded with its index,
  scenario and seed, the others go on, and :class:`GenerateError` lists the
  failed ones at the end;
* a worker process dies (killed, out of memory, a crash in SUMO): it breaks
  the whole ``ProcessPoolExecutor``; the episodes that were running (their
  ``shards/ep_NNNNNN.pid`` claim names a dead process) are retried one at a
  time in a fresh one-worker pool, so one whose worker dies again is named
  exactly; the others go back to the shared pool;
* the disk is full: :class:`DiskFullError` stops the run at once (the next
  episodes would fail the same way), with the partial file removed.
"""

from __future__ import annotations

import errno
import logging
import multiprocessing as mp
import os
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from scenarios.atomic import leftover_tmp_files
from sim.dataset import DatasetError, shard_name

log = logging.getLogger(__name__)

PID_SUFFIX = ".pid"
"""``shards/ep_NNNNNN.pid`` holds the pid of the process running that episode, while it runs."""
_DISK_FULL = {errno.ENOSPC, errno.EDQUOT}


class GenerateError(DatasetError):
    """Some episodes failed; the shards of every other episode are written and kept.

    Attributes:
        failures: ``(episode, scenario, seed, reason)`` of each failed episode.
    """

    def __init__(self, message: str, failures: list[tuple[int, str, int, str]]) -> None:
        super().__init__(message)
        self.failures = failures


class DiskFullError(DatasetError):
    """The device of ``--out`` ran out of space (or quota); what was written before is intact."""


def is_disk_full(exc: BaseException) -> bool:
    """True for ENOSPC/EDQUOT, whether in ``errno`` or, as HDF5 reports it, in the text."""
    if isinstance(exc, OSError) and exc.errno in _DISK_FULL:
        return True
    text = str(exc)
    return isinstance(exc, OSError) and ("No space left" in text or "Disk quota" in text)


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else '(no message)'}"


def _partial_files(shard: Path) -> list[Path]:
    """The temporary files a killed writer of ``shard`` and its sidecar left behind."""
    return [*leftover_tmp_files(shard), *leftover_tmp_files(shard.with_suffix(".json"))]


def episode_failed(t: Any, exc: BaseException, failures: list, out: Path, shard_dir: Path) -> None:
    """Record a failed episode (or stop the run at once when the disk is full).

    Args:
        t: the episode (a :class:`sim.generate.EpisodeTask`).
        exc: what it raised.
        failures: ``(episode, scenario, seed, reason)`` list to append to.
        out: the dataset folder (for the message).
        shard_dir: where the episode's partial files are removed from.

    Raises:
        DiskFullError: ``exc`` is ENOSPC/EDQUOT.
    """
    path = shard_dir / (shard_name(t.episode) + ".h5")
    for leftover in (*_partial_files(path), path.with_suffix(PID_SUFFIX)):
        leftover.unlink(missing_ok=True)
    if is_disk_full(exc):
        kept = len(list(shard_dir.glob("ep_*.json")))
        raise DiskFullError(
            f"no space left on the device of {out} while writing episode {t.episode}'s shard "
            f"{path.name} ({exc}); the {kept} shard(s) written before are intact and no "
            "partial shard was kept: free some space and rerun the same command to resume"
        ) from exc
    log.error("episode %d (scenario %s, seed %d) failed: %s", t.episode, t.scenario, t.seed, exc)
    failures.append((t.episode, t.scenario, t.seed, _reason(exc)))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_pool(
    fn: Callable[[Any], dict],
    todo: list,
    args_of: Callable[[Any], Any],
    workers: int,
    done: Callable[[dict], None],
    failures: list,
    out: Path,
    shard_dir: Path,
) -> None:
    """Run episodes on a process pool; survive a worker that dies.

    A worker killed from outside (OOM killer, a signal) breaks the whole
    ``ProcessPoolExecutor``: every unfinished episode fails with
    ``BrokenProcessPool``. The episodes that were running then (their
    ``.pid`` claim is on disk) are retried one at a time, each in a fresh
    one-worker pool, so an episode whose worker dies again is named exactly;
    the episodes that had not started go back to the shared pool. Shards
    written before are never touched.

    Args:
        fn: runs one episode in a worker (picklable by reference) and returns its
            sidecar; it writes ``shards/ep_NNNNNN.pid`` with its pid while it runs.
        todo: the episodes (``EpisodeTask``) to run.
        args_of: episode -> the argument of ``fn``.
        workers: pool size.
        done: called in the parent with each finished episode's sidecar.
        failures: failed episodes are appended here (see :func:`episode_failed`).
        out, shard_dir: the dataset folder and its shard folder.
    """
    ctx = mp.get_context("spawn")
    queue = list(todo)
    alone: list = []
    blind_breaks = 0
    while queue or alone:
        if alone:
            batch, width = [alone.pop(0)], 1
        else:
            batch, width, queue = queue, workers, []
        lost: list = []
        with ProcessPoolExecutor(max_workers=width, mp_context=ctx) as pool:
            futs = {pool.submit(fn, args_of(t)): t for t in batch}
            pending = set(futs)
            try:
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        t = futs[fut]
                        try:
                            done(fut.result())
                        except BrokenProcessPool:
                            lost.append(t)
                        except Exception as exc:  # noqa: BLE001 - reported per episode
                            episode_failed(t, exc, failures, out, shard_dir)
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise
        if not lost:
            continue
        lost.sort(key=lambda t: t.episode)
        running = []
        for t in lost:
            claim = shard_dir / (shard_name(t.episode) + PID_SUFFIX)
            pid = int(claim.read_text() or 0) if claim.is_file() else 0
            if pid and not _pid_alive(pid):
                running.append((t, pid))
            for leftover in (claim, *_partial_files(claim.with_suffix(".h5"))):
                leftover.unlink(missing_ok=True)
        if width == 1 and running:
            t, pid = running[0]
            failures.append(
                (
                    t.episode,
                    t.scenario,
                    t.seed,
                    f"its worker process (pid {pid}) died while running it, twice (killed by a "
                    "signal, out of memory, or a crash in SUMO)",
                )
            )
            log.error("episode %d: its worker process died again; giving up on it", t.episode)
            continue
        if not running:
            blind_breaks += 1
            if blind_breaks >= 3:
                for t in lost:
                    failures.append(
                        (t.episode, t.scenario, t.seed, "the worker pool broke repeatedly")
                    )
                return
        for t, pid in running:
            log.warning(
                "episode %d: its worker process (pid %d) died while running it; retrying it alone",
                t.episode,
                pid,
            )
        alone += [t for t, _ in running]
        queue = [t for t in lost if t not in alone] + queue


__all__ = [
    "PID_SUFFIX",
    "DiskFullError",
    "GenerateError",
    "episode_failed",
    "is_disk_full",
    "run_pool",
]
