"""Where does the fingertip touch? Per-axis pointing error of the fingertip 3D estimators.

The simulated person points at each feature point of each object (the finger is a capsule of
radius ~8.5 mm whose tip sphere touches the point); the renderer gives the RGB-D frame and the
person the hand landmarks a tracker would report. For every held pointing frame the estimators
of labelbot.service.geometry.fingertip are compared with the true contact point (camera frame).
No service, no zenoh: only the geometry, so every point of every object is cheap to measure.

    python benchmarks/pointing.py [--seeds 0 1 2] [--scenes paper_workspace paper_objects tiny]
                                  [--frames 5] [--half] [--json]
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld
from labelbot.service.geometry.fingertip import CONTACT_METHODS, finger_point
from labelbot.wire.spatial import apply_T, invert_T
from labelbot.wire.types import POINT_NAMES


def targets(scene_name: str) -> list[str]:
    """The objects a person teaches in the scene: the paper's eight in paper_objects (the table
    and cart are furniture), else the scene's target."""
    if scene_name == "paper_objects":
        sys.path.insert(0, str(pathlib.Path(__file__).parent))
        from accuracy import PAPER_OBJECTS  # the list the accuracy benchmark uses
        return list(PAPER_OBJECTS)
    return [Scene.load(scene_name).person.target]


def measure(scene_name: str, target: str, seed: int, frames: int, half: bool) -> dict[str, list[np.ndarray]]:
    overrides: dict = {"person": {"target": target}}
    if half:
        overrides["camera"] = {"resolution_scale": 0.5}
    world = SimWorld(Scene.load(scene_name, overrides), seed)
    spec = world.scene.person
    fps = world.scene.camera.fps
    errors: dict[str, list[np.ndarray]] = {m: [] for m in CONTACT_METHODS}
    t = 1.0
    for name in POINT_NAMES:
        world.set_dialog_state(name, t)
        t_hold = t + spec.move_s + spec.settle_s
        for k in range(frames):
            tk = t_hold + k / fps
            frame = world.render(tk)
            hands = world.hands(tk)
            right = next((h for h in hands.hands if h.handedness == "right"), None)
            contact = world.person.contact_world
            if right is None or contact is None:
                continue
            T_cw = invert_T(world.T_world_camera_true(tk))
            truth = apply_T(T_cw, contact)
            for method in CONTACT_METHODS:
                p = finger_point(frame.depth_mm, right.landmarks_px, right.world_m, frame.intrinsics,
                                 contact=method)
                if p.point_m is not None:
                    errors[method].append(np.asarray(p.point_m) - truth)
        t = t_hold + frames / fps + 0.5
    return errors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--scenes", nargs="+", default=["paper_workspace", "paper_objects", "tiny"])
    ap.add_argument("--frames", type=int, default=5, help="held frames measured per point (default 5)")
    ap.add_argument("--half", action="store_true", help="half resolution (640x360)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    total: dict[str, list[np.ndarray]] = {m: [] for m in CONTACT_METHODS}
    for scene in args.scenes:
        for target in targets(scene):
            for seed in args.seeds:
                errs = measure(scene, target, seed, args.frames, args.half)
                for m, e in errs.items():
                    total[m].extend(e)
                rows.append({"scene": scene, "target": target, "seed": seed,
                             **{m: np.abs(np.array(e)).mean(axis=0).round(4).tolist() if e else None
                                for m, e in errs.items()}})
                print(f"{scene:<16} {target:<14} seed {seed}: " + "  ".join(
                    f"{m} {np.abs(np.array(e)).mean(axis=0).round(4) * 100} cm" for m, e in errs.items() if e),
                    file=sys.stderr, flush=True)
    summary = {}
    for m, e in total.items():
        a = np.array(e)
        summary[m] = {"n": int(len(a)), "mean_abs_xyz_cm": (np.abs(a).mean(axis=0) * 100).round(2).tolist(),
                      "bias_xyz_cm": (a.mean(axis=0) * 100).round(2).tolist(),
                      "mean_distance_cm": round(float(np.linalg.norm(a, axis=1).mean() * 100), 2)}
    if args.json:
        print(json.dumps({"rows": rows, "summary": summary}, indent=1))
    else:
        print("method          n   mean |x| |y| |z| (cm)   bias x y z (cm)      distance (cm)")
        for m, s in summary.items():
            print(f"{m:<12} {s['n']:>4}   {s['mean_abs_xyz_cm']}   {s['bias_xyz_cm']}   {s['mean_distance_cm']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
