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
labels on disk after the final refit and the relabel). The table compares coverage with circle per scene;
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


def table(out: pathlib.Path) -> str:
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines() if line]
    lines = ["| scene | plan | runs | stops in an obstacle (truth) | goals refused | side faces covered | "
             "mean side face seen | views | metres driven | turned | scan time (sim) | 2D IoU median, scan / on disk |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    ratios = []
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
                f"{_mean(rs, 'driven_m'):.2f} m | {_mean(rs, 'turned_deg'):.0f} deg | {_mean(rs, 'scan_s'):.1f} s | "
                f"{_mean(rs, 'iou_2d_median'):.3f} / {_mean(rs, 'iou_2d_disk_median'):.3f} |")
        cov, cir = by_plan["coverage"], by_plan["circle"]
        if cov and cir:
            ratios.append(f"{scene}: coverage drives {_mean(cov, 'driven_m') / _mean(cir, 'driven_m'):.2f}x the "
                          f"circle's metres, covers {sum(r['sides_covered'] for r in cov)} vs "
                          f"{sum(r['sides_covered'] for r in cir)} side faces, 2D IoU "
                          f"{_mean(cov, 'iou_2d_median') - _mean(cir, 'iou_2d_median'):+.3f} (scan) / "
                          f"{_mean(cov, 'iou_2d_disk_median') - _mean(cir, 'iou_2d_disk_median'):+.3f} (on disk)")
    return "\n".join(lines) + "\n\n" + "\n".join(f"- {r}" for r in ratios) + "\n"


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
    if args.doc is not None:
        write_doc(args.doc, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
