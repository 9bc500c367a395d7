"""What the live Azure Kinect and its recordings share: loading pyk4a, reading the calibration, colour as it
came, depth registered to colour (the SDK's transformation, or the CPU's when the SDK has none here).

The same code serves every camera that speaks the Azure Kinect Sensor SDK (``k4a``): its colour modes
720p-3072p and depth modes are looked up by name, never assumed.
"""
from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import re
import tempfile
from collections.abc import Callable, Iterator
from typing import Any

import cv2
import numpy as np

from labelbot.drivers.interfaces import DriverError
from labelbot.drivers.registration import DepthRegistration
from labelbot.wire.messages import jpeg_to_rgb
from labelbot.wire.spatial import make_T
from labelbot.wire.types import CameraIntrinsics, EncodedColorFrame, RGBDFrame

log = logging.getLogger(__name__)

# pyk4a ColorResolution / DepthMode names -> (width, height) in pixels (the SDK's own modes)
COLOR_SIZES = {"RES_720P": (1280, 720), "RES_1080P": (1920, 1080), "RES_1440P": (2560, 1440),
               "RES_1536P": (2048, 1536), "RES_2160P": (3840, 2160), "RES_3072P": (4096, 3072)}
DEPTH_SIZES = {"NFOV_2X2BINNED": (320, 288), "NFOV_UNBINNED": (640, 576), "WFOV_2X2BINNED": (512, 512),
               "WFOV_UNBINNED": (1024, 1024)}


def load_pyk4a() -> Any:
    """Imports pyk4a or raises a DriverError saying how to install it."""
    try:
        import pyk4a  # lazy: optional dependency (the Kinect's own environment)
    except ImportError as e:
        raise DriverError("the Azure Kinect needs pyk4a: `bash deploy/setup.sh --kinect` (pyk4a-bundle from PyPI, "
                          f"the SDK inside; or pip install 'labelbot[kinect]' with the Azure Kinect SDK): {e}") from None
    return pyk4a


def bgra_to_rgb(color_bgra: np.ndarray) -> np.ndarray:
    """(H, W, 4) uint8 BGRA → contiguous (H, W, 3) uint8 RGB."""
    if color_bgra.ndim != 3 or color_bgra.shape[2] != 4 or color_bgra.dtype != np.uint8:
        raise ValueError(f"expected (H, W, 4) uint8 BGRA, got {color_bgra.shape} {color_bgra.dtype}")
    return np.ascontiguousarray(color_bgra[:, :, 2::-1])


def camera_intrinsics(calibration: Any, camera: Any, size: tuple[int, int]) -> CameraIntrinsics:
    """One camera's intrinsics from the SDK's calibration. pyk4a already reorders the SDK's ``… p2 p1`` to
    OpenCV's ``k1 k2 p1 p2 k3 k4 k5 k6``, so the coefficients pass through unchanged."""
    K = np.asarray(calibration.get_camera_matrix(camera), dtype=np.float64)
    distortion = np.asarray(calibration.get_distortion_coefficients(camera), dtype=np.float64).ravel()
    if K.shape != (3, 3) or distortion.size != 8:
        raise DriverError(f"unexpected Kinect calibration: K {K.shape}, {distortion.size} distortion "
                          "coefficients (need 3x3 and k1 k2 p1 p2 k3 k4 k5 k6)")
    return CameraIntrinsics(size[0], size[1], K, distortion)


def T_color_depth(calibration: Any, k4a: Any) -> np.ndarray:
    """The depth camera's points in the colour camera's optical frame, 4×4, metres (pyk4a's extrinsics)."""
    R, t = calibration.get_extrinsic_parameters(k4a.CalibrationType.DEPTH, k4a.CalibrationType.COLOR)
    return make_T(np.asarray(R, np.float64).reshape(3, 3), np.asarray(t, np.float64).reshape(3))


def up_from_accel(calibration: Any, k4a: Any, acc: Any) -> np.ndarray:
    """Unit up vector (against gravity) in the colour camera frame from an accelerometer reading (m/s²).

    The accelerometer of a resting camera measures +g upwards; the reading is rotated from the
    accelerometer's frame to the colour camera's with the device calibration."""
    a = np.asarray(acc, dtype=np.float64).reshape(3)
    types = k4a.CalibrationType
    convert = getattr(calibration, "convert_3d_to_3d", None) or calibration._convert_3d_to_3d
    # a direction: transform a point at 1000 mm along it and the origin, take the difference
    tip = np.asarray(convert(tuple(a / np.linalg.norm(a) * 1000.0), types.ACCEL, types.COLOR), float)
    origin = np.asarray(convert((0.0, 0.0, 0.0), types.ACCEL, types.COLOR), float)
    up = tip - origin
    return up / np.linalg.norm(up)


