"""Depth registered to colour on the CPU (drivers/registration.py) on the real Kinect recording, against the
obvious alternative through the SDK in the same run: a loop over every depth pixel calling the SDK's own
per-point calibration (k4a_calibration_2d_to_3d, then 3d_to_2d into the colour image, a z-buffer in Python).

Run (the Kinect's environment: pyk4a-bundle needs NumPy 1):
    .venv-kinect/bin/python benchmarks/k4a_registration.py [--repeat 10] [--every 1]
Pinned input: tests/data/azure_kinect_recording/recording.mkv (640x576 NFOV depth, 1280x720 colour). Prints the
one-off set-up (the ray table), ms per frame (median of the repeats, wall and CPU), the SDK loop's time for the
same frame (``--every N``: every N-th depth pixel, its time scaled up by the pixels it skipped) and the ratio,
and how the two images agree.
"""
from __future__ import annotations

import argparse
import pathlib
import statistics
import time

import numpy as np
import pyk4a

from labelbot.drivers.k4a_sdk import COLOR_SIZES, DEPTH_SIZES, DepthToColor

RECORDING = pathlib.Path(__file__).resolve().parents[1] / "tests" / "data" / "azure_kinect_recording" / "recording.mkv"


def sdk_loop(calibration, depth: np.ndarray, every: int) -> tuple[np.ndarray, float, int]:
    """The SDK's per-point registration of every ``every``-th valid depth pixel: image, seconds, pixels done."""
    CT = pyk4a.CalibrationType
    out = np.zeros((720, 1280), np.uint16)
    vs, us = np.nonzero(depth)
    vs, us = vs[::every], us[::every]
    t0 = time.perf_counter()
    for v, u in zip(vs, us):
        try:
            p = calibration.convert_2d_to_3d((float(u), float(v)), float(depth[v, u]), CT.DEPTH, CT.COLOR)
            uc, vc = calibration.convert_3d_to_2d(p, CT.COLOR, CT.COLOR)
        except ValueError:
            continue
        iu, iv = int(round(uc)), int(round(vc))
        if 0 <= iu < 1280 and 0 <= iv < 720 and (out[iv, iu] == 0 or p[2] < out[iv, iu]):
            out[iv, iu] = int(round(p[2]))
    return out, time.perf_counter() - t0, len(vs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--every", type=int, default=1, help="the SDK loop takes every N-th depth pixel (default: all)")
    args = ap.parse_args()
    playback = pyk4a.PyK4APlayback(RECORDING)
    playback.open()
    capture = playback.get_next_capture()
    depth = np.asarray(capture.depth)
    conf = playback.configuration
    sizes = COLOR_SIZES[conf["color_resolution"].name], DEPTH_SIZES[conf["depth_mode"].name]
    t0, c0 = time.perf_counter(), time.process_time()
    registration = DepthToColor(pyk4a, playback.calibration, "cpu", *sizes).cpu()
    setup_s, setup_cpu = time.perf_counter() - t0, time.process_time() - c0
    ours = registration.register(depth)
    walls, cpus = [], []
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        registration.register(depth)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    sdk, sdk_s, n = sdk_loop(playback.calibration, depth, args.every)
    sdk_full_s = sdk_s * np.count_nonzero(depth) / max(n, 1)
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    both = (ours > 0) & (sdk > 0)
    agree = np.mean(np.abs(ours[both].astype(float) - sdk[both]) <= 0.01 * sdk[both])
    print(f"input: {RECORDING.name}, depth {depth.shape[1]}x{depth.shape[0]} ({np.count_nonzero(depth)} valid), "
          f"colour {sizes[0][0]}x{sizes[0][1]}")
    print(f"set-up (ray table, once per calibration): {setup_s * 1000:.0f} ms wall, {setup_cpu * 1000:.0f} ms CPU")
    print(f"CPU registration: {wall * 1000:.1f} ms/frame wall, {cpu * 1000:.1f} ms CPU (median of {args.repeat}; "
          f"{1 / wall:.1f} frames/s); {np.count_nonzero(ours)} colour pixels with depth")
    print(f"the SDK's per-point calibration in a loop: {sdk_full_s * 1000:.0f} ms/frame ({n} pixels in "
          f"{sdk_s:.2f} s); ratio ours/SDK loop {wall / sdk_full_s:.4f} ({sdk_full_s / wall:.0f}x faster)")
    print(f"agreement where both have depth: {agree * 100:.2f} % within 1 % ({np.count_nonzero(both)} pixels; "
          f"the loop writes one pixel per depth pixel, ours the patch it covers)")


if __name__ == "__main__":
    main()
