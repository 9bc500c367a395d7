"""Camera model against OpenCV, undistortion round trip, back-projection and fingertip depth."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from labelbot.service.geometry.fingertip import finger_point, fingertip_point
from labelbot.service.geometry.lens import backproject, pixel_rays, project_points, undistort_pixels
from labelbot.wire.types import CameraIntrinsics

# Azure Kinect-like 1280x720 color calibration (rational model, values of the order the device reports).
KINECT = CameraIntrinsics.from_pinhole(
    1280, 720, 605.3, 605.1, 639.2, 366.8,
    [0.52, -2.61, 0.0007, -0.0003, 1.51, 0.40, -2.44, 1.44])
PINHOLE = CameraIntrinsics.from_pinhole(640, 480, 525.0, 525.0, 320.0, 240.0)
RNG = np.random.default_rng(3)


def points_in_view(n: int, intr: CameraIntrinsics, z_range=(0.3, 5.0), margin=0.9) -> np.ndarray:
    z = RNG.uniform(*z_range, n)
    x = RNG.uniform(-1, 1, n) * margin * (intr.width / 2) / intr.fx * z
    y = RNG.uniform(-1, 1, n) * margin * (intr.height / 2) / intr.fy * z
    return np.stack([x, y, z], axis=1)


@pytest.mark.parametrize("intr", [KINECT, PINHOLE], ids=["kinect", "pinhole"])
def test_project_points_matches_opencv(intr):
    p = points_in_view(2000, intr)
    ours = project_points(p, intr)
    cv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), intr.K, intr.distortion)
    np.testing.assert_allclose(ours, cv.reshape(-1, 2), atol=1e-6)


def test_points_behind_camera_are_nan():
    px = project_points(np.array([[0.1, 0.2, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), KINECT)
    assert np.all(np.isnan(px[:2])) and np.all(np.isfinite(px[2]))


def test_undistort_round_trip_and_matches_opencv():
    p = points_in_view(2000, KINECT)
    px = project_points(p, KINECT)
    xy = undistort_pixels(px, KINECT)
    np.testing.assert_allclose(xy, p[:, :2] / p[:, 2:3], atol=1e-9)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    if hasattr(cv2, "undistortPointsIter"):    # OpenCV 4 (the Kinect's environment: NumPy 1) names it apart
        cv = cv2.undistortPointsIter(px.reshape(-1, 1, 2), KINECT.K, KINECT.distortion, np.eye(3), np.eye(3), criteria)
    else:
        cv = cv2.undistortPoints(px.reshape(-1, 1, 2), KINECT.K, KINECT.distortion, R=np.eye(3), P=np.eye(3),
                                 criteria=criteria)
    np.testing.assert_allclose(xy, cv.reshape(-1, 2), atol=1e-6)


def test_backproject_inverts_projection():
    p = points_in_view(500, KINECT)
    np.testing.assert_allclose(backproject(project_points(p, KINECT), p[:, 2], KINECT), p, atol=1e-8)
    with pytest.raises(ValueError, match="depths"):
        backproject(np.zeros((3, 2)), np.ones(2), KINECT)


def test_pixel_rays_shape_values_and_cache():
    rays = pixel_rays(KINECT)
    assert rays.shape == (720, 1280, 2) and not rays.flags.writeable
    assert pixel_rays(KINECT) is rays
    # Same numbers, new object: still a cache hit.
    same = CameraIntrinsics.from_pinhole(1280, 720, 605.3, 605.1, 639.2, 366.8, KINECT.distortion.copy())
    assert pixel_rays(same) is rays
    np.testing.assert_allclose(rays[100, 200], undistort_pixels(np.array([[200.0, 100.0]]), KINECT)[0])
    pin = pixel_rays(PINHOLE)
    np.testing.assert_allclose(pin[240, 320], [0, 0], atol=1e-15)
    np.testing.assert_allclose(pin[0, 0], [-320 / 525, -240 / 525])


def depth_image(value_mm: int = 1000) -> np.ndarray:
    return np.full((PINHOLE.height, PINHOLE.width), value_mm, dtype=np.uint16)


def test_fingertip_point_median_ignores_holes_and_out_of_range():
    d = depth_image(1000)
    d[100:107, 197:204] = 0          # holes around the fingertip
    d[100, 200] = 1020
    d[101, 200] = 60000              # beyond max_depth_m: must not be averaged in
    d[102, 199] = 900
    d[102, 200] = 1000
    d[102, 201] = 1100
    r = fingertip_point(d, (200.0, 101.0), PINHOLE, radius_px=1, min_valid=2)
    assert r.reason is None and r.n_total == 5 and r.n_valid == 2
    assert r.depth_m == pytest.approx(1.01)           # median of 1.02 and 1.0
    np.testing.assert_allclose(r.point_m, [(200 - 320) / 525 * 1.01, (101 - 240) / 525 * 1.01, 1.01])


def test_fingertip_point_takes_the_finger_not_the_background_past_its_edge():
    d = depth_image(2400)                  # a wall far behind
    d[:, :201] = 1000                      # the finger ends at column 200
    r = fingertip_point(d, (200.0, 101.0), PINHOLE, radius_px=3)
    assert r.reason is None and r.n_valid == r.n_total
    assert r.depth_m == pytest.approx(1.0)  # a plain median would mix in the wall


def test_fingertip_point_takes_a_thin_far_finger_not_its_mixed_pixels():
    # A finger 2 m away is 2 px wide at 640x360; a time-of-flight camera puts mixed depths between
    # finger and wall at its silhouette (seen in the simulated toolbox's P3: a 20th percentile gave +26 cm).
    d = depth_image(2900)
    d[98:105, 199] = [0, 2485, 2596, 0, 2630, 2703, 0]
    d[98:105, 200] = [2208, 2403, 1985, 1988, 2649, 0, 2510]   # two finger pixels at the tip
    d[98:105, 201] = [2510, 0, 2597, 2466, 0, 2313, 2403]
    r = fingertip_point(d, (200.0, 101.0), PINHOLE, radius_px=3)
    assert r.reason is None
    assert r.depth_m == pytest.approx(1.9865)
    lone = depth_image(2900)
    lone[101, 200] = 1200                  # one stray pixel nearer than everything is not a layer
    assert fingertip_point(lone, (200.0, 101.0), PINHOLE, radius_px=3).depth_m == pytest.approx(2.9)


def test_fingertip_point_rejections():
    d = depth_image(1000)
    r = fingertip_point(d, (700.0, 10.0), PINHOLE)
    assert r.point_m is None and "outside" in r.reason
    d[:] = 0
    r = fingertip_point(d, (300.0, 200.0), PINHOLE)
    assert r.point_m is None and r.n_valid == 0 and "only 0" in r.reason
    d[:] = 200                                     # 0.2 m, nearer than min_depth_m
    assert fingertip_point(d, (300.0, 200.0), PINHOLE).point_m is None
    f = np.full(d.shape, np.nan)                   # float depth with NaN
    f[200, 300] = 1500.0
    assert fingertip_point(f, (300.0, 200.0), PINHOLE, min_valid=1).depth_m == pytest.approx(1.5)
    assert fingertip_point(f, (300.0, 200.0), PINHOLE, min_valid=2).point_m is None
    with pytest.raises(ValueError, match="intrinsics"):
        fingertip_point(np.zeros((10, 10), np.uint16), (1, 1), PINHOLE)


def test_fingertip_point_at_image_border_counts_only_inside_pixels():
    r = fingertip_point(depth_image(800), (0.0, 0.0), PINHOLE, radius_px=3)
    assert r.point_m is not None and r.n_valid < r.n_total


def _finger(tip_uv=(200.0, 101.0), dip_uv=(200.0, 91.0)):
    lm = np.zeros((21, 2))
    lm[8], lm[7], lm[6] = tip_uv, dip_uv, (200.0, 81.0)
    world = np.zeros((21, 3))
    world[7], world[8] = [0.0, -0.01, -0.005], [0.0, 0.012, 0.004]   # tip 2.2 cm below, 9 mm further
    return lm, world


def test_finger_point_reads_the_tip_when_it_has_depth():
    lm, world = _finger()
    r = finger_point(depth_image(1000), lm, world, PINHOLE)
    assert r.landmark == 8 and r.depth_m == pytest.approx(1.0)


def test_finger_point_carries_the_dip_joint_to_the_tip_when_the_tip_has_no_depth():
    lm, world = _finger()
    d = depth_image(1000)
    d[96:107, 195:206] = 0                  # the tip's disc: no depth at all (thin far finger, grazing table)
    r = finger_point(d, lm, world, PINHOLE)
    assert r.reason is None and r.landmark == 7
    p7 = backproject(np.array([[200.0, 91.0]]), np.array([1.0]), PINHOLE)[0]
    np.testing.assert_allclose(r.point_m, p7 + (world[8] - world[7]), atol=1e-12)
    # without the hand's metric shape only the tip is tried: the rejection says why
    alone = finger_point(d, lm, None, PINHOLE)
    assert alone.point_m is None and "have a depth" in alone.reason
    d[76:96, 190:210] = 0                   # and no depth up the finger either
    none = finger_point(d, lm, world, PINHOLE)
    assert none.point_m is None and none.landmark == 8 and "have a depth" in none.reason
