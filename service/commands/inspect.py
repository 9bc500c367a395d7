"""`labelbot inspect IMAGE...`: hands, handedness, gesture and index fingertip in images.

Checks a camera set-up with the same hand tracker and gesture classifier the service uses.
Pixels are (u right, v down), pixel-centre origin; ``fingertip_m`` is in the camera optical frame
(x right, y down, z forward), metres, from a depth image registered to the color image.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import tempfile
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:   # imported where they are used (start-up cost of `labelbot inspect --help`)
    import numpy as np

    from labelbot.dialogs.gestures import GestureResult
    from labelbot.drivers.interfaces import HandTracker
    from labelbot.wire.types import CameraIntrinsics, HandsObservation

    Classifier = Callable[[np.ndarray], GestureResult]

INDEX_FINGERTIP = 8


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="color images (any format OpenCV reads)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per image, one per line")
    parser.add_argument("--draw", metavar="DIR", help="write an annotated copy of each image into DIR")
    parser.add_argument("--depth", metavar="PNG", help="depth image registered to the color image(s)")
    parser.add_argument("--intrinsics", metavar="JSON",
                        help="color intrinsics: {width, height, K[, distortion]} or {width, height, fx, fy, cx, cy}, "
                             "optional depth_scale (depth units per metre, default 1000 = mm)")
    parser.add_argument("--mirrored", action="store_true", help="the images are mirrored (selfie view)")
    parser.add_argument("--model", metavar="PATH", help="MediaPipe hand_landmarker.task (default: installed one)")
    parser.add_argument("--debug", action="store_true", help="also show MediaPipe's and LiteRT's native INFO lines")


def run(args: argparse.Namespace) -> int:
    if bool(args.depth) != bool(args.intrinsics):
        print("labelbot inspect: --depth and --intrinsics go together (give both or neither)", file=sys.stderr)
        return 2


    from labelbot.service.adapters.logs import (  # lazy: start-up cost (the command's parser and --help need none of it)
        quiet_native_logs,
    )

    if not args.debug:
        quiet_native_logs()  # MediaPipe/LiteRT print ~12 INFO lines per call otherwise
    from labelbot.drivers.hands import MediaPipeHandTracker  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.drivers.interfaces import DriverError  # lazy: start-up cost (the command's parser and --help need none of it)

    depth = None
    if args.depth:
        try:
            from labelbot.service.commands.frames import (  # lazy: start-up cost (the command's parser and --help need none of it)
                load_depth,
            )

            depth = load_depth(args.depth, args.intrinsics)
        except ValueError as exc:
            print(f"labelbot inspect: {exc}", file=sys.stderr)
            return 2
    classify = _gesture_classifier()
    draw_dir = pathlib.Path(args.draw) if args.draw else None
    if draw_dir is not None:
        draw_dir.mkdir(parents=True, exist_ok=True)

    failed = False
    try:
        tracker = MediaPipeHandTracker(args.model, mode="image", mirrored_input=args.mirrored)
        tracker.open()
    except DriverError as exc:
        print(f"labelbot inspect: {exc}", file=sys.stderr)
        return 2
    with tracker:
        for image_path in args.images:
            try:
                report, color_rgb, observation = _inspect_one(tracker, classify, image_path, depth)
            except ValueError as exc:
                print(f"labelbot inspect: {exc}", file=sys.stderr)
                failed = True
                continue
            print(json.dumps(report) if args.json else _text(report), flush=True)
            if draw_dir is not None:
                _write_drawing(draw_dir, image_path, color_rgb, observation, report)
    return 2 if failed else 0


def _inspect_one(tracker: HandTracker, classify: Classifier | None, image_path: str,
                 depth: tuple[np.ndarray, CameraIntrinsics] | None,
                 ) -> tuple[dict[str, Any], np.ndarray, HandsObservation]:
    import cv2  # lazy: start-up cost (the command's parser and --help need none of it)
    import numpy as np  # lazy: start-up cost (the command's parser and --help need none of it)

    from labelbot.service.commands.frames import imread  # lazy: start-up cost (the command's parser and --help need none of it)

    bgr = imread(image_path, cv2.IMREAD_COLOR, "image")
    if bgr is None:
        raise ValueError(f"cannot read image {image_path!r} (missing, unreadable or not an image)")
    color_rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    height_px, width_px = color_rgb.shape[:2]
    if depth is not None:
        depth_mm, intrinsics = depth
        if depth_mm.shape != (height_px, width_px):
            raise ValueError(f"image {image_path!r} is {width_px}x{height_px} but the depth image is "
                             f"{depth_mm.shape[1]}x{depth_mm.shape[0]}; depth must be registered to color")
    observation = tracker.detect(color_rgb, stamp_ns=0)
    hands = []
    for hand in observation.hands:
        fingertip_px = hand.landmarks_px[INDEX_FINGERTIP]
        entry: dict[str, Any] = {"handedness": hand.handedness, "handedness_score": round(hand.score, 4)}
        if classify is None:
            entry.update(gesture=None, gesture_score=None)
        else:
            gesture = classify(hand.landmarks_px)
            entry.update(gesture=gesture.name, gesture_score=round(float(gesture.score), 4))
        entry["landmarks_px"] = [[round(float(u), 2), round(float(v), 2)] for u, v in hand.landmarks_px]
        entry["fingertip_px"] = [round(float(fingertip_px[0]), 2), round(float(fingertip_px[1]), 2)]
        if depth is not None:
            from labelbot.service.geometry.fingertip import (  # lazy: start-up cost (the parser and --help need none)
                fingertip_point,
            )

            point = fingertip_point(depth[0], np.asarray(fingertip_px, dtype=np.float64), depth[1])
            entry["fingertip_m"] = (None if point.point_m is None
                                    else [round(float(c), 5) for c in np.asarray(point.point_m).ravel()])
            entry["fingertip_depth_reason"] = point.reason
        hands.append(entry)
    report = {"image": image_path, "width": width_px, "height": height_px, "hands": hands}
    return report, color_rgb, observation


def _gesture_classifier() -> Classifier | None:
    try:
        from labelbot.dialogs.gestures import classify  # lazy: start-up cost (the command's parser and --help need none of it)
    except ImportError as exc:
        print(f"labelbot inspect: no gesture classifier ({exc}); gestures are reported as null", file=sys.stderr)
        return None
    return classify



def _text(report: dict[str, Any]) -> str:
    lines = [f"{report['image']}: {report['width']}x{report['height']}, {len(report['hands'])} hand(s)"]
    for hand in report["hands"]:
        gesture = "?" if hand["gesture"] is None else f"{hand['gesture']} ({hand['gesture_score']:.2f})"
        u, v = hand["fingertip_px"]
        line = (f"  {hand['handedness']:<5} hand ({hand['handedness_score']:.2f})  gesture {gesture}  "
                f"index fingertip u={u:.1f} v={v:.1f} px")
        if "fingertip_m" in hand:
            point = hand["fingertip_m"]
            line += (f"  xyz=({point[0]:.3f}, {point[1]:.3f}, {point[2]:.3f}) m" if point is not None
                     else f"  no 3D point: {hand['fingertip_depth_reason']}")
        lines.append(line)
    return "\n".join(lines)


def _write_drawing(draw_dir: pathlib.Path, image_path: str, color_rgb: np.ndarray, observation: HandsObservation,
                   report: dict[str, Any]) -> None:
    import cv2  # lazy: start-up cost (the command's parser and --help need none of it)

    from labelbot.drivers.hands import HAND_CONNECTIONS  # lazy: start-up cost (the command's parser and --help need none of it)

    canvas = cv2.cvtColor(color_rgb, cv2.COLOR_RGB2BGR)
    scale = max(1, round(max(canvas.shape[:2]) / 640))
    for hand, entry in zip(observation.hands, report["hands"]):
        color_bgr = (0, 200, 255) if hand.handedness == "right" else (255, 160, 0)
        points = [(int(round(u)), int(round(v))) for u, v in hand.landmarks_px]
        for a, b in HAND_CONNECTIONS:
            cv2.line(canvas, points[a], points[b], color_bgr, 2 * scale, cv2.LINE_AA)
        for i, p in enumerate(points):
            cv2.circle(canvas, p, (6 if i == INDEX_FINGERTIP else 3) * scale,
                       (0, 0, 255) if i == INDEX_FINGERTIP else (255, 255, 255), -1, cv2.LINE_AA)
        label = f"{hand.handedness} {entry['gesture'] or '?'}"
        u0 = max(0, min(p[0] for p in points))
        v0 = max(20 * scale, min(p[1] for p in points) - 8 * scale)
        cv2.putText(canvas, label, (u0, v0), cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale, (0, 0, 0), 4 * scale, cv2.LINE_AA)
        cv2.putText(canvas, label, (u0, v0), cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale, color_bgr, 2 * scale, cv2.LINE_AA)
    ok, encoded = cv2.imencode(".png", canvas)
    if not ok:
        raise ValueError(f"cannot encode the drawing of {image_path!r}")
    target = draw_dir / f"{pathlib.Path(image_path).stem}_hands.png"
    fd, tmp = tempfile.mkstemp(dir=draw_dir, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(encoded.tobytes())
        os.replace(tmp, target)
    except BaseException:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise
