"""Atomic file writes: a reader sees the old file or the whole new one, never a part.

Every writer in the project that replaces a file in place goes through here: the
data goes to a temporary file in the same folder (so the rename cannot cross a
file system), is flushed to disk, and is renamed onto the destination with
``os.replace``. On any error, a full disk included, the temporary file is removed
and the old file is left as it was. A process killed half-way can leave a
temporary file behind, named ``<name>.<random>.tmp`` beside the destination;
:data:`TMP_SUFFIX` lets a resuming writer find and remove such leftovers.

Three ways in, for three kinds of writer: :func:`atomic_write_text` /
:func:`atomic_write_bytes` for data already in memory, :func:`atomic_open` for
writers that take a file object (``json.dump``, ``np.savez``), and
:func:`atomic_path` for writers that want a file name (HDF5, ``torch.save``,
safetensors, images; give those a format explicitly, since the temporary name
ends in ``.tmp``). :func:`leftover_tmp_files` lists what a killed writer left.
Whole folders are replaced the same way by ``scenarios.build.prepare_out_dir`` and
``commit_out_dir``.

This module lives in the lowest layer (``scenarios``), so ``sim``, ``drogon`` and
``envs`` can all use it without importing each other.
"""

from __future__ import annotations

import contextlib
import glob
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

TMP_SUFFIX = ".tmp"
"""Suffix of the temporary files (``<name>.<random>.tmp``)."""

_UMASK: int | None = None


def _file_mode() -> int:
    """Permissions of a normal new file (``0o666`` less the umask); read once."""
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0)
        os.umask(_UMASK)
    return 0o666 & ~_UMASK


def _fsync(path: Path) -> None:
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_path(path: str | Path, fsync: bool = True) -> Iterator[Path]:
    """A temporary path to write ``path`` through, for writers that want a file name
    (HDF5, images, ``torch.save``).

    The temporary file exists (empty) when the block starts; when the block ends
    without an error it is fsynced (``fsync=True``) and renamed onto ``path``; on an
    error it is removed and the error propagates.

    Example:
        >>> with atomic_path(out / "shard.h5") as tmp:  # doctest: +SKIP
        ...     write_h5(tmp)
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=TMP_SUFFIX)
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, _file_mode())  # mkstemp makes it private; give it normal permissions
        yield tmp
        if fsync:
            _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk must not leave a partial file behind
        raise


@contextlib.contextmanager
def atomic_open(
    path: str | Path, mode: str = "wb", fsync: bool = True, encoding: str | None = None
) -> Iterator[IO[Any]]:
    """A file object to write ``path`` through (see :func:`atomic_path`); it is closed
    before the rename. ``mode`` is ``"wb"`` or ``"w"`` (text, UTF-8 unless ``encoding``).

    Example:
        >>> with atomic_open(out / "result.json", "w") as f:  # doctest: +SKIP
        ...     json.dump(result, f)
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes a whole new file: mode 'w' or 'wb', not {mode!r}")
    if mode == "w" and encoding is None:
        encoding = "utf-8"
    with atomic_path(path, fsync=fsync) as tmp, open(tmp, mode, encoding=encoding) as f:
        yield f


def leftover_tmp_files(path: str | Path) -> list[Path]:
    """The temporary files that writers of ``path`` killed half-way left beside it
    (``<name>.<random>.tmp``), sorted; never ``path`` itself."""
    path = Path(path)
    pattern = glob.escape(path.name) + ".*" + TMP_SUFFIX
    return sorted(p for p in path.parent.glob(pattern) if p.is_file())


def atomic_write_bytes(path: str | Path, data: bytes, fsync: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | Path, text: str, fsync: bool = True) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_path`)."""
    atomic_write_bytes(path, text.encode("utf-8"), fsync=fsync)


__all__ = [
    "TMP_SUFFIX",
    "atomic_open",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "leftover_tmp_files",
]
