"""Time one saved view at Azure Kinect 720p: labeling, each file, and our PLY writer vs open3d's.

Run: python benchmarks/save_view.py [--width 1280 --height 720 --repeat 3]
Prints seconds per stage (median of the repeats). Not part of the tests.
"""
from __future__ import annotations

import argparse
import pathlib
import statistics
import tempfile
import time

import numpy as np

from labelbot.drivers.types import CameraIntrinsics, RGBDFrame
from labelbot.service.cuboid import Cuboid
from labelbot.service.dataset import SessionWriter
from labelbot.service.labeling import LabeledObject, label_view
from labelbot.service.ply import write_ply
from labelbot.service.transforms import make_T


def synthetic_frame(width: int, height: int) -> tuple[RGBDFrame, list[LabeledObject]]:
    """A wall 2.5 m away with a 0.6 m box 1.7 m in front of the camera (camera = world here)."""
    f = 0.9 * width
    intr = CameraIntrinsics.from_pinhole(width, height, f, f, (width - 1) / 2, (height - 1) / 2)
    rng = np.random.default_rng(0)
    depth = np.full((height, width), 2500, dtype=np.uint16) + rng.integers(0, 8, (height, width), dtype=np.uint16)
    box_px = (slice(height // 3, 2 * height // 3), slice(width // 3, 2 * width // 3))
    depth[box_px] = 1700
    color = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    cub = Cuboid(np.array([0.6, 0.6, 0.5]), make_T(np.eye(3), [0.0, 0.0, 1.9]), "default")
    obj = LabeledObject("box", "box", "me", "lab", cub, "default", {}, np.eye(4))
    return RGBDFrame(0, color, depth, intr), [obj]


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    import open3d as o3d

    frame, objects = synthetic_frame(args.width, args.height)
    T = np.eye(4)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        labels = label_view(objects, frame, T)
        n = labels.scene_points_m.shape[0]
        print(f"{args.width}x{args.height}: {n} scene points, {labels.objects[0].points_in_box} in the box")
        print(f"label_view            {median_time(lambda: label_view(objects, frame, T), args.repeat):.3f} s")

        pts, cols = labels.scene_points_m, labels.scene_colors
        ours = median_time(lambda: write_ply(tmp / "ours.ply", pts, cols), args.repeat)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
        cloud.colors = o3d.utility.Vector3dVector(cols.astype(np.float64) / 255.0)
        theirs = median_time(lambda: o3d.io.write_point_cloud(str(tmp / "o3d.ply"), cloud), args.repeat)
        print(f"write_ply (ours)      {ours:.3f} s  ({(tmp / 'ours.ply').stat().st_size / 1e6:.1f} MB, with fsync)")
        print(f"open3d write (binary) {theirs:.3f} s  ({(tmp / 'o3d.ply').stat().st_size / 1e6:.1f} MB, no fsync,"
              f" points already converted)")

        stages: dict[str, list[float]] = {}
        with SessionWriter(tmp / "data", frame.intrinsics, objects, session_id="bench") as writer:
            for _ in range(args.repeat):
                writer.write_view(frame, T)
                for k, v in writer.last_timings.items():
                    stages.setdefault(k, []).append(v)
        for k, v in stages.items():
            print(f"write_view {k:<12} {statistics.median(v):.3f} s")


if __name__ == "__main__":
    main()
