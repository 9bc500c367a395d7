"""The demo's corrected trajectory and its check: each view's 2D IoU and corner error before and after.

After each scan :func:`publish_corrected` publishes the simulated SLAM's corrected trajectory
(``slam_trajectory``, ``nav_msgs/msg/Path``) from the robot's bus, as a bridge delivers RTAB-Map's
optimized path, and writes it as ``corrected_trajectory.tum``; the service relabels the finished
session in the background. ``compare`` pairs the report of the labels as the service
saved them (``evaluate_session(..., original=True)``) with the report of the relabeled ones, view
by view; ``format_relabel`` prints it under the demo's report.
"""
from __future__ import annotations

import pathlib
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from labelbot.service.dataset.atomic import atomic_write_text
from labelbot.service.dataset.revisions import list_revisions
from labelbot.service.dataset.trajectory import Trajectory, format_tum
from labelbot.wire.ros_msgs import path_to_cdr

if TYPE_CHECKING:   # the demo's run imports them when it runs
    from labelbot.drivers.sim.world import SimWorld
    from labelbot.wire.bus import Bus


def _median(values: list) -> float | None:
    a = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.median(a)) if a else None


def compare(before: dict, after: dict, trajectories: int) -> dict:
    """Per object and view: ``iou_2d`` and ``corner_error_m`` before and after, and their medians."""
    after_objects = {o["true_name"]: o for o in after.get("objects", [])}
    objects = []
    for o in before.get("objects", []):
        a = after_objects.get(o["true_name"], {"views": []})
        then = {(v.get("session"), v["id"]): v for v in a["views"]}
        views = []
        for v in o["views"]:
            w = then.get((v.get("session"), v["id"]))
            if w is None:
                continue
            views.append({"id": v["id"], "session": v.get("session"),
                          "iou_2d": [v["iou_2d"], w["iou_2d"]],
                          "corner_error_m": [v["corner_error_m"], w["corner_error_m"]],
                          "slam_error_m": [v["slam_error_m"], w["slam_error_m"]]})
        objects.append({
            "name": o["name"], "true_name": o["true_name"], "views": views,
            "median_iou_2d": [_median([x["iou_2d"][0] for x in views]), _median([x["iou_2d"][1] for x in views])],
            "median_corner_error_m": [_median([x["corner_error_m"][0] for x in views]),
                                      _median([x["corner_error_m"][1] for x in views])],
        })
    return {"trajectories": trajectories, "objects": objects}


def revisions_of(sessions: list[pathlib.Path]) -> dict[str, list[str]]:
    """Each session's revisions, oldest first, as ``"N: reason"``."""
    return {p.name: [f"{r.number}: {r.reason}" for r in list_revisions(p)] for p in sessions}


def format_relabel(section: dict, name: Callable[[dict], str] = lambda v: str(v["id"])) -> list[str]:
    lines = [f"\nthe scan's labels (as saved at each halt) -> the labels on disk (the first table: the final refit, "
             f"then the relabel from the corrected trajectory, {section['trajectories']} published)"]
    for o in section["objects"]:
        lines.append(f"  object '{o['name']}'")
        lines.append("  view        2D IoU            corner err (camera frame)   camera pose err")
        for v in o["views"]:
            (i0, i1), (c0, c1), (s0, s1) = v["iou_2d"], v["corner_error_m"], v["slam_error_m"]
            lines.append(f"  {name(v):<9} {i0:6.3f} -> {i1:6.3f}    {c0 * 100:5.1f} -> {c1 * 100:5.1f} cm"
                         f"            {s0 * 100:5.1f} -> {s1 * 100:5.1f} cm")
        (m0, m1), (e0, e1) = o["median_iou_2d"], o["median_corner_error_m"]
        if m0 is not None and m1 is not None and e0 is not None and e1 is not None:
            lines.append(f"  median    {m0:6.3f} -> {m1:6.3f}    {e0 * 100:5.1f} -> {e1 * 100:5.1f} cm")
    return lines


def publish_corrected(robot_bus: Bus, world: SimWorld, t_s: float, session_dir: str, out_dir: pathlib.Path,
                      wait_s: float) -> bool:
    """Once the session's writer has closed it (its ``.lock`` is gone, at most ``wait_s``), publishes
    the corrected trajectory up to ``t_s``; False when the scene has no corrected trajectory."""
    if not world.scene.slam.corrected:
        return False
    lock = pathlib.Path(session_dir) / ".lock"
    deadline = time.monotonic() + wait_s
    while lock.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    stamps, poses = world.slam.corrected_trajectory(t_s)
    robot_bus.publish("slam_trajectory", path_to_cdr(stamps, poses, int(round(t_s * 1e9))))
    atomic_write_text(out_dir / "corrected_trajectory.tum", format_tum(Trajectory.from_poses(stamps, poses)))
    return True
