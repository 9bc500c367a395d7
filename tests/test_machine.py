"""Dialog state machine: declared data, config validation, thread-safe posting, purity."""
from __future__ import annotations

import pathlib
import subprocess
import sys
import threading

import numpy as np
import pytest

from labelbot.dialogs import events as ev
from labelbot.dialogs.config import DialogConfig
from labelbot.dialogs.diagram import document
from labelbot.dialogs.flow import PAUSABLE, STATE_NAMES, STATES, TRANSITIONS
from labelbot.dialogs.machine import Dialog

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_every_state_has_a_prompt_and_is_reachable():
    assert all(s.prompt.strip() for s in STATES)
    reached = {"idle"} | {t.dest for t in TRANSITIONS if t.dest}
    assert reached == set(STATE_NAMES)
    for t in TRANSITIONS:
        sources = [t.source] if isinstance(t.source, str) else list(t.source)
        assert all(s == "*" or s in STATE_NAMES for s in sources), t
    assert set(PAUSABLE) < set(STATE_NAMES)


def test_committed_diagram_equals_the_generated_one():
    assert (ROOT / "docs" / "state-machine.md").read_text() == document()


def test_diagram_module_runs_as_a_script():
    out = subprocess.run([sys.executable, "-m", "labelbot.dialogs.diagram"], capture_output=True,
                         text=True, check=True).stdout
    assert out.startswith("# Dialog state machine") and "stateDiagram-v2" in out
    assert "validate --> rejected" in out and "paused --> resumed" in out


@pytest.mark.parametrize("bad, key", [
    ({"hold_s": 0}, "hold_s"), ({"hold_s": "1"}, "hold_s"), ({"min_score": 2.0}, "min_score"),
    ({"stops": 2.5}, "stops"), ({"holds": 1.0}, "holds"), ({"max_reprompts": -1}, "max_reprompts"),
    ({"min_samples": 30}, "min_samples"), ({"point_timeout_s": True}, "point_timeout_s"),
])
def test_config_errors_name_the_key(bad, key):
    with pytest.raises(ValueError, match=key):
        DialogConfig.from_dict(bad)


def test_config_round_trip_and_deferred_validation():
    cfg = DialogConfig.from_dict({"hold_s": 0.8, "stops": 4})
    assert DialogConfig.from_dict(cfg.to_dict()) == cfg
    loose = DialogConfig(hold_s=-1.0)            # constructing never raises
    with pytest.raises(ValueError, match="hold_s"):
        Dialog(loose)


def test_events_validate_arrays():
    with pytest.raises(ValueError, match="landmarks"):
        ev.HandInput(np.zeros((20, 2)))
    with pytest.raises(ValueError, match="point_m"):
        ev.PointMeasured(0.0, "P0", np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ValueError, match="source"):
        ev.InputStale(0.0, "lidar")
    with pytest.raises(TypeError, match="not a dialog event"):
        Dialog().post("start mug end")


def test_post_from_many_threads_then_process_in_one():
    dialog = Dialog(DialogConfig(teach="corners"))
    dialog.post(ev.Heard(0.0, "start mug end"))
    dialog.process()
    assert dialog.state == "P0"
    # Many producer threads post at once; the single worker sees every event exactly once.
    def produce(k: int) -> None:
        for i in range(200):
            dialog.post(ev.Tick(1.0 + 0.001 * (k * 200 + i)))
    threads = [threading.Thread(target=produce, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert dialog._queue.qsize() == 800
    dialog.process()
    assert dialog._queue.qsize() == 0 and dialog.state == "P0"


def test_snapshot_reports_state_label_points_countdown_error():
    dialog = Dialog(DialogConfig(teach="corners"))
    dialog.post(ev.Heard(0.0, "start kettle space ana end"))
    dialog.post(ev.InputStale(1.0, "camera"))
    dialog.process()
    snap = dialog.snapshot()
    assert snap["state"] == "paused" and snap["paused_from"] == "P0"
    assert snap["label"] == {"name": "kettle", "owner": "ana", "place": None}
    assert snap["points"] == {} and snap["countdown"] is None and snap["stale"] == ["camera"]
    dialog.post(ev.InputFresh(2.0, "camera"))
    dialog.post(ev.RemoteLabel(3.0, "start  end"))
    dialog.process()
    assert dialog.state == "P0" and "name is empty" in dialog.snapshot()["last_error"]


def test_time_comes_from_stamps_not_the_wall_clock():
    dialog = Dialog(DialogConfig(name_timeout_s=5.0, max_reprompts=0))
    dialog.post(ev.Heard(100.0, "start kettle"))
    dialog.post(ev.Tick(104.9))
    dialog.process()
    assert dialog.state == "name"
    dialog.post(ev.Tick(105.0))
    actions = dialog.process()
    assert dialog.state == "idle"
    assert ev.Aborted("timeout in name") in actions


def test_the_handler_and_entry_tables_are_checked_at_construction(monkeypatch):
    """Every event type has a handler in the dialog's table and every entry hook names a state: an
    event the dialog does not handle is found when it is built, not when the event first arrives."""
    from dataclasses import dataclass

    from labelbot.dialogs import events as ev
    from labelbot.dialogs.machine import DialogTableError

    d = Dialog()
    assert set(d.handlers) == set(ev.EVENT_TYPES)
    assert set(d.entry_hooks) <= set(STATE_NAMES)

    @dataclass(frozen=True)
    class Unheard:
        stamp_s: float

    monkeypatch.setattr(ev, "EVENT_TYPES", (*ev.EVENT_TYPES, Unheard))
    with pytest.raises(DialogTableError, match="no handler for \\['Unheard'\\]"):
        Dialog()
