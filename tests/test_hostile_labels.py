"""Label text from speech or `ctl label`: any script is kept, lengths are bounded, nothing crashes.

Found as faults: "Müller’s Kaffeebecher" became "m ller s kaffeebecher", a Cyrillic owner rejected
the whole label, a 20 MB typed label was accepted and a 10 kB name stored verbatim."""
from __future__ import annotations

import json

import numpy as np
import scene_util as su

from labelbot.dialogs import events as ev
from labelbot.dialogs.config import DialogConfig
from labelbot.dialogs.grammar import MAX_FIELD_CHARS, MAX_TEXT_CHARS, LabelListener, parse_label, tokenize
from labelbot.dialogs.machine import Dialog
from labelbot.service.dataset.labeling import label_view
from labelbot.service.dataset.session import SessionWriter, load_session


def test_letters_of_any_script_are_kept():
    got = parse_label("start Müller’s Kaffeebecher space Анна space Zimmer 104 end")
    assert got.status == "label"
    assert (got.name, got.owner, got.place) == ("müller's kaffeebecher", "анна", "zimmer 104")
    assert tokenize("O’Brien’s") == ["o'brien's"]
    assert parse_label("start 杯子 end").name == "杯子"


def test_a_cyrillic_owner_does_not_reject_the_label():
    got = parse_label("start кружка space Дмитрий end")
    assert got.status == "label" and got.owner == "дмитрий"


def test_a_field_longer_than_the_limit_is_rejected_with_the_reason():
    got = parse_label("start " + "a" * (MAX_FIELD_CHARS + 1) + " end")
    assert got.status == "rejected" and "name" in got.reason and str(MAX_FIELD_CHARS) in got.reason
    assert parse_label("start " + "a" * MAX_FIELD_CHARS + " end").status == "label"


def test_a_huge_text_is_refused_without_being_read():
    got = parse_label("start " + "x" * (20 * 1024 * 1024) + " end")
    assert got.status == "rejected" and str(MAX_TEXT_CHARS) in got.reason
    lis = LabelListener()
    assert lis.feed(0.0, "start " + "mug " * 1000, True).status == "rejected" and not lis.active


def test_many_words_over_several_utterances_are_rejected():
    lis = LabelListener()
    result = None
    for k in range(30):
        result = lis.feed(float(k), ("start " if k == 0 else "") + "word word", True) or result
    assert result is not None and result.status == "rejected" and "words" in result.reason


def _dialog_in_name_state() -> Dialog:
    d = Dialog(DialogConfig())
    d.post(ev.Heard(0.0, "start", True))
    d.process()
    assert d.state == "name"
    return d


def test_a_huge_remote_label_is_rejected_by_the_dialog_and_it_keeps_going():
    d = _dialog_in_name_state()
    d.post(ev.RemoteLabel(1.0, "m" * (MAX_TEXT_CHARS + 10)))
    d.process()
    assert d.state == "name" and d.label is None
    assert str(MAX_TEXT_CHARS) in (d.last_error or "")
    d.post(ev.RemoteLabel(2.0, "Müller’s Kaffeebecher"))
    d.process()
    assert d.label is not None and d.label.name == "müller's kaffeebecher"


def test_a_unicode_name_is_stored_as_text_and_made_safe_only_for_file_names(tmp_path):
    name = "müller's kaffeebecher"
    obj = su.box_on_floor(name, [0.3, 0.2, 0.25], 2.0, 0.2, 0.3, owner="анна", place="zimmer 104")
    T = su.camera_pose(0.6, 0.0, 1.0, 0.0, 0.35)
    intr = su.intrinsics()
    with SessionWriter(tmp_path, intr, [obj], session_id="s") as writer:
        frame = su.render([obj], T, intr, stamp_ns=1)
        view_id = writer.write_view(frame, T, label_view([obj], frame, T))
        oid = writer.objects[0].id
    assert oid.isascii() and "/" not in oid
    session = load_session(tmp_path / "s")
    assert (session.objects[0].name, session.objects[0].owner) == (name, "анна")
    labels = json.loads((tmp_path / "s" / "views" / view_id / "labels.json").read_text(encoding="utf-8"))
    assert labels["objects"][0]["name"] == name
    assert np.isfinite(labels["objects"][0]["box_2d_px"]).all()