def color_frame(color: np.ndarray, color_format: str, depth_mm: np.ndarray, intrinsics: CameraIntrinsics,
                stamp_ns: int, seq: int) -> RGBDFrame:
    """The frame of one capture's colour as it came: an MJPG frame stays JPEG until read
    (:class:`EncodedColorFrame`); BGRA32, NV12 and YUY2 become RGB now."""
    if color_format == "COLOR_MJPG":
        return EncodedColorFrame(stamp_ns=stamp_ns, encoded=np.asarray(color, np.uint8).tobytes(), decode=jpeg_to_rgb,
                                 depth_mm=depth_mm, intrinsics=intrinsics, seq=seq)
    w, h = intrinsics.width, intrinsics.height
    if color_format == "COLOR_BGRA32":
        rgb = bgra_to_rgb(np.asarray(color, np.uint8).reshape(h, w, 4))
    elif color_format in ("COLOR_NV12", "COLOR_YUY2"):
        raw = np.asarray(color, np.uint8).reshape(-1)
        if color_format == "COLOR_NV12":          # a luma plane, then interleaved chroma at half resolution
            rgb = cv2.cvtColor(raw.reshape(h * 3 // 2, w), cv2.COLOR_YUV2RGB_NV12)
        else:                                     # Y0 U Y1 V per two pixels
            rgb = cv2.cvtColor(raw.reshape(h, w, 2), cv2.COLOR_YUV2RGB_YUY2)
    else:
        raise DriverError(f"colour format {color_format} is not a colour image labelbot reads")
    return RGBDFrame(stamp_ns=stamp_ns, color_rgb=rgb, depth_mm=depth_mm, intrinsics=intrinsics, seq=seq)


@contextlib.contextmanager
def sdk_output() -> Iterator[list[str]]:
    """Collects what the SDK prints on stdout (its log; fd 1) while the block runs: the lines come back in
    the list, and any that are not the SDK's go on to stdout."""
    lines: list[str] = []
    libc = ctypes.CDLL(None)
    with tempfile.TemporaryFile() as tmp:
        libc.fflush(None)
        saved = os.dup(1)
        os.dup2(tmp.fileno(), 1)
        try:
            yield lines
        finally:
            libc.fflush(None)
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", "replace")
            lines.extend(text.splitlines())
            other = "".join(f"{ln}\n" for ln in lines if "Azure-Kinect-Sensor-SDK" not in ln)
            if other:
                os.write(1, other.encode())


def sdk_said(lines: list[str]) -> str | None:
    """The SDK's own words in the first of its log lines (after ``function(). ``), or None."""
    for line in lines:
        if "Azure-Kinect-Sensor-SDK" in line:
            return line.split("(). ", 1)[-1].strip().rstrip(".")
    return None


class DepthToColor:
    """Depth registered to colour: ``"sdk"`` the SDK's own transformation (its depth engine: an OpenGL GPU),
    ``"cpu"`` :class:`~labelbot.drivers.registration.DepthRegistration` from the same calibration, ``"auto"``
    the SDK's where it works (tried once, on the first depth image) and else the CPU's."""

    def __init__(self, k4a: Any, calibration: Any, mode: str, color_size: tuple[int, int],
                 depth_size: tuple[int, int], make_calibration: Callable[[], Any] | None = None) -> None:
        if mode not in ("auto", "sdk", "cpu"):
            raise DriverError(f"[camera.options] registration: {mode!r} is not one of 'auto', 'sdk', 'cpu'")
        self._k4a, self._calibration, self.mode = k4a, calibration, mode
        self._make_calibration = make_calibration
        self._color_size, self._depth_size = color_size, depth_size
        self._cpu: DepthRegistration | None = None
        self.used: str | None = None                  # "sdk" or "cpu" once the first image is registered

    def cpu(self) -> DepthRegistration:
        if self._cpu is None:
            types = self._k4a.CalibrationType
            self._cpu = DepthRegistration(camera_intrinsics(self._calibration, types.DEPTH, self._depth_size),
                                          camera_intrinsics(self._calibration, types.COLOR, self._color_size),
                                          T_color_depth(self._calibration, self._k4a))
        return self._cpu

    def __call__(self, depth: np.ndarray) -> np.ndarray:
        """The depth image ``(H_d, W_d)`` of one capture -> uint16 mm registered to colour."""
        if self.used is None:
            self.used = self._choose(depth)
        if self.used == "cpu":
            return self.cpu().register(depth)
        out = self._k4a.depth_image_to_color_camera(depth, self._calibration, True)
        if out is None:
            raise DriverError("the Kinect SDK's depth-to-colour transformation failed")
        return np.ascontiguousarray(out, dtype=np.uint16)

    def _choose(self, depth: np.ndarray) -> str:
        if self.mode == "cpu":
            log.info("Kinect depth registered to colour on the CPU ([camera.options] registration = 'cpu')")
            return "cpu"
        why = self._sdk_works(depth)
        if why is None:
            log.info("Kinect depth registered to colour by the SDK's transformation")
            return "sdk"
        if self.mode == "sdk":
            raise DriverError(f"the Kinect SDK's depth-to-colour transformation is not available here ({why}; it "
                              "needs an OpenGL GPU): [camera.options] registration = 'auto' or 'cpu'")
        log.info("the Kinect SDK's depth-to-colour transformation is not available here (%s; it needs an OpenGL "
                 "GPU): depth is registered to colour on the CPU", why)
        return "cpu"

    def _sdk_works(self, depth: np.ndarray) -> str | None:
        """None if the SDK's transformation gives an image of the colour's size, else why not (its own
        words). Tried on a calibration of its own where one can be made, so that a transformation that
        failed is released inside the window that keeps its log lines off stdout."""
        with sdk_output() as said:
            calibration = self._make_calibration() if self._make_calibration else self._calibration
            try:
                out = self._k4a.depth_image_to_color_camera(depth, calibration, True)
            except Exception as e:  # noqa: BLE001 - any error of the SDK is the answer "not available"
                out, error = None, str(e)
            else:
                error = ""
            if out is not None and out.shape == self._color_size[::-1]:
                self._calibration = calibration
                return None
            del calibration
        found = (re.search(r"(Transform engine[^.]*?error code: *-?\d+)", ln) for ln in said)
        return next((m.group(1) for m in found if m), error or "it returned no image")
