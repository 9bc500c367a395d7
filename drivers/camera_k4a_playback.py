"""An Azure Kinect recording (k4arecorder's ``.mkv``) played through the real SDK as a :class:`Camera`.

``[camera] driver = "k4a_playback"``, ``[camera.options] path = "FILE.mkv"``. The recording is read with
pyk4a's ``PyK4APlayback`` (the SDK's libk4arecord): its configuration, its factory calibration, its
captures and IMU samples. Each capture with colour and depth becomes a frame:

* colour as it was recorded: MJPG stays JPEG until read (an
  :class:`~labelbot.wire.types.EncodedColorFrame`, as from the live device), BGRA32 / NV12 / YUY2 → RGB;
* depth registered to colour (``registration``): by the SDK's own transformation where it works (its depth
  engine needs an OpenGL GPU), else on the CPU from the recording's calibration
  (``drivers/registration.py``); ``"auto"`` (the default) tries the SDK once and says which it uses;
* the colour camera's intrinsics and rational distortion from the recording's calibration at its colour
  mode (so the dataset's camera is the recording's);
* stamps from the recording's device clock (``color_timestamp_usec``), mapped to the host clock at the
  first frame as the live driver does (``DeviceClock``); with ``loop`` each pass is shifted by its
  captures' span plus one frame period, so stamps keep increasing; ``restamp``: the host clock at
  sending instead (a service far from the recording's time).

``rate = "recording"`` sends each frame at its place in the recording (the recorded frame rate, gaps
included); ``"fast"`` as fast as the sink takes frames. A recording without a colour or depth track, or
without calibration, is refused with one line (``DriverError``) when the driver opens it. With stderr on
a terminal a progress bar follows the recording (``progress``).
"""
from __future__ import annotations

import logging
import pathlib
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from labelbot.drivers.camera_k4a import DeviceClock
from labelbot.drivers.interfaces import Camera, DriverError, Sink
from labelbot.drivers.k4a_sdk import (
    COLOR_SIZES,
    DEPTH_SIZES,
    DepthToColor,
    camera_intrinsics,
    color_frame,
    load_pyk4a,
    sdk_output,
    sdk_said,
    up_from_accel,
)
from labelbot.wire.types import CameraIntrinsics, RGBDFrame

log = logging.getLogger(__name__)

FPS_PERIOD_US = {"FPS_5": 200_000, "FPS_15": 66_667, "FPS_30": 33_333}
IMU_SAMPLES = 200          # gravity: the mean of the first IMU samples (the IMU runs at 1.6 kHz: 0.12 s)


