"""The labeling dialog's states and transitions, declared as data.

``machine.py`` builds the ``transitions`` state machine from these tables and ``diagram.py`` draws
them (docs/state-machine.md). Which hand command each state takes has its one home here too
(``HAND_COMMANDS``): the dialog's confirmation gate and the hand model's rate per state read it.
"""
from __future__ import annotations

from dataclasses import dataclass

from labelbot.dialogs.events import POINT_NAMES


@dataclass(frozen=True)
class StateSpec:
    name: str
    prompt: str
    timeout_key: str | None     # DialogConfig field with this state's timeout (None = none)


STATES: list[StateSpec] = [
    StateSpec("idle", "Say 'start', the object's name and 'end' to teach me an object, or thumb up with your "
                      "right hand and close your left hand to scan the objects I know.", None),
    StateSpec("name", "I'm listening: say the name, then 'space' and the owner, 'space' and the "
                      "place, and 'end'.", "name_timeout_s"),
    StateSpec("clash", "I already know an object with that name. Open your right hand to keep both, or make "
                       "a fist with it to replace the old one, and close your left hand.", "clash_timeout_s"),
    StateSpec("touch", "Touch the {name} and close your left hand.", "point_timeout_s"),
    StateSpec("proposing", "Looking at the {name}.", "propose_timeout_s"),
    StateSpec("proposal", "Is this the {name}? Thumb up to scan, fist to show me its corners.",
              "proposal_timeout_s"),
    StateSpec("more", "Say the next object's name and touch it, or thumb up with your right hand and close your "
                      "left hand to scan.", "ready_timeout_s"),
    StateSpec("P0", "Point at P0, the bottom corner below P1, and close your left hand.",
              "point_timeout_s"),
    StateSpec("P1", "Point at P1, the top corner where the front edge starts, and close your "
                    "left hand.", "point_timeout_s"),
    StateSpec("P2", "Point at P2, the top corner at the other end of the front edge, and close "
                    "your left hand.", "point_timeout_s"),
    StateSpec("P3", "Point at P3, the top corner behind P2, and close your left hand.",
              "point_timeout_s"),
    StateSpec("Aux1", "Point at Aux1, a point on the front edge between P1 and P2, and close "
                      "your left hand.", "point_timeout_s"),
    StateSpec("Aux2", "Point at Aux2, another point on the front edge between P1 and P2, and "
                      "close your left hand.", "point_timeout_s"),
    StateSpec("validate", "Checking the box.", "validate_timeout_s"),
    StateSpec("rejected", "The points disagree, please point again.", "rejected_s"),
    StateSpec("give_up", "Nothing is saved for the {name}. To try again, say 'start', its name and 'end', and "
                         "point along a front edge you can see from end to end.", "give_up_s"),
    StateSpec("ready", "The box is ready. Thumb up with your right hand and close your left "
                       "hand to start scanning.", "ready_timeout_s"),
    StateSpec("scan", "Scanning: the robot moves around the object.", "scan_timeout_s"),
    StateSpec("save", "Saving a view.", "save_timeout_s"),
    StateSpec("paused", "Paused: an input stopped. Waiting for it to come back.",
              "paused_timeout_s"),
    StateSpec("done", "Done: the object is labeled.", "done_s"),
]
STATE_NAMES = [s.name for s in STATES]
SPECS = {s.name: s for s in STATES}
TOUCH_STATES = ("touch", "proposing", "proposal", "more")
PAUSABLE = ("name", "clash") + TOUCH_STATES + POINT_NAMES + ("validate", "ready", "scan", "save")
# in "clash": the right hand's answer, confirmed by the left fist as every command
CLASH_COMMANDS = {"open_palm": "keep", "fist": "replace"}
# in "proposal": is it the object? (thumb up: yes; a right fist: no, show the corners; open hand: touch again)
PROPOSAL_COMMANDS = {"thumb_up": "accept", "fist": "reject", "open_palm": "cancel"}
# the states whose right-hand gestures mean other commands than COMMAND_OF_GESTURE's
STATE_GESTURES: dict[str, dict[str, str]] = {"clash": CLASH_COMMANDS, "proposal": PROPOSAL_COMMANDS}
# the hand commands each state takes (one home: the dialog's gate, and the hand model's rate per state)
HAND_COMMANDS: dict[str, tuple[str, ...]] = {
    **{p: ("point", "cancel") for p in POINT_NAMES}, "name": ("cancel",), "validate": ("cancel",),
    "clash": ("keep", "replace"), "ready": ("cancel", "scan"), "idle": ("scan",),
    "touch": ("point", "cancel"), "proposing": ("cancel",), "proposal": ("accept", "reject", "cancel"),
    "more": ("scan", "cancel")}
# the states whose prompt, on entry, starts with why the dialog came there (a refused proposal, its size)
SAYS_WHY = ("P0", "touch", "proposal", "give_up")
TIMED_DISPLAYS = {"rejected": "retry", "give_up": "gave_up", "done": "reset"}   # state -> trigger when its time is up


