"""The scan's plan, measured: coverage (the next-best view on the floor grid) against the circle, same scenes.

    python benchmarks/scan_plan.py --out scan-plan-runs --limit 2      # the next 2 runs not yet measured
    python benchmarks/scan_plan.py --out scan-plan-runs                # all of them (2-3 min each)
    python benchmarks/scan_plan.py --report scan-plan-runs --doc docs/scan-plan.md

Each run is one `labelbot demo` (the real service over zenoh against the simulator, the paper's pointing,
depth and SLAM noise) on one scene, seed and ``[scan] plan``; its row is appended to ``runs.jsonl`` in the
output folder as soon as it is measured, so the benchmark resumes where it stopped (run it in chunks with
``--limit``). Scenes: room_objects (two objects taught one after the other, the cabinet from where the
scene brings the robot), paper_workspace (the paper's 2.2 x 2.7 m workspace) and furniture_room (a coffee
table and an armchair between the robot and the case, a side table beside it, a bookshelf behind it). Plans:
coverage (the default) and circle (``[scan] count`` 7 stops on a circle of ``radius_m`` 1.2 m, the shipped
defaults; ``--circle-count``, ``--circle-radius`` to change them).

Per run, from the demo's report (``report.json`` ``scan``, service/demo/scan_report.py) over the sessions
that teach an object: stops planned inside an obstacle of the simulator's true room (the robot's footprint,
``robot.radius_m``, touching an object or a wall; target 0), goals the base refused, side faces covered (>=
90 % of the face seen at <= 60 deg from its normal, from the views' true camera poses, every object's true box
an occluder), views, metres driven and degrees turned during the scans, scan time (simulated), and the labels'
2D IoU (median over the taught objects' views that show at least half of them: the scan's labels, and the
labels on disk after the final refit and the relabel); from each run's folder (``drives.json`` there): the
plan's stops as a straight tour from the labeling spot (metres planned: the circle's as if the base had taken
every goal), and for coverage the drive's lower bound and the shortest drive found on the true room from the
labeling spot (``nbv.drive_bounds``). ``--stops`` prints each run halt by halt: the leg's metres and what it
added. The table compares coverage with circle per scene;
the target: the same or better coverage with <= 0.6x the distance driven and no worse labels.

Exit codes: 0 measured (targets met or not: the table says), 1 a run failed, 2 bad arguments.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys
import time

import numpy as np

SCENES = ("room_objects", "paper_workspace", "furniture_room")
PLANS = ("coverage", "circle")
HALF = 0.5
BEGIN, END = "<!-- tables: benchmarks/scan_plan.py --doc -->", "<!-- end of scan plan tables -->"


def _shown(v: dict) -> float:
    return (v.get("true_visibility") or 0.0) * (1.0 - (v.get("true_truncation") or 0.0))


def measure(report: dict, targets: list[str]) -> dict:
    """One run's row from its report.json."""
    scan = report.get("scan") or {}
    teaching = [s for s in scan.get("sessions") or [] if s.get("coverage_true")]
    iou, iou_disk = [], []
    disk = {(v["session"], v["id"]): v["iou_2d"][1] for o in (report.get("relabel") or {}).get("objects", [])
            for v in o["views"]}
    for o in report.get("objects") or []:
        if o["true_name"] not in targets:
            continue
        for v in o["views"]:
            if _shown(v) >= HALF:
                iou.append(v["iou_2d"])
                if (v.get("session"), v["id"]) in disk:
                    iou_disk.append(disk[(v.get("session"), v["id"])])
    return {"stops": sum(s["stops"] for s in teaching),
            "stops_in_obstacle": sum(len(s["stops_in_obstacle"]) for s in teaching),
            "goals_refused": sum(len(s["goals_refused"]) for s in teaching),
            "sides_covered": sum(s["sides_covered_true"] for s in teaching),
            "sides": sum(s["sides_true"] for s in teaching),
            "face_share_mean": float(np.mean([f for s in teaching for t in s["coverage_true"].values()
                                               for k, f in t["faces"].items() if k != "+z"] or [np.nan])),
            "views": sum(s["views"] or 0 for s in teaching),
            "driven_m": scan.get("driven_m"), "turned_deg": scan.get("turned_deg"), "scan_s": scan.get("scan_s"),
            "iou_2d_median": float(np.median(iou)) if iou else None, "iou_2d_views": len(iou),
            "iou_2d_disk_median": float(np.median(iou_disk)) if iou_disk else None,
            "notes": [s.get("plan_note") for s in teaching if s.get("plan_note")]}


