"""Save at a halt: the full view set (raw PNG, preview JPEG, depth PNG, ~1M-point scene PLY, one PLY per
object, labels) for one and for five objects, each stage next to its obvious alternative, same run.

Run: python benchmarks/save_view.py [--repeat 5]
Pinned input: a synthetic 1280x720 frame (a wall 2.5 m away, seeded colour noise on a smooth gradient,
a 0.6 m box in front), 921,600 scene points. Prints ms per stage (median of the repeats), before
(serial PNG writes) and after (PNGs encoded on two threads while the PLYs are written), and the
instance masks (`[dataset] masks`: off, depth, grabcut; the `masks` stage, while the PNGs encode).
"""
from __future__ import annotations

import argparse
import pathlib
import statistics
import tempfile
import time

import numpy as np

from labelbot.service.dataset.instances import view_instances
from labelbot.service.dataset.labeling import LabeledObject, label_view
from labelbot.service.dataset.ply import write_ply
from labelbot.service.dataset.session import SessionWriter
from labelbot.service.geometry.cloud import crop_mask
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.wire.spatial import make_T
from labelbot.wire.types import CameraIntrinsics, RGBDFrame


def synthetic_frame(width: int, height: int, n_objects: int) -> tuple[RGBDFrame, list[LabeledObject]]:
    """A wall 2.5 m away with ``n_objects`` boxes 1.7 m in front of the camera (camera = world here).

    Colour is a smooth gradient plus a little seeded noise (compresses like a camera image,
    unlike pure noise); depth has +-4 mm of noise.
    """
    f = 0.9 * width
    intr = CameraIntrinsics.from_pinhole(width, height, f, f, (width - 1) / 2, (height - 1) / 2)
    rng = np.random.default_rng(0)
    depth = np.full((height, width), 2500, dtype=np.uint16) + rng.integers(0, 8, (height, width), dtype=np.uint16)
    box_px = (slice(height // 3, 2 * height // 3), slice(width // 3, 2 * width // 3))
    depth[box_px] = 1700
    v, u = np.mgrid[0:height, 0:width]
    base = np.stack([u * 200 // width, v * 200 // height, (u + v) * 100 // (width + height)], axis=2)
    color = (base + rng.integers(0, 24, (height, width, 3))).astype(np.uint8)
    objects = []
    for i in range(n_objects):
        x = -0.8 + 0.4 * i if n_objects > 1 else 0.0
        cub = Cuboid(np.array([0.35, 0.35, 0.5]), make_T(np.eye(3), [x, 0.0, 1.9]), "default")
        objects.append(LabeledObject(f"box{i}", f"box {i}", "me", "lab", cub, "default", {}, np.eye(4)))
    return RGBDFrame(0, color, depth, intr), objects


def upright_scene(frame: RGBDFrame, n_objects: int) -> tuple[RGBDFrame, list[LabeledObject]]:
    """The frame with ``n_objects`` upright boxes (height along the image's up) 1.9 m in front of the
    camera: each box's camera-facing side in the depth image and painted a flat colour with seeded
    noise, what the instance masks segment (the boxes of :func:`synthetic_frame` face the camera
    with their bottom, which the masks leave out as the floor)."""
    intr = frame.intrinsics
    depth, color = frame.depth_mm.copy(), frame.color_rgb.copy()
    rng = np.random.default_rng(1)
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])   # object z (up) = camera -y
    dims = np.array([0.35, 0.35, 0.5])
    objects = []
    for k in range(n_objects):
        x = -0.8 + 0.4 * k if n_objects > 1 else 0.0
        cub = Cuboid(dims, make_T(R, [x, 0.0, 1.9]), "default")
        objects.append(LabeledObject(f"box{k}", f"box {k}", "me", "lab", cub, "default", {}, np.eye(4)))
        z = 1.9 - dims[1] / 2
        u0, u1 = (intr.fx * (x + s * dims[0] / 2) / z + intr.cx for s in (-1, 1))
        v0, v1 = (intr.fy * (s * dims[2] / 2) / z + intr.cy for s in (-1, 1))
        region = (slice(max(0, int(np.ceil(v0))), int(np.floor(v1)) + 1),
                  slice(max(0, int(np.ceil(u0))), int(np.floor(u1)) + 1))
        depth[region] = int(round(z * 1000))
        tint = np.array([200, 60 + 30 * k, 40], np.int32)
        color[region] = np.clip(tint + rng.integers(0, 24, color[region].shape), 0, 255).astype(np.uint8)
    return RGBDFrame(frame.stamp_ns, color, depth, intr), objects


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench(n_objects: int, width: int, height: int, repeat: int, tmp: pathlib.Path) -> None:
    import cv2
    import open3d as o3d

    frame, objects = synthetic_frame(width, height, n_objects)
    T = np.eye(4)
    labels = label_view(objects, frame, T)
    boxed, upright = upright_scene(frame, n_objects)
    boxed_labels = label_view(upright, boxed, T)
    pts, cols = labels.scene_points_m, labels.scene_colors
    ms = lambda fn: 1e3 * median_time(fn, repeat)   # noqa: E731
    print(f"\n{n_objects} object(s): {pts.shape[0]} scene points, "
          f"{sum(o.points_in_box for o in labels.objects)} in the boxes")
    print(f"  label_view (cloud + crops + visibility)   {ms(lambda: label_view(objects, frame, T)):7.1f} ms")

    cpu = {}
    for method in ("depth", "grabcut"):    # the writer thread's own CPU time: robust on a loaded machine
        times = []
        for _ in range(repeat):
            t0 = time.thread_time()
            view_instances(boxed.depth_mm, boxed.color_rgb, boxed_labels, method)
            times.append(time.thread_time() - t0)
        cpu[method] = 1e3 * statistics.median(times)
    print(f"  instance masks of the upright boxes, CPU of the calling thread: depth {cpu['depth']:.0f} ms, "
          f"grabcut {cpu['grabcut']:.0f} ms")
    print("  PNG encode+write, ms (MB) by zlib level:   " + "".join(f"{f'level {k}':>16s}" for k in (0, 1, 3, 6)))
    bgr = cv2.cvtColor(frame.color_rgb, cv2.COLOR_RGB2BGR)
    for name, img in (("color", bgr), ("depth", frame.depth_mm)):
        cells = []
        for level in (0, 1, 3, 6):
            path = tmp / f"{name}{level}.png"
            t = ms(lambda: cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, level]))
            cells.append(f"{t:7.1f} ({path.stat().st_size / 1e6:4.2f})")
        print(f"    {name:38s} " + "".join(f"{c:>16s}" for c in cells))
    # CPU time of the encoding thread alone: what a save costs the robot, whatever else runs
    print("  PNG encode, CPU ms of the thread (median):  " + "".join(f"{f'level {k}':>16s}" for k in (0, 1, 3, 6)))
    for name, img in (("color", bgr), ("depth", frame.depth_mm)):
        cells = []
        for level in (0, 1, 3, 6):
            cpu = []
            for _ in range(repeat):
                t0 = time.thread_time()
                cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, level])
                cpu.append(time.thread_time() - t0)
            cells.append(f"{1e3 * statistics.median(cpu):7.1f}")
        print(f"    {name:38s} " + "".join(f"{c:>16s}" for c in cells))

    ours = ms(lambda: write_ply(tmp / "ours.ply", pts, cols))

    def o3d_write() -> None:   # what the call costs from our arrays: conversion + write
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
        cloud.colors = o3d.utility.Vector3dVector(cols.astype(np.float64) / 255.0)
        o3d.io.write_point_cloud(str(tmp / "o3d.ply"), cloud, write_ascii=False)
    theirs = ms(o3d_write)
    print(f"  scene PLY: ours {ours:.1f} ms ({(tmp / 'ours.ply').stat().st_size / 1e6:.1f} MB, fsync) vs "
          f"open3d {theirs:.1f} ms ({(tmp / 'o3d.ply').stat().st_size / 1e6:.1f} MB, no fsync)")

    def crops(backend: str) -> None:
        for o in objects:
            crop_mask(pts, o.T_world_object, o.dimensions_m, (0.03, 0.03, 0.02), backend=backend)
    print(f"  crop {n_objects} box(es): numpy {ms(lambda: crops('numpy')):.1f} ms vs open3d "
          f"{ms(lambda: crops('open3d')):.1f} ms")

    # (label, color level, depth level, 2 threads, scene cloud, masks)
    for label, level, dlevel, parallel, cloud, masks in (
            ("before: serial PNGs, level 1", 1, 1, False, "ply", "off"),
            ("PNGs on 2 threads, level 1", 1, 1, True, "ply", "off"),
            ("serial, level 0 (raw) PNGs", 0, 0, False, "ply", "off"),
            ("2 threads, level 0, scene.ply (12-14)", 0, 0, True, "ply", "off"),
            ("2 threads, level 0, cloud on demand", 0, 0, True, "on_demand", "off"),
            ("2 threads, level 1, cloud on demand", 1, 1, True, "on_demand", "off"),
            ("2 threads, color 0 depth 1, on demand", 0, 1, True, "on_demand", "off"),
            ("upright boxes in depth: masks off", 0, 1, True, "on_demand", "off"),
            ("upright boxes in depth: masks depth", 0, 1, True, "on_demand", "depth"),
            ("upright boxes in depth: masks grabcut", 0, 1, True, "on_demand", "grabcut")):
        if label.startswith("upright boxes in depth"):   # masks need the boxes' own depth points
            frame, labels, objects = boxed, boxed_labels, upright
        stages: dict[str, list[float]] = {}
        sid = f"b{n_objects}{level}{dlevel}{parallel:d}{cloud}{masks}{'u' if objects is upright else ''}"
        with SessionWriter(tmp / "data", frame.intrinsics, objects, session_id=sid) as w:
            w.png_compression, w.depth_png_compression = level, dlevel
            w.parallel, w.scene_cloud, w.masks = parallel, cloud, masks
            for _ in range(repeat):
                w.write_view(frame, T, labels)   # labels precomputed, as the runtime does
                for k, v in w.last_timings.items():
                    stages.setdefault(k, []).append(1e3 * v)
        views = [d for d in (tmp / "data" / sid / "views").iterdir() if d.is_dir()]
        mb = sum(f.stat().st_size for d in views for f in d.iterdir()) / len(views) / 1e6
        row = ", ".join(f"{k} {statistics.median(v):.0f}" for k, v in stages.items() if k != "labels")
        print(f"  write_view {label:38s} {mb:5.1f} MB/view  ms: {row}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for n in (1, 5):
            bench(n, args.width, args.height, args.repeat, pathlib.Path(tmp))


if __name__ == "__main__":
    main()
