"""The small drawing of the box on the robot's screen: where the feature points are, and the proposed box.

A box seen as the camera sees it (the front face towards the viewer, the top visible, P1→P2 left to
right), drawn from the corner order and the feature points' corners of the geometry
(``CORNER_SIGNS``, ``feature_point_signs``, ``EDGES``: their one home), in an oblique projection. The
page only draws what this module gives it (coordinates 0..1 in a square), so the drawing cannot
disagree with the fit.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from labelbot.service.geometry.cuboid import AUX_ALONG_P1P2, CORNER_SIGNS, POINT_CORNERS, feature_point_signs
from labelbot.service.geometry.projection import EDGES

# the drawing's proportions (length, width, height) when the box's own are not known
DEFAULT_PROPORTIONS = (1.5, 1.0, 0.8)
# how far the back (+y) face is shifted right and up in the drawing, per unit of width
_DEPTH_U, _DEPTH_V = 0.5, 0.38
ASPECT = 1.7              # the drawing's width : height (at least)
_MARGIN = 0.1             # above and below the box, of the height
_SIDE = 0.32              # left and right of the box, room for the names
_GAP = 0.05               # a corner's name from its point
_BELOW = 0.13             # an edge point's name under its point


def _project(signs: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Corner-sign space (N, 3) -> drawing (N, 2): x right, z up, y (away from the camera) up-right."""
    p = signs * half
    u = p[:, 0] + _DEPTH_U * p[:, 1]
    v = -p[:, 2] - _DEPTH_V * p[:, 1]
    return np.column_stack([u, v])


def _proportions(dimensions_m: Sequence[float] | None) -> np.ndarray:
    """Length, width, height for the drawing; a box's own, kept within 1:4 so a thin box stays visible."""
    if dimensions_m is None:
        return np.asarray(DEFAULT_PROPORTIONS, float)
    d = np.asarray(dimensions_m, float).reshape(3)
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        return np.asarray(DEFAULT_PROPORTIONS, float)
    return np.clip(d / d.max(), 0.25, 1.0)


def hidden_corner() -> int:
    """The corner the viewer cannot see: at the bottom, at the back, on the left (x−, y+, z−)."""
    return int(np.flatnonzero((CORNER_SIGNS == (-1, 1, -1)).all(axis=1))[0])


def pictogram(dimensions_m: Sequence[float] | None = None) -> dict[str, Any]:
    """The drawing in a ``width`` × 1 box (v down): ``corners`` 8 × [u, v], ``edges`` [[a, b, hidden]]
    (``hidden``: it runs to the corner the viewer cannot see), ``points`` {name: [u, v]} and
    ``labels`` {name: {"at": [u, v], "anchor": start | end}}, where each point's name goes."""
    half = _proportions(dimensions_m) / 2.0
    points = feature_point_signs()
    corners = _project(CORNER_SIGNS, half)
    marks = _project(np.array(list(points.values())), half)
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    # the box fills the height between the margins; the width holds the box and the names beside it
    scale = (1.0 - 2 * _MARGIN) / float(hi[1] - lo[1])
    width = max(ASPECT, float(hi[0] - lo[0]) * scale + 2 * _SIDE)
    offset = np.array([(width - float(hi[0] - lo[0]) * scale) / 2.0, _MARGIN])

    def norm(uv: np.ndarray) -> list[list[float]]:
        return [[round(float(x), 4) for x in row] for row in (uv - lo) * scale + offset]

    back = hidden_corner()
    pts = dict(zip(points, norm(marks)))
    return {"width": round(width, 4), "corners": norm(corners),
            "edges": [[a, b, back in (a, b)] for a, b in EDGES],
            "points": pts, "labels": {name: _label(name, pts[name], points[name]) for name in points}}


def _label(name: str, at: list[float], signs: np.ndarray) -> dict[str, Any]:
    """A corner's name beside it, on the outer side (left of x−, right of x+); of the two points on
    the P1→P2 edge, Aux1's name under the edge and Aux2's above it, so the names of P1, Aux1, Aux2
    and P2 never share a place."""
    u, v = at
    if name in POINT_CORNERS:
        left = signs[0] < 0
        return {"at": [round(u - _GAP if left else u + _GAP, 4), round(v, 4)], "anchor": "end" if left else "start"}
    below = AUX_ALONG_P1P2[name] <= 0.5
    return {"at": [round(u, 4), round(v + _BELOW if below else v - _BELOW, 4)], "anchor": "middle"}
