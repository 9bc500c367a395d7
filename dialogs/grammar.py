"""The spoken label grammar (paper III-B-1):

    start <name…> [space <owner…>] [space <place…>] end

Text is normalised before parsing: lowercase; punctuation becomes spaces; the filler words
in ``FILLERS`` are dropped everywhere; an article (``the``, ``a``, ``an``) is dropped only as
the FIRST word of a field that has more words ("start the red mug" -> "red mug", but a
field that is only "a" stays "a", and "a hundred" stays); spoken numbers become digits ("one zero four" -> "104",
"one hundred four" -> "104", "nineteen eighty four" -> "1984"; "oh" is a zero only after
another number word). Words stay lowercase; title case is the display's business.

Any script's letters are words ("müller’s kaffeebecher", "кружка"): text is NFC-normalised,
lower-cased, and typographic apostrophes become ``'``; the original letters are kept (file names
are made safe later, by the dataset). Limits, each a rejection with a reason: a field of more than
``MAX_FIELD_CHARS`` characters, a label of more than ``MAX_LABEL_WORDS`` words, an utterance of more
than ``MAX_TEXT_CHARS`` characters.

Decisions: words before ``start`` are ignored; a second ``start`` before ``end`` restarts
the label; words after ``end`` are ignored; ``end`` before any ``start``, an empty field or
more than two ``space`` keywords reject the label with a reason.
"""
from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass

from labelbot.wire.types import MAX_FIELD_CHARS as MAX_FIELD_CHARS
from labelbot.wire.types import label_text_problem

START, SPACE, END = "start", "space", "end"
FILLERS = frozenset({"um", "umm", "uh", "uhh", "uhm", "er", "erm", "ah", "hmm", "mm", "please"})
ARTICLES = frozenset({"the", "a", "an"})
MAX_SPACES = 2
FIELDS = ("name", "owner", "place")
# MAX_FIELD_CHARS (a name, owner or place) and the printable rule: labelbot.wire.types, their one home
MAX_LABEL_WORDS = 40        # words collected between start and end
MAX_TEXT_CHARS = 2000       # one utterance or typed label

_APOSTROPHES = str.maketrans({"\u2019": "'", "\u2018": "'", "\u02bc": "'", "\u00b4": "'", "`": "'"})
# a word: letters and digits of any script, with inner apostrophes ("o'brien"); the rest separates
_NOT_WORD = re.compile(r"[^\w']+|_")

_UNITS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7,
          "eight": 8, "nine": 9}
_TEENS = {"ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13, "fourteen": 14, "fifteen": 15,
          "sixteen": 16, "seventeen": 17, "eighteen": 18, "nineteen": 19}
_TENS = {"twenty": 20, "thirty": 30, "forty": 40, "fifty": 50, "sixty": 60, "seventy": 70,
         "eighty": 80, "ninety": 90}
_NUMBER_WORDS = frozenset(_UNITS) | frozenset(_TEENS) | frozenset(_TENS) | {"zero", "hundred",
                                                                              "thousand"}


@dataclass(frozen=True)
class LabelParse:
    """``status`` is "label" (complete), "incomplete" (no ``end`` yet) or "rejected" (see
    ``reason``). Fields are lowercase word strings or None when not given."""

    status: str
    name: str | None = None
    owner: str | None = None
    place: str | None = None
    reason: str | None = None


def tokenize(text: str) -> list[str]:
    """Lowercase words without punctuation and fillers."""
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    if len(text) > MAX_TEXT_CHARS:
        raise ValueError(f"the text is {len(text)} characters long; at most {MAX_TEXT_CHARS} are read")
    text = unicodedata.normalize("NFC", text).translate(_APOSTROPHES).lower()
    words = _NOT_WORD.sub(" ", text).split()
    words = [w.strip("'") for w in words]
    return [w for w in words if w and w not in FILLERS]


class _Cardinal:
    """Accumulates one spoken cardinal ("one hundred four"); ``take`` refuses a word that
    cannot continue it, so "one zero four" splits into three cardinals."""

    def __init__(self) -> None:
        self.total = 0        # thousands already closed
        self.current = 0      # the part under a thousand
        self.last: str | None = None

    def take(self, word: str) -> bool:
        last = self.last
        if word in ("zero", "oh"):
            if last is not None:
                return False
            self.last = "zero"
            return True
        if last == "zero":
            return False
        if word in _UNITS:
            if last == "tens" or last in (None, "hundred", "thousand"):
                self.current += _UNITS[word]
                self.last = "unit"
                return True
            return False
        if word in _TEENS or word in _TENS:
            if last in (None, "hundred", "thousand"):
                self.current += _TEENS.get(word) or _TENS[word]
                self.last = "teen" if word in _TEENS else "tens"
                return True
            return False
        if word == "hundred":
            if last in ("unit", "teen") and self.current < 100:
                self.current *= 100
                self.last = "hundred"
                return True
            return False
        if word == "thousand":
            if last in ("unit", "teen", "tens", "hundred") and self.total == 0:
                self.total, self.current = (self.current or 1) * 1000, 0
                self.last = "thousand"
                return True
            return False
        return False

    def digits(self) -> str:
        return "0" if self.last == "zero" else str(self.total + self.current)


