"""A room of objects: `labelbot demo` on room_objects over several seeds, measured per object.

    python benchmarks/room.py --out room-runs                  # seeds 0 1 2, in sequence (~2 min each)
    python benchmarks/room.py --out room-runs --seeds 0 1 2 3 --noise-free
    python benchmarks/room.py --report room-runs --doc docs/accuracy.md   # the table from saved runs
    python benchmarks/room.py --out room-known --then-scan-known --doc docs/accuracy.md
    python benchmarks/room.py --out room-cov --then-scan-known --plan coverage     # both scans on the floor grid

Each run teaches the scene's targets one after another (the storage bin, then the cabinet from the
last scan stop) with the paper's noise (pointing, depth, SLAM) unless --noise-free; every known
object is labeled in every view it is seen in. Per object, over the views that show at least 30 %
of it (the renderer's unoccluded share of its in-image pixels times the share of its true 2D box
inside the image): dimension error, camera-frame corner error and 2D IoU; the 2D IoU median of the
views that show at least half of it is held against the target 0.9. Occlusion: the labels'
depth-based visible_fraction against the renderer's truth (mean absolute error, target <= 0.1), and
the objects labeled in a view where the renderer sees none of them (target: none). Instance masks:
each saved mask against the renderer's true pixels of the object, the IoU median over the views that
show at least half of it held against 0.85.

With --then-scan-known the person, once both are taught, asks for a scan of the known objects (right
thumb up and the left fist, in idle): the robot plans its stops around them ([scan] known_count per
object) and labels what it sees in a new session. Its own table: views, the scan's simulated time
(from leaving idle to done) and views per simulated minute, and per object the 2D IoU of that
session's views.

Exit codes: 0 measured (targets met or not: the table says), 1 a run failed, 2 bad arguments.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

BEGIN, END = "<!-- tables: benchmarks/room.py --doc -->", "<!-- end of room tables -->"
SHOWN_MIN, HALF, IOU_TARGET, VIS_MAE_TARGET, MASK_IOU_TARGET = 0.3, 0.5, 0.9, 0.1, 0.85


def shown(view: dict) -> float:
    return (view.get("true_visibility") or 0.0) * (1.0 - (view.get("true_truncation") or 0.0))


def run_seeds(out: pathlib.Path, seeds: list[int], noise: bool, then_scan_known: bool = False,
              plan: str = "list") -> None:
    from labelbot.service.demo.run import run_demo
    for seed in seeds:
        folder = out / f"seed{seed}"
        if (folder / "report.json").is_file():
            print(f"seed {seed}: already measured in {folder}", flush=True)
            continue
        overrides: dict = {} if noise else {"noise": False}
        if then_scan_known:
            overrides["person"] = {"then_scan_known": True}
        result = run_demo("room_objects", seed=seed, out_dir=folder, overrides=overrides or None, progress=None,
                          max_sim_s=900, plan=plan, teach="corners")
        print(f"seed {seed}: {result.views} views, {result.wall_s:.0f} s wall", flush=True)
        if then_scan_known:
            _save_known_scan(folder, result)


def _save_known_scan(folder: pathlib.Path, result) -> None:
    """scan_known.json: the scan of known objects of one run (its session, views, simulated and wall time)."""
    from labelbot.service.dataset.session import load_session
    session = load_session(result.session_dir)
    if session.taught is not None:
        raise RuntimeError(f"{folder}: the last session {session.path.name} is no scan of known objects")
    events = result.events
    last_idle = max(i for i, e in enumerate(events) if e["state"] == "idle")
    start, end = events[last_idle + 1], events[-1]
    (folder / "scan_known.json").write_text(json.dumps({
        "session": session.path.name, "views": len(session.views), "objects": [o.id for o in session.objects],
        "sim_s": round(end["sim_s"] - start["sim_s"], 2), "wall_s": round(end["wall_s"] - start["wall_s"], 2)}))


def table(out: pathlib.Path) -> str:
    runs = sorted(out.glob("seed*/report.json"))
    if not runs:
        raise FileNotFoundError(f"no seed*/report.json under {out}")
    per: dict[str, dict[str, list]] = {}
    hidden = 0
    for path in runs:
        rep = json.loads(path.read_text())
        hidden += len(rep.get("hidden_labeled") or [])
        info = path.parent / "scan_known.json"     # that session has its own table below
        skip = json.loads(info.read_text())["session"] if info.is_file() else None
        for o in rep.get("scan_labels", rep)["objects"]:     # the scan's labels, as these tables measure
            d = per.setdefault(o["true_name"], {"dim": [], "corner": [], "iou": [], "iou_half": [], "vis": [],
                                                "mask_half": [], "views": 0, "views_all": 0})
            d["dim"].append(float(np.abs(o["dimension_error_m"]).max()))
            for v in o["views"]:
                if v.get("session") == skip:
                    continue
                d["views_all"] += 1
                if v.get("visible_fraction") is not None and v.get("true_visibility") is not None:
                    d["vis"].append(abs(v["visible_fraction"] - v["true_visibility"]))
                if shown(v) >= SHOWN_MIN:
                    d["views"] += 1
                    d["corner"].append(v["corner_error_m"])
                    d["iou"].append(v["iou_2d"])
                if shown(v) >= HALF:
                    d["iou_half"].append(v["iou_2d"])
                    if v.get("mask_iou") is not None:
                        d["mask_half"].append(v["mask_iou"])
    lines = [f"{len(runs)} runs ({', '.join(p.parent.name for p in runs)}), room_objects at half resolution; "
             f"objects labeled where the renderer sees none of them: {hidden}", "",
             "| object | views ≥ 30 % shown (all labeled) | max dimension error, mean over runs | corner error mean / median | "
             "2D IoU median (≥ 30 %) | 2D IoU median (≥ 50 %) | visibility MAE | meets IoU ≥ 0.9 | "
             "mask IoU median / min (≥ 50 %) | meets mask IoU ≥ 0.85 |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in per.items():
        med_half = float(np.median(d["iou_half"])) if d["iou_half"] else float("nan")
        mask = (f"{np.median(d['mask_half']):.3f} / {np.min(d['mask_half']):.3f} ({len(d['mask_half'])} views)"
                if d["mask_half"] else "n/a")
        mask_ok = "yes" if d["mask_half"] and np.median(d["mask_half"]) >= MASK_IOU_TARGET else "no"
        lines.append(
            f"| {name} | {d['views']} ({d['views_all']}) | {np.mean(d['dim']) * 100:.1f} cm | "
            f"{np.mean(d['corner']) * 100:.1f} / {np.median(d['corner']) * 100:.1f} cm | "
            f"{np.median(d['iou']):.3f} | {med_half:.3f} | {np.mean(d['vis']):.3f} | "
            f"{'yes' if med_half >= IOU_TARGET else 'no'} | {mask} | {mask_ok} |")
    known = known_scan_table(runs)
    return "\n".join(lines) + "\n" + (f"\n{known}" if known else "")


def _median(xs: list) -> str:
    return f"{np.median(xs):.3f}" if xs else "n/a"


def known_scan_table(runs: list[pathlib.Path]) -> str:
    """The scans of known objects of the runs that have one (scan_known.json), or ""."""
    rows, per = [], {}
    for path in runs:
        info_path = path.parent / "scan_known.json"
        if not info_path.is_file():
            continue
        info = json.loads(info_path.read_text())
        rep = json.loads(path.read_text())
        rows.append(f"| {path.parent.name} | {', '.join(info['objects'])} | {info['views']} | {info['sim_s']:.1f} s | "
                    f"{info['views'] / (info['sim_s'] / 60.0):.1f} | {info['wall_s']:.0f} s |")
        for o in rep.get("scan_labels", rep)["objects"]:     # the scan's labels, as these tables measure
            d = per.setdefault(o["true_name"], {"iou": [], "iou_half": [], "views": 0})
            for v in o["views"]:
                if v.get("session") != info["session"]:
                    continue
                d["views"] += 1
                if shown(v) >= SHOWN_MIN:
                    d["iou"].append(v["iou_2d"])
                if shown(v) >= HALF:
                    d["iou_half"].append(v["iou_2d"])
    if not rows:
        return ""
    lines = ["Scan of the known objects (thumb up in idle, after both were taught), per run:", "",
             "| run | objects known | views | scan, simulated | views per simulated minute | wall |",
             "|---|---|---|---|---|---|", *rows, "",
             "| object | views labeled in these scans | 2D IoU median (≥ 30 % shown) | 2D IoU median (≥ 50 %) | "
             "2D IoU min (≥ 50 %) |", "|---|---|---|---|---|"]
    for name, d in per.items():
        if d["views"]:
            low = f"{min(d['iou_half']):.3f}" if d["iou_half"] else "n/a"
            lines.append(f"| {name} | {d['views']} | {_median(d['iou'])} | {_median(d['iou_half'])} | {low} |")
    return "\n".join(lines) + "\n"


def write_doc(doc: pathlib.Path, text: str) -> None:
    body = doc.read_text()
    block = f"{BEGIN}\n{text}{END}"
    if BEGIN in body and END in body:
        body = body[:body.index(BEGIN)] + block + body[body.index(END) + len(END):]
    else:
        body = body.rstrip("\n") + "\n\n" + block + "\n"
    doc.write_text(body)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=pathlib.Path, help="folder for the runs (one seedN/ each)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--noise-free", action="store_true", help="no pointing, depth or SLAM noise")
    ap.add_argument("--then-scan-known", action="store_true",
                    help="after teaching, the person asks for a scan of the known objects (its own table)")
    ap.add_argument("--plan", choices=("list", "coverage", "circle"), default="list",
                    help="the scans' [scan] plan: list (the scene's stops; the scan of known objects on circles "
                         "clear of the known footprints, as measured before issue 29) or coverage (both planned "
                         "on the floor grid)")
    ap.add_argument("--report", type=pathlib.Path, help="only print the table of the runs in this folder")
    ap.add_argument("--doc", type=pathlib.Path, help="also write the table into this markdown file")
    args = ap.parse_args(argv)
    if (args.out is None) == (args.report is None):
        print("room.py: give --out FOLDER (run and measure) or --report FOLDER (measure saved runs)", file=sys.stderr)
        return 2
    folder = args.out or args.report
    try:
        if args.out is not None:
            run_seeds(folder, args.seeds, not args.noise_free, args.then_scan_known, args.plan)
        text = table(folder)
    except Exception as exc:  # noqa: BLE001 - one line for the user, the exit code says which
        print(f"room.py: {exc}", file=sys.stderr)
        return 1
    print(text, end="")
    if args.doc is not None:
        write_doc(args.doc, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
