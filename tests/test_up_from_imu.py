"""`[camera] up_from = "imu"`: the box stands along the gravity the camera's own accelerometer measured (a
Kinect's ``up_camera``, live or from its recording), not along the camera's -y."""
from __future__ import annotations

import logging

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.drivers.slam import SlamTracker
from labelbot.service.config.sections import CameraConfig
from labelbot.service.core.inbox import FrameBuffer
from labelbot.service.core.placement import Placement
from labelbot.service.core.settings import ServiceSettings
from labelbot.wire.types import CameraIntrinsics, RGBDFrame, SlamPose

UP = np.array([0.02056, -0.96232, 0.27114])          # what the shared Kinect recording's IMU gives (pitched 15.7 deg)
UP /= np.linalg.norm(UP)


def box_points(up: np.ndarray) -> dict[str, list[float]]:
    """The six feature points of a 0.20 x 0.10 x 0.15 m box standing along ``up``, 0.6 m in front of the camera."""
    z = up
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    centre = np.array([0.0, 0.05, 0.6])
    L, W, H = 0.20, 0.10, 0.15

    def at(a: float, b: float, c: float) -> list[float]:
        return (centre + a * L / 2 * x + b * W / 2 * y + c * H / 2 * z).tolist()
    p1, p2 = np.array(at(-1, -1, 1)), np.array(at(1, -1, 1))
    return {"P0": at(-1, -1, -1), "P1": p1.tolist(), "P2": p2.tolist(), "P3": at(1, 1, 1),
            "Aux1": (p1 + (p2 - p1) / 3).tolist(), "Aux2": (p1 + 2 * (p2 - p1) / 3).tolist()}


def placed_up(imu_up) -> np.ndarray:
    frames, slam = FrameBuffer(), SlamTracker()
    intr = CameraIntrinsics.from_pinhole(64, 48, 50.0, 50.0, 31.5, 23.5)
    frames.push(RGBDFrame(stamp_ns=1_000_000_000, color_rgb=np.zeros((48, 64, 3), np.uint8),
                          depth_mm=np.zeros((48, 64), np.uint16), intrinsics=intr))
    slam.push(SlamPose(stamp_ns=1_000_000_000, T_world_camerabase=np.eye(4)))
    placement = Placement(ServiceSettings(camera=CameraConfig(up_from="imu")), frames, slam, now_s=lambda: 1.0, imu_up=imu_up)
    answer = placement.check_box(ev.CheckBox(points=box_points(UP)))
    assert answer.accepted, answer.reason
    T = np.asarray(placement.object.details["cuboid_camera_at_label"]["T_camera_object"])
    return T[:3, 2]


def test_the_box_stands_along_the_cameras_accelerometer():
    np.testing.assert_allclose(placed_up(lambda: UP.copy()), UP, atol=1e-9)


def test_without_a_reading_the_box_stands_along_the_cameras_minus_y_and_says_so(caplog):
    with caplog.at_level(logging.WARNING, logger="labelbot.service"):
        z = placed_up(lambda: None)
    np.testing.assert_allclose(z, [0.0, -1.0, 0.0], atol=1e-9)
    assert "up_from = 'imu': the camera gave no accelerometer reading" in caplog.text
    assert np.degrees(np.arccos(z @ UP)) > 15            # what the IMU saves here: 15.7 deg of tilt
