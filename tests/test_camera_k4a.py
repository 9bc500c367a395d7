"""Azure Kinect driver conversions with ONLY the pyk4a module replaced by a fake module object."""
from __future__ import annotations

import enum
import pathlib
import threading
import types

import cv2
import numpy as np
import pytest

from labelbot.drivers.camera_k4a import AzureKinectCamera, DeviceClock, bgra_to_rgb, load_pyk4a
from labelbot.drivers.interfaces import DriverError
from labelbot.wire.types import EncodedColorFrame

H, W = 720, 1280
PHOTO = pathlib.Path(__file__).parent / "data" / "hand_gestures" / "point_index_03.jpg"
K_COLOR = np.array([[605.1, 0.0, 639.2], [0.0, 604.8, 366.4], [0.0, 0.0, 1.0]])
# what pyk4a's get_distortion_coefficients returns: k1 k2 p1 p2 k3 k4 k5 k6
DIST_PYK4A = np.array([0.51, -2.61, 0.0007, -0.0002, 1.52, 0.39, -2.44, 1.45])


class K4AException(Exception):
    pass


class K4ATimeoutException(K4AException):
    pass


class CalibrationType(enum.IntEnum):
    DEPTH = 0
    COLOR = 1
    GYRO = 2
    ACCEL = 3


def make_fake_pyk4a(captures, connected=True, acc=(0.0, 0.0, 9.81)):
    made = types.SimpleNamespace(devices=[], configs=[])
    # accel -> color: a rotation of 90 degrees about x plus an offset in mm (like a real extrinsic)
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    t = np.array([-51.0, 3.2, 1.1])

    class Calibration:
        def get_camera_matrix(self, camera):
            assert camera == CalibrationType.COLOR
            return K_COLOR.copy()

        def get_distortion_coefficients(self, camera):
            assert camera == CalibrationType.COLOR
            return DIST_PYK4A.copy()

        def convert_3d_to_3d(self, point, source, target):
            assert (source, target) == (CalibrationType.ACCEL, CalibrationType.COLOR)
            return tuple(R @ np.asarray(point) + t)

    class PyK4A:
        def __init__(self, config, device_id=0):
            self.config, self.device_id = config, device_id
            self.calibration = Calibration()
            self.queue = list(captures)
            self.started = self.stopped = False
            made.devices.append(self)

        def start(self):
            if not connected:
                raise K4AException("Failed to open device")
            self.started = True

        def stop(self):
            self.stopped = True

        def get_capture(self, timeout=-1):
            if self.queue:
                return self.queue.pop(0)
            threading.Event().wait(timeout / 1000.0 / 50)
            raise K4ATimeoutException()

        def get_imu_sample(self, timeout=-1):
            return {"temperature": 30.0, "acc_sample": acc, "acc_timestamp": 1, "gyro_sample": (0, 0, 0),
                    "gyro_timestamp": 1}

    def Config(**kw):
        made.configs.append(kw)
        return types.SimpleNamespace(**kw)

    module = types.SimpleNamespace(
        PyK4A=PyK4A, Config=Config, CalibrationType=CalibrationType,
        K4AException=K4AException, K4ATimeoutException=K4ATimeoutException,
        ColorResolution=enum.Enum("ColorResolution", "RES_720P RES_1080P"),
        ImageFormat=enum.Enum("ImageFormat", "COLOR_MJPG COLOR_BGRA32"),
        DepthMode=enum.Enum("DepthMode", "NFOV_2X2BINNED NFOV_UNBINNED WFOV_2X2BINNED"),
        FPS=enum.Enum("FPS", "FPS_5 FPS_15 FPS_30"))
    return module, made


def make_capture(i, usec):
    rng = np.random.default_rng(i)
    color = rng.integers(0, 256, size=(H, W, 4), dtype=np.uint8)
    depth = rng.integers(0, 6000, size=(H, W), dtype=np.uint16)
    return types.SimpleNamespace(color=color, transformed_depth=depth, color_timestamp_usec=usec)


