"""A preview picture of one view: each object's 2D box, its projected 3D box and its label text.

The box colours are chosen per view and per object from :data:`PALETTE_RGB`: the 3D box takes the
colour that differs most (CIELAB) from the pixels under the object, the 2D box the next one that also
differs from the 3D box's, so a blue box is never drawn over a blue object. Edges are solid lines on
a thin dark halo (readable on any background), the box's outline is filled faintly.

Works on RGB images (docs/conventions.md); the colours below are RGB. cv2 drawing only.
"""
from __future__ import annotations

import unicodedata
from collections.abc import Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import ViewLabels

GREEN_RGB = (0, 220, 0)
BLUE_RGB = (30, 90, 255)
# the box colours to choose from (RGB): saturated, bright, far apart from each other
PALETTE_RGB: tuple[tuple[int, int, int], ...] = (
    (255, 214, 0), (255, 43, 214), (0, 229, 255), (255, 120, 0), (60, 255, 60), (40, 110, 255), (255, 255, 255))
HALO_RGB = (0, 0, 0)
FILL_ALPHA = 0.12            # the faint fill of the box's outline
MIN_APART_DELTA_E = 45.0     # the 2D box's colour differs at least this much from the 3D box's
_SAMPLE_PX = 48              # the object's pixels are compared on at most this many per side
TEXT_RGB = (255, 255, 255)
TEXT_BG_RGB = (20, 20, 20)
_COORD_LIMIT_PX = 100_000.0  # clamp far-off points so integer pixel maths cannot overflow


def label_text(name: str, owner: str, place: str) -> str:
    """``name / owner / place`` with empty parts left out, reduced to printable ASCII for cv2's fonts."""
    parts = [p.strip() for p in (name, owner, place) if p and p.strip()]
    text = " / ".join(" ".join(p.split()) for p in parts) or "object"
    text = "".join(c for c in unicodedata.normalize("NFKD", text) if not unicodedata.combining(c))
    return "".join(c if 32 <= ord(c) < 127 else "?" for c in text)


def _pt(p: npt.ArrayLike) -> tuple[int, int]:
    u, v = np.clip(np.asarray(p, dtype=np.float64), -_COORD_LIMIT_PX, _COORD_LIMIT_PX)
    return int(round(u)), int(round(v))


