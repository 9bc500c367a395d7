"""`labelbot propose`: the box of the object under one touched pixel of one RGB-D frame.

What the service does after "Touch the <name>": the object around the touched point found in depth
and colour, an upright box proposed with its mask and a confidence, or refused with the reason
(docs/geometry.md, "One touch"). For checking a camera set-up and for tests on real frames.
Exit code: 0 a proposal, 1 none (one line says why), 2 bad input.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

EXAMPLE = ("example:\n  labelbot propose --color rgb.png --depth depth.png --intrinsics camera.json --touch 320 240 "
           "--draw proposal.png\n\n"
           "The intrinsics JSON is the one `labelbot inspect` takes: {width, height, K[, distortion]} or\n"
           "{width, height, fx, fy, cx, cy}, with depth_scale (depth units per metre, default 1000).\n"
           "Depth must be registered to the colour image. The box is in the camera optical frame\n"
           "(x right, y down, z forward; metres), corners in the order of docs/conventions.md.\n\n"
           "exit codes: 0 a proposal, 1 no proposal (the reason is printed), 2 bad input")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--color", required=True, metavar="C", help="colour image (any format OpenCV reads)")
    parser.add_argument("--depth", required=True, metavar="D", help="16-bit depth image registered to the colour")
    parser.add_argument("--intrinsics", required=True, metavar="K.json", help="colour intrinsics and depth_scale")
    parser.add_argument("--touch", required=True, nargs=2, type=float, metavar=("U", "V"),
                        help="the touched pixel (u right, v down)")
    parser.add_argument("--up", nargs=3, type=float, metavar=("X", "Y", "Z"),
                        help="world up in the camera frame (default: estimated from the floor or a table in view)")
    parser.add_argument("--draw", metavar="OUT.png", help="write the frame with the proposal drawn on it")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _num(x: float) -> float | None:
    return round(float(x), 6) if math.isfinite(float(x)) else None


def box_json(cuboid: Any) -> dict[str, Any]:
    """A box in `labelbot fit --json`'s schema."""
    return {"method": cuboid.method, "dimensions_m": [_num(v) for v in cuboid.dimensions_m],
            "center_m": [_num(v) for v in cuboid.center_m],
            "rotation": [[_num(v) for v in row] for row in cuboid.rotation],
            "corners_m": [[_num(v) for v in c] for c in cuboid.corners()]}


def _result(res: Any, touch_px: list[float], touch_m: Any, cpu_s: float) -> dict[str, Any]:
    out: dict[str, Any] = {"ok": bool(res.ok), "reason": res.reason or None,
                           "touch_px": touch_px, "touch_m": None if touch_m is None else [_num(v) for v in touch_m],
                           "cpu_ms": round(cpu_s * 1000.0, 1)}
    if res.ok:
        out.update(box=box_json(res.cuboid), box_2d_px=[round(float(v), 2) for v in res.box_2d_px],
                   confidence=round(float(res.confidence), 3), mask_pixels=res.mask_pixels)
    out["details"] = {k: v for k, v in res.details.items() if isinstance(v, (int, float, str, bool, list, type(None)))}
    return out


def _text(out: dict[str, Any]) -> str:
    if not out["ok"]:
        return f"no proposal: {out['reason']}"
    L, W, H = out["box"]["dimensions_m"]
    cx, cy, cz = out["box"]["center_m"]
    x0, y0, x1, y1 = out["box_2d_px"]
    return (f"proposal: length {L:.3f} m, width {W:.3f} m, height {H:.3f} m, confidence {out['confidence']:.2f}\n"
            f"centre (camera frame): x {cx:.3f} m, y {cy:.3f} m, z {cz:.3f} m\n"
            f"2D box: [{x0:.1f}, {y0:.1f}, {x1:.1f}, {y1:.1f}] px, mask {out['mask_pixels']} px")


def _draw(path: str, color: Any, intr: Any, res: Any, touch_px: list[float]) -> None:
    import cv2  # lazy: start-up cost (the command's parser and --help need none of it)

    from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
        atomic_write_bytes,
    )
    from labelbot.service.dataset.preview import (  # lazy: start-up cost (the command's parser and --help need none of it)
        draw_proposal,
    )
    from labelbot.service.geometry.projection import (  # lazy: start-up cost (the command's parser and --help need none of it)
        project_box,
    )

    if res.ok:
        proj = project_box(res.cuboid.corners(), intr)
        L, W, H = res.cuboid.dimensions_m
        text = f"{100 * L:.0f} x {100 * W:.0f} x {100 * H:.0f} cm, confidence {res.confidence:.2f}"
        img = draw_proposal(color, proj.edges_px, res.mask, res.box_2d_px, touch_px, text)
    else:
        img = draw_proposal(color, [], None, None, touch_px, f"no proposal: {res.reason}")
    ok, data = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"cannot encode the drawing for {path!r}")
    atomic_write_bytes(path, data.tobytes())


def run(args: argparse.Namespace) -> int:
    from labelbot.service.commands.frames import load_frame  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.geometry.proposal import (  # lazy: start-up cost (the command's parser and --help need none of it)
        propose_box,
        touch_from_pixel,
    )

    try:
        color, depth, intr = load_frame(args.color, args.depth, args.intrinsics)
        u, v = args.touch
        if not (math.isfinite(u) and math.isfinite(v) and 0 <= u < intr.width and 0 <= v < intr.height):
            raise ValueError(f"--touch {u:g} {v:g} is outside the {intr.width}x{intr.height} image")
        if args.up is not None and (not all(map(math.isfinite, args.up)) or math.hypot(*args.up) < 1e-9):
            raise ValueError("--up must be a non-zero finite vector")
    except ValueError as exc:
        print(f"labelbot propose: {exc}", file=sys.stderr)
        return 2
    touch_m = touch_from_pixel(depth, (u, v), intr)
    t0 = time.process_time()
    if touch_m is None:
        from labelbot.service.geometry.proposal import (  # lazy: start-up cost (the command's parser and --help need none of it)
            Proposal,
        )
        res = Proposal(False, "there is no depth reading at or near the touched pixel")
    else:
        res = propose_box(color, depth, intr, touch_m, up=args.up)
    cpu = time.process_time() - t0
    out = _result(res, [u, v], touch_m, cpu)
    print(json.dumps(out, indent=2) if args.json else _text(out), flush=True)
    if args.draw:
        try:
            _draw(args.draw, color, intr, res, [u, v])
        except (OSError, ValueError) as exc:
            print(f"labelbot propose: cannot write {args.draw}: {exc}", file=sys.stderr)
            return 2
    return 0 if res.ok else 1
