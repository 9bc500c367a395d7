"""Reading one RGB-D frame from files for the commands that check a camera set-up (`inspect`,
`propose`, `fit --depth`): a colour image, a depth image registered to it and the intrinsics JSON.

The intrinsics JSON is ``{width, height, K[, distortion]}`` or ``{width, height, fx, fy, cx, cy}``
with an optional ``depth_scale`` (depth units per metre, default 1000 = millimetres; TUM's PNGs
are 5000). Every problem is a ``ValueError`` whose text is one line naming the file.
"""
from __future__ import annotations

import json
import pathlib
from typing import Any

import numpy as np

from labelbot.drivers.hands import MAX_IMAGE_PIXELS
from labelbot.wire.types import CameraIntrinsics

MAX_JSON_BYTES = 1_000_000


def imread(path: str, flags: int, what: str) -> np.ndarray | None:
    """The image through the header guard (labelbot.wire.images): PNG, JPEG, PNM or TIFF, refused
    from its header beyond the hand tracker's MAX_IMAGE_PIXELS; ValueError with one line."""
    from labelbot.wire.images import ImageError, read_image  # lazy: start-up cost (the command's parser and --help need none of it)

    if not pathlib.Path(path).is_file():
        raise ValueError(f"cannot read {what} {path!r}: no such file")
    try:
        return read_image(path, flags=flags, max_pixels=MAX_IMAGE_PIXELS, what=what,
                          formats=("jpeg", "png", "pnm", "tiff"))
    except ImageError as exc:
        if "declares" in str(exc):
            raise ValueError(str(exc)) from None
        raise ValueError(f"cannot read {what} {path!r}: {exc}") from None


def read_color(path: str) -> np.ndarray:
    """The colour image as RGB uint8 (H, W, 3)."""
    import cv2  # lazy: start-up cost (the command's parser and --help need none of it)

    bgr = imread(path, cv2.IMREAD_COLOR, "image")
    if bgr is None:
        raise ValueError(f"cannot read image {path!r} (missing, unreadable or not an image)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_intrinsics(path: str) -> tuple[CameraIntrinsics, float]:
    """(intrinsics, depth_scale) from the intrinsics JSON."""
    try:
        raw = pathlib.Path(path).read_bytes()[:MAX_JSON_BYTES + 1]
        if len(raw) > MAX_JSON_BYTES:
            raise ValueError(f"intrinsics {path!r} is larger than {MAX_JSON_BYTES // 1000} kB")
        spec: Any = json.loads(raw.decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"cannot read intrinsics {path!r}: {exc}") from None
    if not isinstance(spec, dict):
        raise ValueError(f"intrinsics {path!r} must be a JSON object (width, height and K or fx fy cx cy)")
    try:
        intrinsics = CameraIntrinsics.from_dict(spec)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"intrinsics {path!r} are invalid (need width, height and K or "
                         f"fx fy cx cy): {exc!r}") from None
    try:
        depth_scale = float(spec.get("depth_scale", 1000.0))
    except (TypeError, ValueError):
        raise ValueError(f"intrinsics {path!r}: depth_scale must be a number") from None
    if not np.isfinite(depth_scale) or depth_scale <= 0:
        raise ValueError(f"intrinsics {path!r}: depth_scale must be positive, got {depth_scale}")
    return intrinsics, depth_scale


def read_depth(path: str, intrinsics: CameraIntrinsics, depth_scale: float) -> np.ndarray:
    """The depth image in millimetres (uint16, 0 = no reading), checked against the intrinsics."""
    import cv2  # lazy: start-up cost (the command's parser and --help need none of it)

    raw = imread(path, cv2.IMREAD_UNCHANGED, "depth image")
    if raw is None:
        raise ValueError(f"cannot read depth image {path!r}")
    if raw.ndim != 2 or raw.dtype not in (np.uint16, np.uint8):
        raise ValueError(f"depth image {path!r} must be single-channel 16-bit, got shape {raw.shape} {raw.dtype}")
    if raw.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth image {path!r} is {raw.shape[1]}x{raw.shape[0]} but the intrinsics say "
                         f"{intrinsics.width}x{intrinsics.height}")
    if depth_scale == 1000.0:
        return raw.astype(np.uint16)
    return np.clip(np.round(raw.astype(np.float64) * (1000.0 / depth_scale)), 0, 65535).astype(np.uint16)


def load_depth(depth_path: str, intrinsics_path: str) -> tuple[np.ndarray, CameraIntrinsics]:
    """(depth_mm uint16 (H, W), intrinsics); depth converted to mm by the JSON's depth_scale."""
    intrinsics, scale = read_intrinsics(intrinsics_path)
    return read_depth(depth_path, intrinsics, scale), intrinsics


def load_frame(color_path: str, depth_path: str, intrinsics_path: str) -> tuple[np.ndarray, np.ndarray,
                                                                                 CameraIntrinsics]:
    """(color RGB, depth mm, intrinsics) of one registered RGB-D frame, checked against each other."""
    depth, intrinsics = load_depth(depth_path, intrinsics_path)
    color = read_color(color_path)
    if color.shape[:2] != depth.shape:
        raise ValueError(f"image {color_path!r} is {color.shape[1]}x{color.shape[0]} but the depth image is "
                         f"{depth.shape[1]}x{depth.shape[0]}; depth must be registered to colour")
    return color, depth, intrinsics
