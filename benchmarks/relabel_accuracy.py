"""Relabel accuracy: `labelbot demo` sessions relabeled from the simulated corrected trajectory.

    python benchmarks/relabel_accuracy.py                      # paper_workspace, seeds 0 1 2 (~10 min)
    python benchmarks/relabel_accuracy.py --seeds 0 --scene tiny
    python benchmarks/relabel_accuracy.py --refine           # refinement on, in the scan and the relabel

Each run is one full session of the real service over zenoh with the paper's SLAM error and
refinement off (`[geometry] refine = false`): the labels then carry the SLAM error of the view and
of the labeling spot. After the scan the simulator publishes its corrected trajectory (the true one
with the residual error of the scene's `[slam] corrected_sigma_m` / `corrected_sigma_yaw_deg`), the
service relabels the session in the background, and the demo's report compares every view's 2D IoU
and camera-frame corner error before and after against the simulator's truth. Printed: one table row
per seed (medians over the views after the labeling spot) and the median over all of them.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile
import time

import numpy as np


def run(scene: str, seed: int, out: pathlib.Path, scale: float, refine: bool = False) -> dict:
    from labelbot.service.demo.run import run_demo
    t0 = time.monotonic()
    result = run_demo(scene, plan="list", seed=seed, out_dir=out, progress=None, max_sim_s=600,
                      overrides={"camera": {"resolution_scale": scale}}, config={"geometry": {"refine": refine}},
                      teach="corners")
    section = result.report["relabel"]
    views = [v for o in section["objects"][:1] for v in o["views"] if v["id"] != "000001"]
    return {"scene": scene, "seed": seed, "views": len(views), "wall_s": round(time.monotonic() - t0, 1),
            "iou_2d": [[v["iou_2d"][0], v["iou_2d"][1]] for v in views],
            "corner_m": [[v["corner_error_m"][0], v["corner_error_m"][1]] for v in views],
            "pose_m": [[v["slam_error_m"][0], v["slam_error_m"][1]] for v in views]}


def _med(rows: list, k: int, i: int) -> float:
    return float(np.median([r[i] for r in rows[k]]))


def table(runs: list[dict]) -> str:
    lines = ["| seed | views | camera pose err cm | 2D IoU median | corner err cm median |",
             "|---|---|---|---|---|"]
    every: dict[str, list] = {"iou_2d": [], "corner_m": [], "pose_m": []}
    for r in runs:
        for key in every:
            every[key] += r[key]
        lines.append(f"| {r['seed']} | {r['views']} | {_med(r, 'pose_m', 0) * 100:.1f} → {_med(r, 'pose_m', 1) * 100:.1f}"
                     f" | {_med(r, 'iou_2d', 0):.3f} → {_med(r, 'iou_2d', 1):.3f}"
                     f" | {_med(r, 'corner_m', 0) * 100:.1f} → {_med(r, 'corner_m', 1) * 100:.1f} |")
    lines.append(f"| **all** | {len(every['iou_2d'])} | {_med(every, 'pose_m', 0) * 100:.1f} → "
                 f"{_med(every, 'pose_m', 1) * 100:.1f} | {_med(every, 'iou_2d', 0):.3f} → {_med(every, 'iou_2d', 1):.3f}"
                 f" | {_med(every, 'corner_m', 0) * 100:.1f} → {_med(every, 'corner_m', 1) * 100:.1f} |")
    worst = min(v[1] for v in every["iou_2d"])
    lines.append(f"\nlowest relabeled 2D IoU of a view: {worst:.3f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="paper_workspace")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--scale", type=float, default=0.5, help="camera.resolution_scale (default 0.5)")
    ap.add_argument("--refine", action="store_true", help="with per-view refinement (scan and relabel)")
    ap.add_argument("--out", help="keep the runs here (default: a temp folder)")
    ap.add_argument("--jsonl", help="append each run's figures to this file")
    args = ap.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        root = pathlib.Path(args.out or tmp)
        for seed in args.seeds:
            r = run(args.scene, seed, root / f"{args.scene}-{seed}", args.scale, args.refine)
            runs.append(r)
            print(f"seed {seed}: {r['views']} views, {r['wall_s']} s", file=sys.stderr)
            if args.jsonl:
                with open(args.jsonl, "a", encoding="utf-8") as f:
                    f.write(json.dumps(r) + "\n")
    print(f"{args.scene}, camera.resolution_scale {args.scale}, refine {'on' if args.refine else 'off'}, "
          f"seeds {' '.join(map(str, args.seeds))}; "
          "before → after the relabel")
    print(table(runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
