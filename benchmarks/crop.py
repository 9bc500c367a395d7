"""Time crop_mask backends (numpy vs open3d) on a synthetic cloud: python benchmarks/crop.py [--points N]."""
from __future__ import annotations

import argparse
import time

import numpy as np

from labelbot.service.geometry.cloud import CROP_BACKENDS, crop_mask
from labelbot.wire.spatial import make_T, rot_x, rot_z


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    T = make_T(rot_z(0.7) @ rot_x(0.3), [0.2, -0.1, 1.5])
    dims = np.array([0.5, 0.3, 0.2])
    for dtype in (np.float32, np.float64):
        pts = (rng.uniform(-1, 1, (args.points, 3)) + T[:3, 3]).astype(dtype)
        for backend in CROP_BACKENDS:
            crop_mask(pts[:1000], T, dims, backend=backend)           # warm up imports
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                m = crop_mask(pts, T, dims, (0.02, 0.02, 0.0), backend=backend)
                times.append(time.perf_counter() - t0)
            print(f"{backend:7s} {np.dtype(dtype).name:8s} {args.points} points: "
                  f"best {min(times) * 1000:.1f} ms, median {np.median(times) * 1000:.1f} ms, {int(m.sum())} inside")


if __name__ == "__main__":
    main()
