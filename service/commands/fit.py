"""`labelbot fit POINTS.json`: fit the 3D box to six feature points and run the orientation check.

POINTS.json maps each of P0, P1, P2, P3, Aux1, Aux2 to one point [x, y, z] or a list of samples
[[x, y, z], ...] (camera optical frame, metres); samples are combined with ``robust_point``.
Exit code: 0 accepted, 1 rejected by the orientation check, 2 bad input.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:   # numpy is imported where it is used (start-up cost of `labelbot fit --help`)
    import numpy as np

    from labelbot.service.geometry.cuboid import Cuboid


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("points", metavar="POINTS.json", help="feature points (camera frame, metres)")
    parser.add_argument("--method", choices=("default", "paper"), default="default",
                        help="box fit: 'default' (upright, orthonormal) or 'paper' (eq. 1-7); default: default")
    up = parser.add_mutually_exclusive_group()
    up.add_argument("--up", nargs=3, type=float, metavar=("X", "Y", "Z"),
                    help="world up direction in the camera frame (default: 0 -1 0)")
    up.add_argument("--tilt-deg", type=float, help="camera pitched down by this many degrees")
    parser.add_argument("--tolerance-deg", type=float, default=3.0,
                        help="orientation check tolerance in degrees (default: 3)")
    parser.add_argument("--min-inliers", type=int, default=10,
                        help="inliers needed when a point is given as samples (default: 10)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    frame = parser.add_argument_group(
        "snap to a frame", "with all three, the result adds \"snapped\": the box refined against that frame's points "
                           "by the service's own snap (the final refit's, from this one view)")
    frame.add_argument("--color", metavar="C", help="colour image of the frame the points were taken in")
    frame.add_argument("--depth", metavar="D", help="its 16-bit depth image, registered to the colour")
    frame.add_argument("--intrinsics", metavar="K.json", help="its intrinsics JSON (as `labelbot inspect` takes)")


# six points of three numbers, or a few hundred samples each: a few hundred kB at most
MAX_POINTS_BYTES = 10_000_000


class _BadInput(Exception):
    pass


def _read_points(path: str, min_inliers: int) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:

    import numpy as np  # lazy: start-up cost (the command's parser and --help need none of it)

    from labelbot.service.geometry.cuboid import (  # lazy: start-up cost (the command's parser and --help need none of it)
        POINT_NAMES,
    )
    from labelbot.service.geometry.sampler import (  # lazy: start-up cost (the command's parser and --help need none of it)
        robust_point,
    )

    try:
        with open(path, "rb") as f:
            data = f.read(MAX_POINTS_BYTES + 1)
    except OSError as e:
        raise _BadInput(f"cannot read {path}: {e.strerror or e}") from None
    if len(data) > MAX_POINTS_BYTES:
        raise _BadInput(f"{path} is larger than {MAX_POINTS_BYTES // 1_000_000} MB; six points need far less")
    try:
        raw = json.loads(data.decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise _BadInput(f"{path} is not valid JSON: {e}") from None
    except RecursionError:
        raise _BadInput(f"{path} nests too deeply to be feature points") from None
    except ValueError as e:        # e.g. an integer of more digits than Python converts
        raise _BadInput(f"{path} holds a value that is not a usable number: {e}") from None
    if not isinstance(raw, dict):
        raise _BadInput(f"{path} must hold a JSON object mapping point names to coordinates")
    missing = [n for n in POINT_NAMES if n not in raw]
    if missing:
        raise _BadInput(f"missing feature point(s): {', '.join(missing)}")
    points: dict[str, np.ndarray] = {}
    info: dict[str, dict[str, Any]] = {}
    for name in POINT_NAMES:
        try:
            arr = np.asarray(raw[name], dtype=np.float64)
        except (TypeError, ValueError):
            raise _BadInput(f"{name} must be [x, y, z] or a list of [x, y, z] samples of numbers") from None
        if arr.shape == (3,):
            if not np.all(np.isfinite(arr)):
                raise _BadInput(f"{name} has NaN or infinite coordinates")
            points[name] = arr
            info[name] = {"point_m": arr.tolist(), "n_samples": 1, "n_inliers": 1, "spread_m": 0.0}
        elif arr.ndim == 2 and arr.shape[1] == 3 and arr.shape[0] > 0:
            s = robust_point(arr, min_inliers=min(min_inliers, arr.shape[0]))
            if not s.accepted or s.point_m is None:
                raise _BadInput(f"{name}: samples rejected: {s.reason}")
            points[name] = s.point_m
            info[name] = {"point_m": s.point_m.tolist(), "n_samples": s.n_samples,
                          "n_inliers": s.n_inliers, "spread_m": s.spread_m}
        else:
            raise _BadInput(f"{name} must be [x, y, z] or a list of [x, y, z] samples, got shape {arr.shape}")
    return points, info


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def run(args: argparse.Namespace) -> int:
    from labelbot.service.geometry.cuboid import (  # lazy: start-up cost (the command's parser and --help need none of it)
        GeometryError,
        fit,
        orientation_check,
        up_from_tilt,
    )

    try:
        points, info = _read_points(args.points, args.min_inliers)
        up = args.up if args.up is not None else (
            up_from_tilt(args.tilt_deg) if args.tilt_deg is not None else None)
        check = orientation_check(points, tolerance_deg=args.tolerance_deg)
        box = fit(points, method=args.method, up_camera=up)
    except (_BadInput, GeometryError) as e:
        print(f"labelbot fit: {e}", file=sys.stderr)
        return 2
    result = {
        "check": {"accepted": check.accepted, "angle_p1p2_deg": check.angle_p1p2_deg,
                  "angle_aux_deg": check.angle_aux_deg, "difference_deg": check.difference_deg,
                  "tolerance_deg": check.tolerance_deg},
        "box": {"method": box.method, "dimensions_m": box.dimensions_m.tolist(),
                "center_m": box.center_m.tolist(), "rotation": box.rotation.tolist(),
                "corners_m": box.corners().tolist()},
        "points": {n: {k: (_num(v) if isinstance(v, float) else v) for k, v in d.items()}
                   for n, d in info.items()},
    }
    frame_args = (args.color, args.depth, args.intrinsics)
    if any(frame_args):
        try:
            result["snapped"] = _snapped(box, *frame_args)
        except (ValueError, GeometryError) as e:
            print(f"labelbot fit: {e}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        verdict = "ACCEPTED" if check.accepted else "REJECTED"
        L, W, H = box.dimensions_m
        cx, cy, cz = box.center_m
        print(f"orientation check: {verdict}  P1->P2 {check.angle_p1p2_deg:.2f} deg, "
              f"Aux1->Aux2 {check.angle_aux_deg:.2f} deg, difference {check.difference_deg:.2f} deg "
              f"(tolerance {check.tolerance_deg:g} deg)")
        print(f"box ({box.method}): length {L:.3f} m, width {W:.3f} m, height {H:.3f} m")
        print(f"centre (camera frame): x {cx:.3f} m, y {cy:.3f} m, z {cz:.3f} m")
        snapped = result.get("snapped")
        if snapped is not None:
            sL, sW, sH = snapped["dimensions_m"]
            print(f"snapped to the frame ({snapped['shape']}): length {sL:.3f} m, width {sW:.3f} m, "
                  f"height {sH:.3f} m")
        for n, d in info.items():
            if d["n_samples"] > 1:
                print(f"  {n}: {d['n_inliers']}/{d['n_samples']} samples kept, "
                      f"spread {d['spread_m'] * 1000:.1f} mm")
    return 0 if check.accepted else 1


def _snapped(box: Cuboid, color_path: str | None, depth_path: str | None, intrinsics_path: str | None,
             ) -> dict[str, Any]:
    """The box snapped to the frame's points by the service's own snap (``snap.final_box`` with this one
    view: the points in and around the box, its support, its faces), in the box schema plus the snap's
    shape and where each face came from."""

    import numpy as np  # lazy: start-up cost (the command's parser and --help need none of it)

    from labelbot.service.commands.frames import load_frame  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.commands.propose import box_json  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.geometry.cuboid import (  # lazy: start-up cost (the command's parser and --help need none of it)
        Cuboid,
        GeometryError,
    )
    from labelbot.service.geometry.refine import box_cloud  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.geometry.snap import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ObjectView,
        final_box,
    )
    from labelbot.wire.spatial import is_rotation  # lazy: start-up cost (the command's parser and --help need none of it)

    if not (color_path and depth_path and intrinsics_path):
        raise ValueError("--color, --depth and --intrinsics go together (give all three or none)")
    _, depth, intr = load_frame(color_path, depth_path, intrinsics_path)
    T = np.asarray(box.T_frame_object, float)
    if not is_rotation(T[:3, :3], tol=1e-6):
        raise GeometryError("the paper's box is not a rigid pose; snap the default method's box (--method default)")
    points = box_cloud(depth, intr, np.eye(4), T, box.dimensions_m, 0.12)
    if points is None:
        raise GeometryError("the box is not in front of the camera of that frame")
    fb = final_box([ObjectView(points, np.eye(4), T)], box.dimensions_m)
    snapped = Cuboid(np.asarray(fb.dimensions_m, float), T @ fb.T_prior_final, "snapped")
    out = box_json(snapped)
    out.update(shape=fb.snap.shape, faces=dict(fb.snap.faces), points=int(len(points)),
               reason=fb.snap.reason or None)
    return out
