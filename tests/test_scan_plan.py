"""The plan of a scan of known objects (service/runtime/scan_plan.plan_known): stops around the chosen
objects, facing them, never inside any known footprint grown by the clearance."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
import pytest

from labelbot.service.core.scan_plan import (
    KnownScanSettings,
    footprint_distance_m,
    plan_known,
    stop_is_clear,
)


@dataclass(frozen=True)
class Box:
    id: str
    dimensions_m: np.ndarray
    T_world_object: np.ndarray


def box(oid: str, x: float, y: float, size=(0.4, 0.3, 0.3), yaw_deg: float = 0.0) -> Box:
    T = np.eye(4)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x, y, size[2] / 2]
    return Box(oid, np.asarray(size, float), T)


SETTINGS = KnownScanSettings(count=4, radius_m=1.0, clearance_m=0.35)


def test_footprint_distance_follows_the_box_yaw():
    b = box("a", 0.0, 0.0, size=(1.0, 0.2, 0.5), yaw_deg=90.0)     # long along world y
    assert footprint_distance_m([0.0, 0.45], b) == 0.0               # inside (half length 0.5)
    assert footprint_distance_m([0.45, 0.0], b) == pytest.approx(0.35)   # half width 0.1 along x
    assert footprint_distance_m([0.1 + 0.3, 0.5 + 0.4], b) == pytest.approx(0.5)  # off a corner
    assert not stop_is_clear([0.4, 0.0], [b], 0.35) and stop_is_clear([0.5, 0.0], [b], 0.35)


def test_stops_face_their_object_at_the_radius_from_the_robot_bearing():
    target = box("bin", 2.0, 0.0)
    plan = plan_known([target], [target], (0.0, 0.0, 0.0), SETTINGS)
    assert len(plan) == 4 and all(s.object_id == "bin" for s in plan)
    assert [s.goal.goal_id for s in plan] == [1, 2, 3, 4]
    first = plan[0].goal
    assert (first.x_m, first.y_m) == pytest.approx((1.0, 0.0))      # the robot's own bearing, nearest first
    for s in plan:
        g = s.goal
        assert math.hypot(g.x_m - 2.0, g.y_m) == pytest.approx(1.0)
        facing = math.atan2(0.0 - g.y_m, 2.0 - g.x_m)
        assert math.cos(g.yaw_rad - facing) == pytest.approx(1.0)


def test_no_stop_inside_another_known_footprint_plus_clearance():
    target = box("bin", 2.0, 0.0)
    blocker = box("cabinet", 2.0, 1.0, size=(0.6, 0.4, 0.8))       # right where the stop at +90 deg would be
    known = [target, blocker]
    plan = plan_known([target], known, (0.0, 0.0, 0.0), SETTINGS)
    assert len(plan) == 4
    for s in plan:
        assert stop_is_clear([s.goal.x_m, s.goal.y_m], known, SETTINGS.clearance_m), s
    # the moved stop still faces the bin
    for s in plan:
        g = s.goal
        assert math.cos(g.yaw_rad - math.atan2(-g.y_m, 2.0 - g.x_m)) == pytest.approx(1.0)


def test_a_stop_with_no_clear_place_is_left_out_and_big_objects_get_a_wider_circle():
    target = box("bin", 0.0, 0.0)
    wall = box("shelf", 0.0, 1.2, size=(6.0, 1.6, 2.0))             # covers the whole +y side
    plan = plan_known([target], [target, wall], (-2.0, 0.0, 0.0), KnownScanSettings(4, 1.0, 0.35))
    assert 0 < len(plan) < 4
    assert all(stop_is_clear([s.goal.x_m, s.goal.y_m], [target, wall], 0.35) for s in plan)
    big = box("table", 0.0, 0.0, size=(2.4, 1.6, 0.7))
    for s in plan_known([big], [big], (-3.0, 0.0, 0.0), KnownScanSettings(3, 0.8, 0.35)):
        assert footprint_distance_m([s.goal.x_m, s.goal.y_m], big) > 0.35


def test_several_objects_are_visited_nearest_first():
    a, b = box("a", 1.5, 0.0), box("b", 6.0, 0.0)
    plan = plan_known([b, a], [a, b], (0.0, 0.0, 0.0), KnownScanSettings(2, 1.0, 0.3))
    assert [s.object_id for s in plan] == ["a", "a", "b", "b"]
    steps = [math.dist((p.goal.x_m, p.goal.y_m), (q.goal.x_m, q.goal.y_m)) for p, q in zip(plan, plan[1:])]
    assert max(steps) < 6.0


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="count >= 1"):
        plan_known([box("a", 1, 0)], [], (0, 0, 0), KnownScanSettings(0, 1.0, 0.3))


def test_the_known_scan_keys_are_checked_naming_the_key():
    from labelbot.service.adapters.node import settings_from_config
    from labelbot.service.config.loader import ConfigError, parse_config
    s = settings_from_config(parse_config({"scan": {"known_count": 2, "clearance_m": 0.5, "area_m": [0, 0, 4, 3.5]}}))
    assert (s.scan.known_count, s.scan.clearance_m, s.scan.area_m) == (2, 0.5, [0.0, 0.0, 4.0, 3.5])
    for bad, key in (({"area_m": [1, 2, 0, 3]}, "[scan] area_m"), ({"area_m": [0, 0, 1]}, "[scan] area_m"),
                     ({"known_count": 0}, "[scan] known_count"), ({"clearance_m": -0.1}, "[scan] clearance_m")):
        with pytest.raises(ConfigError, match=re.escape(key)):
            parse_config({"scan": bad})


def test_stops_stay_inside_the_area_less_the_clearance():
    target = box("bin", 0.8, 0.8)
    area = (0.0, 0.0, 4.0, 3.0)
    plan = plan_known([target], [target], (2.0, 1.5, 0.0), KnownScanSettings(4, 1.0, 0.3, area))
    assert plan
    for s in plan:
        assert 0.3 <= s.goal.x_m <= 3.7 and 0.3 <= s.goal.y_m <= 2.7
