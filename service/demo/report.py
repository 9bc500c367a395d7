"""The accuracy report of a labeled session against ground truth (``sim_truth.json``).

Per object: the dimension error and the pointing error of the feature points. Per view: the
corner error, the 3D IoU and the 2D IoU of the saved label against the truth *in that view's
true camera frame*, so SLAM error at labeling time and at the view both count, as they do in the
saved image. Pure computation plus two writers (JSON/text report and a contact sheet).
"""
from __future__ import annotations

import json
import math
import pathlib
from collections.abc import Iterable
from typing import Any

import cv2
import numpy as np

from labelbot.service.dataset.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from labelbot.service.dataset.instances import object_mask
from labelbot.service.dataset.labeling import LabeledObject
from labelbot.service.dataset.revisions import original_session
from labelbot.service.dataset.session import load_session
from labelbot.service.demo.corrections import format_relabel
from labelbot.service.demo.explain import outcome_text
from labelbot.service.demo.scan_report import format_scan
from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.evaluation import corner_errors, dimension_errors, iou_2d, iou_3d
from labelbot.service.geometry.masks import mask_iou
from labelbot.service.geometry.projection import project_box
from labelbot.wire.images import try_read_image
from labelbot.wire.spatial import apply_T, invert_T
from labelbot.wire.types import CameraIntrinsics


def _stats(values: Iterable[float | None]) -> dict[str, Any]:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if a.size == 0:
        return {"mean": None, "max": None, "min": None, "n": 0}
    return {"mean": float(a.mean()), "max": float(a.max()), "min": float(a.min()), "n": int(a.size)}


def evaluate_session(session_dir: str | pathlib.Path, truth: dict, original: bool = False) -> dict:
    """Compares every object of every view of a session with the truth; returns the report dict.
    ``original``: the labels as the service saved them, before any relabel (its first revision)."""
    session = load_session(session_dir)
    if original:
        session = original_session(session)
    camera: CameraIntrinsics = session.camera
    taught = session.taught
    truth_objects = {o["name"]: o for o in truth["objects"]}
    truth_views = {v["id"]: v for v in truth["views"] if v.get("session", session.path.name) == session.path.name}
    objects_report = []
    for obj in session.objects:
        # the object the person pointed at, whatever it was called (the spoken name is a fallback);
        # the other known objects of the view by their names
        # (by name first: a table of objects taught in one go has one session and many targets)
        t = truth_objects.get(obj.name) or truth_objects.get(obj.name.replace(" ", "_")) \
            or (truth_objects.get(truth.get("target", "")) if obj is taught else None)
        if t is None:
            continue
        T_wo_true = np.asarray(t["T_world_object"], float)
        dims_true = np.asarray(t["dimensions_m"], float)
        true_id = next(i for i, o in enumerate(truth["objects"]) if o["name"] == t["name"]) + 1
        dim_err = dimension_errors(obj.dimensions_m, dims_true)
        entry: dict[str, Any] = {
            "name": obj.name, "true_name": t["name"], "method": obj.method,
            "dimensions_m": np.round(obj.dimensions_m, 4).tolist(), "true_dimensions_m": dims_true.tolist(),
            "dimension_error_m": np.round(dim_err, 4).tolist(),
            "pointing_error_m": _pointing_errors(obj, truth) if obj is taught else None,
            "views": [],
        }
        for view in session.views:
            tv = truth_views.get(view.id)
            if tv is None:
                continue
            labels = view.labels()
            lab = next((o for o in labels["objects"] if o["name"] == obj.name), None)
            if lab is None:
                continue
            T_cw_true = invert_T(np.asarray(tv["T_world_camera"], float))
            true_cam = apply_T(T_cw_true @ T_wo_true, box_corners(np.eye(4), dims_true))
            est_cam = np.asarray(lab["corners_camera_m"], float)
            proj = project_box(true_cam, camera)
            entry["views"].append({
                "id": view.id, "session": session.path.name,
                "corner_error_m": float(np.mean(corner_errors(est_cam, true_cam))),
                "iou_3d": iou_3d(est_cam, true_cam),
                "iou_2d": iou_2d(lab.get("box_2d_px"), proj.box_2d_px),
                "box_2d_px": lab.get("box_2d_px"),
                "true_box_2d_px": None if proj.box_2d_px is None else [float(v) for v in proj.box_2d_px],
                "truncation": lab.get("truncation"), "visibility": lab.get("visibility"),
                "points_in_box": lab.get("points_in_box"),
                "visible_fraction": lab.get("visible_fraction"),
                "true_visibility": next((o["visibility"] for o in tv.get("objects", []) if o["name"] == t["name"]),
                                        None),
                "true_truncation": float(proj.truncation),
                "slam_error_m": float(np.linalg.norm(
                    np.asarray(view.T_world_camera)[:3, 3] - np.asarray(tv["T_world_camera"])[:3, 3])),
                "mask_iou": _mask_iou(session.path, lab, tv, true_id, camera),
            })
        for key in ("corner_error_m", "iou_3d", "iou_2d", "mask_iou"):
            entry[key] = _stats(v[key] for v in entry["views"])
        entry["mask_iou_half_shown"] = _median_half_shown(entry["views"])
        objects_report.append(entry)
    return {"session": str(session.path), "objects": objects_report, "n_views": len(session.views)}


