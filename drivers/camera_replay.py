"""Replays recorded RGB-D frames as a :class:`Camera`.

Two folder layouts are read:

* a labelbot session/dataset: ``dataset.json`` (``camera`` = {width, height, K, distortion},
  ``views`` = [{id, stamp_ns, …}]) with ``views/<id>/color.png`` and ``views/<id>/depth.png``;
* a plain recording: ``camera.json`` (our intrinsics form or ``fx fy cx cy``, optional ``depth_scale``)
  with ``color/<name>.png|jpg`` and ``depth/<name>.png|pgm`` paired by file stem (or, without those
  folders, ``<x>color<y>.png`` beside ``<x>depth<y>.png``) and an optional ``stamps.txt`` (one stamp per
  frame in name order: integer nanoseconds, or seconds with a decimal point).

Depth is converted to uint16 millimetres: ``depth_mm = raw · 1000 / depth_scale`` (1000 = already mm,
5000 = TUM). Frames that are missing or unreadable are skipped with a logged reason (kept in
``skipped``). Without stamps, frame i is stamped ``i / rate`` seconds (30 Hz when ``rate_hz`` is None).
When looping, each pass is shifted by the recording's span plus one period so stamps keep increasing.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import re
import threading
import time
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from typing import Any

import cv2
import numpy as np

from labelbot.drivers.interfaces import Camera, DriverError, Sink
from labelbot.wire.images import MAX_FRAME_PIXELS, ImageError, read_image
from labelbot.wire.types import CameraIntrinsics, RGBDFrame

log = logging.getLogger(__name__)

DEFAULT_PERIOD_NS = 33_333_333
COLOR_SUFFIXES = (".png", ".jpg", ".jpeg")
_FORMATS = ("jpeg", "png", "pnm", "tiff")          # what the folder's images may be (read through the guard)
DEPTH_SUFFIXES = (".png", ".pgm", ".tif", ".tiff")


@dataclass(frozen=True)
class ReplayItem:
    """One recorded frame on disk."""

    name: str
    color_path: pathlib.Path
    depth_path: pathlib.Path
    stamp_ns: int | None


def _natural_key(name: str) -> list[int | str]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def _read_json(path: pathlib.Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise DriverError(f"{path} is not valid JSON: {e}") from None
    if not isinstance(data, dict):
        raise DriverError(f"{path} must hold a JSON object")
    return data


def _intrinsics(d: object, where: pathlib.Path) -> CameraIntrinsics:
    if not isinstance(d, dict):
        raise DriverError(f"{where}: camera must be an object with width, height and K (or fx fy cx cy)")
    try:
        return CameraIntrinsics.from_dict(d)
    except (KeyError, TypeError, ValueError) as e:
        raise DriverError(f"{where}: bad camera intrinsics ({type(e).__name__}: {e})") from None


def _parse_stamp(text: str, where: str) -> int:
    try:
        if "." in text or "e" in text.lower():
            return int((Decimal(text) * 1_000_000_000).to_integral_value())  # exact, unlike float
        return int(text)
    except (ValueError, InvalidOperation):
        raise DriverError(f"{where}: stamp {text!r} is neither integer ns nor decimal seconds") from None


def index_dataset(root: pathlib.Path) -> tuple[CameraIntrinsics, float | None, list[ReplayItem]]:
    """Reads a ``dataset.json`` folder: intrinsics, depth scale (None = mm) and the views in file order."""
    data = _read_json(root / "dataset.json")
    intr = _intrinsics(data.get("camera"), root / "dataset.json")
    views = data.get("views")
    if not isinstance(views, list):
        raise DriverError(f"{root / 'dataset.json'}: 'views' must be a list")
    items = []
    for i, v in enumerate(views):
        if not isinstance(v, dict) or "id" not in v:
            log.warning("dataset view #%d has no id; skipped", i)
            continue
        vid = str(v["id"])
        stamp = v.get("stamp_ns")
        items.append(ReplayItem(vid, root / "views" / vid / "color.png", root / "views" / vid / "depth.png",
                                None if stamp is None else int(stamp)))
    scale = data.get("depth_scale")
    return intr, None if scale is None else float(scale), items


def index_plain(root: pathlib.Path) -> tuple[CameraIntrinsics, float | None, list[ReplayItem]]:
    """Reads a ``camera.json`` + ``color/`` + ``depth/`` folder (or ``*color*`` / ``*depth*`` file pairs)."""
    cam = _read_json(root / "camera.json")
    intr = _intrinsics(cam, root / "camera.json")
    pairs: list[tuple[str, pathlib.Path, pathlib.Path]] = []
    if (root / "color").is_dir():
        depth_by_stem = {p.stem: p for p in sorted((root / "depth").glob("*")) if p.suffix.lower() in DEPTH_SUFFIXES}
        for c in sorted((root / "color").iterdir(), key=lambda p: _natural_key(p.name)):
            if c.suffix.lower() in COLOR_SUFFIXES:
                pairs.append((c.stem, c, depth_by_stem.get(c.stem, root / "depth" / f"{c.stem}.png")))
    else:
        for c in sorted(root.glob("*color*"), key=lambda p: _natural_key(p.name)):
            if c.suffix.lower() in COLOR_SUFFIXES:
                pairs.append((c.stem, c, c.with_name(c.name.replace("color", "depth"))))
    if not pairs:
        raise DriverError(f"{root}: no color images (expected color/*.png or *color*.png)")
    stamps: list[int | None] = [None] * len(pairs)
    stamps_file = root / "stamps.txt"
    if stamps_file.exists():
        lines = [ln.split()[0] for ln in stamps_file.read_text(encoding="utf-8").splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")]
        if len(lines) != len(pairs):
            raise DriverError(f"{stamps_file}: {len(lines)} stamps for {len(pairs)} color images")
        stamps = [_parse_stamp(t, str(stamps_file)) for t in lines]
    scale = cam.get("depth_scale")
    items = [ReplayItem(name, c, d, s) for (name, c, d), s in zip(pairs, stamps)]
    return intr, None if scale is None else float(scale), items


class ReplayCamera(Camera):
    """``rate_hz=None`` delivers as fast as the sink takes frames; ``depth_scale`` overrides the file's."""

    def __init__(self, folder: str | pathlib.Path, rate_hz: float | None = None, loop: bool = False,
                 depth_scale: float | None = None, restamp: bool = False) -> None:
        """``restamp``: stamp each frame with the host clock when it is sent (to feed a live service)
        instead of the recording's stamps."""
        if rate_hz is not None and rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive or None, got {rate_hz}")
        if depth_scale is not None and depth_scale <= 0:
            raise ValueError(f"depth_scale must be positive, got {depth_scale}")
        self.folder = pathlib.Path(folder)
        self.rate_hz = rate_hz
        self.loop = loop
        self.depth_scale = depth_scale
        self.restamp = restamp
        self._intrinsics: CameraIntrinsics | None = None
        self._items: list[ReplayItem] = []
        self._scale = 1000.0
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self.skipped: list[tuple[str, str]] = []  # (frame name, reason)
        self.frames_sent = 0

    @property
    def intrinsics(self) -> CameraIntrinsics:
        if self._intrinsics is None:
            raise DriverError("ReplayCamera.intrinsics is valid only after start()")
        return self._intrinsics

    def open(self) -> None:
        """Indexes the folder (done by ``start``; call it early to validate)."""
        if not self.folder.is_dir():
            raise DriverError(f"replay folder not found: {self.folder}")
        if (self.folder / "dataset.json").is_file():
            intr, scale, items = index_dataset(self.folder)
        elif (self.folder / "camera.json").is_file():
            intr, scale, items = index_plain(self.folder)
        else:
            raise DriverError(f"{self.folder}: neither dataset.json nor camera.json found")
        self._intrinsics, self._items = intr, items
        self._scale = self.depth_scale or scale or 1000.0

    def start(self, sink: Sink[RGBDFrame]) -> None:
        if self._thread is not None:
            raise DriverError("ReplayCamera already started")
        self.open()
        self._stopping.clear()
        self._thread = threading.Thread(target=self._run, args=(sink,), name="camera-replay", daemon=True)
        self._thread.start()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Blocks until a non-looping replay has sent everything; True if it has."""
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

    # -- worker ------------------------------------------------------------------------------------
    def _stamps(self) -> list[int]:
        period_ns = int(1e9 / self.rate_hz) if self.rate_hz else DEFAULT_PERIOD_NS
        return [it.stamp_ns if it.stamp_ns is not None else i * period_ns for i, it in enumerate(self._items)]

    def _run(self, sink: Sink[RGBDFrame]) -> None:
        stamps = self._stamps()
        period_ns = int(1e9 / self.rate_hz) if self.rate_hz else DEFAULT_PERIOD_NS
        span_ns = (max(stamps) - min(stamps) + period_ns) if stamps else period_ns
        t_next = time.monotonic()
        seq, pass_index = 0, 0
        while not self._stopping.is_set():
            for item, stamp in zip(self._items, stamps):
                if self._stopping.is_set():
                    return
                frame = self._load(item, stamp + pass_index * span_ns, seq)
                if frame is None:
                    continue
                if self.rate_hz:
                    t_next += 1.0 / self.rate_hz
                    if self._stopping.wait(max(0.0, t_next - time.monotonic())):
                        return
                if self.restamp:
                    frame = dataclasses.replace(frame, stamp_ns=time.time_ns())
                sink(frame)
                seq += 1
                self.frames_sent += 1
            pass_index += 1
            if not self.loop or seq == 0:
                if self.loop:
                    log.error("replay loop stopped: no frame of %s is readable", self.folder)
                return

    def _skip(self, item: ReplayItem, reason: str) -> None:
        log.warning("replay frame %s skipped: %s", item.name, reason)
        self.skipped.append((item.name, reason))

    def _load(self, item: ReplayItem, stamp_ns: int, seq: int) -> RGBDFrame | None:

        for path in (item.color_path, item.depth_path):
            if not path.is_file():
                self._skip(item, f"missing {path.name}")
                return None
        try:        # through the header guard: a file declaring gigapixels is refused, not decoded
            bgr = read_image(item.color_path, max_pixels=MAX_FRAME_PIXELS, what="color image", formats=_FORMATS)
        except ImageError as exc:
            self._skip(item, f"unreadable color image {item.color_path.name} ({exc})")
            return None
        try:
            raw = read_image(item.depth_path, flags=cv2.IMREAD_UNCHANGED, max_pixels=MAX_FRAME_PIXELS,
                             what="depth image", formats=_FORMATS)
        except ImageError as exc:
            self._skip(item, f"unreadable depth image {item.depth_path.name} ({exc})")
            return None
        if raw.ndim != 2 or raw.dtype not in (np.uint16, np.float32):
            self._skip(item, f"depth {item.depth_path.name} is {raw.dtype} {raw.shape}, need one-channel 16-bit")
            return None
        intr = self.intrinsics
        if bgr.shape[:2] != (intr.height, intr.width) or raw.shape != bgr.shape[:2]:
            self._skip(item, f"size mismatch: color {bgr.shape[1]}x{bgr.shape[0]}, depth {raw.shape[1]}x"
                             f"{raw.shape[0]}, camera {intr.width}x{intr.height}")
            return None
        if self._scale == 1000.0 and raw.dtype == np.uint16:
            depth_mm = raw
        else:
            depth_mm = np.clip(np.rint(raw.astype(np.float64) * (1000.0 / self._scale)), 0, 65535).astype(np.uint16)
        return RGBDFrame(stamp_ns=int(stamp_ns), color_rgb=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
                         depth_mm=depth_mm, intrinsics=intr, seq=seq)
