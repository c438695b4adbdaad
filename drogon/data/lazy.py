"""A sequence of scene windows rendered into samples on access (shared by the readers)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from sim.sample import SceneSample


class LazyScenes(Sequence[SceneSample]):
    """Subclasses give ``__len__`` (number of windows) and ``_item(i)`` (render window i).

    Indexing accepts negative indices and slices; an index out of range raises an
    IndexError that names the reader and the number of windows.
    """

    def __len__(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def _item(self, i: int) -> SceneSample:  # pragma: no cover - abstract
        raise NotImplementedError

    def __iter__(self) -> Iterator[SceneSample]:
        for i in range(len(self)):
            yield self._item(i)

    def __getitem__(self, index):  # type: ignore[override]
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        n = len(self)
        i = int(index)
        if not -n <= i < n:
            raise IndexError(f"{type(self).__name__} index {index} out of range for {n} windows")
        return self._item(i % n)