def _true_boxes(truth: dict) -> list:
    from labelbot.service.planning.faces import Box
    return [Box(o["name"], np.asarray(o["dimensions_m"], float), np.asarray(o["T_world_object"], float))
            for o in truth["objects"]]


def _room_grid(scene: str, boxes: list):
    """The simulator's true room as the planner's grid: free floor, the walls, the floor objects (each as high
    as its box, set by the planner from the boxes given as known)."""
    from labelbot.drivers.sim.navigation import room_map
    from labelbot.drivers.sim.scene import Scene
    from labelbot.service.planning.grid import FloorGrid, merge_published
    occ = room_map(Scene.load(scene))
    x0, y0, _ = occ.origin_xy_yaw
    empty = FloorGrid.empty((x0, y0), (x0 + occ.width * occ.resolution_m, y0 + occ.height * occ.resolution_m),
                            occ.resolution_m)
    return merge_published(empty, occ)


def session_drives(folder: pathlib.Path, scene: str) -> list[dict]:
    """Per teaching session of a run: where its labeling view was taken (true pose), each halt's leg (straight
    metres from the view before, true poses) and the faces it added (scan.json), the plan's stops as a tour
    from the labeling spot (straight lines, as if the base had driven to every one: the circle's planned
    metres), and for a coverage run the drive's lower bound and the shortest drive found on the true room
    (nbv.drive_bounds from the labeling spot, with what its view saw). Cached in the run's folder."""
    cache = folder / "drives.json"
    if cache.is_file():
        return json.loads(cache.read_text())
    from labelbot.service.dataset.session import load_session
    from labelbot.service.planning.faces import CameraModel, face_samples, visible
    from labelbot.service.planning.nbv import CoverageSettings, drive_bounds
    report = json.loads((folder / "report.json").read_text())
    truth = json.loads((folder / "sim_truth.json").read_text())
    boxes = _true_boxes(truth)
    grid = None
    out = []
    for sess in (report.get("scan") or {}).get("sessions") or []:
        if not sess.get("coverage_true"):
            continue
        scan = json.loads((folder / sess["session"] / "scan.json").read_text())
        views = [np.asarray(v["T_world_camera"], float) for v in truth["views"] if v["session"] == sess["session"]]
        if not views:
            continue
        xy = [v[:2, 3] for v in views]
        added = {v["stop"]: v["added"] for v in (scan.get("coverage") or {}).get("views") or []}
        halts = [{"stop": k, "leg_m": round(float(np.linalg.norm(xy[k] - xy[k - 1])), 3) if k else 0.0,
                  "added": added.get(k, {})} for k in range(len(xy))]
        stops = [np.asarray(st[:2], float) for st in scan.get("stops") or []]
        tour = [xy[0], *stops]
        planned = float(sum(np.linalg.norm(b - a) for a, b in zip(tour, tour[1:])))
        row = {"session": sess["session"], "plan": sess["plan"], "halts": halts, "planned_m": round(planned, 3)}
        if sess["plan"] == "coverage":
            names = [t["true_name"] for t in sess["coverage_true"].values()]
            targets = [b for b in boxes if b.id in names]
            grid = _room_grid(scene, boxes) if grid is None else grid
            intr = load_session(folder / sess["session"]).camera
            K = np.array([[intr.fx, 0, intr.cx], [0, intr.fy, intr.cy], [0, 0, 1]])
            s = CoverageSettings()
            cam = CameraModel.from_pose(views[0], K, intr.width, intr.height, 0.5, s.max_distance_m + 0.3)
            samples = face_samples(targets, s.sample_spacing_m)
            seen = visible(cam, views[:1][0][None], samples, boxes, max_incidence_deg=s.max_incidence_deg).any(axis=0)
            robot = (float(views[0][0, 3]), float(views[0][1, 3]), float(np.arctan2(views[0][1, 2], views[0][0, 2])))
            b = drive_bounds(targets, boxes, grid, robot, cam, s, seen=seen, samples=samples)
            row.update({"lower_m": round(b.lower_m, 3), "best_m": round(b.best_m, 3), "best_stops": b.best_stops,
                        "open_faces": b.open_faces})
        out.append(row)
    cache.write_text(json.dumps(out, indent=1))
    return out


