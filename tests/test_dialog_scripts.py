"""Scripted dialog tests: tests/dialog_scripts/*.toml drive a real Dialog with hand streams made
from gesture templates or recorded landmarks of real photos, speech, base halts and health
events; an in-test fake service answers the Dialog's requests with simple geometry.

Script format (all times in seconds of data time):
  title = "..."                 [config] DialogConfig overrides
  [[step]] at = <start>         required, non-decreasing
    say / partial = "<text>"    a final / partial utterance at `at`
    right / left = "<gesture>"  template name, "none", or "photo:<file>[#<hand>]"; with
    for = <s>, fps = <hz>       a hand stream of that length (default 30 fps)
    fingertip_m = [x, y, z]     3D index tip during the stream (omit = no depth reading)
    measure_fail = "<reason>"   the fake service rejects the points measured in this step
    propose_fail = "<reason>"   the fake service proposes no box in this step (else a box, 0.3 x 0.2 x 0.2 m)
    halt = <i> | finish = true  the base halted at stop i / visited every stop
    save_fail = "<reason>"      the fake service fails the SaveView of this step
    stale / fresh = "<source>"  input health; remote = "abort"|"cancel"|"scan";
    remote_label = "<text>"     a typed label
    wait = <s>                  Ticks at 1 Hz for that long
    register = ["P0", ...]      shorthand: for each name a 1.2 s pointing + left-fist hold at
                                the script's [points] position, one every 2 s
  expectations, checked after the step: expect_state, expect_prompt_contains, expect_action
  (name or list, each emitted during the step), expect_no_action, expect_points (count),
  expect_label = {name, owner, place}, expect_error_contains, expect_views (count),
  expect_replace (the clash answer: true = replace the known object), expect_table (the names of the
  objects accepted for the scan, in order).
  known = ["<name>", ...]         names the robot knows before the script (its object map); as the
                                service does, the fake service adds each taught name at BeginScan
  known_ids = ["<id>", ...]       the ids of those objects (a scan of known objects names them);
  objects = ["<id>", ...]         with remote = "scan": the known objects to scan (ctl scan --objects);
  expect_known_scan = [...]       the ids of the scan of known objects under way ([] = all), or false
"""
from __future__ import annotations

import json
import pathlib
import tomllib

import numpy as np
import pytest
from handmodel import synthetic_hand

from labelbot.dialogs import events as ev
from labelbot.dialogs.config import DialogConfig
from labelbot.dialogs.machine import Dialog

SCRIPTS = sorted((pathlib.Path(__file__).parent / "dialog_scripts").glob("*.toml"))
PHOTOS = pathlib.Path(__file__).parent / "data" / "hand_gestures" / "landmarks.json"


def _landmarks(spec: str, side: str) -> np.ndarray | None:
    if spec == "none":
        return None
    if spec.startswith("photo:"):
        file_name, _, index = spec[len("photo:"):].partition("#")
        record = json.loads(PHOTOS.read_text())[file_name]
        return np.asarray(record["hands"][int(index or 0)]["landmarks_px"], dtype=float)
    # A person facing the camera: the right hand on the image left, the left hand mirrored.
    if side == "right":
        return synthetic_hand(spec, roll_deg=15.0, scale_px=90.0, center_px=(420.0, 360.0))
    return synthetic_hand(spec, roll_deg=-10.0, scale_px=85.0, center_px=(860.0, 380.0), mirror=True)


