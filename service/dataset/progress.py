"""The one progress bar of every long command (export, relabel, the dataset card, replay).

A tqdm bar on stderr, shown only when asked for and stderr is a terminal: quiet under ``--json``,
``--quiet``, in a pipe, a log file or a systemd journal.
"""
from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")

__all__ = ["bar", "progress", "shown"]


def shown(enabled: bool = True) -> bool:
    """Whether a bar would be drawn: asked for, and stderr is a terminal."""
    return bool(enabled) and sys.stderr.isatty()


def progress(items: Iterable[T], desc: str, enabled: bool = True, total: int | None = None,
             unit: str = "it") -> Iterator[T]:
    """``items`` behind a bar named ``desc`` (nothing drawn unless :func:`shown`)."""
    yield from tqdm(items, desc=desc, total=total, unit=unit, file=sys.stderr, disable=not shown(enabled),
                    leave=False, dynamic_ncols=True)


def bar(desc: str, total: float | None, enabled: bool = True, unit: str = "it") -> tqdm:
    """A bar to ``update`` by hand (a replay's simulated seconds); a no-op one unless :func:`shown`."""
    return tqdm(desc=desc, total=total, unit=unit, file=sys.stderr, disable=not shown(enabled), leave=False,
                dynamic_ncols=True)
