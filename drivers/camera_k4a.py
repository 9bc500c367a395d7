"""Azure Kinect camera through ``pyk4a`` (optional extra ``labelbot[kinect]``).

Streams 1280×720 color with NFOV-unbinned depth transformed into the color camera
(``capture.transformed_depth``, uint16 mm), at ``fps`` (30 by default; 15 or 5: the device's own rates,
for a robot whose CPU cannot spare frame handling at 30), synchronized captures only.

Color, ``color_format``: ``"mjpg"`` (the default) takes the device's own MJPEG and hands it on as an
:class:`~labelbot.wire.types.EncodedColorFrame`, decoded (OpenCV) by the first consumer that reads it:
the hand model at its rate and the saves decode a few frames a second instead of 30 (a 1280×720 photo
as JPEG, quality 75-90, took 3.9-7.1 ms of CPU to decode on our 2-core test machine: 0.12-0.21 of a
core at 30 fps; docs/benchmarks.md). ``"bgra"`` has the SDK decode every frame to BGRA32 (then → RGB),
as before.
Intrinsics come from the device calibration: ``get_camera_matrix(COLOR)`` and
``get_distortion_coefficients(COLOR)``, which pyk4a already returns in OpenCV order
``k1 k2 p1 p2 k3 k4 k5 k6`` (it reorders the SDK's ``… p2 p1`` parameters), so they pass through unchanged.

A recording of the same device (k4arecorder's ``.mkv``) plays through ``drivers/camera_k4a_playback.py``; what
the two share (the SDK's loading, the calibration, colour as it came, depth registered to colour) is
``drivers/k4a_sdk.py``.

Stamps: the device clock (``color_timestamp_usec``, µs since the camera started) is mapped to host time
with one offset taken at the first capture: ``stamp_ns = host_ns_at_first + (usec − usec_at_first)·1000``.
Stamps are thus monotonic and spaced by the device's frame clock; their absolute value carries the
USB/driver latency of the first frame (a few tens of ms).
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from labelbot.drivers.interfaces import Camera, DriverError, Sink
from labelbot.drivers.k4a_sdk import bgra_to_rgb, camera_intrinsics, load_pyk4a, up_from_accel
from labelbot.wire.messages import jpeg_to_rgb
from labelbot.wire.types import CameraIntrinsics, EncodedColorFrame, RGBDFrame

__all__ = ["AzureKinectCamera", "DeviceClock", "bgra_to_rgb", "load_pyk4a"]

log = logging.getLogger(__name__)

COLOR_WIDTH_PX, COLOR_HEIGHT_PX = 1280, 720
COLOR_FORMATS = {"mjpg": "COLOR_MJPG", "bgra": "COLOR_BGRA32"}     # option -> pyk4a ImageFormat


class DeviceClock:
    """Maps device microseconds to host nanoseconds with the offset seen at the first sample."""

    def __init__(self, host_ns: Callable[[], int] = time.time_ns) -> None:
        self._host_ns = host_ns
        self._offset_ns: int | None = None

    def to_host_ns(self, device_usec: int) -> int:
        device_ns = int(device_usec) * 1000
        if self._offset_ns is None:
            self._offset_ns = self._host_ns() - device_ns
        return device_ns + self._offset_ns


class AzureKinectCamera(Camera):
    """``device_id`` picks the Kinect; ``fps`` its frame rate (5, 15 or 30 frames per second);
    ``color_format`` "mjpg" (decoded on first use) or "bgra" (decoded by the SDK, every frame);
    ``get_timeout_ms`` bounds one capture wait (so ``stop`` is quick)."""

    def __init__(self, device_id: int = 0, get_timeout_ms: int = 500, loader: Callable[[], Any] = load_pyk4a,
                 host_ns: Callable[[], int] = time.time_ns, fps: Literal[5, 15, 30] = 30,
                 color_format: Literal["mjpg", "bgra"] = "mjpg") -> None:
        if fps not in (5, 15, 30):
            raise DriverError(f"the Azure Kinect runs at 5, 15 or 30 fps, not {fps!r} ([camera.options] fps)")
        if color_format not in COLOR_FORMATS:
            raise DriverError(f"[camera.options] color_format: {color_format!r} is not one of "
                              f"{', '.join(map(repr, COLOR_FORMATS))}")
        self.fps = int(fps)
        self.color_format = color_format
        self.device_id = device_id
        self.get_timeout_ms = get_timeout_ms
        self._loader = loader
        self._host_ns = host_ns
        self._device: Any = None
        self._k4a: Any = None
        self._intrinsics: CameraIntrinsics | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self.error: BaseException | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        if self._intrinsics is None:
            raise DriverError("AzureKinectCamera.intrinsics is valid only after start()")
        return self._intrinsics

    def start(self, sink: Sink[RGBDFrame]) -> None:
        if self._thread is not None:
            raise DriverError("AzureKinectCamera already started")
        k4a = self._loader()
        self._k4a = k4a
        config = k4a.Config(color_resolution=k4a.ColorResolution.RES_720P,
                            color_format=getattr(k4a.ImageFormat, COLOR_FORMATS[self.color_format]),
                            depth_mode=k4a.DepthMode.NFOV_UNBINNED, camera_fps=getattr(k4a.FPS, f"FPS_{self.fps}"),
                            synchronized_images_only=True)
        device = k4a.PyK4A(config=config, device_id=self.device_id)
        try:
            device.start()
        except Exception as e:  # K4AException: no device, busy, or USB trouble  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
            raise DriverError(f"cannot open Azure Kinect #{self.device_id} (connected? used by another program? "
                              f"USB 3?): {e}") from None
        try:
            self._intrinsics = self._read_intrinsics(device)
        except Exception:
            device.stop()
            raise
        self._device = device
        self._stopping.clear()
        self.error = None
        self._thread = threading.Thread(target=self._run, args=(sink,), name="camera-k4a", daemon=True)
        self._thread.start()

    def _read_intrinsics(self, device: Any) -> CameraIntrinsics:
        return camera_intrinsics(device.calibration, self._k4a.CalibrationType.COLOR, (COLOR_WIDTH_PX, COLOR_HEIGHT_PX))

    def _run(self, sink: Sink[RGBDFrame]) -> None:
        clock = DeviceClock(self._host_ns)
        timeout_error = getattr(self._k4a, "K4ATimeoutException", ())
        seq = 0
        while not self._stopping.is_set():
            try:
                capture = self._device.get_capture(timeout=self.get_timeout_ms)
            except timeout_error:
                continue
            except Exception as e:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
                if not self._stopping.is_set():
                    self.error = e
                    log.error("Azure Kinect capture failed: %s", e)
                return
            frame = self._to_frame(capture, clock, seq)
            if frame is None:
                continue
            sink(frame)
            seq += 1

    def _to_frame(self, capture: Any, clock: DeviceClock, seq: int) -> RGBDFrame | None:
        color, depth = capture.color, capture.transformed_depth
        if color is None or depth is None:
            log.debug("capture without color or depth skipped")
            return None
        depth_mm = np.ascontiguousarray(depth, dtype=np.uint16)
        if self.color_format == "mjpg":       # the device's JPEG bytes; decoded by whoever reads the color
            if depth_mm.shape != (COLOR_HEIGHT_PX, COLOR_WIDTH_PX):
                log.warning("depth %s not registered to the %dx%d color; capture skipped", depth_mm.shape,
                            COLOR_WIDTH_PX, COLOR_HEIGHT_PX)
                return None
            return EncodedColorFrame(stamp_ns=clock.to_host_ns(capture.color_timestamp_usec),
                                     encoded=np.asarray(color, np.uint8).tobytes(), decode=jpeg_to_rgb,
                                     depth_mm=depth_mm, intrinsics=self.intrinsics, seq=seq)
        if depth_mm.shape != color.shape[:2]:
            log.warning("depth %s not registered to color %s; capture skipped", depth_mm.shape, color.shape)
            return None
        return RGBDFrame(stamp_ns=clock.to_host_ns(capture.color_timestamp_usec), color_rgb=bgra_to_rgb(color),
                         depth_mm=depth_mm, intrinsics=self.intrinsics, seq=seq)

    def up_camera(self, timeout_ms: int = 100) -> np.ndarray | None:
        """Unit vector pointing up (against gravity) in the color camera frame, from one IMU sample.

        The accelerometer of a resting camera measures +g upwards; it is rotated from the accelerometer
        frame to the color frame with the device calibration. None if no sample arrives in time."""
        if self._device is None:
            raise DriverError("up_camera() needs a started camera")
        try:
            sample = self._device.get_imu_sample(timeout=timeout_ms)
        except Exception as e:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
            log.warning("no IMU sample: %s", e)
            return None
        if not sample:
            return None
        return up_from_accel(self._device.calibration, self._k4a, sample["acc_sample"])

    def stop(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._device is not None:
            try:
                self._device.stop()
            except Exception as e:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
                log.warning("Azure Kinect stop: %s", e)
            self._device = None
