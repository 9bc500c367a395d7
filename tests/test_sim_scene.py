"""Scene files: built-ins load, validation names the bad key, ground truth and feature points."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.drivers.sim.scene import Scene, SceneError, feature_points_world, list_scenes

TINY = {
    "room": {"size_m": [4.0, 3.0]},
    "objects": [{"name": "box", "size_m": [0.4, 0.3, 0.25], "position_m": [2.5, 1.5, 0.0], "yaw_deg": 90.0}],
    "person": {"target": "box"},
    "robot": {"start": [1.0, 1.5, 0.0]},
}


def _with(**changes) -> dict:
    import copy
    d = copy.deepcopy(TINY)
    for path, value in changes.items():
        *head, leaf = path.split("__")
        t = d
        for h in head:
            t = t[int(h)] if isinstance(t, list) else t.setdefault(h, {})
        t[leaf] = value
    return d


def test_builtins_load_with_the_paper_objects():
    assert {"tiny", "paper_objects", "paper_workspace"} <= set(list_scenes())
    objects = Scene.load("paper_objects")
    names = {o.name for o in objects.objects}
    assert {"study_table", "humidifier", "battery_charger", "sensors_set", "storage_box",
            "helium_container", "toolbox", "tea_pack"} <= names
    tea = next(t for t in objects.object_truths() if t.name == "tea_pack")
    np.testing.assert_allclose(tea.dimensions_m, [0.058, 0.056, 0.072])
    assert len(Scene.load("paper_workspace").robot.stops) == 8


@pytest.mark.parametrize("changes, key", [
    ({"objects__0__shape": "sphere"}, "objects[box].shape"),
    ({"objects__0__size_m": [0.4, 0.3]}, "objects[box].size_m"),
    ({"objects__0__colour": [1, 0, 0]}, "objects[box].colour"),
    ({"person__target": "cup"}, "person.target"),
    ({"person__mistake": "P9"}, "person.mistake"),
    ({"robot__start": [1.0, "a", 0.0]}, "robot.start"),
    ({"slam__lost_between": [5.0, 2.0]}, "slam.lost_between"),
    ({"camera__depth_max_m": 0.2}, "camera.depth_max_m"),
    ({"objects__0__on": "table"}, "objects[box].on"),
])
def test_bad_values_name_the_key(changes, key):
    with pytest.raises(SceneError, match=key.replace("[", r"\[").replace("]", r"\]")):
        Scene.from_dict(_with(**changes))


def test_missing_table_and_bad_file(tmp_path):
    d = _with()
    del d["robot"]
    with pytest.raises(SceneError, match="robot: missing required key"):
        Scene.from_dict(d)
    bad = tmp_path / "bad.toml"
    bad.write_text("[room\nsize_m = 1")
    with pytest.raises(SceneError, match="not valid TOML"):
        Scene.load(bad)
    with pytest.raises(SceneError, match="no scene file or built-in"):
        Scene.load("no_such_scene")


def test_on_adds_the_support_height_and_cycles_fail():
    d = _with()
    d["objects"].append({"name": "cup", "size_m": [0.08, 0.08, 0.1], "position_m": [2.5, 1.5, 0.0],
                         "shape": "cylinder", "on": "box", "color": [255, 0, 0]})
    truths = Scene.from_dict(d).object_truths()
    cup = truths[1]
    assert cup.T_world_object[2, 3] == pytest.approx(0.25 + 0.05)
    assert cup.color_rgb == (1.0, 0.0, 0.0)
    d["objects"][0]["on"] = "cup"
    with pytest.raises(SceneError, match="cycle"):
        Scene.from_dict(d)


def test_feature_points_follow_the_conventions():
    box = Scene.from_dict(_with()).object_truths()[0]   # length along world y, camera at x = 1 looking +x
    f = feature_points_world(box, [1.0, 1.5, 0.9])
    # P1 -> P2 is the length edge facing the camera, left to right as seen from it (world -y is right)
    np.testing.assert_allclose(f["P1"], [2.35, 1.7, 0.25])
    np.testing.assert_allclose(f["P2"], [2.35, 1.3, 0.25])
    np.testing.assert_allclose(f["P3"], [2.65, 1.3, 0.25])
    np.testing.assert_allclose(f["P0"], [2.35, 1.7, 0.0])
    np.testing.assert_allclose(f["Aux1"], f["P1"] + (f["P2"] - f["P1"]) / 3)
    # seen from the other side the roles swap to the other length edge
    g = feature_points_world(box, [4.0, 1.5, 0.9])
    np.testing.assert_allclose(g["P1"], [2.65, 1.3, 0.25])


def test_a_new_target_is_also_the_name_the_person_says():
    # the scene says "start humidifier space park ..."; pointing at the tea pack, the person names it
    assert Scene.load("paper_objects", {"person": {"target": "tea_pack"}}).person.utterance == \
        "start tea pack space park space room one zero four end"
    # an explicit utterance wins (a person may call it anything)
    assert Scene.load("paper_objects", {"person": {"target": "tea_pack", "utterance": "start tea end"}}
                      ).person.utterance == "start tea end"