def session_targets(sessions: list[pathlib.Path], targets: list[str]) -> list[str | None]:
    """The true target of each session, in order: the person's targets for the sessions that teach,
    None for a scan of known objects (dataset.json ``"taught": null``)."""
    left = iter(targets)
    return [None if load_session(folder).taught is None else next(left, None) for folder in sessions]


def evaluate_sessions(sessions: list[pathlib.Path], truth: dict, targets: list[str | None],
                      original: bool = False) -> dict:
    """Several sessions of one room (one taught object each, or none in a scan of known objects; the
    other known objects labeled too): per object and per view, and per view whether a truly hidden
    object was labeled. Each taught object's pointing is compared with its own target's truth."""
    reports = []
    for folder, target in zip(sessions, targets):
        label = (truth.get("labels") or {}).get(target or "") or (truth.get("label") if target == truth.get("target")
                                                                   else None)
        reports.append(evaluate_session(folder, dict(truth, target=target or "", label=label), original))
    objects: dict[str, dict] = {}
    for rep in reports:
        for o in rep["objects"]:
            entry = objects.setdefault(o["true_name"], {**o, "views": []})
            entry["views"] += o["views"]
            if entry.get("pointing_error_m") is None and o.get("pointing_error_m") is not None:
                entry["pointing_error_m"] = o["pointing_error_m"]    # the session that taught it
    labeled = {(v["session"], v["id"], name) for name, o in objects.items() for v in o["views"]}
    hidden_labeled = [{"view": v["id"], "session": v.get("session"), "name": o["name"]}
                      for v in truth["views"] for o in v.get("objects", [])
                      if o["visibility"] == 0.0 and (v.get("session"), v["id"], o["name"]) in labeled]
    for o in objects.values():
        for key in ("corner_error_m", "iou_3d", "iou_2d", "mask_iou"):
            o[key] = _stats(v[key] for v in o["views"])
        o["mask_iou_half_shown"] = _median_half_shown(o["views"])
        pairs = [(v["visible_fraction"], v["true_visibility"]) for v in o["views"]
                 if v.get("visible_fraction") is not None and v.get("true_visibility") is not None]
        o["visibility_mae"] = float(np.mean([abs(a - b) for a, b in pairs])) if pairs else None
    return {"session": ", ".join(str(p) for p in sessions), "sessions": [str(p) for p in sessions],
            "objects": list(objects.values()), "n_views": sum(r["n_views"] for r in reports),
            "hidden_labeled": hidden_labeled}


HALF_SHOWN = 0.5   # mask IoU target: median >= MASK_IOU_TARGET over the views that show half of the object
MASK_IOU_TARGET = 0.85


def shown(view: dict) -> float:
    """The share of an object a view shows: its true unoccluded share times the share of its true 2D
    box inside the image."""
    return (view.get("true_visibility") or 0.0) * (1.0 - (view.get("true_truncation") or 0.0))


def _median_half_shown(views: list[dict]) -> dict:
    """Median mask IoU over the views that show at least half of the object."""
    ious = [v["mask_iou"] for v in views if v.get("mask_iou") is not None and shown(v) >= HALF_SHOWN]
    return {"median": float(np.median(ious)) if ious else None, "n": len(ious)}


def _mask_iou(session_path: pathlib.Path, lab: dict, truth_view: dict, true_id: int,
              camera: CameraIntrinsics) -> float | None:
    """IoU of the object's saved mask with the renderer's true pixels of it (None when the view has
    no mask or the truth no instance image; 0 when one is empty and the other not)."""
    rel = truth_view.get("instances")
    mask = object_mask(lab, camera.width, camera.height)
    if mask is None or not rel:
        return None
    truth = try_read_image(session_path / rel, flags=cv2.IMREAD_UNCHANGED)
    if truth is None or truth.shape != mask.shape:
        return None
    iou = mask_iou(mask, truth == true_id)
    return None if not math.isfinite(iou) else iou


