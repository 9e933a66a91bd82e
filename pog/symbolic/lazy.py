"""A mapping computed on first use."""

from __future__ import annotations

from typing import Any, Callable, Iterator, Mapping, Sequence

__all__ = ["LazyMapping"]


class LazyMapping(Mapping):
    """A mapping with known keys whose values are computed, all at once, on first use
    (constraint forces and section variables can be costly and are often not needed)."""

    def __init__(self, keys: Sequence[Any], compute: Callable[[], Mapping[Any, Any]]):
        self._keys = list(keys)
        self._keyset = set(self._keys)
        self._compute = compute
        self._data: Mapping[Any, Any] | None = None

    def _get(self) -> Mapping[Any, Any]:
        if self._data is None:
            self._data = dict(self._compute())
        return self._data

    def __getitem__(self, key):
        if key not in self._keyset:
            raise KeyError(key)
        return self._get()[key]

    def __iter__(self) -> Iterator[Any]:
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)

    def __contains__(self, key) -> bool:
        return key in self._keyset

    def __repr__(self) -> str:
        state = "computed" if self._data is not None else "not computed yet"
        return f"<{len(self._keys)} entries, {state}: {', '.join(map(str, self._keys[:6]))}>"