class KinectPlaybackCamera(Camera):
    """``path`` a k4arecorder ``.mkv``; ``rate`` "recording" or "fast"; ``loop`` play it again from the start;
    ``registration`` "auto" | "sdk" | "cpu"; ``restamp`` host-clock stamps at sending; ``progress`` a bar on
    a terminal."""

    def __init__(self, path: str, rate: Literal["recording", "fast"] = "recording", loop: bool = False,
                 registration: Literal["auto", "sdk", "cpu"] = "auto", restamp: bool = False, progress: bool = True,
                 loader: Callable[[], Any] = load_pyk4a, host_ns: Callable[[], int] = time.time_ns) -> None:
        if rate not in ("recording", "fast"):
            raise DriverError(f"[camera.options] rate: {rate!r} is not one of 'recording', 'fast'")
        if registration not in ("auto", "sdk", "cpu"):
            raise DriverError(f"[camera.options] registration: {registration!r} is not one of 'auto', 'sdk', 'cpu'")
        self.path = pathlib.Path(path).expanduser()
        self.rate, self.loop, self.restamp, self.progress = rate, bool(loop), bool(restamp), bool(progress)
        self.registration = registration
        self._loader, self._host_ns = loader, host_ns
        self._k4a: Any = None
        self._playback: Any = None
        self._intrinsics: CameraIntrinsics | None = None
        self._depth_to_color: DepthToColor | None = None
        self._up: np.ndarray | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self.color_format = ""
        self.period_us = FPS_PERIOD_US["FPS_30"]
        self.length_us = 0
        self.start_us = 0                                # the recording's first device time
        self.frames_sent = 0
        self.skipped = 0                                 # captures without colour or depth
        self.error: BaseException | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        if self._intrinsics is None:
            raise DriverError("KinectPlaybackCamera.intrinsics is valid only after start()")
        return self._intrinsics

    @property
    def registration_used(self) -> str | None:
        """"sdk" or "cpu" once the first depth image was registered."""
        return None if self._depth_to_color is None else self._depth_to_color.used

    def open(self) -> None:
        """Opens the recording and reads its configuration, calibration and gravity (``start`` does it)."""
        if not self.path.is_file():
            raise DriverError(f"{self.path}: no such recording")
        self._k4a = k4a = self._loader()
        playback = k4a.PyK4APlayback(self.path)
        with sdk_output() as said:
            try:
                playback.open()
                error = None
            except Exception as e:  # noqa: BLE001 - the SDK's K4AException: not a recording it can read
                error = str(e) or type(e).__name__
        if error is not None:
            raise DriverError(f"{self.path}: not an Azure Kinect recording the SDK can open ({sdk_said(said) or error})")
        try:
            self._read_recording(playback)
        except Exception:
            playback.close()
            raise
        self._playback = playback

    def _read_recording(self, playback: Any) -> None:
        k4a = self._k4a
        conf = playback.configuration
        depth_mode, color_res = conf["depth_mode"].name, conf["color_resolution"].name
        if not conf["color_track_enabled"] or color_res not in COLOR_SIZES:
            raise DriverError(f"{self.path}: the recording has no colour track (colour {color_res}); labelbot needs "
                              "colour and depth")
        if not conf["depth_track_enabled"] or depth_mode not in DEPTH_SIZES:
            raise DriverError(f"{self.path}: the recording has no depth track (depth mode {depth_mode}); labelbot "
                              "needs colour and depth")
        with sdk_output() as said:
            try:
                calibration, raw, error = playback.calibration, playback.calibration_raw, None
            except Exception as e:  # noqa: BLE001 - the SDK's K4AException: the attachment is missing or unreadable
                error = str(e) or type(e).__name__
        if error is not None:
            raise DriverError(f"{self.path}: the recording holds no calibration the SDK can read ({sdk_said(said) or error}"
                              "); k4arecorder stores it as the attachment calibration.json")
        self.color_format = conf["color_format"].name
        self.period_us = FPS_PERIOD_US.get(conf["camera_fps"].name, self.period_us)
        self.length_us = int(playback.length)
        self.start_us = int(conf["start_timestamp_offset_usec"])
        color_size, depth_size = COLOR_SIZES[color_res], DEPTH_SIZES[depth_mode]
        self._intrinsics = camera_intrinsics(calibration, k4a.CalibrationType.COLOR, color_size)
        self._depth_to_color = DepthToColor(
            k4a, calibration, self.registration, color_size, depth_size,
            make_calibration=lambda: k4a.Calibration.from_raw(raw, conf["depth_mode"], conf["color_resolution"]))
        self._up = self._gravity(playback, calibration) if conf["imu_track_enabled"] else None
        log.info("%s: %s colour %dx%d, depth %s, %.1f s, IMU %s", self.path.name, self.color_format, *color_size,
                 depth_mode, self.length_us / 1e6, "yes" if self._up is not None else "no")

    def _gravity(self, playback: Any, calibration: Any) -> np.ndarray | None:
        """The up vector in the colour camera from the mean of the recording's first IMU samples."""
        acc = []
        for _ in range(IMU_SAMPLES):
            try:
                sample = playback.get_next_imu_sample()
            except EOFError:
                break
            except Exception as e:  # noqa: BLE001 - a broken IMU track loses only gravity
                log.warning("%s: IMU track unreadable (%s); no gravity from it", self.path.name, e)
                break
            if sample:
                acc.append(sample["acc_sample"])
        if not acc or not np.all(np.isfinite(acc)) or np.linalg.norm(np.mean(acc, axis=0)) < 1.0:
            return None
        return up_from_accel(calibration, self._k4a, np.mean(acc, axis=0))

    def up_camera(self, timeout_ms: int = 100) -> np.ndarray | None:
        """Unit vector pointing up (against gravity) in the colour camera frame, from the recording's IMU
        (None without an IMU track)."""
        if self._playback is None and self._intrinsics is None:
            raise DriverError("up_camera() needs a started camera")
        return None if self._up is None else self._up.copy()

    def start(self, sink: Sink[RGBDFrame]) -> None:
        if self._thread is not None:
            raise DriverError("KinectPlaybackCamera already started")
        if self._playback is None:
            self.open()
        self._stopping.clear()
        self.error = None
        self._thread = threading.Thread(target=self._run, args=(sink,), name="camera-k4a-playback", daemon=True)
        self._thread.start()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Blocks until a playback without ``loop`` has sent everything; True if it has."""
        t = self._thread
        if t is None:
            return True
        t.join(timeout_s)
        return not t.is_alive()

    def stop(self) -> None:
        self._stopping.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
            self._thread = None
        if self._playback is not None:
            self._playback.close()
            self._playback = None

    # -- the playback thread ----------------------------------------------------------------------------
    def _run(self, sink: Sink[RGBDFrame]) -> None:
        bar = self._progress_bar()
        try:
            self._play(sink, bar)
        except Exception as e:  # noqa: BLE001 - any error of the SDK is reported here, never raised into its thread
            if not self._stopping.is_set():
                self.error = e
                log.error("%s: playback failed: %s", self.path.name, e)
        finally:
            if bar is not None:
                bar.close()
        log.info("%s: %d frames played (%s registration), %d captures without colour or depth", self.path.name,
                 self.frames_sent, self.registration_used or "no", self.skipped)

    def _play(self, sink: Sink[RGBDFrame], bar: Any) -> None:
        clock = DeviceClock(self._host_ns)
        first_us = last_us = -1              # the first pass's first and last capture (device µs)
        pass_us = 0                          # one pass as the stamps see it: its captures' span plus a period
        t0 = time.monotonic()
        n_pass, seq = 0, 0
        while not self._stopping.is_set():
            capture = self._next_capture()
            if capture is None:                            # the end of the recording
                if bar is not None:
                    bar.update(bar.total - bar.n)
                if not self.loop or seq == 0:
                    return
                pass_us = pass_us or last_us - first_us + self.period_us
                n_pass += 1
                self._playback.seek(0)
                if bar is not None:
                    bar.reset()
                    bar.set_description(f"{self.path.name} (pass {n_pass + 1})")
                continue
            raw_us = int(capture.color_timestamp_usec)
            if n_pass == 0:
                first_us = raw_us if first_us < 0 else first_us
                last_us = raw_us
            usec = raw_us + n_pass * pass_us
            wait_s = t0 + (usec - first_us) / 1e6 - time.monotonic()
            if self.rate == "recording" and self._stopping.wait(max(0.0, wait_s)):
                return
            frame = self._frame(capture, clock, usec, seq)
            if frame is None:
                continue
            sink(frame)
            seq += 1
            self.frames_sent += 1
            if bar is not None:
                bar.update(max(0.0, min(bar.total, (raw_us - self.start_us) / 1e6) - bar.n))

    def _next_capture(self) -> Any:
        try:
            return self._playback.get_next_capture()
        except EOFError:
            return None

    def _frame(self, capture: Any, clock: DeviceClock, usec: int, seq: int) -> RGBDFrame | None:
        color, depth = capture.color, capture.depth
        if color is None or depth is None:
            self.skipped += 1
            log.debug("capture at %d us without colour or depth skipped", usec)
            return None
        assert self._depth_to_color is not None
        depth_mm = self._depth_to_color(np.asarray(depth))
        stamp_ns = time.time_ns() if self.restamp else clock.to_host_ns(usec)
        return color_frame(color, self.color_format, depth_mm, self.intrinsics, stamp_ns, seq)

    def _progress_bar(self) -> Any:
        """A tqdm bar over the recording's seconds when stderr is a terminal (and ``progress``), else None."""
        if not self.progress or not sys.stderr.isatty():
            return None
        return tqdm(total=round(self.length_us / 1e6, 1), desc=self.path.name, unit="s", file=sys.stderr,
                    bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s recorded [{elapsed}<{remaining}]")
