"""The two-hand confirmation gate (paper Fig. 2).

The person's RIGHT hand shows the primary gesture, the LEFT hand confirms with a closed palm
(``fist``). A command fires once both have been held continuously for ``hold_s`` seconds.
Any frame that breaks the pattern (flicker, a lost hand, a changed primary gesture, a score
under ``min_score``, no frame for more than ``max_gap_s``) resets the count; after firing the gate re-arms only once the pattern
has been released. Time is the caller's stamp in seconds (data time, not the wall clock).
"""
from __future__ import annotations

from dataclasses import dataclass

from labelbot.dialogs.gestures import GestureResult

# Primary right-hand gesture -> command.
COMMAND_OF_GESTURE = {"pointing": "point", "open_palm": "cancel", "thumb_up": "scan"}
COMMANDS = tuple(COMMAND_OF_GESTURE.values())
CONFIRM_GESTURE = "fist"


def shown_command(right: GestureResult | None, left: GestureResult | None, commands: dict[str, str],
                  min_score: float) -> str | None:
    """The command one frame's two hands show (the right hand's gesture in ``commands``, the left a
    fist, both at least ``min_score``), not yet held; None when they show none."""
    if right is None or left is None:
        return None
    if left.name != CONFIRM_GESTURE or left.score < min_score or right.score < min_score:
        return None
    return commands.get(right.name)


@dataclass(frozen=True)
class GateOutput:
    """Result of one frame. ``fired`` is the command that fired on this frame (at most once
    per hold); ``pending`` the command being held, with ``remaining_s`` until it fires and
    ``progress`` 0..1; ``since_s`` the stamp the current hold started (None when idle)."""

    fired: str | None = None
    pending: str | None = None
    remaining_s: float = 0.0
    progress: float = 0.0
    since_s: float | None = None


class ConfirmGate:
    """Fires a right-hand command confirmed by a left fist held for ``hold_s`` seconds."""

    def __init__(self, hold_s: float = 1.0, min_score: float = 0.3, max_gap_s: float = 0.5,
                 commands: dict[str, str] | None = None) -> None:
        self.commands = dict(COMMAND_OF_GESTURE if commands is None else commands)   # right gesture -> command
        if not hold_s > 0:
            raise ValueError(f"hold_s must be > 0 seconds, got {hold_s}")
        if not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be > 0 seconds, got {max_gap_s}")
        self.max_gap_s = float(max_gap_s)
        if not 0.0 <= min_score <= 1.0:
            raise ValueError(f"min_score must be within 0..1, got {min_score}")
        self.hold_s = float(hold_s)
        self.min_score = float(min_score)
        self.reset()

    def reset(self) -> None:
        """Forget any hold in progress and re-arm."""
        self._pending: str | None = None
        self._since_s: float | None = None
        self._latched = False
        self._last_s: float | None = None

    def _command(self, right: GestureResult | None, left: GestureResult | None) -> str | None:
        """The held command of this frame, or None when the two-hand pattern is not shown."""
        return shown_command(right, left, self.commands, self.min_score)

    def update(self, now_s: float, right: GestureResult | None,
               left: GestureResult | None) -> GateOutput:
        """Feed one frame's classified hands (None = hand not seen) at stamp ``now_s``."""
        if self._last_s is not None and not 0.0 <= now_s - self._last_s <= self.max_gap_s:
            self.reset()  # no frames for a while (= hands lost) or time went backwards
        self._last_s = now_s
        command = self._command(right, left)
        if command is None:
            self._pending, self._since_s, self._latched = None, None, False
            return GateOutput()
        if command != self._pending:
            self._pending, self._since_s, self._latched = command, now_s, False
        if self._latched:
            return GateOutput()  # already fired: wait for the release
        elapsed_s = now_s - (now_s if self._since_s is None else self._since_s)
        if elapsed_s >= self.hold_s:
            self._latched = True
            return GateOutput(fired=command, pending=command, remaining_s=0.0, progress=1.0,
                              since_s=self._since_s)
        return GateOutput(pending=command, remaining_s=self.hold_s - elapsed_s,
                          progress=elapsed_s / self.hold_s, since_s=self._since_s)