@dataclass(frozen=True)
class TransitionSpec:
    trigger: str
    source: str | tuple[str, ...]    # "*" = any state
    dest: str | None                 # None = internal (stays, re-prompts)
    why: str                         # what causes it (for the diagram and docs)
    conditions: tuple[str, ...] = ()


def _point_chain() -> list[TransitionSpec]:
    out = []
    chain = list(POINT_NAMES) + ["validate"]
    for here, nxt in zip(chain, chain[1:]):
        out.append(TransitionSpec("point_ok", here, nxt, "point measured"))
    out.append(TransitionSpec("cancel", "P0", "touch", "cancel: touch again", ("teach_touch",)))
    back = {"P0": "name", **{p: q for q, p in zip(POINT_NAMES, POINT_NAMES[1:])}}
    for here, prev in back.items():
        out.append(TransitionSpec("cancel", here, prev, "cancel: forget the last point"))
    return out


def _touch_flow() -> list[TransitionSpec]:
    """One touch per object: the robot proposes the box, the person confirms; a table of objects in one go."""
    return [
        TransitionSpec("point_ok", "touch", "proposing", "touch measured"),
        TransitionSpec("cancel", "touch", "name", "cancel: say the name again"),
        TransitionSpec("proposed", "proposing", "proposal", "a box proposed"),
        TransitionSpec("no_proposal", "proposing", "touch", "no box: says why, asks for a second touch on another face",
                       ("first_refusal",)),
        TransitionSpec("no_proposal", "proposing", "P0", "no box again: says why, then the corners"),
        TransitionSpec("cancel", ("proposing", "proposal"), "touch", "cancel: touch again"),
        TransitionSpec("accept", "proposal", "more", "thumb up: it is the object"),
        TransitionSpec("reject", "proposal", "P0", "fist: not the object, show the corners"),
        TransitionSpec("hear_start", "more", "name", "'start' heard: the next object"),
        TransitionSpec("scan", "more", "scan", "thumb up: scan the table"),
        TransitionSpec("cancel", "more", "touch", "cancel: undo the last object, touch it again"),
    ]


TRANSITIONS: list[TransitionSpec] = [
    TransitionSpec("hear_start", "idle", "name", "'start' heard"),
    TransitionSpec("label_ok", ("idle", "name"), "touch", "label complete", ("teach_touch",)),
    TransitionSpec("label_ok", ("idle", "name"), "P0", "label complete", ("teach_corners",)),
    TransitionSpec("cancel", "name", "more", "cancel: back to the table", ("has_table",)),
    TransitionSpec("cancel", "name", "idle", "cancel"),
    TransitionSpec("label_clash", ("idle", "name"), "clash", "label names a known object"),
    TransitionSpec("keep", "clash", "touch", "open right hand: keep both", ("teach_touch",)),
    TransitionSpec("replace", "clash", "touch", "right fist: replace the known one", ("teach_touch",)),
    TransitionSpec("keep", "clash", "P0", "open right hand: keep both", ("teach_corners",)),
    TransitionSpec("replace", "clash", "P0", "right fist: replace the known one", ("teach_corners",)),
    TransitionSpec("cancel", "clash", "idle", "cancel"),
    *_touch_flow(),
    *_point_chain(),
    TransitionSpec("cancel", ("validate", "ready"), "Aux2", "cancel: forget Aux2"),
    TransitionSpec("box_ok", "validate", "more", "3 deg check passed: on the table", ("teach_touch",)),
    TransitionSpec("box_ok", "validate", "ready", "3 deg check passed", ("teach_corners",)),
    TransitionSpec("box_bad", "validate", "rejected", "3 deg check failed", ("rounds_left",)),
    TransitionSpec("box_bad", "validate", "give_up", "3 deg check failed max_rejections times: says why, saves nothing",
                   ("no_rounds_left",)),
    TransitionSpec("retry", "rejected", "P0", "points cleared"),
    TransitionSpec("gave_up", "give_up", "more", "shown: the table's other objects", ("has_table",)),
    TransitionSpec("gave_up", "give_up", "idle", "shown"),
    TransitionSpec("scan", "ready", "scan", "start scanning"),
    TransitionSpec("resume_scan", "idle", "scan", "resume an interrupted session's scan"),
    TransitionSpec("scan_known", "idle", "scan", "thumb up + left fist, or ctl scan: scan the known objects",
                   ("knows_objects",)),
    TransitionSpec("halt", "scan", "save", "base halted"),
    TransitionSpec("saved", "save", "done", "last stop saved", ("all_stops_saved",)),
    TransitionSpec("saved", "save", "scan", "view saved or failed"),
    TransitionSpec("finish", ("scan", "save"), "done", "scan finished"),
    TransitionSpec("reset", "done", "idle", "shown"),
    TransitionSpec("pause", PAUSABLE, "paused", "input stale"),
    *[TransitionSpec("resume", "paused", s, "inputs fresh", ("is_target",)) for s in PAUSABLE],
    TransitionSpec("abort", "*", "idle", "abort or timeout"),
    TransitionSpec("reprompt", "*", None, "timeout, bad label or bad point"),
]
