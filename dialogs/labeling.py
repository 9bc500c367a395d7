"""The spoken (or typed) label part of the dialog: listening for 'start' ... 'end', the label's
verdict, a name that clashes with a known object.

Threading: only ``Dialog.process`` (one worker thread) calls it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from labelbot.dialogs import events as ev
from labelbot.dialogs.grammar import END, START, LabelListener, LabelParse, check_fields, parse_label, tokenize

if TYPE_CHECKING:
    from labelbot.dialogs.machine import Dialog


def same_name(a: str, b: str) -> bool:
    """Names are the same when equal ignoring case, spacing and underscores."""
    def norm(s: str) -> str:
        return " ".join(s.replace("_", " ").lower().split())
    return norm(a) == norm(b)


class Labeling:
    """Speech (and typed labels) in, the label out."""

    def __init__(self, dialog: Dialog) -> None:
        self._d = dialog
        self._listener = LabelListener(dialog.config.label_timeout_s)

    def reset(self) -> None:
        self._listener.reset()

    def on_tick(self, event: ev.Tick) -> None:
        result = self._listener.tick(event.stamp_s)
        if result is not None:
            self._label_result(result)

    def on_heard(self, event: ev.Heard) -> None:
        d = self._d
        if d.state not in ("idle", "name", "more"):
            return
        result = self._listener.feed(event.stamp_s, event.text, event.is_final)
        if d.state in ("idle", "more") and (self._listener.active or (result and result.status == "label")):
            d.fire("hear_start")
        if d.state == "name" and self._listener.active:
            d.keep_waiting()
        if result is not None and d.state == "name":
            self._label_result(result)

    def _label_result(self, result: LabelParse) -> None:
        d = self._d
        if d.state != "name":
            return
        if result.status == "label":
            self._set_label(result)
        elif result.status == "rejected":
            d.reprompt(f"I could not use that label: {result.reason}.")
        else:
            d.reprompt(f"I did not hear 'end' ({result.reason}).")

    def _set_label(self, result: LabelParse) -> None:
        d = self._d
        d.label = result
        assert result.name is not None, "a complete label has a name"
        d.emit(ev.LabelSet(result.name, result.owner, result.place))
        d.replace_known = False
        if any(same_name(result.name, known) for known in d.known_names):
            d.fire("label_clash")
        else:
            d.fire("label_ok")

    def on_remote_label(self, event: ev.RemoteLabel) -> None:
        d = self._d
        result = _typed_label(event.text)
        if result.status != "label":
            d.last_error = f"remote label not used: {result.reason}"
            if d.state == "name":
                d.reprompt(d.last_error)
            return
        self._listener.reset()
        if d.state == "more":
            d.fire("hear_start")
        if d.state in ("idle", "name"):
            self._set_label(result)
        elif d.state not in ("scan", "save", "done"):
            d.label = result                 # a correction while pointing
            assert result.name is not None, "a complete label has a name"
            d.emit(ev.LabelSet(result.name, result.owner, result.place))


def _typed_label(text: str) -> LabelParse:
    """A typed label: with 'start' ... 'end' as spoken, or the name alone."""
    try:
        words = tokenize(text)
    except ValueError as exc:
        return LabelParse("rejected", reason=str(exc))
    if START in words or END in words:
        return parse_label(text)
    return check_fields(LabelParse("label" if words else "rejected", " ".join(words) or None,
                                   reason=None if words else "the name is empty"))