def _pointing_errors(obj: LabeledObject, truth: dict[str, Any]) -> dict[str, Any] | None:
    """Registered feature points vs the true ones, in the true camera frame at labeling."""
    label = truth.get("label")
    if not label or not obj.feature_points_camera:
        return None
    T_cw = invert_T(np.asarray(label["T_world_camera"], float))
    out = {}
    for name, p_world in label.get("feature_points_world", {}).items():
        p = obj.feature_points_camera.get(name)
        if p is None:
            continue
        true_cam = apply_T(T_cw, np.asarray(p_world, float)[None])[0]
        out[name] = np.round(np.asarray(p, float) - true_cam, 4).tolist()
    if not out:
        return None
    errs = np.asarray(list(out.values()))
    # against where the fingertip touched (the simulated person's own error taken out): the estimator's share
    touched = {k: apply_T(T_cw, np.asarray(p_world, float)[None])[0]
               for k, p_world in (label.get("touched_points_world") or {}).items() if k in out}
    vs_touched = np.asarray([np.asarray(obj.feature_points_camera[k], float) - t for k, t in touched.items()])
    out["mean_abs_xyz_m"] = np.round(np.abs(errs).mean(axis=0), 4).tolist()
    out["mean_norm_m"] = float(np.round(np.linalg.norm(errs, axis=1).mean(), 4))
    if len(vs_touched):
        out["touched_mean_abs_xyz_m"] = np.round(np.abs(vs_touched).mean(axis=0), 4).tolist()
        out["touched_mean_xyz_m"] = np.round(vs_touched.mean(axis=0), 4).tolist()
        out["touched_n"] = int(len(vs_touched))
    return out


def format_report(report: dict, phases: dict | None = None) -> str:
    """A plain-text table of the report for the terminal and report.txt."""
    sessions = [pathlib.Path(p).name for p in report.get("sessions") or []]
    named = "".join(f"\n  {k}: {name}" for k, name in enumerate(sessions, 1)) if len(sessions) > 1 else ""
    lines = [f"session: {report['session']}  ({report['n_views']} views){named}",
             "the labels on disk (what an export ships" + (": after the revisions below)" if any(
                 (report.get("revisions") or {}).values()) else ")")]
    for o in report["objects"]:
        d = o["dimensions_m"]
        t = o["true_dimensions_m"]
        e = o["dimension_error_m"]
        lines.append(f"\nobject '{o['name']}' (method {o['method']})")
        lines.append(f"  dimensions  L W H  {d[0]:.3f} {d[1]:.3f} {d[2]:.3f} m   true {t[0]:.3f} {t[1]:.3f} {t[2]:.3f}"
                     f"   error {e[0] * 100:+.1f} {e[1] * 100:+.1f} {e[2] * 100:+.1f} cm")
        pe = o.get("pointing_error_m")
        if pe:
            m = pe["mean_abs_xyz_m"]
            lines.append(f"  pointing error (mean |x| |y| |z|)  {m[0] * 100:.1f} {m[1] * 100:.1f} {m[2] * 100:.1f} cm,"
                         f"  mean distance {pe['mean_norm_m'] * 100:.1f} cm")
            if pe.get("touched_mean_abs_xyz_m"):
                t = pe["touched_mean_abs_xyz_m"]
                lines.append(f"  ... against where the finger touched  {t[0] * 100:.1f} {t[1] * 100:.1f} {t[2] * 100:.1f} cm")
        if o.get("visibility_mae") is not None:
            lines.append(f"  visibility estimate vs truth: mean |error| {o['visibility_mae']:.3f}")
        lines.append("  view      corner err   3D IoU   2D IoU   visib.  trunc.  points  SLAM err  mask IoU")
        for v in o["views"]:
            lines.append(f"  {_view_name(report, v):<9} {v['corner_error_m'] * 100:7.1f} cm  {v['iou_3d']:7.3f}  {v['iou_2d']:7.3f}"
                         f"  {_f(v['visibility'])}  {_f(v['truncation'])}  {v['points_in_box'] or 0:6d}"
                         f"  {v['slam_error_m'] * 100:5.1f} cm  {_f(v.get('mask_iou'))}")
        ce, i3, i2 = o["corner_error_m"], o["iou_3d"], o["iou_2d"]
        if ce["n"]:
            lines.append(f"  mean      {ce['mean'] * 100:7.1f} cm  {i3['mean']:7.3f}  {i2['mean']:7.3f}")
        half = o.get("mask_iou_half_shown") or {}
        if (o.get("mask_iou") or {}).get("n"):
            mi = o["mask_iou"]
            med = "n/a" if half.get("median") is None else f"{half['median']:.3f}"
            lines.append(f"  mask IoU vs truth: mean {mi['mean']:.3f}, min {mi['min']:.3f} over {mi['n']} views; "
                         f"median {med} over the {half.get('n', 0)} views showing at least half of it "
                         f"(target >= {MASK_IOU_TARGET})")
    if report.get("checks"):
        lines.append(f"\nthe 3° check (P1→P2 against Aux1→Aux2), {len(report['checks'])} round(s)")
        lines += [f"  round {i}: {outcome_text(c)}" for i, c in enumerate(report["checks"], 1)]
    if report.get("relabel"):
        lines += format_relabel(report["relabel"], lambda v: _view_name(report, v))
    for sid, revs in (report.get("revisions") or {}).items():
        lines.append(f"\nrevisions of {sid}: {len(revs)}" + "".join(f"\n  {r}" for r in revs)
                     + ("\n  (`labelbot relabel SESSION --undo` restores the labels before the last one; "
                        f"{len(revs)} times gives the scan's)" if revs else ""))
    if report.get("scan"):
        lines += format_scan(report["scan"])
    w = report.get("halt_wait_s") or {}
    if w.get("n"):
        st, cap = w["settle_s"], w["capture_s"]
        lines.append(f"\nrobot at a halt, {w['n']} stops: settle (still -> halted) {st['mean'] * 1000:.0f} ms, then "
                     f"capture -> next goal mean {cap['mean'] * 1000:.0f} ms, max {cap['max'] * 1000:.0f} ms "
                     f"(the view is written while it drives on)")
    if phases:
        lines.append("\nphases (simulated s / wall s)")
        for name, p in phases.items():
            lines.append(f"  {name:<10} {p['sim_s']:7.1f} {p['wall_s']:7.1f}")
    return "\n".join(lines) + "\n"