def _overlaps(a: Sequence[float], b: Sequence[float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _draw_label(img: np.ndarray, text: str, x0: float, y0: float, scale: float,
                placed: list[tuple[int, int, int, int]]) -> None:
    """Text on a filled box above the 2D box (inside its top when there is no room above),
    moved up or down until it does not cover a label drawn before."""

    font = cv2.FONT_HERSHEY_SIMPLEX
    thickness = max(1, int(round(scale * 2)))
    (tw, th), base = cv2.getTextSize(text, font, scale, thickness)
    pad = max(2, int(round(4 * scale)))
    h, w = img.shape[:2]
    box_w, box_h = tw + 2 * pad, th + base + 2 * pad
    bx = int(np.clip(round(x0), 0, max(0, w - box_w)))
    first = int(round(y0)) - box_h
    candidates = [first - k * box_h for k in range(0, 8)] + [int(round(y0)) + k * box_h for k in range(0, 8)]
    by = None
    for y in candidates:
        if 0 <= y <= h - box_h and not any(_overlaps((bx, y, bx + box_w, y + box_h), r) for r in placed):
            by = y
            break
    if by is None:
        by = int(np.clip(first, 0, max(0, h - box_h)))
    placed.append((bx, by, bx + box_w, by + box_h))
    cv2.rectangle(img, (bx, by), (bx + box_w, by + box_h), TEXT_BG_RGB, thickness=-1)
    cv2.putText(img, text, (bx + pad, by + pad + th), font, scale, TEXT_RGB, thickness, cv2.LINE_AA)


def _lab(rgb: np.ndarray) -> np.ndarray:
    """RGB uint8 (..., 3) -> CIELAB float (L 0..100, a, b), D65."""
    flat = np.asarray(rgb, dtype=np.float32).reshape(-1, 1, 3) / 255.0
    return cv2.cvtColor(flat, cv2.COLOR_RGB2LAB).reshape(np.shape(rgb))


def box_colours(color_rgb: np.ndarray, box_2d_px: Sequence[float] | None) -> tuple[tuple[int, int, int],
                                                                                   tuple[int, int, int]]:
    """The 3D box's and the 2D box's colour for the object in ``box_2d_px`` of the image: the palette
    colour whose CIELAB distance to the object's pixels is largest (its 10th percentile over them, so
    a colour like a large part of the object loses), then the best one at least
    ``MIN_APART_DELTA_E`` from the first. Without pixels (no 2D box) the palette's order."""
    h, w = color_rgb.shape[:2]
    palette = np.asarray(PALETTE_RGB, dtype=np.uint8)
    patch = None
    if box_2d_px is not None:
        x0, y0 = (max(0, int(np.floor(v))) for v in box_2d_px[:2])
        x1, y1 = min(w, int(np.ceil(box_2d_px[2]))), min(h, int(np.ceil(box_2d_px[3])))
        if x1 > x0 and y1 > y0:
            patch = color_rgb[y0:y1, x0:x1]
            if max(patch.shape[:2]) > _SAMPLE_PX:
                f = _SAMPLE_PX / max(patch.shape[:2])
                patch = cv2.resize(patch, (max(1, round(patch.shape[1] * f)), max(1, round(patch.shape[0] * f))),
                                   interpolation=cv2.INTER_AREA)
    if patch is None:
        order = list(range(len(palette)))
    else:
        px, pal = _lab(patch).reshape(-1, 3), _lab(palette)
        score = np.percentile(np.linalg.norm(px[:, None, :] - pal[None, :, :], axis=2), 10, axis=0)
        order = [int(i) for i in np.argsort(-score, kind="stable")]
    first = order[0]
    pal = _lab(palette)
    second = next((i for i in order[1:] if np.linalg.norm(pal[i] - pal[first]) >= MIN_APART_DELTA_E), order[1])
    return _rgb(palette[first]), _rgb(palette[second])


def _rgb(row: np.ndarray) -> tuple[int, int, int]:
    return int(row[0]), int(row[1]), int(row[2])


def _fill_faint(img: np.ndarray, corners_px: np.ndarray, colour: tuple[int, int, int]) -> None:
    """Blends ``colour`` into the outline of the projected box (all corners in front of the camera)."""
    pts = np.clip(np.asarray(corners_px, np.float64), -_COORD_LIMIT_PX, _COORD_LIMIT_PX)
    if pts.shape != (8, 2) or not np.all(np.isfinite(pts)):
        return
    hull = cv2.convexHull(np.round(pts).astype(np.int32))
    h, w = img.shape[:2]
    x, y, bw, bh = cv2.boundingRect(hull)
    x0, y0, x1, y1 = max(0, x), max(0, y), min(w, x + bw), min(h, y + bh)
    if x1 <= x0 or y1 <= y0:
        return
    roi = img[y0:y1, x0:x1]
    mask = np.zeros(roi.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, hull - np.array([x0, y0], np.int32), 1)
    sel = mask.astype(bool)
    roi[sel] = np.round(roi[sel] * (1.0 - FILL_ALPHA) + np.asarray(colour, np.float64) * FILL_ALPHA).astype(np.uint8)


def draw_preview(color_rgb: np.ndarray, view_labels: ViewLabels) -> np.ndarray:
    """A copy of ``color_rgb`` (H, W, 3 uint8 RGB) with every object's boxes and label drawn."""

    img = np.array(color_rgb, dtype=np.uint8, copy=True)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"color image must be (H, W, 3) RGB, got {img.shape}")
    h, w = img.shape[:2]
    scale = max(0.4, min(w, h) / 900.0)
    line = max(2, int(round(min(w, h) / 360.0)))      # solid: at least 2 px, on a dark halo
    colours = [box_colours(color_rgb, lb.box_2d_px) for lb in view_labels.objects]
    for label, (c3d, _) in zip(view_labels.objects, colours):
        _fill_faint(img, label.corners_px, c3d)
    shown = [(lb, lb.box_2d_px, c2d) for lb, (_, c2d) in zip(view_labels.objects, colours) if lb.box_2d_px is not None]
    for _, (x0, y0, x1, y1), c2d in shown:
        cv2.rectangle(img, _pt((x0, y0)), _pt((x1, y1)), HALO_RGB, line + 3)
        cv2.rectangle(img, _pt((x0, y0)), _pt((x1, y1)), c2d, line + 1)
    for label, (c3d, _) in zip(view_labels.objects, colours):     # the 3D edges on top, solid
        for a, b in label.edges_px:
            cv2.line(img, _pt(a), _pt(b), HALO_RGB, line + 2, cv2.LINE_AA)
        for a, b in label.edges_px:
            cv2.line(img, _pt(a), _pt(b), c3d, line, cv2.LINE_AA)
    placed: list[tuple[int, int, int, int]] = []
    for label, box, _ in shown:
        obj = label.object
        _draw_label(img, label_text(obj.name, obj.owner, obj.place), box[0], box[1], scale, placed)
    return img


MASK_RGB = (255, 60, 40)
TOUCH_RGB = (255, 230, 0)


def draw_proposal(color_rgb: np.ndarray, edges_px: Sequence[tuple[tuple[float, float], tuple[float, float]]],
                  mask: np.ndarray | None, box_2d_px: Sequence[float] | None, touch_px: Sequence[float] | None,
                  text: str) -> np.ndarray:
    """A copy of ``color_rgb`` with a proposed box: its mask tinted, its 3D edges (blue), its 2D box
    (green), the touched point (a yellow ring) and ``text`` (what is proposed, or why nothing is)."""

    img = np.array(color_rgb, dtype=np.uint8, copy=True)
    h, w = img.shape[:2]
    scale = max(0.4, min(w, h) / 900.0)
    line = max(1, int(round(min(w, h) / 360.0)))
    if mask is not None and mask.shape == (h, w) and mask.any():
        tint = np.array(MASK_RGB, np.float32)
        img[mask] = (0.55 * img[mask] + 0.45 * tint).astype(np.uint8)
    for a, b in edges_px:
        cv2.line(img, _pt(a), _pt(b), BLUE_RGB, line, cv2.LINE_AA)
    if box_2d_px is not None:
        x0, y0, x1, y1 = box_2d_px
        cv2.rectangle(img, _pt((x0, y0)), _pt((x1, y1)), GREEN_RGB, line)
    if touch_px is not None:
        cv2.circle(img, _pt(touch_px), 4 * line + 2, TOUCH_RGB, line + 1, cv2.LINE_AA)
    placed: list[tuple[int, int, int, int]] = []
    ascii_text = label_text(text, "", "")
    _draw_label(img, ascii_text, 4, 4 + 30 * scale, scale, placed)
    return img