def collect(camera, n):
    got, done = [], threading.Event()

    def sink(frame):
        got.append(frame)
        if len(got) >= n:
            done.set()

    camera.start(sink)
    assert done.wait(30.0), f"only {len(got)} of {n} frames"
    return got


def test_frames_intrinsics_and_stamps():
    usecs = [1_000_000, 1_033_333, 1_066_667]
    captures = [make_capture(i, u) for i, u in enumerate(usecs)]
    captures.insert(1, types.SimpleNamespace(color=None, transformed_depth=None, color_timestamp_usec=1_010_000))
    module, made = make_fake_pyk4a(captures)
    host = iter([5_000_000_000_000])
    camera = AzureKinectCamera(device_id=1, loader=lambda: module, host_ns=lambda: next(host), color_format="bgra")
    frames = collect(camera, 3)
    cfg = made.configs[0]
    assert cfg["color_resolution"].name == "RES_720P" and cfg["depth_mode"].name == "NFOV_UNBINNED"
    assert cfg["color_format"].name == "COLOR_BGRA32" and cfg["camera_fps"].name == "FPS_30"
    assert cfg["synchronized_images_only"] is True and made.devices[0].device_id == 1

    intr = camera.intrinsics
    assert (intr.width, intr.height) == (W, H)
    np.testing.assert_allclose(intr.K, K_COLOR)
    assert (intr.fx, intr.cy) == (605.1, 366.4)
    np.testing.assert_allclose(intr.distortion, DIST_PYK4A)  # already k1 k2 p1 p2 k3 k4 k5 k6

    for f, cap in zip(frames, [captures[0], captures[2], captures[3]]):
        assert f.color_rgb.shape == (H, W, 3) and f.color_rgb.dtype == np.uint8
        np.testing.assert_array_equal(f.color_rgb[..., 0], cap.color[..., 2])  # R from BGRA index 2
        np.testing.assert_array_equal(f.color_rgb[..., 2], cap.color[..., 0])  # B from BGRA index 0
        assert f.depth_mm.dtype == np.uint16 and f.depth_mm.shape == (H, W)
        np.testing.assert_array_equal(f.depth_mm, cap.transformed_depth)
    assert [f.seq for f in frames] == [0, 1, 2]
    assert [f.stamp_ns for f in frames] == [5_000_000_000_000, 5_000_033_333_000, 5_000_066_667_000]

    up = camera.up_camera()
    np.testing.assert_allclose(up, [0.0, -1.0, 0.0], atol=1e-12)  # accel +z rotated into color -y (up)
    camera.stop()
    assert made.devices[0].stopped
    camera.stop()


def test_the_frame_rate_is_the_devices_own_and_nothing_else():
    module, made = make_fake_pyk4a([make_capture(0, 1_000_000)])
    camera = AzureKinectCamera(loader=lambda: module, fps=15)
    collect(camera, 1)
    assert made.configs[0]["camera_fps"].name == "FPS_15"
    camera.stop()
    with pytest.raises(DriverError, match=r"5, 15 or 30 fps, not 20 \(\[camera.options\] fps\)"):
        AzureKinectCamera(loader=lambda: module, fps=20)


def jpeg_capture(usec, quality=90):
    """What the device gives in MJPG mode: the JPEG's bytes as a 1-D uint8 array (a real photo, 1280x720)."""
    bgr = cv2.resize(cv2.imread(str(PHOTO)), (W, H))
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    depth = np.full((H, W), 1500, np.uint16)
    return types.SimpleNamespace(color=buf.ravel(), transformed_depth=depth, color_timestamp_usec=usec)


