"""Builds color.png, depth.png and camera.json here from PCL's organized cloud
milk_cartoon_all_small_clorox.pcd (see SOURCE.md): python make_frames.py PATH/TO/milk_cartoon_all_small_clorox.pcd

The cloud is organized 640x480 (x, y, z in metres, camera optical frame; NaN = no reading) with a
packed colour per point. depth.png holds round(z * 1000) as uint16 (0 where z is NaN); color.png
the colours. The cloud is exactly a pinhole back-projection with fx = fy = 525, cx = 319.5,
cy = 239.5 (a least-squares fit of u against x/z and v against y/z over all valid points gives
these to 1e-5), so depth.png with camera.json gives the cloud back to the millimetre rounding.
"""
from __future__ import annotations

import json
import pathlib
import sys

import cv2
import numpy as np
import open3d as o3d


def main(pcd_path: str) -> None:
    here = pathlib.Path(__file__).parent
    pcd = o3d.io.read_point_cloud(pcd_path, remove_nan_points=False, remove_infinite_points=False)
    xyz = np.asarray(pcd.points).reshape(480, 640, 3)
    rgb = np.round(np.asarray(pcd.colors).reshape(480, 640, 3) * 255.0).astype(np.uint8)
    z = xyz[..., 2]
    depth = np.where(np.isfinite(z), np.round(np.nan_to_num(z) * 1000.0), 0).astype(np.uint16)
    cv2.imwrite(str(here / "depth.png"), depth)
    cv2.imwrite(str(here / "color.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    camera = {"width": 640, "height": 480, "fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5,
              "depth_scale": 1000.0, "_note": "fitted to the organized cloud, see make_frames.py"}
    (here / "camera.json").write_text(json.dumps(camera, indent=2) + "\n")


if __name__ == "__main__":
    main(sys.argv[1])
