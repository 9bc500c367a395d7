"""Where the robot stops during a scan: explicit map-frame stops, a circle around the object, or
stops around known objects that keep clear of every known footprint (pure, no I/O)."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from labelbot.wire.types import BaseGoal


def stops_from_list(stops: Sequence[Sequence[float]]) -> tuple[BaseGoal, ...]:
    """``[[x_m, y_m, yaw_deg], ...]`` (map frame) as goals numbered 1, 2, ..."""
    return tuple(BaseGoal(i + 1, float(x), float(y), math.radians(float(yaw))) for i, (x, y, yaw) in enumerate(stops))


def plan_around(center_world_m: npt.ArrayLike, camera_world_m: npt.ArrayLike, count: int,
                radius_m: float) -> tuple[BaseGoal, ...]:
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


class Boxed(Protocol):
    """What the planner needs of an object: its id, its box size and its pose in the map."""

    @property
    def id(self) -> str: ...

    @property
    def dimensions_m(self) -> np.ndarray: ...

    @property
    def T_world_object(self) -> np.ndarray: ...


@dataclass(frozen=True)
class KnownScanSettings:
    """How a scan of known objects is planned (``[scan] known_count``, ``radius_m``, ``clearance_m``)."""

    count: int          # stops per chosen object
    radius_m: float     # wanted distance of a stop from the object's centre
    clearance_m: float  # no stop nearer than this to any known object's footprint
    area_m: tuple[float, float, float, float] | None = None   # stops within x_min, y_min, x_max, y_max
                                                              # (less the clearance); None = anywhere


@dataclass(frozen=True)
class PlannedStop:
    """A stop of a scan of known objects: the base goal and the object it faces."""

    goal: BaseGoal
    object_id: str


def footprint_distance_m(point_xy: npt.ArrayLike, box: Boxed) -> float:
    """Distance on the floor from ``point_xy`` to the box's footprint (its rectangle seen from above,
    about the box's own z axis; 0 inside it)."""
    T = np.asarray(box.T_world_object, float)
    half = np.asarray(box.dimensions_m, float)[:2] / 2.0
    x_axis = T[:2, 0] / max(float(np.linalg.norm(T[:2, 0])), 1e-9)
    y_axis = np.array([-x_axis[1], x_axis[0]])
    d = np.asarray(point_xy, float)[:2] - T[:2, 3]
    local = np.array([d @ x_axis, d @ y_axis])
    return float(np.linalg.norm(np.maximum(np.abs(local) - half, 0.0)))


def stop_is_clear(point_xy: npt.ArrayLike, boxes: Sequence[Boxed], clearance_m: float) -> bool:
    """True when ``point_xy`` lies outside every box's footprint grown by ``clearance_m``."""
    return all(footprint_distance_m(point_xy, b) > clearance_m for b in boxes)


def plan_known(chosen: Sequence[Boxed], known: Sequence[Boxed], robot_xy_yaw: tuple[float, float, float],
               settings: KnownScanSettings) -> tuple[PlannedStop, ...]:
    """Stops around each chosen object, facing its centre, none inside any known object's footprint
    grown by the clearance; in the order the robot drives them (from the robot's pose, always the
    nearest stop left next).

    Per object the stops sit on a circle around its centre, ``settings.count`` of them evenly over
    the full turn, starting at the robot's bearing from it; the circle is at least ``radius_m`` and
    at least the clearance beyond the object's own footprint. A stop that falls inside a footprint
    (another object stands there) or outside the area is moved along its circle, by up to half the
    spacing either way, then onto wider or narrower circles (by up to ``radius_m`` out and down to the
    object's footprint plus the clearance); where no place is clear it is left out.
    """
    if settings.count < 1 or settings.radius_m <= 0 or settings.clearance_m < 0:
        raise ValueError(f"a scan of known objects needs count >= 1, radius_m > 0 and clearance_m >= 0, "
                         f"got {settings.count}, {settings.radius_m} and {settings.clearance_m}")
    robot = np.asarray(robot_xy_yaw[:2], float)
    obstacles = list(known) + [c for c in chosen if all(c.id != k.id for k in known)]
    candidates: list[tuple[np.ndarray, str, np.ndarray]] = []     # (stop xy, object id, object centre xy)
    for obj in chosen:
        c = np.asarray(obj.T_world_object, float)[:2, 3]
        half_diag = float(np.linalg.norm(np.asarray(obj.dimensions_m, float)[:2])) / 2.0
        nearest = half_diag + settings.clearance_m + 0.05
        radius = max(settings.radius_m, nearest)
        start = math.atan2(robot[1] - c[1], robot[0] - c[0])
        step = 2.0 * math.pi / settings.count
        for k in range(settings.count):
            a0 = start + step * k
            spot = _clear_spot(c, a0, radius, nearest, step, obstacles, settings)
            if spot is not None:
                candidates.append((spot, obj.id, c))
    stops: list[PlannedStop] = []
    here = robot
    while candidates:
        i = min(range(len(candidates)), key=lambda j: float(np.linalg.norm(candidates[j][0] - here)))
        xy, oid, c = candidates.pop(i)
        yaw = math.atan2(c[1] - xy[1], c[0] - xy[0])
        stops.append(PlannedStop(BaseGoal(len(stops) + 1, float(xy[0]), float(xy[1]), yaw), oid))
        here = xy
    return tuple(stops)


def _clear_spot(centre: np.ndarray, angle: float, radius: float, nearest: float, spacing: float,
                obstacles: Sequence[Boxed], settings: KnownScanSettings) -> np.ndarray | None:
    """The first clear place near the circle point at ``angle``: along the circle (nearest first), then
    on other circles (wider and narrower in turn, never nearer than ``nearest``)."""
    shifts = [0.0]
    for n in range(1, 5):
        shifts += [spacing / 2.0 * n / 4.0, -spacing / 2.0 * n / 4.0]
    radii = [radius]
    for n in range(1, 5):
        radii.append(radius + settings.radius_m * n / 4.0)
        if radius - settings.radius_m * n / 8.0 >= nearest:
            radii.append(radius - settings.radius_m * n / 8.0)
    for r in radii:
        for shift in shifts:
            a = angle + shift
            xy = centre + r * np.array([math.cos(a), math.sin(a)])
            if _in_area(xy, settings) and stop_is_clear(xy, obstacles, settings.clearance_m):
                return xy
    return None


def _in_area(xy: np.ndarray, settings: KnownScanSettings) -> bool:
    if settings.area_m is None:
        return True
    x0, y0, x1, y1 = settings.area_m
    m = settings.clearance_m
    return bool(x0 + m <= xy[0] <= x1 - m and y0 + m <= xy[1] <= y1 - m)
