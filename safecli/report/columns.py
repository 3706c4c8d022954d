"""A column of a registry table (algorithms, domains) as a read-only mapping that reads
the table live, so a row added later (a new algorithm, a test's toy one) is in it too."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any


class Column(Mapping):
    def __init__(self, table: Mapping[str, Any], read: Callable[[Any], Any]):
        self._table, self._read = table, read

    def __getitem__(self, name: str):
        return self._read(self._table[name])

    def __iter__(self) -> Iterator[str]:
        return iter(self._table)

    def __len__(self) -> int:
        return len(self._table)