class FakeService:
    """Answers like the real service: mean of samples, angle comparison, numbered views."""

    def __init__(self, dialog: Dialog) -> None:
        self.dialog = dialog
        self.saved = 0
        self.measure_fail: str | None = None
        self.save_fail: str | None = None
        self.propose_fail: str | None = None
        self.requests: list = []

    @staticmethod
    def _angle_to_x_deg(a, b) -> float:
        v = np.asarray(b) - np.asarray(a)
        return float(np.degrees(np.arccos(np.clip(v[0] / np.linalg.norm(v), -1.0, 1.0))))

    def answer(self, stamp_s: float, actions: list) -> None:
        for action in actions:
            self.requests.append(action)
            if isinstance(action, ev.MeasurePoint):
                if self.measure_fail:
                    self.dialog.post(ev.PointMeasured(stamp_s, action.name, None, 0.0, 0,
                                                      self.measure_fail))
                else:
                    mean = action.samples_m.mean(axis=0)
                    spread = float(np.linalg.norm(action.samples_m - mean, axis=1).max())
                    self.dialog.post(ev.PointMeasured(stamp_s, action.name, mean, spread,
                                                      len(action.samples_m)))
            elif isinstance(action, ev.CheckBox):
                p = action.points
                a12 = self._angle_to_x_deg(p["P1"], p["P2"])
                aux = self._angle_to_x_deg(p["Aux1"], p["Aux2"])
                ok = abs(a12 - aux) < 3.0
                self.dialog.post(ev.BoxChecked(stamp_s, ok, a12, aux,
                                               None if ok else "P1-P2 and Aux1-Aux2 differ"))
            elif isinstance(action, ev.ProposeBox):
                if self.propose_fail:
                    self.dialog.post(ev.ProposalMade(stamp_s, False, self.propose_fail))
                else:
                    self.dialog.post(ev.ProposalMade(stamp_s, True, None, (0.3, 0.2, 0.2), 0.9))
            elif isinstance(action, ev.BeginScan) and self.dialog.label is not None:
                name = self.dialog.label.name
                if not self.dialog.replace_known:
                    self.dialog.known_names = [*self.dialog.known_names, name]
            elif isinstance(action, ev.SaveView):
                if self.save_fail:
                    self.dialog.post(ev.SaveFailed(stamp_s, self.save_fail))
                else:
                    self.saved += 1
                    self.dialog.post(ev.ViewSaved(stamp_s, f"view_{self.saved:03d}"))


def _stream(t0: float, duration_s: float, fps: float, right, left, tip, rng) -> list:
    out = []
    for i in range(int(round(duration_s * fps))):
        noisy = None if tip is None else np.asarray(tip) + rng.normal(0.0, 0.002, 3)
        r = None if right is None else ev.HandInput(right + rng.normal(0, 0.5, right.shape),
                                                    0.95, fingertip_m=noisy)
        l = None if left is None else ev.HandInput(left + rng.normal(0, 0.5, left.shape), 0.95)
        out.append(ev.HandsSeen(t0 + i / fps, r, l))
    return out


def _events_of(step: dict, points: dict, rng: np.random.Generator) -> list:
    t0 = float(step["at"])
    out: list = []
    for k, name in enumerate(step.get("register", [])):
        out.extend(_stream(t0 + 2.0 * k, 1.2, 30.0, _landmarks("pointing", "right"),
                           _landmarks("fist", "left"), points[name], rng))
    if "say" in step:
        out.append(ev.Heard(t0, step["say"], True))
    if "partial" in step:
        out.append(ev.Heard(t0, step["partial"], False))
    if "remote_label" in step:
        out.append(ev.RemoteLabel(t0, step["remote_label"]))
    remote = {"abort": ev.RemoteAbort, "cancel": ev.RemoteCancel, "scan": ev.RemoteScan}
    if "remote" in step:
        if step["remote"] == "scan":
            out.append(ev.RemoteScan(t0, tuple(step.get("objects", ()))))
        else:
            out.append(remote[step["remote"]](t0))
    if "stale" in step:
        out.append(ev.InputStale(t0, step["stale"]))
    if "fresh" in step:
        out.append(ev.InputFresh(t0, step["fresh"]))
    if "halt" in step:
        out.append(ev.Halted(t0, int(step["halt"])))
    if step.get("finish"):
        out.append(ev.ScanFinished(t0))
    if "right" in step or "left" in step:
        right = _landmarks(step.get("right", "none"), "right")
        left = _landmarks(step.get("left", "none"), "left")
        out.extend(_stream(t0, float(step["for"]), float(step.get("fps", 30.0)), right, left,
                           step.get("fingertip_m"), rng))
    if "wait" in step:
        out.extend(ev.Tick(t0 + k) for k in range(1, int(step["wait"]) + 1))
    if not out:
        out.append(ev.Tick(t0))
    return out


STEP_KEYS = {"at", "say", "partial", "right", "left", "for", "fps", "fingertip_m", "measure_fail", "propose_fail",
             "expect_table", "halt",
             "finish", "save_fail", "stale", "fresh", "remote", "remote_label", "wait", "register",
             "expect_state", "expect_prompt_contains", "expect_action", "expect_no_action", "expect_points",
             "expect_label", "expect_error_contains", "expect_views", "expect_replace", "objects",
             "expect_known_scan"}
SCRIPT_KEYS = {"title", "config", "points", "step", "known", "known_ids"}


