"""A setting's declaration: one dataclass field holds its name, type, default, allowed values or range,
and the sentence that documents it.

Every configuration section (the service's ``[camera]`` ... ``[record]``, the dialog's ``DialogConfig``,
the bus's ``ZenohConfig``) declares its keys with :func:`setting`; the validation, the packaged
``default_config.toml`` and the docs' table of keys are all read from these declarations.

``check_number`` is the one rule for a number's range, used by every section.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

__all__ = ["Setting", "declared", "check_number", "setting", "setting_of", "range_text"]


@dataclass(frozen=True)
class Setting:
    """What a key allows beyond its type, and its documentation.

    ``low``/``high`` bound a number (inclusive; ``low_open`` makes the low bound exclusive: ``> low``);
    ``choices`` lists a string's values; ``shape`` says in words what a list must look like;
    ``example`` is shown (commented out) in the default file for a key whose default is unset; ``empty_ok``
    lets a string be ``""`` (which then means "none").
    """

    doc: str
    choices: tuple[Any, ...] | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    shape: str | None = None
    example: str | None = None
    empty_ok: bool = False


def setting(default: Any = dataclasses.MISSING, doc: str = "", *, factory: Callable[[], Any] | None = None,
            choices: tuple[Any, ...] | None = None, low: float | None = None, high: float | None = None,
            low_open: bool = False, shape: str | None = None, example: str | None = None,
            empty_ok: bool = False) -> Any:
    """A dataclass field that declares a setting (``default`` or ``factory`` gives its default)."""
    meta = {"setting": Setting(doc=doc, choices=choices, low=low, high=high, low_open=low_open, shape=shape,
                               example=example, empty_ok=empty_ok)}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def setting_of(f: dataclasses.Field) -> Setting | None:
    """The declaration of a dataclass field, or None for a field that is no setting."""
    found = f.metadata.get("setting")
    return found if isinstance(found, Setting) else None


def declared(cls: type) -> Iterator[tuple[dataclasses.Field, Setting]]:
    """Every declared setting of a dataclass, in declaration order."""
    for f in dataclasses.fields(cls):
        s = setting_of(f)
        if s is not None:
            yield f, s


def range_text(s: Setting, integer: bool = False) -> str:
    """The range of a number in words: ``> 0``, ``0..100``, ``>= 1``."""
    fmt = (lambda v: str(int(v))) if integer else (lambda v: f"{v:g}")
    if s.low is not None and s.high is not None and not s.low_open:
        return f"{fmt(s.low)}..{fmt(s.high)}"
    parts = []
    if s.low is not None:
        parts.append(f"{'>' if s.low_open else '>='} {fmt(s.low)}")
    if s.high is not None:
        parts.append(f"<= {fmt(s.high)}")
    return " and ".join(parts)


def check_number(where: str, value: Any, s: Setting, integer: bool) -> int | float:
    """``value`` as an int or float if it is a finite number of the right kind within the declared range;
    else raises ValueError with one line naming ``where`` and what is allowed."""
    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: must be {kind}, got {value!r}")
    if integer and int(value) != value:
        raise ValueError(f"{where}: must be a whole number, got {value!r}")
    low_ok = s.low is None or (value > s.low if s.low_open else value >= s.low)
    high_ok = s.high is None or value <= s.high
    if not (low_ok and high_ok):
        raise ValueError(f"{where}: must be {range_text(s, integer)}, got {value!r}")
    return int(value) if integer else float(value)