def done_keys(jsonl: pathlib.Path) -> set[tuple[str, int, str]]:
    if not jsonl.is_file():
        return set()
    return {(r["scene"], r["seed"], r["plan"]) for r in map(json.loads, jsonl.read_text().splitlines()) if r}


def run(out: pathlib.Path, scenes: list[str], seeds: list[int], plans: list[str], limit: int | None,
        circle: tuple[int, float]) -> None:
    from labelbot.drivers.sim.scene import Scene
    from labelbot.service.demo.run import run_demo
    out.mkdir(parents=True, exist_ok=True)
    jsonl = out / "runs.jsonl"
    done = done_keys(jsonl)
    todo = [(sc, seed, plan) for sc in scenes for seed in seeds for plan in plans if (sc, seed, plan) not in done]
    for scene, seed, plan in todo[:limit]:
        folder = out / f"{scene}-{plan}-seed{seed}"
        if folder.exists():
            shutil.rmtree(folder)            # a run that stopped before its row was written
        config = {"scan": {"count": circle[0], "radius_m": circle[1]}} if plan == "circle" else None
        t0 = time.monotonic()
        result = run_demo(scene, seed=seed, out_dir=folder, plan=plan, progress=None, max_sim_s=900, config=config)
        targets = list(Scene.load(scene).person.targets)
        row = {"scene": scene, "seed": seed, "plan": plan, "wall_s": round(time.monotonic() - t0, 1),
               **measure(result.report, targets)}
        with jsonl.open("a") as f:
            f.write(json.dumps(row) + "\n")
        print(f"{scene} {plan} seed {seed}: {row['sides_covered']}/{row['sides']} sides, {row['views']} views, "
              f"{row['driven_m']} m, {row['goals_refused']} refused, {row['stops_in_obstacle']} in obstacles, "
              f"2D IoU {row['iou_2d_median']}, {row['wall_s']:.0f} s wall", flush=True)


def _mean(rows: list[dict], key: str) -> float:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(vals)) if vals else float("nan")


def _drives(out: pathlib.Path, rows: list[dict]) -> None:
    """Adds to each row its sessions' drives (:func:`session_drives`), where its run's folder is kept."""
    for r in rows:
        folder = out / f"{r['scene']}-{r['plan']}-seed{r['seed']}"
        if "drives" not in r and (folder / "report.json").is_file():
            r["drives"] = session_drives(folder, r["scene"])


def _sum_drives(r: dict, key: str) -> float | None:
    vals = [d[key] for d in r.get("drives") or [] if d.get(key) is not None]
    return float(sum(vals)) if vals and len(vals) == len(r.get("drives") or []) else None