def check_keys(script: dict) -> None:
    """A misspelt key would be ignored silently and the step would test nothing: refuse it."""
    unknown = sorted(set(script) - SCRIPT_KEYS)
    if unknown:
        raise ValueError(f"unknown script key(s) {unknown}; known: {sorted(SCRIPT_KEYS)}")
    for n, step in enumerate(script.get("step", [])):
        bad = sorted(set(step) - STEP_KEYS)
        if bad:
            raise ValueError(f"step {n} (at {step.get('at')}): unknown key(s) {bad}")
        if "at" not in step:
            raise ValueError(f"step {n}: no 'at'")


def run_script(script: dict) -> tuple[Dialog, FakeService, list[str]]:
    check_keys(script)
    dialog = Dialog(DialogConfig.from_dict(script.get("config", {})))
    dialog.known_names = list(script.get("known", []))
    dialog.known_ids = list(script.get("known_ids", []))
    fake = FakeService(dialog)
    rng = np.random.default_rng(11)
    failures: list[str] = []
    last_at = -np.inf
    for n, step in enumerate(script["step"]):
        where = f"step {n} (at {step['at']})"
        assert step["at"] >= last_at, f"{where}: steps must be in time order"
        last_at = step["at"]
        fake.measure_fail = step.get("measure_fail")
        fake.save_fail = step.get("save_fail")
        fake.propose_fail = step.get("propose_fail")
        emitted: list = []
        for event in _events_of(step, script.get("points", {}), rng):
            dialog.post(event)
            # Drain: the fake service answers at the event's stamp until nothing is left.
            while True:
                actions = dialog.process()
                if not actions:
                    break
                emitted.extend(actions)
                fake.answer(event.stamp_s, actions)
        names = [type(a).__name__ for a in emitted]
        prompts = [a.text for a in emitted if isinstance(a, ev.Prompt)]
        if "expect_state" in step and dialog.state != step["expect_state"]:
            failures.append(f"{where}: state {dialog.state!r}, expected {step['expect_state']!r}")
        if "expect_prompt_contains" in step:
            want = step["expect_prompt_contains"]
            if not any(want.lower() in p.lower() for p in prompts):
                failures.append(f"{where}: no prompt contains {want!r}; prompts {prompts}")
        for want in np.atleast_1d(step.get("expect_action", [])):
            if want not in names:
                failures.append(f"{where}: no {want} action; got {sorted(set(names))}")
        for unwanted in np.atleast_1d(step.get("expect_no_action", [])):
            if unwanted in names:
                failures.append(f"{where}: unexpected {unwanted} action")
        if "expect_replace" in step and dialog.replace_known != step["expect_replace"]:
            failures.append(f"{where}: replace_known {dialog.replace_known}, expected {step['expect_replace']}")
        if "expect_known_scan" in step:
            want = step["expect_known_scan"]
            got = None if dialog.known_scan is None else list(dialog.known_scan)
            if got != (None if want is False else want):
                failures.append(f"{where}: known_scan {got}, expected {want}")
        if "expect_points" in step and len(dialog.points) != step["expect_points"]:
            failures.append(f"{where}: {len(dialog.points)} points {sorted(dialog.points)}, "
                            f"expected {step['expect_points']}")
        if "expect_label" in step:
            snap = dialog.snapshot()["label"]
            want = step["expect_label"] and {"name": None, "owner": None, "place": None,
                                              **step["expect_label"]} or None  # {} = no label
            if snap != want:
                failures.append(f"{where}: label {snap}, expected {want}")
        if "expect_error_contains" in step:
            err = dialog.last_error or ""
            if step["expect_error_contains"].lower() not in err.lower():
                failures.append(f"{where}: last_error {err!r}")
        if "expect_table" in step and dialog.touching.names != step["expect_table"]:
            failures.append(f"{where}: table {dialog.touching.names}, expected {step['expect_table']}")
        if "expect_views" in step and len(dialog.views) != step["expect_views"]:
            failures.append(f"{where}: {len(dialog.views)} views, expected {step['expect_views']}")
    return dialog, fake, failures


def test_a_misspelt_key_is_refused():
    with pytest.raises(ValueError, match="expect_stat"):
        run_script({"step": [{"at": 0.0, "expect_stat": "idle"}]})
    with pytest.raises(ValueError, match="stepz"):
        run_script({"stepz": [], "step": [{"at": 0.0}]})


def test_there_are_scripts():
    assert len(SCRIPTS) >= 10


@pytest.mark.parametrize("path", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_script(path):
    script = tomllib.loads(path.read_text())
    assert script.get("step"), f"{path.name} has no [[step]]"
    _, _, failures = run_script(script)
    assert failures == [], "\n".join([script.get("title", path.stem)] + failures)
