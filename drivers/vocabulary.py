"""The words labelbot listens for: object names, owners, places, number words and extra pronunciations.

Used by the offline recogniser (to build a constraining JSGF grammar) and by the Azure driver (as
phrase hints). The spoken label grammar is ``start <name…> [space <owner…>] [space <place…>] end``;
``start``, ``space`` and ``end`` are reserved and may not appear inside a phrase.
"""
from __future__ import annotations

import pathlib
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources

KEYWORDS: tuple[str, ...] = ("start", "space", "end")

DIGIT_WORDS: tuple[str, ...] = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")
TEEN_WORDS: tuple[str, ...] = ("ten", "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen",
                               "seventeen", "eighteen", "nineteen")
TENS_WORDS: tuple[str, ...] = ("twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety")
SCALE_WORDS: tuple[str, ...] = ("hundred",)
NUMBER_WORDS: tuple[str, ...] = DIGIT_WORDS + TEEN_WORDS + TENS_WORDS + SCALE_WORDS

_WORD_RE = re.compile(r"^[a-z][a-z']*$")
_PHONE_RE = re.compile(r"^[A-Z]{1,3}[012]?$")


class VocabularyError(ValueError):
    """The vocabulary file or its values are invalid; the message names the entry."""


def _clean_phrases(kind: str, raw: object) -> tuple[str, ...]:
    if not isinstance(raw, (list, tuple)):
        raise VocabularyError(f"'{kind}' must be a list of phrases, got {type(raw).__name__}")
    phrases: list[str] = []
    for item in raw:
        if not isinstance(item, str):
            raise VocabularyError(f"'{kind}' entry {item!r} is not a string")
        words = item.lower().split()
        if not words:
            raise VocabularyError(f"'{kind}' has an empty phrase")
        for w in words:
            if not _WORD_RE.match(w):
                raise VocabularyError(f"'{kind}' phrase {item!r}: word {w!r} must be letters only "
                                      "(spell numbers as words)")
            if w in KEYWORDS:
                raise VocabularyError(f"'{kind}' phrase {item!r} contains the reserved keyword {w!r}")
        phrase = " ".join(words)
        if phrase not in phrases:
            phrases.append(phrase)
    return tuple(phrases)


def _clean_pronunciations(raw: object) -> dict[str, str]:
    if not isinstance(raw, dict):
        raise VocabularyError(f"'pronunciations' must be a table word = \"PHONES\", got {type(raw).__name__}")
    out: dict[str, str] = {}
    for word, phones in raw.items():
        w = str(word).lower()
        if not _WORD_RE.match(w):
            raise VocabularyError(f"pronunciation key {word!r} must be one lowercase word")
        if not isinstance(phones, str) or not phones.split():
            raise VocabularyError(f"pronunciation of {word!r} must be a non-empty string of phones")
        bad = [p for p in phones.split() if not _PHONE_RE.match(p)]
        if bad:
            raise VocabularyError(f"pronunciation of {word!r} has invalid phones {bad} "
                                  "(use ARPAbet, e.g. \"M AH L T IY\")")
        out[w] = " ".join(phones.split())
    return out


@dataclass(frozen=True)
class Vocabulary:
    """Phrases the robot can hear. Phrases are lowercase words separated by single spaces."""

    names: tuple[str, ...]
    owners: tuple[str, ...] = ()
    places: tuple[str, ...] = ()
    numbers: bool = True
    pronunciations: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = _clean_phrases("names", list(self.names))
        if not names:
            raise VocabularyError("'names' must hold at least one object name")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "owners", _clean_phrases("owners", list(self.owners)))
        object.__setattr__(self, "places", _clean_phrases("places", list(self.places)))
        if not isinstance(self.numbers, bool):
            raise VocabularyError(f"'numbers' must be true or false, got {self.numbers!r}")
        object.__setattr__(self, "pronunciations", _clean_pronunciations(dict(self.pronunciations)))

    @classmethod
    def from_dict(cls, data: dict) -> "Vocabulary":
        known = {"names", "owners", "places", "numbers", "pronunciations"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise VocabularyError(f"unknown vocabulary keys {unknown}; expected {sorted(known)}")
        if "names" not in data:
            raise VocabularyError("vocabulary needs a 'names' list")
        return cls(names=data["names"], owners=data.get("owners", ()), places=data.get("places", ()),
                   numbers=data.get("numbers", True), pronunciations=data.get("pronunciations", {}))

    @classmethod
    def load(cls, path: str | pathlib.Path) -> "Vocabulary":
        """Reads a vocabulary TOML file (see the packaged ``vocabulary.toml`` for the layout)."""
        p = pathlib.Path(path)
        try:
            with p.open("rb") as f:
                data = tomllib.load(f)
        except FileNotFoundError:
            raise VocabularyError(f"vocabulary file not found: {p}") from None
        except tomllib.TOMLDecodeError as e:
            raise VocabularyError(f"vocabulary file {p} is not valid TOML: {e}") from None
        try:
            return cls.from_dict(data)
        except VocabularyError as e:
            raise VocabularyError(f"{p}: {e}") from None

    @classmethod
    def default(cls) -> "Vocabulary":
        """The vocabulary shipped with labelbot (``labelbot/drivers/vocabulary.toml``)."""
        text = resources.files(__package__).joinpath("vocabulary.toml").read_text(encoding="utf-8")
        return cls.from_dict(tomllib.loads(text))

    @property
    def number_words(self) -> tuple[str, ...]:
        return NUMBER_WORDS if self.numbers else ()

    def words(self) -> list[str]:
        """Every distinct word the grammar can produce (keywords, phrase words, number words), sorted."""
        found = set(KEYWORDS) | set(self.number_words)
        for phrase in self.names + self.owners + self.places:
            found.update(phrase.split())
        return sorted(found)

    def phrase_hints(self) -> list[str]:
        """Phrases for a cloud recogniser's phrase list: keywords, names, owners, places (no duplicates)."""
        hints: list[str] = []
        for phrase in KEYWORDS + self.names + self.owners + self.places:
            if phrase not in hints:
                hints.append(phrase)
        return hints
