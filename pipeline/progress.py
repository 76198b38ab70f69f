"""Progress bars for long work: tqdm on a terminal, silent otherwise."""

from __future__ import annotations

from typing import Iterable, TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")


def progress(iterable: Iterable[T], desc: str, total: int | None = None, unit: str = "it") -> Iterable[T]:
    """Wrap ``iterable`` in a tqdm bar that disables itself when stderr is not a TTY."""
    return tqdm(iterable, desc=desc, total=total, unit=unit, disable=None, leave=False)
