"""A new object must never take an old object's map id (issue 27, item 2).

Before: ``KnownObjects.teach()`` remembered taught objects by Python's ``id()`` of the object without
keeping them alive; CPython reuses addresses, so in 10-13 of 20 runs a new object came back renamed
to an old map id and was not added to the map (its scan labeled it under the old id)."""
from __future__ import annotations

import gc

import scene_util as su

from labelbot.service.core.known_objects import KnownObjects


def _teach_and_forget(known: KnownObjects, k: int) -> str:
    obj = su.box_on_floor(f"thing {k}", [0.3, 0.2, 0.25], 2.0 + k, 0.0, 0.0)
    taught = known.teach(obj)
    return taught.id                 # obj and taught die here: their addresses are free again


def test_twenty_objects_taught_one_after_another_are_twenty_objects(tmp_path):
    known = KnownObjects(str(tmp_path), "robot", "default")
    ids = []
    for k in range(20):
        ids.append(_teach_and_forget(known, k))
        gc.collect()
    assert len(set(ids)) == 20, ids
    assert [o.id for o in known.map] == ids
    assert [o.name for o in known.map] == [f"thing {k}" for k in range(20)]


def test_a_resumed_scan_teaches_its_object_once(tmp_path):
    """The scan begins again after a pause with the object it already added: no second entry."""
    known = KnownObjects(str(tmp_path), "robot", "default")
    obj = su.box_on_floor("mug", [0.1, 0.1, 0.12], 2.0, 0.0, 0.0)
    first = known.teach(obj)
    again = known.teach(first)
    also = known.teach(obj)
    assert first.id == again.id == also.id == "mug"
    assert len(known.map) == 1
