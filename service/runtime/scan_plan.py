"""Where the robot stops during a scan: explicit map-frame stops, or a circle around the object."""
from __future__ import annotations

import math

import numpy as np

from labelbot.wire.types import BaseGoal


def stops_from_list(stops) -> tuple[BaseGoal, ...]:
    """``[[x_m, y_m, yaw_deg], ...]`` (map frame) as goals numbered 1, 2, ..."""
    return tuple(BaseGoal(i + 1, float(x), float(y), math.radians(float(yaw))) for i, (x, y, yaw) in enumerate(stops))


def plan_around(center_world_m, camera_world_m, count: int, radius_m: float) -> tuple[BaseGoal, ...]:
    """``count`` stops on a circle of ``radius_m`` around the object, each facing its centre.

    The circle starts at the robot's own bearing from the object (the labeling spot, stop 0) and
    the stops divide the full turn evenly, going counter-clockwise seen from above.
    """
    if count < 0 or radius_m <= 0:
        raise ValueError(f"a scan needs count >= 0 and radius_m > 0, got {count} and {radius_m}")
    c = np.asarray(center_world_m, float)[:2]
    p = np.asarray(camera_world_m, float)[:2]
    start = math.atan2(p[1] - c[1], p[0] - c[0])
    goals = []
    for k in range(1, count + 1):
        a = start + 2.0 * math.pi * k / (count + 1)
        x, y = c[0] + radius_m * math.cos(a), c[1] + radius_m * math.sin(a)
        goals.append(BaseGoal(k, x, y, math.atan2(c[1] - y, c[0] - x)))
    return tuple(goals)
