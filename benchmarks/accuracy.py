"""Accuracy against the paper: `labelbot demo` sessions in simulation, measured against the truth.

    python benchmarks/accuracy.py            # full set (about 30 min on 2 cores)
    python benchmarks/accuracy.py --quick    # workspace, one seed, both refine settings (~3 min)
    python benchmarks/accuracy.py --report runs.jsonl --doc docs/accuracy.md   # tables from saved runs

Each run is one full session (name, six points, check, scan, save) of the real service over zenoh.
Per run it records: pointing error (registered feature points vs truth, true labeling camera frame),
dimension error of the box fitted with the run's method AND with the other method from the same
confirmed points, and per view the corner error, 3D IoU and 2D IoU with refinement (the saved
labels) and without it (the SLAM-predicted pose that the refinement record keeps for each view;
the simulation is lockstep and deterministic, so this equals a run with `refine = false`, which
`--check-off` verifies on one seed).
Paper figures: Table 3 pointing error < 1.5 cm; Fig. 8 dimension error < 2 cm; Fig. 10 SLAM
mean error 3.36 cm (x), 3.93 cm (z), 0.68 deg.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import datetime
import json
import os
import pathlib
import platform
import subprocess
import sys
import time

import numpy as np

BEGIN, END = "<!-- tables: benchmarks/accuracy.py --doc -->", "<!-- end of tables -->"
PAPER = {"pointing_m": 0.015, "dimension_m": 0.02, "slam_x_m": 0.0336, "slam_z_m": 0.0393, "slam_yaw_deg": 0.68}
PAPER_OBJECTS = ["study_table", "humidifier", "battery_charger", "sensors_set", "storage_box",
                 "helium_container", "toolbox", "tea_pack"]
SLAM_DEFAULT = {"sigma_xy_m": (0.040, 0.047), "sigma_yaw_deg": 0.80, "jump_m": 0.05,
                "drift_m_per_sqrt_m": 0.006, "drift_yaw_deg_per_sqrt_m": 0.08}
DEPTH_DEFAULT = {"sigma_mm": 1.5, "sigma_mm_per_m2": 1.5, "bias_mm": 1.0, "bias_mm_per_m": 1.5}


def slam_scaled(k: float) -> dict:
    d = SLAM_DEFAULT
    return {"sigma_xy_m": [d["sigma_xy_m"][0] * k, d["sigma_xy_m"][1] * k], "sigma_yaw_deg": d["sigma_yaw_deg"] * k,
            "jump_m": d["jump_m"] * k, "drift_m_per_sqrt_m": d["drift_m_per_sqrt_m"] * k,
            "drift_yaw_deg_per_sqrt_m": d["drift_yaw_deg_per_sqrt_m"] * k}


def depth_scaled(k: float) -> dict:
    return {key: v * k for key, v in DEPTH_DEFAULT.items()}


SHORT_OBJECTS = ["humidifier", "battery_charger", "tea_pack"]
N_STOPS = 8
CLEARANCE_M = 0.3


def _inside_box(p, corners_xy: np.ndarray, margin: float) -> bool:
    """Is the 2D point within ``margin`` of a box footprint (4 corners in order)?"""
    c = corners_xy.mean(axis=0)
    for ax in (corners_xy[1] - corners_xy[0], corners_xy[3] - corners_xy[0]):
        if abs((p - c) @ (ax / np.linalg.norm(ax))) > np.linalg.norm(ax) / 2 + margin:
            return False
    return True


def _blocks_view(o, cam_xy, cam_z: float, target_xy, target_z: float) -> bool:
    """Does object ``o`` stand in the sight line camera -> target (heights taken into account)?"""
    top = float(o.corners_world()[:, 2].max())
    for t in np.linspace(0.0, 1.0, 41):
        if top > cam_z + (target_z - cam_z) * t and _inside_box(cam_xy + (target_xy - cam_xy) * t,
                                                               o.corners_world()[:4, :2], 0.0):
            return True
    return False


def object_stops(scene_name: str, target: str, count: int = N_STOPS) -> list[list[float]]:
    """``count`` stops facing ``target`` in a cluttered room: inside the walls and clear of every
    object by ``CLEARANCE_M`` (a base's radius), with a line of sight over the objects in between,
    spread over an arc on the robot's side (a robot cannot drive behind an object at a wall)."""
    from labelbot.drivers.sim.scene import Scene
    sc = Scene.load(scene_name, {"person": {"target": target}})
    objs = sc.object_truths()
    tgt = objs[sc.object_index(target)]
    support = next((o.on for o in sc.objects if o.name == target), None)
    on_target = {o.name for o in sc.objects if o.on == target}
    others = [o for o in objs if o.name not in (target, support, *on_target)]
    c = tgt.T_world_object[:2, 3]
    start = np.asarray(sc.robot.start[:2], float)
    a0 = np.arctan2(*(start - c)[::-1])
    X, Y = sc.room_size_m

    cam_z = sc.robot.camera_height_m
    target_z = float(tgt.corners_world()[:, 2].max())

    def free(p) -> bool:
        if not (CLEARANCE_M <= p[0] <= X - CLEARANCE_M and CLEARANCE_M <= p[1] <= Y - CLEARANCE_M):
            return False
        if any(_inside_box(p, o.corners_world()[:4, :2], CLEARANCE_M) for o in [tgt, *others]):
            return False
        return not any(_blocks_view(o, p, cam_z, c, target_z) for o in others)

    radii = (1.0, 1.1, 1.2, 0.9, 1.3, 1.4, 0.8, 1.5, 1.6, 1.7)
    for spread in (70.0, 85.0, 100.0, 120.0):
        found = []
        for off in np.linspace(-spread, spread, 4 * count + 1):
            direction = np.array([np.cos(a0 + np.radians(off)), np.sin(a0 + np.radians(off))])
            p = next((c + r * direction for r in radii if free(c + r * direction)), None)
            if p is not None and np.linalg.norm(p - start) > 0.15:
                yaw = np.degrees(np.arctan2(*(c - p)[::-1]))
                found.append([round(float(p[0]), 3), round(float(p[1]), 3), round(float(yaw), 1)])
        if len(found) >= count:
            pick = np.round(np.linspace(0, len(found) - 1, count)).astype(int)
            return [found[i] for i in pick]
    raise SystemExit(f"no {count} free stops around {target} in {scene_name}")


def plan(quick: bool, scale: float, short: bool = False, only: dict | None = None) -> list[dict]:
    """The runs; ``only`` (from --sweeps / --objects / --object-seeds) keeps a subset of them."""
    runs = _plan(quick, scale, short)
    if not only:
        return runs
    keep = []
    for r in runs:
        if r["group"] == "sweep" and only.get("sweeps") is not None and r["sweep"] not in only["sweeps"]:
            continue
        if r["group"] == "objects":
            target = r["overrides"]["person"]["target"]
            if only.get("objects") is not None and target not in only["objects"]:
                continue
            if only.get("object_seeds") is not None and r["seed"] not in only["object_seeds"].get(target, []):
                continue
        keep.append(r)
    return keep


def _plan(quick: bool, scale: float, short: bool = False) -> list[dict]:
    cam = {"resolution_scale": scale}
    runs = []
    seeds = [0] if quick else [0, 1] if short else [0, 1, 2]
    for s in seeds:
        runs.append(dict(group="workspace", scene="paper_workspace", seed=s, method="default",
                         overrides={"camera": cam}, sweep="slam 1x"))
    if quick:
        return runs
    # a real `paper` session: checks that the paper boxes evaluated from a default run's points are exact
    runs.append(dict(group="workspace", scene="paper_workspace", seed=0, method="paper",
                     overrides={"camera": cam}, sweep="slam 1x"))
    for k in (2.0,) if short else (0.0, 0.5, 2.0):
        runs.append(dict(group="sweep", scene="paper_workspace", seed=0, method="default",
                         overrides={"camera": cam, "slam": slam_scaled(k)}, sweep=f"slam {k:g}x"))
    for k in () if short else (0.0, 2.0, 3.0):
        runs.append(dict(group="sweep", scene="paper_workspace", seed=0, method="default",
                         overrides={"camera": {**cam, "depth_noise": depth_scaled(k)}}, sweep=f"depth {k:g}x"))
    for name in SHORT_OBJECTS if short else PAPER_OBJECTS:
        stops = object_stops("paper_objects", name)
        for s in seeds[:2]:
            runs.append(dict(group="objects", scene="paper_objects", seed=s, method="default",
                             overrides={"camera": cam, "person": {"target": name}, "robot": {"stops": stops}},
                             sweep="slam 1x"))
    return runs


def _view_metrics(T_wc_est, T_wo_est, dims_est, T_wc_true, T_wo_true, dims_true, camera) -> dict:
    from labelbot.service.geometry.cuboid import box_corners
    from labelbot.service.geometry.evaluation import corner_errors, iou_2d, iou_3d
    from labelbot.service.geometry.projection import project_box
    from labelbot.wire.spatial import apply_T, invert_T
    unit = box_corners(np.eye(4), [1.0, 1.0, 1.0])
    est = apply_T(invert_T(T_wc_est) @ T_wo_est, unit * np.asarray(dims_est))
    true = apply_T(invert_T(T_wc_true) @ T_wo_true, unit * np.asarray(dims_true))
    pe, pt = project_box(est, camera), project_box(true, camera)
    from scipy.optimize import linear_sum_assignment
    rows, cols = linear_sum_assignment(np.linalg.norm(est[:, None, :] - true[None, :, :], axis=2))
    return {"corner_error_m": float(np.mean(corner_errors(est, true))), "iou_3d": float(iou_3d(est, true)),
            "iou_2d": float(iou_2d(pe.box_2d_px, pt.box_2d_px)),
            # mean |error| of the matched corners per camera axis (x right, y down, z along the view)
            "corner_axes_m": np.mean(np.abs(est[rows] - true[cols]), axis=0).tolist()}


def one_run(spec: dict, out_root: str, refine: bool = True) -> dict:
    """Runs one demo session and measures it (in its own process)."""
    import logging
    logging.disable(logging.WARNING)
    from labelbot.service.adapters import node as app
    from labelbot.service.demo.run import run_demo
    original = app.settings_from_config

    def with_refine(cfg, stops=None):
        import dataclasses
        settings = original(cfg, stops=stops)
        return dataclasses.replace(settings, geometry=dataclasses.replace(settings.geometry, refine=refine))
    app.settings_from_config = with_refine
    tag = f"{spec['scene']}-{spec['overrides'].get('person', {}).get('target', 'main')}-{spec['method']}-s{spec['seed']}" \
          f"-{spec['sweep'].replace(' ', '')}-{'on' if refine else 'off'}"
    out = pathlib.Path(out_root) / tag
    t0 = time.monotonic()
    res = run_demo(spec["scene"], spec["seed"], out, spec["method"], spec["overrides"], progress=None, plan="list", teach="corners")
    wall = time.monotonic() - t0
    return measure(spec, out, pathlib.Path(res.session_dir), refine, wall)


def measure(spec: dict, out: pathlib.Path, session_dir: pathlib.Path, refine: bool, wall: float,
            rerefined: bool = False) -> dict:
    """The figures of one finished run from its saved session, truth and report (no demo).
    ``rerefined``: the session's latest labels are a re-refinement (:func:`rerefine_session`): the
    saved labels ("on") are read from them, not from the demo's report, and the refit starts from them."""
    from labelbot.service.dataset.revisions import original_file, original_session
    from labelbot.service.dataset.session import load_session
    from labelbot.service.demo.report import shown
    from labelbot.service.geometry.cuboid import fit
    truth = json.loads((out / "sim_truth.json").read_text())
    # the session as the scan wrote it: the service's own revisions after the scan (the final refit,
    # a relabel from the simulator's corrected trajectory) change labels, poses and the object's file
    session = load_session(session_dir)
    if not rerefined:
        session = original_session(session)
    full = json.loads((out / "report.json").read_text())
    rep = full.get("scan_labels", full)["objects"][0]     # the scan's labels (the report leads with the disk's)
    obj = session.objects[0]
    t_obj = next(o for o in truth["objects"] if o["name"] == truth["target"])
    T_wo_true, dims_true = np.asarray(t_obj["T_world_object"]), np.asarray(t_obj["dimensions_m"])
    details_path = f"objects/{obj.id}.json"
    details = json.loads((session_dir / details_path if rerefined else original_file(session_dir, details_path))
                         .read_text())
    # the other method's box from the same confirmed points
    pts = {k: np.asarray(v, float) for k, v in details["feature_points"].items()}
    T_wc_label = np.asarray(details["T_world_camera_at_label"], float)
    dims, boxes = {}, {}
    for m in ("default", "paper"):
        cub = fit(pts, method=m, up_camera=T_wc_label[:3, :3].T @ np.array([0.0, 0.0, 1.0]))
        dims[m] = np.abs(np.sort(np.asarray(cub.dimensions_m, float)) - np.sort(dims_true)).tolist()
        boxes[m] = (T_wc_label @ np.asarray(cub.T_frame_object, float), np.asarray(cub.dimensions_m, float))
    views_true = {v["id"]: v for v in truth["views"]}
    fused, fused_s = None, None
    if refine and spec["method"] == "default":
        from labelbot.service.dataset.fused_box import fused_final_box
        t1 = time.process_time()
        # from the scan's labels, as the service does (a re-refined session: its re-refined labels),
        # with the scan's refinement records (a later revision's records go with its own poses)
        fused = fused_final_box(session, obj.id, records=details.get("refinement") or {})
        fused_s = time.process_time() - t1
    rec = details.get("refinement", {})
    views = []
    for v, rv in zip(session.views, rep["views"]):
        T_wc_true = np.asarray(views_true[v.id]["T_world_camera"])
        entry = {"id": v.id, "on": {k: rv[k] for k in ("corner_error_m", "iou_3d", "iou_2d")},
                 "slam_error_m": rv["slam_error_m"]}
        entry["on"]["mask_iou"], entry["on"]["shown"] = rv.get("mask_iou"), shown(rv)
        if rerefined:     # the labels of the re-refinement, not the demo's (its masks are not scored)
            label = next(o for o in v.labels()["objects"] if o["id"] == obj.id)
            T_wo_on = np.asarray(v.T_world_camera, float) @ np.asarray(label["T_camera_object"], float)
            entry["on"] = dict(_view_metrics(v.T_world_camera, T_wo_on, obj.dimensions_m, T_wc_true, T_wo_true,
                                             dims_true, session.camera), mask_iou=None, shown=shown(rv))
        r = rec.get(v.id)
        if r is not None:
            entry["used"], entry["reason"] = r["used"], r["reason"]
            entry["correction_m"] = r["correction_m"]
            T_wc_est = np.asarray(r["T_world_camera"])
            entry["off"] = _view_metrics(T_wc_est, np.asarray(r["T_world_object_slam"]),
                                         obj.dimensions_m, T_wc_true, T_wo_true, dims_true, session.camera)
            # the other method's box from the same points, carried by the same SLAM poses (the paper
            # has no refinement): exactly what a session with that method would label
            other = "paper" if spec["method"] == "default" else "default"
            entry[other] = _view_metrics(T_wc_est, *boxes[other], T_wc_true, T_wo_true, dims_true, session.camera)
        if fused is not None:
            # the view relabeled with the box refit from every view (in memory; a relabel would write it)
            label = next(o for o in v.labels()["objects"] if o["id"] == obj.id)
            T_wo_view = np.asarray(v.T_world_camera, float) @ np.asarray(label["T_camera_object"], float)
            entry["fused"] = _view_metrics(v.T_world_camera, fused.T_world_object_for(T_wo_view, v.id),
                                           fused.dimensions_m, T_wc_true, T_wo_true, dims_true, session.camera)
        views.append(entry)
    pe = rep.get("pointing_error_m") or {}
    return {"spec": spec, "refine": refine, "wall_s": wall, "views": views, "out": str(out),
            "session_dir": str(session_dir),
            "pointing_m": pe.get("mean_norm_m"), "pointing_axes_m": pe.get("mean_abs_xyz_m"),
            "pointing_touched_axes_m": pe.get("touched_mean_abs_xyz_m"),
            "fused_s": fused_s, "fused": None if fused is None else fused.box.snap.to_json(),
            "fused_views": None if fused is None else len(fused.view_ids),
            "outline": None if fused is None or fused.outline is None else
            {"views": len(fused.outline.outlines), "reason": fused.outline.reason,
             "face_shifts_mm": np.round(1000 * fused.outline.face_shifts_m, 2).tolist()},
            "dimension_error_fused_m": None if fused is None else
            np.abs(np.sort(fused.dimensions_m) - np.sort(dims_true)).tolist(),
            "dimension_error_depth_fit_m": None if fused is None else
            np.abs(np.sort(fused.box.dimensions_m) - np.sort(dims_true)).tolist(),
            "dimension_error_m": np.abs(rep["dimension_error_m"]).tolist(),
            "dimension_error_by_method_m": dims}


def _remeasure(r: dict) -> dict:
    return measure(r["spec"], pathlib.Path(r["out"]), pathlib.Path(r["session_dir"]), r["refine"], r["wall_s"])


def rerefine_session(session_dir: pathlib.Path, into: pathlib.Path) -> pathlib.Path:
    """A copy of a saved session (in ``into``) whose views are refined again with the current code:
    the scan's taught box, every view's saved depth and SLAM pose, through the relabel core (the
    writer's own per-view refinement, :mod:`labelbot.service.dataset.view_labeler`), written as one
    revision of the copy. The saved session is not touched."""
    import shutil

    from labelbot.service.dataset.relabel import ObjectBox, relabel_session, write_relabeled
    from labelbot.service.dataset.revisions import original_session
    from labelbot.service.dataset.session import load_session
    dst = into / session_dir.parent.name / session_dir.name
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(session_dir, dst)
    scan = original_session(load_session(dst))
    taught = scan.taught
    if taught is None:
        raise SystemExit(f"{session_dir}: no taught object to refine")
    box = ObjectBox(np.asarray(taught.T_world_object, float), np.asarray(taught.dimensions_m, float))
    write_relabeled(relabel_session(scan, boxes={taught.id: box}, refine=True), "benchmark: refined again")
    return dst


def _rerefine(job: tuple[dict, str]) -> dict:
    r, into = job
    if not r["refine"] or r["spec"]["method"] != "default":
        return _remeasure(r)
    dst = rerefine_session(pathlib.Path(r["session_dir"]), pathlib.Path(into))
    res = measure(r["spec"], pathlib.Path(r["out"]), dst, r["refine"], r["wall_s"], rerefined=True)
    res["rerefined_from"] = r["session_dir"]
    return res


def _mean(xs):
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else float("nan")


def _later(r: dict) -> list[dict]:
    return r["views"][1:]   # the views after the labeling spot (the ones SLAM carries the box to)


def _m(views: list[dict], which: str, key: str) -> float:
    return _mean([v[which][key] for v in views if which in v])


def _triple(views: list[dict], key: str, scale: float = 1.0, fmt: str = ".3f") -> str:
    """paper / default without refinement / default with it (the saved labels) / relabeled with
    the box refit from every view (when the run has it)."""
    kinds = ("paper", "off", "on", "fused") if any("fused" in v for v in views) else ("paper", "off", "on")
    return " / ".join(format(scale * _m(views, w, key), fmt) for w in kinds)


def _med(views: list[dict], which: str, key: str, scale: float = 1.0) -> float:
    xs = [scale * v[which][key] for v in views if which in v and v[which][key] is not None]
    return float(np.median(xs)) if xs else float("nan")


TARGETS = {"corner_m": 0.010, "dimension_m": 0.010, "iou_2d": 0.9, "pointing_axis_m": 0.0075}


def target_rows(label: str, rs: list[dict]) -> str:
    """One row of the issue-14 targets: medians over the later views of the runs ``rs``."""
    v = [x for r in rs for x in _later(r)]
    axes = [r["pointing_axes_m"] for r in rs if r.get("pointing_axes_m")]
    ax = np.max(axes, axis=0) * 100 if axes else [np.nan] * 3
    # against where the finger touched (sessions whose truth has it): the estimator's share alone
    touched = [r["pointing_touched_axes_m"] for r in rs if r.get("pointing_touched_axes_m")]
    tx = (" (" + " / ".join(f"{100 * a:.2f}" for a in np.max(touched, axis=0)) + ")") if touched else ""
    on_dim = max((max(r["dimension_error_by_method_m"]["default"]) for r in rs), default=np.nan)
    fu = [max(r["dimension_error_fused_m"]) for r in rs if r.get("dimension_error_fused_m")]
    fu_dim = max(fu) if fu else np.nan
    # the refit box's corners per camera axis: median over each run's later views, the worst run
    per_run = [np.median([x["fused"]["corner_axes_m"] for x in _later(r) if "corner_axes_m" in x.get("fused", {})],
                         axis=0) for r in rs if any("corner_axes_m" in x.get("fused", {}) for x in _later(r))]
    cx = " / ".join(f"{100 * a:.2f}" for a in np.max(per_run, axis=0)) if per_run else "-"

    def mark(x: float, limit: float, above: bool = False) -> str:
        ok = x >= limit if above else x <= limit
        text = f"{x:.3f}" if above else f"{x:.2f}"
        return f"**{text}**" if ok else text
    return (f"| {label} | {ax[0]:.2f} / {ax[1]:.2f} / {ax[2]:.2f}{tx} | {100 * on_dim:.2f} / "
            f"{mark(100 * fu_dim, 100 * TARGETS['dimension_m'])} | {_med(v, 'on', 'corner_error_m', 100):.2f} / "
            f"{mark(_med(v, 'fused', 'corner_error_m', 100), 100 * TARGETS['corner_m'])} | "
            f"{_med(v, 'on', 'iou_2d'):.3f} / {mark(_med(v, 'fused', 'iou_2d'), TARGETS['iou_2d'], True)} | "
            f"{_med(v, 'on', 'iou_3d'):.3f} / {_med(v, 'fused', 'iou_3d'):.3f} | "
            f"{sum(r.get('fused_views') or 0 for r in rs)}/{sum(len(r['views']) for r in rs)} | {cx} |")


def _fused_table(fused_runs: list[dict]) -> list[str]:
    """The issue-14 targets of the sessions relabeled with the box refit from every view."""
    L: list[str] = []
    if not fused_runs:
        return L
    L += ["## Issue 14 targets: the box refit from every view (relabeled in memory)", "",
          "Medians over the later views; each pair is **saved labels / relabeled with the refit box**; "
          "**bold** meets the target (corner and dimension error ≤ 1.0 cm, 2D IoU ≥ 0.9). Pointing: "
          "mean |error| per camera axis x / y / z against the intended corner (worst run; target ≤ 0.75 cm) "
          "and, in brackets where the session's truth has it, against the point the simulated finger "
          "touched (the estimator's share, the person's own placement error taken out). Dimension error: the "
          "worst of |ΔL|, |ΔW|, |ΔH| over the runs. Views: used in the refit / saved. Refit corners: the "
          "relabeled box's corners, mean |error| per camera axis x / y / z (median over the later views, "
          "worst run): where the labels' corners are, which the six pointed points no longer decide.", "",
          "| runs | pointing x / y / z cm | dim err cm | corner cm | 2D IoU | 3D IoU | views | refit corners "
          "x / y / z cm |",
          "|---|---|---|---|---|---|---|---|"]
    ws_f = [r for r in fused_runs if r["spec"]["group"] == "workspace"]
    if ws_f:
        L.append(target_rows(f"paper_workspace, {len(ws_f)} seed(s)", ws_f))
    for r in sorted((r for r in fused_runs if r["spec"]["group"] == "sweep"), key=lambda r: r["spec"]["sweep"]):
        L.append(target_rows(f"paper_workspace seed {r['spec']['seed']}, {r['spec']['sweep']}", [r]))
    names = list(dict.fromkeys(r["spec"]["overrides"]["person"]["target"] for r in fused_runs
                               if r["spec"]["group"] == "objects"))
    for n in names:
        rs = [r for r in fused_runs if r["spec"]["group"] == "objects"
              and r["spec"]["overrides"]["person"]["target"] == n]
        L.append(target_rows(f"{n}, {len(rs)} seed(s)", rs))
    cpu = [r["fused_s"] for r in fused_runs if r.get("fused_s") is not None]
    if cpu:
        L += ["", f"The refit's CPU time per session (reading the views' depth included): median "
              f"{np.median(cpu):.2f} s, max {max(cpu):.2f} s over {len(cpu)} sessions."]
    L.append("")
    return L


def tables(results: list[dict]) -> str:
    L = []
    runs = [r for r in results if r["refine"]]
    ws = [r for r in runs if r["spec"]["group"] == "workspace" and r["spec"]["method"] == "default"]
    if ws:
        L += ["## Workspace (paper_workspace, 8 stops after the labeling spot), the paper's SLAM and depth noise", "",
              "Per-view figures are means over the 8 later views; each cell is **paper / default without "
              "refinement / default (the saved labels) / the saved views relabeled with the box refit from every "
              "view** (the last only where measured).", "",
              "| seed | pointing cm | dim err cm default / paper | corner cm | 3D IoU | 2D IoU | refined views |",
              "|---|---|---|---|---|---|---|"]
        for r in sorted(ws, key=lambda r: r["spec"]["seed"]):
            v, d = _later(r), r["dimension_error_by_method_m"]
            L.append(f"| {r['spec']['seed']} | {100 * (r['pointing_m'] or np.nan):.2f} | "
                     f"{100 * np.mean(d['default']):.2f} / {100 * np.mean(d['paper']):.2f} | "
                     f"{_triple(v, 'corner_error_m', 100, '.1f')} | {_triple(v, 'iou_3d')} | {_triple(v, 'iou_2d')} | "
                     f"{sum(x.get('used') == 'refined' for x in v)}/{len(v)} |")
        allv = [x for r in ws for x in _later(r)]
        L.append(f"| **mean** | {100 * _mean([r['pointing_m'] for r in ws]):.2f} | "
                 f"{100 * _mean([np.mean(r['dimension_error_by_method_m']['default']) for r in ws]):.2f} / "
                 f"{100 * _mean([np.mean(r['dimension_error_by_method_m']['paper']) for r in ws]):.2f} | "
                 f"{_triple(allv, 'corner_error_m', 100, '.1f')} | {_triple(allv, 'iou_3d')} | "
                 f"{_triple(allv, 'iou_2d')} | |")
        L.append("")
        real = next((r for r in runs if r["spec"]["group"] == "workspace" and r["spec"]["method"] == "paper"), None)
        same = next((r for r in ws if r["spec"]["seed"] == (real or {}).get("spec", {}).get("seed")), None)
        if real and same:
            diff = max((abs(a["off"]["iou_2d"] - b["paper"]["iou_2d"]) for a, b in zip(real["views"], same["views"])
                        if "off" in a and "paper" in b), default=float("nan"))
            L += [f"Check: a real `method = paper` session (seed {real['spec']['seed']}) labels its views with "
                  f"2D IoU equal to the paper boxes evaluated from the default session's points to {diff:.1e} "
                  f"(max over views).", ""]
    for off_run in (r for r in results if not r["refine"]):
        twin = next((r for r in runs if r["spec"] == off_run["spec"]), None)
        if twin:
            diff = max((abs(a["on"]["iou_2d"] - b["off"]["iou_2d"]) for a, b in zip(off_run["views"], twin["views"])
                        if "off" in b), default=float("nan"))
            L += [f"Check: a session with `refine = false` ({off_run['spec']['scene']}, seed {off_run['spec']['seed']}) "
                  f"labels its views with 2D IoU equal to the 'off' figures recomputed from the refined session "
                  f"to {diff:.1e} (max over views).", ""]
    sw = [r for r in runs if r["spec"]["scene"] == "paper_workspace" and r["spec"]["seed"] == 0
          and r["spec"]["method"] == "default"]
    if len(sw) > 1:
        L += ["## Sweep (paper_workspace, seed 0; later views; paper / default off / default on / refit)", "",
              "| noise | mean SLAM err cm | corner cm | 3D IoU | 2D IoU | pointing cm | refined |",
              "|---|---|---|---|---|---|---|"]
        for r in sorted(sw, key=lambda r: (r["spec"]["sweep"].split()[0], float(r["spec"]["sweep"].split()[1][:-1]))):
            v = _later(r)
            L.append(f"| {r['spec']['sweep']} | {100 * _mean([x['slam_error_m'] for x in v]):.1f} | "
                     f"{_triple(v, 'corner_error_m', 100, '.1f')} | {_triple(v, 'iou_3d')} | {_triple(v, 'iou_2d')} | "
                     f"{100 * (r['pointing_m'] or np.nan):.2f} | {sum(x.get('used') == 'refined' for x in v)}/{len(v)} |")
        L.append("")
    ob = [r for r in runs if r["spec"]["group"] == "objects"]
    if ob:
        names = list(dict.fromkeys(r["spec"]["overrides"]["person"]["target"] for r in ob))
        n_seeds = max(sum(r["spec"]["overrides"]["person"]["target"] == n for r in ob) for n in names)
        L += [f"## The paper's eight objects (paper_objects, 8 stops each, {n_seeds} seed(s) per object)", "",
              "Means over seeds; per-view figures over the 8 later views, **paper / default off / default on / "
              "refit**; "
              "view 1 = the labeling view.", "",
              "| object | pointing cm | dim err cm default / paper (max) | corner cm | 3D IoU | 2D IoU | "
              "2D IoU view 1 default |", "|---|---|---|---|---|---|---|"]
        for n in names:
            rs = [r for r in ob if r["spec"]["overrides"]["person"]["target"] == n]
            v = [x for r in rs for x in _later(r)]
            dd = [np.mean(r["dimension_error_by_method_m"]["default"]) for r in rs]
            dp = [np.mean(r["dimension_error_by_method_m"]["paper"]) for r in rs]
            mx = lambda m: 100 * max(max(r["dimension_error_by_method_m"][m]) for r in rs)  # noqa: E731
            L.append(f"| {n} | {100 * _mean([r['pointing_m'] for r in rs]):.2f} | {100 * _mean(dd):.2f} / "
                     f"{100 * _mean(dp):.2f} ({mx('default'):.1f} / {mx('paper'):.1f}) | "
                     f"{_triple(v, 'corner_error_m', 100, '.1f')} | {_triple(v, 'iou_3d')} | {_triple(v, 'iou_2d')} | "
                     f"{_mean([r['views'][0]['on']['iou_2d'] for r in rs]):.3f} |")
        allv = [x for r in ob for x in _later(r)]
        L.append(f"| **mean** | {100 * _mean([r['pointing_m'] for r in ob]):.2f} | "
                 f"{100 * _mean([np.mean(r['dimension_error_by_method_m']['default']) for r in ob]):.2f} / "
                 f"{100 * _mean([np.mean(r['dimension_error_by_method_m']['paper']) for r in ob]):.2f} | "
                 f"{_triple(allv, 'corner_error_m', 100, '.1f')} | {_triple(allv, 'iou_3d')} | {_triple(allv, 'iou_2d')} | "
                 f"{_mean([r['views'][0]['on']['iou_2d'] for r in ob]):.3f} |")
        L.append("")
    masks = [x["on"]["mask_iou"] for r in runs for x in r["views"]
             if x["on"].get("mask_iou") is not None and x["on"].get("shown", 0.0) >= 0.5]
    if masks:
        L += [f"Instance masks against the renderer's true pixels, every saved view that shows at least half of "
              f"its object ({len(masks)} views): mask IoU median {np.median(masks):.3f}, min {np.min(masks):.3f} "
              f"(target: median ≥ 0.85).", ""]
    L += _fused_table([r for r in runs if r.get("fused")])
    L.append(f"Paper: pointing < {PAPER['pointing_m'] * 100:g} cm (Table 3), dimension error < "
             f"{PAPER['dimension_m'] * 100:g} cm (Fig. 8), SLAM {PAPER['slam_x_m'] * 100:g} / "
             f"{PAPER['slam_z_m'] * 100:g} cm, {PAPER['slam_yaw_deg']:g} deg (Fig. 10).")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one workspace seed only")
    ap.add_argument("--short", action="store_true", help="a 10-minute subset: 2 seeds, SLAM 2x, 3 objects")
    ap.add_argument("--skip-done", action="store_true", help="skip runs already in OUT/runs.jsonl")
    ap.add_argument("--scale", type=float, default=0.5, help="camera.resolution_scale of every run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="accuracy-out", help="folder for the sessions and runs.jsonl")
    ap.add_argument("--report", help="only print tables from this runs.jsonl")
    ap.add_argument("--doc", help="also write the tables as markdown to this file")
    ap.add_argument("--check-off", action="store_true", help="also run seed 0 with refine = false")
    ap.add_argument("--sweeps", help="only these sweep runs, e.g. 'slam 2x,depth 2x' ('' for none)")
    ap.add_argument("--object-seeds", help="only these object runs: 'SEEDS' for all, or 'name:0,1;name:0'")
    ap.add_argument("--remeasure", metavar="OUT_JSONL",
                    help="with --report: measure the saved sessions again and write the runs here ('-': nowhere)")
    ap.add_argument("--rerefine", metavar="DIR",
                    help="with --remeasure: first refine every default session's views again with the current "
                         "code, in a copy under DIR (the saved sessions are not touched)")
    args = ap.parse_args(argv)
    if args.report:
        results = [json.loads(line) for line in pathlib.Path(args.report).read_text().splitlines() if line]
        if args.remeasure:   # the same sessions measured again with the current code (no demo runs)
            import logging
            logging.disable(logging.WARNING)
            with cf.ProcessPoolExecutor(args.workers) as pool:
                if args.rerefine:
                    results = list(pool.map(_rerefine, [(r, args.rerefine) for r in results]))
                else:
                    results = list(pool.map(_remeasure, results))
            if args.remeasure != "-":
                pathlib.Path(args.remeasure).write_text("".join(json.dumps(r) + "\n" for r in results))
    else:
        out = pathlib.Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        only: dict = {}
        if args.sweeps is not None:
            only["sweeps"] = [x.strip() for x in args.sweeps.split(",") if x.strip()]
        if args.object_seeds is not None:   # e.g. "tea_pack:0,1;humidifier:0" or "0" for every object
            spec_seeds: dict[str, list[int]] = {}
            for part in args.object_seeds.split(";"):
                name, _, seeds = part.rpartition(":")
                for n in ([name] if name else PAPER_OBJECTS):
                    spec_seeds[n] = [int(x) for x in seeds.split(",")]
            only["object_seeds"] = spec_seeds
        jobs = [(s, True) for s in plan(args.quick, args.scale, args.short, only)]
        done = []
        if args.skip_done and (out / "runs.jsonl").exists():
            done = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines() if line]
            jobs = [(s, r) for s, r in jobs if not any(d["spec"] == s and d["refine"] == r for d in done)]
        if args.check_off:
            jobs.append((jobs[0][0], False))
        results = []
        with cf.ProcessPoolExecutor(args.workers) as pool, open(out / "runs.jsonl", "a") as log:
            futs = {pool.submit(one_run, s, str(out), r): (s, r) for s, r in jobs}
            for f in cf.as_completed(futs):
                s, r = futs[f]
                try:
                    res = f.result()
                except Exception as e:  # noqa: BLE001 - report and go on
                    print(f"run failed: {s['scene']} {s['overrides'].get('person', {}).get('target', '')} "
                          f"{s['method']} {s['sweep']} seed {s['seed']}: {e}", flush=True)
                    continue
                results.append(res)
                log.write(json.dumps(res) + "\n")  # noqa
                log.flush()
                print(f"done {s['scene']} {s.get('overrides', {}).get('person', {}).get('target', '')} "
                      f"{s['method']} {s['sweep']} seed {s['seed']} refine={r} in {res['wall_s']:.0f} s", flush=True)
        results = done + results
    text = tables(results)
    print(text)
    if args.doc:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
        head = (f"Measured {datetime.date.today()} on {platform.node() or 'host'} ({os.cpu_count()} cores, "
                f"{platform.processor() or platform.machine()}), commit {commit}; camera.resolution_scale "
                f"{results[0]['spec']['overrides']['camera'].get('resolution_scale', 1) if results else '?'}.\n\n")
        doc = pathlib.Path(args.doc)
        body = head + text + "\n"
        old = doc.read_text() if doc.exists() else ""
        if BEGIN in old and END in old:   # keep the prose around the generated tables
            body = old[:old.index(BEGIN) + len(BEGIN)] + "\n" + body + old[old.index(END):]
        doc.write_text(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
