"""benchmarks/teach.py counts every touch: one of an object the robot gave up on (its run not measured) is not
accepted on the first touch, and a box accepted from a second touch is not either."""
from __future__ import annotations

import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _teach():
    spec = importlib.util.spec_from_file_location("teach_benchmark", ROOT / "benchmarks" / "teach.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _measured(name: str, first: bool) -> dict:
    obj = {"name": name, "views": 3, "corner_m": 0.004, "iou_3d": 0.9, "iou_2d": 0.98, "first_touch": first,
           "accepted_low": 0}
    return {"scene": "paper_objects", "target": name, "seed": 0, "teach": "touch", "ok": True, "human_s": 9.0,
            "proposal_cpu_s": [0.2], "objects": [obj], "untaught": []}


def test_a_touch_that_ended_in_a_given_up_object_counts_as_not_accepted():
    teach = _teach()
    gave_up = {"scene": "paper_objects", "target": "cart", "seed": 0, "teach": "touch", "ok": False,
               "error": "the cart was not taught", "untaught": teach.untaught_touches({"cart": []})}
    row = teach._row("all", "touch", [_measured("box", True), _measured("mug", True), gave_up])
    assert "67 % (2/3)" in row          # the cart's touch gave no box it accepted: 2 of 3, not 2 of 2
    assert "| 2/3 |" in row             # two runs measured of three


def test_first_touch_is_the_first_answer_to_the_first_touch_only():
    teach = _teach()
    assert teach.first_touch([{"accepted": True, "iou_2d": 0.9, "attempt": 1}])
    assert not teach.first_touch([{"accepted": True, "iou_2d": 0.9, "attempt": 2}])     # a second touch's box
    assert not teach.first_touch([{"accepted": False, "iou_2d": 0.6, "attempt": 1},
                                  {"accepted": True, "iou_2d": 0.9, "attempt": 1}])
    assert not teach.first_touch([])                                                    # refused: no box shown
    low = teach.untaught_touches({"cart": [{"accepted": True, "iou_2d": 0.5, "attempt": 1}]})
    assert low == [{"name": "cart", "first_touch": True, "proposal_iou_2d": [0.5], "accepted_low": 1}]