def _view_name(report: dict, view: dict) -> str:
    """A view's id, with its session's number (``2:000003``) when the report has several sessions."""
    sessions = [pathlib.Path(p).name for p in report.get("sessions") or []]
    if len(sessions) > 1 and view.get("session") in sessions:
        return f"{sessions.index(view['session']) + 1}:{view['id']}"
    return str(view["id"])


def _f(v: float | None) -> str:
    return "  n/a " if v is None else f"{float(v):6.2f}"


def contact_sheet(session_dir: str | pathlib.Path, out_path: str | pathlib.Path, columns: int | None = None,
                  tile_width: int = 640) -> pathlib.Path | None:
    """Tiles the previews of all views into a near-square grid JPEG with a large label over each tile
    (view id, stop); returns its path (None without views). ``columns`` defaults to ceil(sqrt(views))."""
    session = load_session(session_dir)
    tiles = []
    for view in session.views:
        img = try_read_image(view.preview_path)
        if img is None:
            continue
        h = int(round(img.shape[0] * tile_width / img.shape[1]))
        tile = cv2.resize(img, (tile_width, h), interpolation=cv2.INTER_AREA)
        _label(tile, view.id)
        tiles.append(tile)
    if not tiles:
        return None
    columns = columns or max(1, math.ceil(math.sqrt(len(tiles))))
    h = max(t.shape[0] for t in tiles)
    gap = 6
    tiles = [cv2.copyMakeBorder(t, 0, h - t.shape[0] + gap, 0, gap, cv2.BORDER_CONSTANT, value=(40, 40, 40))
             for t in tiles]
    while len(tiles) % columns:
        tiles.append(np.full_like(tiles[0], 40))
    rows = [np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)]
    ok, buf = cv2.imencode(".jpg", np.vstack(rows), [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise RuntimeError("could not encode the contact sheet")
    out = pathlib.Path(out_path)
    atomic_write_bytes(out, buf.tobytes())
    return out


def _label(tile: np.ndarray, text: str) -> None:
    """A large white label on a dark band across the top of the tile (readable at a glance)."""
    scale = tile.shape[1] / 400.0          # ~1.6 at 640 px: letters ~35 px high
    thickness = max(2, int(round(scale * 2)))
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    band = h + base + 16
    tile[:band] = (tile[:band] * 0.35).astype(tile.dtype)
    cv2.putText(tile, text, (12, 8 + h), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thickness, cv2.LINE_AA)


def write_report(report: dict, out_dir: str | pathlib.Path, phases: dict | None = None) -> str:
    out = pathlib.Path(out_dir)
    text = format_report(report, phases)
    atomic_write_json(out / "report.json", dict(report, phases=phases or {}))
    atomic_write_text(out / "report.txt", text)
    return text


def load_truth(path: str | pathlib.Path) -> dict:
    return json.loads(pathlib.Path(path).read_text())
