"""Depth registered to colour on the CPU (drivers/registration.py), against geometry the test works out itself.

The scenes are planes and boxes whose colour-camera image follows from the pinhole model by hand; the lens
case uses the simulator's own undistortion (fixed-point, drivers/sim/geometry.py), independent of the
registration's Newton solver. The same code on a real Kinect recording, against the SDK: tests/test_k4a_playback.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.drivers.registration import DepthRegistration
from labelbot.drivers.sim.geometry import undistort_normalized as sim_undistort
from labelbot.wire.spatial import make_T
from labelbot.wire.types import CameraIntrinsics, distort_normalized

DEPTH = CameraIntrinsics.from_pinhole(320, 288, 252.0, 252.0, 159.5, 143.5)
COLOR = CameraIntrinsics.from_pinhole(640, 360, 306.0, 306.0, 319.5, 179.5)
BASELINE_M = 0.032                               # the colour camera 32 mm to the depth camera's right, as on a Kinect
T_COLOR_DEPTH = make_T(np.eye(3), np.array([-BASELINE_M, 0.0, 0.0]))


def plane(z_mm: int) -> np.ndarray:
    return np.full((DEPTH.height, DEPTH.width), z_mm, np.uint16)


def colour_u(x_depth_m: float, z_m: float) -> float:
    """The colour column of a depth-camera point (x, 0, z) through the pinhole colour camera."""
    return COLOR.fx * (x_depth_m - BASELINE_M) / z_m + COLOR.cx


def test_a_plane_fills_the_colour_image_where_both_cameras_see_it_without_holes():
    reg = DepthRegistration(DEPTH, COLOR, T_COLOR_DEPTH)
    out = reg.register(plane(1500))
    assert out.shape == (COLOR.height, COLOR.width) and out.dtype == np.uint16
    # the depth camera's field of view at 1.5 m, in colour columns and rows (its image edges at +-half a pixel)
    x_lo, x_hi = [(e - DEPTH.cx) / DEPTH.fx * 1.5 for e in (-0.5, DEPTH.width - 0.5)]
    u_lo, u_hi = colour_u(x_lo, 1.5), colour_u(x_hi, 1.5)
    v_half = (DEPTH.height / 2) / DEPTH.fy * COLOR.fy
    inside = out[int(COLOR.cy - v_half) + 2:int(COLOR.cy + v_half) - 2, int(np.ceil(u_lo)) + 2:int(u_hi) - 2]
    assert inside.size > 0.5 * out.size
    assert np.all(inside == 1500)                                     # no hole, the plane's depth everywhere
    assert np.all(out[:, :max(0, int(u_lo) - 2)] == 0)                 # left of what the depth camera sees: nothing
    assert np.all(out[:, int(np.ceil(u_hi)) + 2:] == 0)


def test_the_nearest_surface_wins_and_what_only_the_colour_camera_sees_stays_empty():
    depth = plane(2000)
    depth[120:168, 140:180] = 500                                      # a box 0.5 m away in front of a wall at 2 m
    out = DepthRegistration(DEPTH, COLOR, T_COLOR_DEPTH).register(depth)
    # the box's own columns in colour, by hand: its depth pixels' edges at 0.5 m
    x0, x1 = [(e - DEPTH.cx) / DEPTH.fx * 0.5 for e in (139.5, 179.5)]
    u0, u1 = colour_u(x0, 0.5), colour_u(x1, 0.5)
    v = int(COLOR.cy - ((143.5 - 144) / DEPTH.fy) * COLOR.fy)          # a row through the box's middle
    row = out[v]
    assert np.all(row[int(np.ceil(u0)) + 1:int(u1)] == 500)
    # the wall the box hides from the depth camera but not from the colour camera (it sits 32 mm to the right)
    # lies right of the box: the depth camera's ray past the box's right edge meets the wall at x1 * 4
    shadow_end = colour_u(x1 * 2000 / 500, 2.0)
    assert np.all(row[int(u1) + 2:int(shadow_end) - 1] == 0) and shadow_end - u1 > 10
    assert np.all(row[int(shadow_end) + 2:int(shadow_end) + 40] == 2000)
    assert np.all(row[int(u0) - 40:int(u0) - 2] == 2000)               # the wall left of the box


def test_through_distorted_lenses_each_depth_pixel_lands_where_an_independent_projection_puts_it():
    """Kinect-like rational distortion on both cameras and a small rotation: every 7th depth pixel of a
    slanted plane is moved by the test's own computation (the simulator's fixed-point undistortion, a
    projection written out here) and the registered image holds its depth there within 1 %."""
    d_depth = np.array([0.55, -0.02, 2e-5, -7e-5, -0.0027, 0.89, 0.086, -0.014])
    d_color = np.array([0.33, -2.49, -1.6e-4, -1.3e-4, 1.45, 0.21, -2.30, 1.38])
    depth_intr = CameraIntrinsics(DEPTH.width, DEPTH.height, DEPTH.K, d_depth)
    color_intr = CameraIntrinsics(COLOR.width, COLOR.height, COLOR.K, d_color)
    a = np.radians(5.0)
    R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), np.sin(a)], [0.0, -np.sin(a), np.cos(a)]])
    T = make_T(R, np.array([-0.032, -0.002, 0.004]))
    v, u = np.mgrid[0:DEPTH.height, 0:DEPTH.width]
    depth = (1200 + 2.0 * u).astype(np.uint16)                          # a plane receding to the right
    out = DepthRegistration(depth_intr, color_intr, T).register(depth)
    uu, vv = u[::7, ::7].ravel().astype(float), v[::7, ::7].ravel().astype(float)
    z = depth[::7, ::7].ravel().astype(float) / 1000.0
    xyd = np.stack([(uu - DEPTH.cx) / DEPTH.fx, (vv - DEPTH.cy) / DEPTH.fy], axis=1)
    xy = sim_undistort(xyd, d_depth, iterations=60)
    p = np.column_stack([xy * z[:, None], z]) @ R.T + T[:3, 3]
    q = distort_normalized(p[:, :2] / p[:, 2:3], d_color)
    uc, vc = COLOR.fx * q[:, 0] + COLOR.cx, COLOR.fy * q[:, 1] + COLOR.cy
    inside = (uc > 1) & (uc < COLOR.width - 2) & (vc > 1) & (vc < COLOR.height - 2) & (np.hypot(*xyd.T) < 0.9)
    assert inside.sum() > 500
    got = out[np.rint(vc[inside]).astype(int), np.rint(uc[inside]).astype(int)].astype(float)
    want = p[inside, 2] * 1000
    assert np.all(np.abs(got - want) <= 0.01 * want), np.max(np.abs(got - want) / want)


def test_a_depth_image_of_another_size_is_refused():
    reg = DepthRegistration(DEPTH, COLOR, T_COLOR_DEPTH)
    with pytest.raises(ValueError, match=r"depth is \(576, 640\), the calibration's depth camera 288x320"):
        reg.register(np.zeros((576, 640), np.uint16))
    with pytest.raises(ValueError, match="4x4"):
        DepthRegistration(DEPTH, COLOR, np.eye(3))


def test_a_recordings_raw_colour_formats_become_rgb():
    """k4arecorder records MJPG (kept as JPEG) or raw colour: BGRA32, NV12, YUY2 become RGB in the frame."""
    import cv2

    from labelbot.drivers.k4a_sdk import color_frame
    w, h = 64, 48
    intr = CameraIntrinsics.from_pinhole(w, h, 50.0, 50.0, 31.5, 23.5)
    depth = np.zeros((h, w), np.uint16)
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, :32] = (200, 40, 30)
    rgb[:, 32:] = (20, 180, 220)
    bgra = np.dstack([rgb[..., ::-1], np.full((h, w), 255, np.uint8)])
    i420 = cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV_I420).reshape(-1)          # Y, then U and V planes
    y, u, v = i420[:w * h], i420[w * h:w * h * 5 // 4], i420[w * h * 5 // 4:]
    nv12 = np.concatenate([y, np.stack([u, v], axis=1).reshape(-1)])        # Y, then U V interleaved
    u_rows = np.repeat(u.reshape(h // 2, w // 2), 2, axis=0)                # chroma at full height, half width
    v_rows = np.repeat(v.reshape(h // 2, w // 2), 2, axis=0)
    yuy2 = np.empty((h, w, 2), np.uint8)                                    # Y0 U Y1 V
    yuy2[..., 0] = y.reshape(h, w)
    yuy2[:, 0::2, 1], yuy2[:, 1::2, 1] = u_rows, v_rows
    for fmt, data in (("COLOR_BGRA32", bgra), ("COLOR_NV12", nv12), ("COLOR_YUY2", yuy2.reshape(h, w * 2))):
        frame = color_frame(data, fmt, depth, intr, 1, 0)
        assert frame.color_rgb.shape == (h, w, 3), fmt
        assert np.abs(frame.color_rgb[4:-4, 4:28].astype(int) - (200, 40, 30)).max() <= 6, fmt
        assert np.abs(frame.color_rgb[4:-4, 36:-4].astype(int) - (20, 180, 220)).max() <= 6, fmt
