"""A typed label from remote control (``ctl label``) and the dialog's verdict on it.

Remote control's thread posts the label and waits (bounded) for the verdict; the worker thread runs the
dialog on it at once and answers: set (the label's fields) or refused (the reason).
"""
from __future__ import annotations

import threading
from collections.abc import Callable

from labelbot.dialogs import events as ev
from labelbot.dialogs.machine import Dialog


class _Verdict:
    """The dialog's answer to one remote label (set by the worker, read by remote control)."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.ok = False
        self.text = ""


class LabelVerdicts:
    """Remote labels waiting for the dialog, keyed by their event."""

    def __init__(self, dialog: Dialog, post_remote: Callable[[ev.Event], None], run_dialog: Callable[[], None],
                 now_s: Callable[[], float]) -> None:
        self._dialog, self._post_remote, self._run_dialog, self._now_s = dialog, post_remote, run_dialog, now_s
        self._waiting: dict[int, _Verdict] = {}
        self._lock = threading.Lock()
        self.label_set: tuple[str, str, str] | None = None     # the worker's record of the last LabelSet

    def ask(self, text: str, timeout_s: float = 2.0) -> tuple[bool | None, str]:
        """Posts a typed label and waits (at most ``timeout_s``) for the dialog's verdict on it:
        (True, "name; owner; place") when it set the label, (False, why) when it did not, (None,
        why) without a verdict in time. Called from remote control's thread."""
        event = ev.RemoteLabel(stamp_s=self._now_s(), text=text)
        verdict = _Verdict()
        with self._lock:
            self._waiting[id(event)] = verdict
        try:
            self._post_remote(event)
            if not verdict.done.wait(timeout_s):
                return None, f"the dialog gave no verdict on the label within {timeout_s:g} s"
            return verdict.ok, verdict.text
        finally:
            with self._lock:
                self._waiting.pop(id(event), None)

    def answer(self, event: ev.RemoteLabel) -> None:
        """Worker thread: the dialog runs on the label at once, so its verdict is known here."""
        with self._lock:
            verdict = self._waiting.get(id(event))
        error_before = self._dialog.last_error
        self.label_set = None
        self._dialog.post(event)
        self._run_dialog()
        if verdict is None:
            return
        if self.label_set is not None:
            verdict.ok, verdict.text = True, "; ".join(x for x in self.label_set if x)
        else:
            error = self._dialog.last_error
            verdict.ok = False
            verdict.text = (error if error and error != error_before
                            else f"the dialog takes no label in state {self._dialog.state}")
        verdict.done.set()
