"""Continuous capture against halts-only: labeled views per minute of scan and their 2D IoU.

    python benchmarks/capture.py                                  # paper_workspace, seeds 0 1, half resolution
    python benchmarks/capture.py --scenes paper_workspace room_objects --seeds 0 1 2 --jobs 2
    python benchmarks/capture.py --full-resolution
    python benchmarks/capture.py --seeds 2 --runs b.jsonl; python benchmarks/capture.py --report a.jsonl b.jsonl
    python benchmarks/capture.py --blur                          # the simulator's motion blur by speed

Each run is one full `labelbot demo` session (the real service over zenoh, lockstep simulation) with
``[scan] capture = "halts"`` or ``"continuous"``, on the same scene and seed. Per run:

* per taught object (one per session; room_objects teaches two): its session's scan time, the
  simulated seconds in the dialog's scan and save states (from the labeling spot's halt to done),
  and its labeled views, the views *of that session* in which *that object* has a 2D box (a
  known object labeled in the same views, or the object in a later session's views, is not
  counted); views per minute = labeled views / scan time, summed over the taught objects;
* 2D IoU of the taught object's box against the truth (median and mean over its labeled views);
* moving frames: considered, taken, rejected for blur, motion, pose uncertainty or out of view
  (summed over the sessions' scan.json).

Before 2026-12-15 (later) the script counted the views of the first object over every session
against the scan time of all sessions (``labeled_first``, ``scan_s`` in a run's JSON line); for a
scene teaching one object the two measures are the same.

The table compares the modes per scene (runs pooled over the seeds) and gives the ratio of
views per minute and the difference of the median 2D IoU.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import pathlib
import subprocess
import sys
import tempfile

import numpy as np


def one_run(scene: str, seed: int, mode: str, out: pathlib.Path, half: bool, scan: dict | None = None) -> dict:
    from labelbot.service.demo.run import PHASES, run_demo
    overrides = {"camera": {"resolution_scale": 0.5}} if half else None
    r = run_demo(scene, plan="list", seed=seed, out_dir=out, overrides=overrides, progress=None,
                 config={"scan": {**(scan or {}), "capture": mode}}, max_sim_s=1800,
                 stall_s=600, teach="corners")   # a halt waits for the moving views still being written: on a loaded machine long
    sessions = [pathlib.Path(s) for s in r.report.get("sessions", [r.report["session"]])]
    scan_times = session_scan_s(r.events, r.sim_s, PHASES)
    if len(scan_times) != len(sessions):
        raise RuntimeError(f"{len(sessions)} sessions but {len(scan_times)} scans in the dialog's events")
    taught = []
    frames: dict[str, int] = {}
    for folder, scan_s in zip(sessions, scan_times):
        index = json.loads((folder / "dataset.json").read_text())
        obj = next(o for o in r.report.get("scan_labels", r.report)["objects"] if o["true_name"] == index["taught"])
        views = [v for v in obj["views"] if v["session"] == folder.name and v["box_2d_px"] is not None]
        moving = {v["id"] for v in index["views"] if "capture" in v}
        taught.append({"object": index["taught"], "scan_s": scan_s, "labeled": len(views),
                       "labeled_moving": sum(v["id"] in moving for v in views),
                       "iou_2d": [v["iou_2d"] for v in views]})
        for k, n in (json.loads((folder / "scan.json").read_text()).get("moving_frames") or {}).items():
            frames[k] = frames.get(k, 0) + n
    first = [v for v in r.report.get("scan_labels", r.report)["objects"][0]["views"] if v["box_2d_px"] is not None]
    return {"scene": scene, "seed": seed, "mode": mode, "scan_config": scan or {}, "views": r.views,
            "taught": taught, "labeled": sum(t["labeled"] for t in taught),
            "scan_s_taught": round(sum(t["scan_s"] for t in taught), 2),
            "iou_2d": [x for t in taught for x in t["iou_2d"]],
            "labeled_first": len(first), "iou_2d_first": [v["iou_2d"] for v in first],
            "scan_s": r.phases.get("scan", {}).get("sim_s"),
            "moving_frames": frames or None, "wall_s": round(r.wall_s, 1)}


def session_scan_s(events: list[dict], end_sim_s: float, phases: dict[str, str]) -> list[float]:
    """Simulated seconds of each scan (a run of the dialog's scan-phase states), in order."""
    out: list[float] = []
    start = None
    for e in events + [{"state": "done", "sim_s": end_sim_s}]:
        scanning = phases.get(e["state"]) == "scan"
        if scanning and start is None:
            start = e["sim_s"]
        elif not scanning and start is not None:
            out.append(round(e["sim_s"] - start, 2))
            start = None
    return out


def table(runs: list[dict]) -> str:
    lines = ["| scene | capture | runs | labeled views | scan time (s) | views / min | 2D IoU median | 2D IoU mean "
             "| moving frames: taken / blur / motion / pose / out of view / hidden |",
             "|---|---|---|---|---|---|---|---|---|"]
    summary: dict[tuple[str, str], dict] = {}
    for scene in dict.fromkeys(r["scene"] for r in runs):
        for mode in ("halts", "continuous"):
            rs = [r for r in runs if r["scene"] == scene and r["mode"] == mode]
            if not rs:
                continue
            n = sum(r["labeled"] for r in rs)
            t = sum(r.get("scan_s_taught", r["scan_s"]) for r in rs)
            iou = np.concatenate([r["iou_2d"] for r in rs]) if n else np.zeros(0)
            vpm = n / (t / 60.0)
            summary[(scene, mode)] = {"vpm": vpm, "median": float(np.median(iou)), "mean": float(np.mean(iou))}
            mf = [r["moving_frames"] for r in rs if r["moving_frames"]]
            moving = " / ".join(str(sum(m.get(k, 0) for m in mf)) for k in
                                ("taken", "rejected_blur", "rejected_motion", "rejected_pose",
                                 "rejected_out_of_view", "rejected_hidden")) if mf else "-"
            lines.append(f"| {scene} | {mode} | {len(rs)} | {n} | {t:.1f} | {vpm:.2f} | {np.median(iou):.3f} "
                         f"| {np.mean(iou):.3f} | {moving} |")
    lines.append("")
    for scene in dict.fromkeys(r["scene"] for r in runs):
        h, c = summary.get((scene, "halts")), summary.get((scene, "continuous"))
        if h and c:
            lines.append(f"{scene}: continuous / halts views per minute {c['vpm'] / h['vpm']:.2f}x; "
                         f"2D IoU median {c['median'] - h['median']:+.3f}, mean {c['mean'] - h['mean']:+.3f}")
    return "\n".join(lines)


def view_rows(out: pathlib.Path) -> list[dict]:
    """Every labeled view of each taught object in its own session, in one demo's output folder, with
    what may explain its 2D IoU: moving or at a halt, the label's truncation and visibility, the
    SLAM error of its pose, and whether the true box touches the image's edge."""
    report = json.loads((out / "report.json").read_text())
    rows = []
    for folder in map(pathlib.Path, report.get("sessions", [report["session"]])):
        index = json.loads((folder / "dataset.json").read_text())
        width, height = index["camera"]["width"], index["camera"]["height"]
        moving = {v["id"] for v in index["views"] if "capture" in v}
        obj = next(o for o in report.get("scan_labels", report)["objects"] if o["true_name"] == index["taught"])
        for v in obj["views"]:
            if v["session"] != folder.name or v["box_2d_px"] is None:
                continue
            b = v["true_box_2d_px"]
            edge = (b is None or min(b[0], b[1], width - 1 - b[2], height - 1 - b[3]) <= 1.0)
            rows.append({"object": index["taught"], "moving": v["id"] in moving, "iou_2d": v["iou_2d"],
                         "truncation": v["truncation"], "visibility": v["visibility"],
                         "slam_error_m": v["slam_error_m"], "at_edge": bool(edge)})
    return rows


def views_table(outs: list[pathlib.Path]) -> str:
    """The labeled views of the taught objects of these demo folders, grouped by what may explain their IoU."""
    rows = [r for out in outs for r in view_rows(out)]
    groups = [("all", lambda r: True), ("visibility >= 0.8", lambda r: r["visibility"] >= 0.8),
              ("visibility < 0.8", lambda r: r["visibility"] < 0.8),
              ("truncation 0", lambda r: r["truncation"] == 0), ("truncation > 0", lambda r: r["truncation"] > 0),
              ("true box touches the image edge", lambda r: r["at_edge"]),
              ("true box clear of the edge", lambda r: not r["at_edge"]),
              ("SLAM error < 5 cm", lambda r: r["slam_error_m"] < 0.05),
              ("SLAM error >= 5 cm", lambda r: r["slam_error_m"] >= 0.05)]
    lines = ["| views | group | n | 2D IoU median | mean | lowest | SLAM error median (cm) |",
             "|---|---|---|---|---|---|---|"]
    for kind, is_moving in (("halt", False), ("moving", True)):
        for name, keep in groups:
            group = [r for r in rows if r["moving"] == is_moving and keep(r)]
            if group:
                iou = np.array([r["iou_2d"] for r in group])
                slam = 100 * np.median([r["slam_error_m"] for r in group])
                lines.append(f"| {kind} | {name} | {iou.size} | {np.median(iou):.3f} | {iou.mean():.3f} "
                             f"| {iou.min():.3f} | {slam:.1f} |")
    return "\n".join(lines)


def in_view_table(scene: str, speeds: list[tuple[float, float]]) -> str:
    """How much of the base's moving time each taught object is in view (true camera poses; the
    capture policy's in-view rule), turning and driving, when the base drives the scene's stops one
    session after another as the demo does (every 0.05 s of simulated time)."""
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld
    from labelbot.service.config.sections import ScanConfig
    from labelbot.service.core.capture import in_view
    from labelbot.wire.types import BaseGoal
    sc = Scene.load(scene, {"camera": {"resolution_scale": 0.5}})
    objects = {o.name: o for o in sc.object_truths()}
    lines = [f"{scene}: | base limits | taught object | turning (s) | in view | driving (s) | in view |",
             "|---|---|---|---|---|---|"]
    for lin, ang in speeds:
        w = SimWorld(sc, 0)
        t = 0.0
        for name in sc.person.targets:
            o = objects[name]
            T_wo, dims = np.asarray(o.T_world_object, float), np.asarray(o.dimensions_m, float)
            count = {"turn": [0, 0], "drive": [0, 0]}
            for i, (x, y, yaw) in enumerate(sc.robot.stops):
                w.send_goal(BaseGoal(i + 1, x, y, float(np.radians(yaw)), max_speed_mps=lin,
                                     max_yaw_rate_radps=float(np.radians(ang))), t)
                end = w.base._motion_end_s
                for ts in np.arange(t, end, 0.05):
                    v, a = w.base.velocity(ts)
                    kind = "drive" if abs(v) > 1e-3 else "turn" if abs(a) > 1e-3 else None
                    if kind is not None:
                        count[kind][0] += 1
                        count[kind][1] += in_view(w.T_world_camera_true(ts), sc.camera.intrinsics, T_wo, dims,
                                                  ScanConfig().capture_max_truncation)
                t = end + 1.0
            (tn, ti), (dn, di) = count["turn"], count["drive"]
            lines.append(f"| {lin:g} m/s, {ang:g} deg/s | {name} | {tn * 0.05:.1f} | {ti / max(tn, 1):.0%} "
                         f"| {dn * 0.05:.1f} | {di / max(dn, 1):.0%} |")
    return "\n".join(lines)


def blur_table(scene: str, half: bool) -> str:
    """The simulator's motion blur: image motion over the exposure and sharpness (capture.sharpness)
    of a frame rendered while the base turns or drives at a set speed, over the same frame standing."""
    from labelbot.drivers.sim.geometry import inv_T
    from labelbot.drivers.sim.render import exposure_flow_px
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld
    from labelbot.service.core.capture import sharpness
    from labelbot.wire.types import BaseGoal
    overrides = {"camera": {"resolution_scale": 0.5}} if half else {}
    sc = Scene.load(scene, overrides)
    lines = [f"{scene}, exposure {sc.camera.exposure_s * 1000:.0f} ms, {sc.camera.intrinsics.width}x"
             f"{sc.camera.intrinsics.height}", "| motion | image motion over the exposure (px) | sharpness / standing |",
             "|---|---|---|"]
    x, y, yaw = SimWorld(sc, 0).base.pose(0.0)
    for kind, speed in (("turn", 15.0), ("turn", 30.0), ("turn", 60.0), ("drive", 0.10), ("drive", 0.22),
                        ("drive", 0.30)):
        w = SimWorld(sc, 0)
        lim = {"max_speed_mps": speed} if kind == "drive" else {"max_yaw_rate_radps": float(np.radians(speed))}
        goal = (BaseGoal(1, x + 2 * np.cos(yaw), y + 2 * np.sin(yaw), yaw, **lim) if kind == "drive"
                else BaseGoal(1, x, y, yaw + 1.5, **lim))
        w.send_goal(goal, 0.0)
        t = 1.5                                          # past the acceleration at these speeds
        lin, ang = w.base.velocity(t)
        frame = w.render(t)
        T = w.T_world_camera_true(t)
        e = sc.camera.exposure_s
        ends = [inv_T(w.T_world_camera_true(t + d)) @ T for d in (-e / 2, e / 2)]
        du, dv = exposure_flow_px(frame.depth_mm, frame.intrinsics.K, *ends)
        sharp = w.renderer.render(T, stamp_ns=frame.stamp_ns, seq=frame.seq, person=w.person.mesh(t),
                                  body=w.person.body())
        unit = "m/s" if kind == "drive" else "deg/s"
        lines.append(f"| {kind} {speed:g} {unit} (base at {abs(lin):.2f} m/s, {np.degrees(abs(ang)):.0f} deg/s) "
                     f"| {np.hypot(du, dv):.1f} | {sharpness(frame.color_rgb) / sharpness(sharp.color_rgb):.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["paper_workspace"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--modes", nargs="+", default=["halts", "continuous"], choices=["halts", "continuous"])
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time (each is a process)")
    ap.add_argument("--full-resolution", action="store_true", help="1280x720 (default: half, 640x360)")
    ap.add_argument("--runs", type=pathlib.Path, help="also write every run as a JSON line here")
    ap.add_argument("--report", nargs="+", type=pathlib.Path, metavar="RUNS",
                    help="only the table, from runs saved with --runs (pooled)")
    ap.add_argument("--blur", action="store_true", help="only the simulator's motion blur table")
    ap.add_argument("--views", nargs="+", type=pathlib.Path, metavar="DEMO_OUT",
                    help="only the taught objects' labeled views of these demo folders, grouped by cause")
    ap.add_argument("--in-view", action="store_true",
                    help="only the share of the moving time each taught object is in view (capture limits, "
                         "then the base's own)")
    ap.add_argument("--scan", action="append", default=[], metavar="KEY=JSON",
                    help="another [scan] key for the runs, e.g. capture_min_sharpness=0")
    ap.add_argument("--one", nargs=4, metavar=("SCENE", "SEED", "MODE", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    half = not args.full_resolution
    scan_keys = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.scan)}
    if args.one:
        scene, seed, mode, out = args.one
        print(json.dumps(one_run(scene, int(seed), mode, pathlib.Path(out), half, scan_keys)))
        return 0
    if args.report:
        runs = [json.loads(line) for f in args.report for line in f.read_text().splitlines() if line.strip()]
        print(table(runs))
        return 0
    if args.blur:
        for scene in args.scenes:
            print(blur_table(scene, half))
        return 0
    if args.views:
        print(views_table(args.views))
        return 0
    if args.in_view:
        from labelbot.service.config.sections import ScanConfig
        scan = ScanConfig()
        for scene in args.scenes:
            print(in_view_table(scene, [(0.15, scan.capture_yaw_rate_degps),
                                        (scan.capture_speed_mps, scan.capture_yaw_rate_degps)]))
        return 0
    work = pathlib.Path(tempfile.mkdtemp(prefix="capture-bench-"))
    plan = [(s, seed, m) for s in args.scenes for seed in args.seeds for m in args.modes]
    print(f"demo folders under {work} (for --views)", flush=True)

    def run(item) -> dict:
        scene, seed, mode = item
        cmd = [sys.executable, __file__, "--one", scene, str(seed), mode, str(work / f"{scene}-{seed}-{mode}")]
        if not half:
            cmd.insert(2, "--full-resolution")
        for kv in args.scan:
            cmd[2:2] = ["--scan", kv]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"{scene} seed {seed} {mode}: {done.stderr.strip().splitlines()[-1:]}")
        r = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"  {scene} seed {seed} {mode}: {r['labeled']} labeled views in {r['scan_s_taught']:.1f} s of scan "
              f"({r['wall_s']:.0f} s wall)", flush=True)
        return r

    with cf.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        runs = list(pool.map(run, plan))
    if args.runs:
        args.runs.write_text("".join(json.dumps(r) + "\n" for r in runs))
    print(f"{'half' if half else 'full'} resolution, seeds {' '.join(map(str, args.seeds))}")
    print(table(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