def table(out: pathlib.Path) -> str:
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines() if line]
    _drives(out, rows)
    for r in rows:
        for key in ("planned_m", "lower_m", "best_m"):
            r[key] = _sum_drives(r, key)
    lines = ["| scene | plan | runs | stops in an obstacle (truth) | goals refused | side faces covered | "
             "mean side face seen | views | metres driven | metres planned | turned | scan time (sim) | "
             "2D IoU median, scan / on disk |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    ratios, bounds = [], []
    for scene in SCENES:
        by_plan = {p: [r for r in rows if r["scene"] == scene and r["plan"] == p] for p in (*PLANS, "list")}
        for plan, rs in by_plan.items():
            if not rs:
                continue
            lines.append(
                f"| {scene} | {plan} | {len(rs)} (seeds {', '.join(str(r['seed']) for r in rs)}) | "
                f"{sum(r['stops_in_obstacle'] for r in rs)} of {sum(r['stops'] for r in rs)} | "
                f"{sum(r['goals_refused'] for r in rs)} | {sum(r['sides_covered'] for r in rs)} of "
                f"{sum(r['sides'] for r in rs)} | {_mean(rs, 'face_share_mean'):.2f} | {_mean(rs, 'views'):.1f} | "
                f"{_mean(rs, 'driven_m'):.2f} m | {_mean(rs, 'planned_m'):.2f} m | {_mean(rs, 'turned_deg'):.0f} deg | "
                f"{_mean(rs, 'scan_s'):.1f} s | "
                f"{_mean(rs, 'iou_2d_median'):.3f} / {_mean(rs, 'iou_2d_disk_median'):.3f} |")
        cov, cir = by_plan["coverage"], by_plan["circle"]
        if cov and cir:
            ratios.append(f"{scene}: coverage drives {_mean(cov, 'driven_m') / _mean(cir, 'driven_m'):.2f}x the "
                          f"circle's metres ({_mean(cov, 'driven_m') / _mean(cir, 'planned_m'):.2f}x its planned "
                          f"metres), covers {sum(r['sides_covered'] for r in cov)} vs "
                          f"{sum(r['sides_covered'] for r in cir)} side faces, 2D IoU "
                          f"{_mean(cov, 'iou_2d_median') - _mean(cir, 'iou_2d_median'):+.3f} (scan) / "
                          f"{_mean(cov, 'iou_2d_disk_median') - _mean(cir, 'iou_2d_disk_median'):+.3f} (on disk)")
            per_seed = ", ".join(f"{r['lower_m']:.2f} / {r['best_m']:.2f} / {r['driven_m']:.2f}" for r in cov
                                 if r.get("lower_m") is not None and r.get("best_m") is not None)
            bounds.append(f"| {scene} | {0.6 * _mean(cir, 'driven_m'):.2f} m | {_mean(cov, 'lower_m'):.2f} m | "
                          f"{_mean(cov, 'best_m'):.2f} m | {_mean(cov, 'driven_m'):.2f} m | {per_seed} |")
    text = "\n".join(lines) + "\n\n" + "\n".join(f"- {r}" for r in ratios) + "\n"
    if bounds:
        text += ("\nThe coverage runs' drive against what the true room allows, from each run's labeling spot "
                 "(nbv.drive_bounds on the simulator's room and boxes, with what the labeling view saw): a lower "
                 "bound no plan beats, and the shortest drive the whole-set search finds; means over the seeds, "
                 "then per seed lower / best found / driven.\n\n"
                 "| scene | 0.6x the circle's metres driven | lower bound | shortest found | coverage drove | "
                 "per seed (m) |\n|---|---|---|---|---|---|\n" + "\n".join(bounds) + "\n")
    return text


def stops_text(out: pathlib.Path) -> str:
    """Per run and teaching session, halt by halt: the leg to it (straight, true poses) and what it added."""
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines() if line]
    _drives(out, rows)
    lines = []
    for r in rows:
        for d in r.get("drives") or []:
            bound = f", lower bound {d['lower_m']:.2f} m, shortest found {d['best_m']:.2f} m" if "lower_m" in d else ""
            lines.append(f"{r['scene']} {r['plan']} seed {r['seed']} {d['session']}: planned {d['planned_m']:.2f} m"
                         f"{bound}")
            for h in d["halts"]:
                added = ", ".join(f"{k} +{v:.2f}" for k, v in h["added"].items()) or "nothing"
                lines.append(f"  stop {h['stop']}: {h['leg_m']:.2f} m, added {added}")
    return "\n".join(lines) + "\n"


def write_doc(doc: pathlib.Path, text: str) -> None:
    body = doc.read_text() if doc.is_file() else ""
    block = f"{BEGIN}\n{text}{END}"
    if BEGIN in body and END in body:
        body = body[:body.index(BEGIN)] + block + body[body.index(END) + len(END):]
    else:
        body = body.rstrip("\n") + "\n\n" + block + "\n"
    doc.write_text(body)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--out", type=pathlib.Path, help="folder of the runs (runs.jsonl and one folder per run)")
    ap.add_argument("--report", type=pathlib.Path, help="only print the table of the runs in this folder")
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--plans", nargs="+", default=list(PLANS), choices=(*PLANS, "list"))
    ap.add_argument("--limit", type=int, help="measure at most this many runs, then stop (resume later)")
    ap.add_argument("--circle-count", type=int, default=7)
    ap.add_argument("--circle-radius", type=float, default=1.2)
    ap.add_argument("--doc", type=pathlib.Path, help="also write the table into this markdown file")
    ap.add_argument("--stops", action="store_true", help="also print each run's halts: leg metres, faces added")
    args = ap.parse_args(argv)
    if (args.out is None) == (args.report is None):
        print("scan_plan.py: give --out FOLDER (run and measure) or --report FOLDER", file=sys.stderr)
        return 2
    folder = args.out or args.report
    try:
        if args.out is not None:
            run(folder, args.scenes, args.seeds, args.plans, args.limit, (args.circle_count, args.circle_radius))
        text = table(folder)
    except Exception as exc:  # noqa: BLE001 - one line for the user, the exit code says which
        print(f"scan_plan.py: {exc}", file=sys.stderr)
        return 1
    print(text, end="")
    if args.stops:
        print("\n" + stops_text(folder), end="")
    if args.doc is not None:
        write_doc(args.doc, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
