"""The demo report's scan section: each session's plan against the simulator's truth.

Per session, from its scan.json: the plan, its stops and the goals the base refused, the faces' coverage the
service measured from its views' depth; and from the simulator: the planned stops whose footprint (the robot's
radius) lies in an obstacle of the true room, and each target face's coverage from the true camera poses of the
saved views with the true boxes of every object as occluders (``labelbot.service.planning.faces.visible``, the
camera's real image size and intrinsics, depth up to 3.86 m). Per run: the metres the base drove and the degrees
it turned. ``python benchmarks/scan_plan.py`` tabulates these over scenes, seeds and plans.
"""
from __future__ import annotations

import json
import math
import pathlib
from typing import Any

import numpy as np

from labelbot.drivers.sim.navigation import SimNavigator, room_map
from labelbot.drivers.sim.world import SimWorld
from labelbot.service.dataset.session import load_session
from labelbot.service.geometry.cuboid import SIDE_FACES
from labelbot.service.planning.faces import Box, CameraModel, face_samples, visible

COVERED = 0.9          # a face's share that counts as covered (the [scan] coverage_target default)
MAX_INCIDENCE_DEG = 60.0


def _true_boxes(world: SimWorld) -> list[Box]:
    return [Box(o.name, np.asarray(o.dimensions_m, float), np.asarray(o.T_world_object, float)) for o in world.objects]


def _nearest_true(T_world_object: np.ndarray, boxes: list[Box]) -> Box:
    c = np.asarray(T_world_object, float)[:3, 3]
    return min(boxes, key=lambda b: float(np.linalg.norm(b.centre - c)))


def true_coverage(world: SimWorld, folder: pathlib.Path, truth: dict, target_ids: list[str]) -> dict[str, dict]:
    """Per target (the service's object id): its true name and each face's share seen by the session's saved
    views at their true poses."""
    session = load_session(folder)
    boxes = _true_boxes(world)
    targets, ids, frames = [], [], []
    for oid in target_ids:
        obj = next((o for o in session.objects if o.id == oid), None)
        if obj is not None:
            targets.append(_nearest_true(obj.T_world_object, boxes))
            ids.append(oid)
            frames.append(np.asarray(obj.T_world_object, float)[:3, :3])
    if not targets:
        return {}
    samples = face_samples(targets)
    intr = session.camera
    views = [np.asarray(v["T_world_camera"], float) for v in truth.get("views", []) if v["session"] == folder.name]
    seen = np.zeros(len(samples.area_m2), bool)
    if views:
        cam = CameraModel(intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy, np.eye(4), 0.5, 3.86)
        seen = np.asarray(visible(cam, np.stack(views), samples, boxes, max_incidence_deg=MAX_INCIDENCE_DEG).any(axis=0),
                          bool)
    fractions = samples.fractions(seen)
    return {oid: {"true_name": box.id, "faces": _renamed(fractions[box.id], box, R)}
            for oid, box, R in zip(ids, targets, frames)}


_NORMAL = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0), "+z": (2, 1.0)}


def _renamed(faces: dict[str, float], true_box: Box, R_service: np.ndarray) -> dict[str, float]:
    """The true box's faces under the names the service's box gives them (the face whose normal points the same
    way in the map: the taught box's x may be the true box's -x)."""
    R_true = np.asarray(true_box.T_world_object, float)[:3, :3]

    def normal(R: np.ndarray, name: str) -> np.ndarray:
        axis, sign = _NORMAL[name]
        return sign * R[:, axis]
    out = {}
    for name, share in faces.items():
        n = normal(R_true, name)
        mine = max(_NORMAL, key=lambda g: float(normal(R_service, g) @ n))
        out[mine] = round(float(share), 3)
    return out


def scan_section(world: SimWorld, sessions: list[pathlib.Path], truth: dict, base: dict) -> dict[str, Any]:
    """report.json's ``scan``: per session its plan against the truth, and the base's travel (``base``)."""
    nav = SimNavigator(room_map(world.scene), world.scene.robot.radius_m)
    out = []
    for folder in sessions:
        path = folder / "scan.json"
        if not path.is_file():
            continue
        scan = json.loads(path.read_text())
        cov = scan.get("coverage") or {}
        ids = list((cov.get("objects") or {}).keys())
        stops = scan.get("stops") or []
        inside = [k + 1 for k, (x, y, _yaw) in enumerate(stops) if nav.refusal(x, y) is not None]
        faces = true_coverage(world, folder, truth, ids)
        out.append({
            "session": folder.name, "plan": scan.get("plan", "list"), "stops": len(stops),
            "stops_in_obstacle": inside, "goals_refused": scan.get("goals_refused") or [],
            "views": scan.get("views_saved"), "plan_note": scan.get("plan_note"),
            "floor_grid": scan.get("floor_grid"), "coverage_service": cov.get("objects") or {},
            "coverage_true": faces,
            "sides_covered_true": sum(t["faces"].get(f, 0.0) >= COVERED - 1e-9 for t in faces.values()
                                      for f in SIDE_FACES),
            "sides_true": sum(f in t["faces"] for t in faces.values() for f in SIDE_FACES)})
    scans = base.get("scans") or []
    if len(scans) == len(out):          # the travel of each session's scan
        for entry, travel in zip(out, scans):
            entry.update(travel)
    return {"sessions": out, **base}


def format_scan(scan: dict) -> list[str]:
    """The report text's scan lines."""
    lines = [f"\nthe scans: the base drove {scan.get('driven_m', math.nan):.2f} m and turned "
             f"{scan.get('turned_deg', math.nan):.0f} deg in {scan.get('scan_s', math.nan):.1f} s of scanning"]
    for s in scan.get("sessions") or []:
        refused = s["goals_refused"]
        drove = f", {s['driven_m']:.2f} m driven" if "driven_m" in s else ""
        lines.append(f"  {s['session']}: plan {s['plan']}, {s['stops']} stops, {s['views']} views{drove}, "
                     f"{len(refused)} goals refused, {len(s['stops_in_obstacle'])} stops in an obstacle (truth)")
        for r in refused:
            lines.append(f"    refused stop {r['stop']} at ({r['x_m']:.2f}, {r['y_m']:.2f}): {r['reason']}")
        for oid, t in s["coverage_true"].items():
            est = (s["coverage_service"].get(oid) or {}).get("faces") or {}
            shown = "  ".join(f"{f} {t['faces'].get(f, 0.0):.2f}" + (f" ({est[f]:.2f})" if f in est else "")
                              for f in (*SIDE_FACES, "+z"))
            lines.append(f"    {oid} faces seen, truth (the service's own estimate): {shown}")
        if s.get("plan_note"):
            lines.append(f"    plan: {s['plan_note']}")
        if s.get("floor_grid"):
            lines.append(f"    floor grid: {s['floor_grid']}")
    return lines
