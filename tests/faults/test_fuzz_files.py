"""A hypothesis fuzz of the files labelbot reads from outside besides the bus (issue 27): TUM trajectories
(`relabel --trajectory`, the live relabel) and object map files. Whatever the bytes, the reader returns
what it can use or raises its one documented error (TrajectoryError, DatasetError), never another
exception; what it returns is finite and in range. Hostile bags have their own cases
(test_hostile_bags.py)."""
from __future__ import annotations

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.objects_map import FORMAT, VERSION, ObjectMap
from labelbot.service.dataset.trajectory import TrajectoryError, parse_tum

NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64).map(repr),
                    st.integers(min_value=-(10 ** 30), max_value=10 ** 30).map(str),
                    st.sampled_from(["1e400", "-1e400", "nan", "inf", "0x10", "1_000", "", "#", "1,5", "１"]))
LINES = st.one_of(st.lists(NUMBERS, min_size=0, max_size=10).map(" ".join), st.text(max_size=40))
GOOD = "1.0 0.1 0.2 0.3 0 0 0 1"
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(st.lists(LINES, max_size=12), st.integers(min_value=0, max_value=3))
def test_a_tum_text_of_any_lines_gives_poses_or_one_trajectory_error(lines, good):
    text = "\n".join([GOOD.replace("1.0", f"{1.0 + i}", 1) for i in range(good)] + lines)
    try:
        traj = parse_tum(text, "fuzz.tum")
    except TrajectoryError as exc:
        assert str(exc).startswith("fuzz.tum") and "\n" not in str(exc)
        return
    stamps = np.asarray(traj.stamps_ns)
    assert stamps.size >= 1 and (stamps >= 0).all() and (np.diff(stamps) > 0).all()
    assert np.isfinite(traj.poses).all() and (np.abs(traj.poses[:, :3, 3]) <= 1e5).all()


JSONISH = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False, allow_infinity=False) |
                       st.integers() | st.text(max_size=20),
                       lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner,
                                                                                   max_size=5),
                       max_leaves=20)
ENTRY = st.fixed_dictionaries({}, optional={
    "id": st.one_of(st.sampled_from(["mug", "-x", "../up", "a b", ""]), JSONISH),
    "name": st.one_of(st.sampled_from(["mug", "x" * 100, "a\x1bb", "\u202eevil", ""]), JSONISH),
    "owner": JSONISH, "place": JSONISH, "history": JSONISH, "method": JSONISH,
    "dimensions_m": st.one_of(st.lists(st.floats(), min_size=3, max_size=3), JSONISH),
    "T_world_object": st.one_of(st.just(np.eye(4).tolist()), JSONISH)})


@FUZZ
@given(st.one_of(
    st.binary(max_size=200),
    st.builds(lambda objects, removed, version: json.dumps(
        {"format": FORMAT, "version": version, "robot": "r", "map": "m", "objects": objects, "removed": removed},
        allow_nan=True).encode(),
        st.one_of(st.lists(ENTRY, max_size=3), JSONISH), st.one_of(st.just([]), JSONISH),
        st.one_of(st.just(VERSION), JSONISH))))
def test_an_object_map_file_of_any_bytes_loads_or_raises_one_dataset_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("map") / "objects-r-m.json"
    path.write_bytes(data)
    try:
        m = ObjectMap.load(path)
    except DatasetError as exc:
        assert "\n" not in str(exc).strip()
        return
    for o in m.objects:
        assert np.isfinite(o.dimensions_m).all() and np.isfinite(o.T_world_object).all()
        assert isinstance(o.name, str) and o.name and len(o.name) <= 64