def test_mjpg_frames_are_decoded_by_their_first_reader_and_only_once():
    captures = [jpeg_capture(1_000_000), jpeg_capture(1_033_333)]
    module, made = make_fake_pyk4a(captures)
    camera = AzureKinectCamera(loader=lambda: module)          # "mjpg" is the default
    frames = collect(camera, 2)
    camera.stop()
    assert made.configs[0]["color_format"].name == "COLOR_MJPG"
    assert all(isinstance(f, EncodedColorFrame) and not f.decoded for f in frames)   # the camera decoded none
    expected = cv2.cvtColor(cv2.imdecode(captures[0].color, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    first = frames[0].color_rgb
    assert frames[0].decoded and not frames[1].decoded
    np.testing.assert_array_equal(first, expected)
    assert frames[0].color_rgb is first                         # kept, not decoded again
    assert first.shape == (H, W, 3) and first.dtype == np.uint8
    np.testing.assert_array_equal(frames[0].depth_mm, captures[0].transformed_depth)


def test_a_corrupt_jpeg_is_one_line_when_read_and_a_misregistered_depth_is_skipped():
    bad = jpeg_capture(1_000_000)
    bad.color = bad.color[:200].copy()          # cut off: no image in it
    small = jpeg_capture(1_033_333)
    small.transformed_depth = np.zeros((576, 640), np.uint16)
    good = jpeg_capture(1_066_667)
    module, _ = make_fake_pyk4a([bad, small, good])
    camera = AzureKinectCamera(loader=lambda: module)
    frames = collect(camera, 2)
    camera.stop()
    assert [f.seq for f in frames] == [0, 1] and frames[1].stamp_ns - frames[0].stamp_ns == 66_667_000
    with pytest.raises(ValueError, match=r"^frame seq=0: its 200 bytes of color did not decode|"
                       r"^frame seq=0: its 200 bytes of color decoded to"):
        frames[0].color_rgb
    assert frames[1].color_rgb.shape == (H, W, 3)
    with pytest.raises(DriverError, match=r"\[camera.options\] color_format: 'yuv' is not one of 'mjpg', 'bgra'"):
        AzureKinectCamera(loader=lambda: module, color_format="yuv")


def test_no_device_and_missing_module_are_clear():
    module, _ = make_fake_pyk4a([], connected=False)
    camera = AzureKinectCamera(loader=lambda: module)
    with pytest.raises(DriverError, match=r"cannot open Azure Kinect #0.*Failed to open device"):
        camera.start(lambda f: None)
    with pytest.raises(DriverError, match="after start"):
        camera.intrinsics
    try:
        import pyk4a  # noqa: F401
    except ImportError:
        with pytest.raises(DriverError, match=r"labelbot\[kinect\]"):
            load_pyk4a()


def test_bgra_to_rgb_and_clock():
    px = np.array([[[10, 20, 30, 255]]], dtype=np.uint8)
    assert bgra_to_rgb(px).tolist() == [[[30, 20, 10]]]
    with pytest.raises(ValueError, match="BGRA"):
        bgra_to_rgb(np.zeros((2, 2, 3), np.uint8))
    clock = DeviceClock(host_ns=lambda: 10_000)
    assert clock.to_host_ns(7) == 10_000
    assert clock.to_host_ns(9) == 12_000


@pytest.mark.parametrize("option, line", [
    ("color_format = \"yuv\"", "[camera.options] color_format: must be one of 'mjpg', 'bgra', got 'yuv'"),
    ("fps = 20", "[camera.options] fps: must be one of 5, 15, 30, got 20"),
])
def test_a_bad_kinect_option_is_refused_by_the_config_check_before_any_device(tmp_path, option, line):
    import subprocess
    import sys
    cfg = tmp_path / "labelbot.toml"
    cfg.write_text(f'[camera]\ndriver = "k4a"\n[camera.options]\n{option}\n')
    out = subprocess.run([sys.executable, "-m", "labelbot.service.cli", "run", "--config", str(cfg), "--check-config"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.strip() == f"labelbot run: {line}", out.stderr