def normalize_numbers(words: list[str]) -> list[str]:
    """Replace each run of spoken number words by one digit string."""
    out: list[str] = []
    run: list[_Cardinal] = []

    def close() -> None:
        if run:
            out.append("".join(c.digits() for c in run))
            run.clear()

    for word in words:
        is_number = word in _NUMBER_WORDS or (word == "oh" and bool(run))
        # "hundred"/"thousand" cannot open a number on their own ("a hundred" stays words).
        if not is_number or (not run and word in ("hundred", "thousand")):
            close()
            out.append(word)
            continue
        if not run or not run[-1].take(word):
            cardinal = _Cardinal()
            if not cardinal.take(word):
                close()
                out.append(word)
                continue
            run.append(cardinal)
    close()
    return out


def _field_text(words: list[str]) -> str:
    if len(words) > 1 and words[0] in ARTICLES and words[1] not in _NUMBER_WORDS:
        words = words[1:]
    return " ".join(normalize_numbers(words))


def parse_tokens(words: list[str]) -> LabelParse:
    """Parse already tokenized words (see ``tokenize``)."""
    try:
        begin = len(words) - 1 - words[::-1].index(START)   # a later start restarts
    except ValueError:
        if END in words:
            return LabelParse("rejected", reason="'end' was heard before 'start'")
        return LabelParse("incomplete", reason="waiting for 'start'")
    body = words[begin + 1:]
    complete = END in body
    if complete:
        body = body[: body.index(END)]
    fields: list[list[str]] = [[]]
    for word in body:
        if word == SPACE:
            fields.append([])
        else:
            fields[-1].append(word)
    if len(body) > MAX_LABEL_WORDS:
        return LabelParse("rejected", reason=f"the label has {len(body)} words; at most {MAX_LABEL_WORDS}")
    if len(fields) > MAX_SPACES + 1:
        return LabelParse("rejected", reason=f"more than {MAX_SPACES} 'space' keywords "
                                             f"(only name, owner and place exist)")
    texts = [_field_text(f) for f in fields]
    values = dict(zip(FIELDS, [t or None for t in texts]))
    if not complete:
        return LabelParse("incomplete", reason="waiting for 'end'", **values)
    for field, text in zip(FIELDS, texts):
        if not text:
            return LabelParse("rejected", reason=f"the {field} is empty", **values)
    return check_fields(LabelParse("label", **values))


def check_fields(result: LabelParse) -> LabelParse:
    """``result`` unless a field breaks the label rules (longer than ``MAX_FIELD_CHARS``, or not
    printable: :func:`labelbot.wire.types.label_text_problem`); then rejected, saying which."""
    for field in FIELDS:
        value = getattr(result, field)
        problem = None if value is None else label_text_problem(value, field)
        if problem is not None:
            return LabelParse("rejected", reason=problem)
    return result


def parse_label(text: str) -> LabelParse:
    """Parse one whole utterance, e.g. "start multimeter space park space room 104 end"."""
    try:
        words = tokenize(text)
    except ValueError as exc:
        return LabelParse("rejected", reason=str(exc))
    return parse_tokens(words)


class LabelListener:
    """Collects final utterances after a ``start`` until ``end`` or a timeout.

    ``feed`` and ``tick`` return a LabelParse when the label is decided ("label",
    "rejected", or "incomplete" after ``timeout_s`` without any speech since the last
    utterance), else None. Partial results only count as activity (they keep the timeout
    from running out while the person is speaking). Times are data stamps in seconds.
    """

    def __init__(self, timeout_s: float = 8.0) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0 seconds, got {timeout_s}")
        self.timeout_s = float(timeout_s)
        self.reset()

    def reset(self) -> None:
        self._words: list[str] = []
        self._last_s: float | None = None

    @property
    def active(self) -> bool:
        """True between a ``start`` and the decision."""
        return self._last_s is not None

    def current(self) -> LabelParse:
        """What has been collected so far (for a display)."""
        return parse_tokens(self._words) if self.active else LabelParse("incomplete")

    def feed(self, now_s: float, text: str, is_final: bool = True) -> LabelParse | None:
        try:
            words = tokenize(text)
        except ValueError as exc:
            self.reset()
            return LabelParse("rejected", reason=str(exc))
        if not is_final:
            if self.active and words:
                self._last_s = now_s
            return None
        if not self.active:
            if START not in words:
                if END in words:
                    return LabelParse("rejected", reason="'end' was heard before 'start'")
                return None
            words = words[words.index(START):]
        self._words.extend(words)
        self._last_s = now_s
        if len(self._words) > MAX_LABEL_WORDS + 4:      # start, 2 x space, end
            self.reset()
            return LabelParse("rejected", reason=f"the label is longer than {MAX_LABEL_WORDS} words")
        result = parse_tokens(self._words)
        if result.status == "incomplete":
            return None
        self.reset()
        return result

    def tick(self, now_s: float) -> LabelParse | None:
        if self._last_s is not None and now_s - self._last_s >= self.timeout_s:
            result = parse_tokens(self._words)
            self.reset()
            return LabelParse("incomplete", result.name, result.owner, result.place,
                              reason=f"no 'end' within {self.timeout_s:g} s")
        return None
