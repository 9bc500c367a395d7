"""Fit a 3D box to the six feature points (paper eq. 1–7, and a better default) and the orientation check.

Feature points are a ``dict[str, (3,)]`` in the color camera optical frame (x right, y down, z forward),
metres: P1, P2, P3, Aux1, Aux2 on the top face, P0 the bottom corner below P1, P1→P2 the length edge
facing the camera, P2→P3 the width edge, Aux1/Aux2 on P1→P2 (docs/conventions.md).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import numpy.typing as npt

from labelbot.wire.types import POINT_NAMES  # noqa: E402,F401 (the one home of the names)

METHODS = ("default", "paper")
# The six feature points by name (POINT_NAMES) -> [x, y, z] metres; validate_points checks them.
FeaturePoints = Mapping[str, npt.ArrayLike]
TOP_NAMES = ("P1", "Aux1", "Aux2", "P2", "P3")

# Two feature points closer than this are "coincident".
MIN_SEPARATION_M = 1e-4
# sin of the smallest angle accepted between two edges (about 0.6 degrees).
_MIN_SIN_ANGLE = 0.01

# Corner signs in our object frame (x length, y width, z up), order of docs/conventions.md.
CORNER_SIGNS = np.array([
    [-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
    [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1],
], dtype=np.float64)

# A box's faces named by their outward normal in the object frame (docs/conventions.md): the four sides, then the top.
FACE_NAMES: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z")
SIDE_FACES: tuple[str, ...] = FACE_NAMES[:4]

# Where the feature points lie on the box when P1→P2 runs left to right as the camera sees the front
# face (the order the robot's screen shows; docs/conventions.md): the corner of each of P0..P3, and
# Aux1 / Aux2 as fractions of the way along P1→P2. The fit takes the mirrored order as well.
POINT_CORNERS: dict[str, int] = {"P0": 0, "P1": 4, "P2": 5, "P3": 6}
AUX_ALONG_P1P2: dict[str, float] = {"Aux1": 1.0 / 3.0, "Aux2": 2.0 / 3.0}


def feature_point_signs() -> dict[str, np.ndarray]:
    """Each feature point (POINT_NAMES order) in corner-sign space (±1 per axis) of the object frame."""
    out = {name: CORNER_SIGNS[i].copy() for name, i in POINT_CORNERS.items()}
    p1, p2 = out["P1"], out["P2"]
    out.update({name: p1 + f * (p2 - p1) for name, f in AUX_ALONG_P1P2.items()})
    return {name: out[name] for name in POINT_NAMES}


# The paper's BBO matrix (eq. 6), rows as [x, y, z] multiples of [L/2, H/2, W/2] in its own frame
# (x = P1→P2, y = down, z = P2→P3).
PAPER_BBO_SIGNS = np.array([
    [-1, 1, -1], [-1, -1, -1], [1, -1, -1], [1, -1, 1],
    [-1, -1, 1], [1, 1, -1], [1, 1, 1], [-1, 1, 1],
], dtype=np.float64)
# Our corner i is row PAPER_BBO_ROW_OF_CORNER[i] of BBO / BBA.
PAPER_BBO_ROW_OF_CORNER = (0, 5, 6, 7, 1, 2, 3, 4)
# p_paper = M @ p_ours: paper x = our x, paper y (down) = −our z, paper z = our y.
R_PAPER_OURS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def box_corners(T_frame_object: np.ndarray, dimensions_m: npt.ArrayLike) -> np.ndarray:
    """The 8 corners ``(8, 3)`` of a box (``dimensions_m`` = length, width, height) in the frame of
    ``T_frame_object``, in the order of docs/conventions.md (the one home of that order)."""
    local = CORNER_SIGNS * (np.asarray(dimensions_m, dtype=np.float64) / 2.0)
    T = np.asarray(T_frame_object, dtype=np.float64)
    return local @ T[:3, :3].T + T[:3, 3]


class GeometryError(ValueError):
    """Feature points that cannot make a box (missing, non-finite, coincident, degenerate)."""


@dataclass(frozen=True)
class Cuboid:
    """A box: ``dimensions_m`` = [length, width, height], pose ``T_frame_object`` of our object frame.

    For ``method == "paper"`` the 3×3 part is the paper's (possibly non-orthonormal) eq. 4 matrix
    times ``R_PAPER_OURS``, so ``corners()`` is exactly eq. 7 reordered.
    """

    dimensions_m: np.ndarray
    T_frame_object: np.ndarray
    method: str

    def corners(self) -> np.ndarray:
        """The 8 corners ``(8, 3)`` in the frame, in the order of docs/conventions.md."""
        return box_corners(self.T_frame_object, self.dimensions_m)

    @property
    def center_m(self) -> np.ndarray:
        return self.T_frame_object[:3, 3].copy()

    @property
    def rotation(self) -> np.ndarray:
        return self.T_frame_object[:3, :3].copy()

    def transformed(self, T_new_frame: np.ndarray) -> "Cuboid":
        """The same box expressed in another frame: ``T_new_frame @ T_frame_object``."""
        return Cuboid(self.dimensions_m.copy(), np.asarray(T_new_frame, float) @ self.T_frame_object,
                      self.method)


@dataclass(frozen=True)
class CheckResult:
    """The paper's orientation check: angles (degrees) of P1→P2 and Aux1→Aux2 against camera x."""

    accepted: bool
    angle_p1p2_deg: float
    angle_aux_deg: float
    difference_deg: float
    tolerance_deg: float


def validate_points(points: FeaturePoints) -> dict[str, np.ndarray]:
    """Checked copy of the six feature points as float64 ``(3,)`` arrays; raises ``GeometryError``."""
    if not isinstance(points, dict):
        raise GeometryError(f"feature points must be a dict of name -> [x, y, z], got {type(points).__name__}")
    missing = [n for n in POINT_NAMES if n not in points]
    if missing:
        raise GeometryError(f"missing feature point(s): {', '.join(missing)} (need {', '.join(POINT_NAMES)})")
    out: dict[str, np.ndarray] = {}
    for name in POINT_NAMES:
        try:
            p = np.asarray(points[name], dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise GeometryError(f"{name} is not numeric: {e}") from None
        if p.shape != (3,):
            raise GeometryError(f"{name} must be 3 numbers [x, y, z] in metres, got shape {p.shape}")
        if not np.all(np.isfinite(p)):
            raise GeometryError(f"{name} has NaN or infinite coordinates: {p.tolist()}")
        out[name] = p
    for a, b in combinations(POINT_NAMES, 2):
        if np.linalg.norm(out[a] - out[b]) < MIN_SEPARATION_M:
            raise GeometryError(f"{a} and {b} coincide (closer than {MIN_SEPARATION_M * 1000:.1f} mm)")
    _require_not_collinear(out, "P1", "P2", "P3", "the top face P1, P2, P3")
    _require_not_collinear(out, "P1", "P2", "P0", "the front face P0, P1, P2")
    return out


def _require_not_collinear(p: dict[str, np.ndarray], a: str, b: str, c: str, what: str) -> None:
    u, v = p[b] - p[a], p[c] - p[a]
    sin_angle = np.linalg.norm(np.cross(u, v)) / (np.linalg.norm(u) * np.linalg.norm(v))
    if sin_angle < _MIN_SIN_ANGLE:
        raise GeometryError(f"degenerate points: {what} are (nearly) collinear")


def _angle_to_x_deg(v: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(v[0] / np.linalg.norm(v), -1.0, 1.0))))


def orientation_check(points: FeaturePoints, tolerance_deg: float = 3.0) -> CheckResult:
    """Paper check step 2: accepted when angle(P1→P2, x_C) and angle(Aux1→Aux2, x_C) differ by < tolerance."""
    p = validate_points(points)
    a12 = _angle_to_x_deg(p["P2"] - p["P1"])
    aux = _angle_to_x_deg(p["Aux2"] - p["Aux1"])
    diff = abs(a12 - aux)
    return CheckResult(bool(diff < tolerance_deg), a12, aux, diff, float(tolerance_deg))


def paper_transform(points: FeaturePoints) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1–5: (dimensions [L, W, H], the paper's 4×4 ``T^{C}_{B}`` in its own box frame)."""
    p = validate_points(points)
    P0, P1, P2, P3 = p["P0"], p["P1"], p["P2"], p["P3"]
    L = np.linalg.norm(P2 - P1)                                   # eq. 1
    W = np.linalg.norm(P3 - P2)
    H = np.linalg.norm(P1 - P0)
    top_y = (P1[1] + P2[1] + P3[1] + p["Aux1"][1] + p["Aux2"][1]) / 5.0
    origin = np.array([(P0[0] + P3[0]) / 2.0, (P0[1] + top_y) / 2.0, (P0[2] + P3[2]) / 2.0])  # eq. 2-3
    x = (P2 - P1) / L                                             # eq. 4
    z = (P3 - P2) / W
    y = np.cross(z, x)
    T = np.eye(4)                                                 # eq. 5
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, origin
    return np.array([L, W, H]), T


def paper_bba(points: FeaturePoints) -> np.ndarray:
    """Eq. 6–7: the 8 BBA corner rows ``(8, 3)`` in the paper's BBO row order (camera frame)."""
    dims, T = paper_transform(points)
    L, W, H = dims
    bbo = np.hstack([PAPER_BBO_SIGNS * np.array([L / 2, H / 2, W / 2]), np.ones((8, 1))])
    return (T @ bbo.T).T[:, :3]


def fit_paper(points: FeaturePoints) -> Cuboid:
    """The paper's box, exactly eq. 1–7 (its rotation may be non-orthonormal)."""
    dims, T_paper = paper_transform(points)
    T = T_paper.copy()
    T[:3, :3] = T_paper[:3, :3] @ R_PAPER_OURS
    return Cuboid(dims, T, "paper")


def up_from_tilt(tilt_deg: float) -> np.ndarray:
    """World up (against gravity) in the camera optical frame for a camera pitched down by ``tilt_deg``."""
    t = np.radians(tilt_deg)
    return np.array([0.0, -np.cos(t), -np.sin(t)])


def _unit_up(up_camera: npt.ArrayLike | None) -> np.ndarray:
    if up_camera is None:
        return np.array([0.0, -1.0, 0.0])
    up = np.asarray(up_camera, dtype=np.float64).reshape(-1)
    n = np.linalg.norm(up) if up.shape == (3,) else 0.0
    if up.shape != (3,) or not np.isfinite(n) or n < 1e-9:
        raise GeometryError(f"up_camera must be a non-zero 3-vector, got {np.asarray(up_camera).tolist()}")
    return up / n


def _scatter_2d(pts: np.ndarray) -> np.ndarray:
    c = pts - pts.mean(axis=0)
    return c.T @ c


def fit_default(points: FeaturePoints, up_camera: npt.ArrayLike | None = None) -> Cuboid:
    """An upright box (object z along ``up_camera``), proper rotation, all six points used.

    In the horizontal plane (perpendicular to up) the footprint is a rectangle fitted by least
    squares: the front edge through P0, P1, Aux1, Aux2, P2, the left side through P0, P1, the right
    side through P2, P3, the back side through P3, sides perpendicular. Height = mean height of the
    five top points minus the height of P0. Default up is −camera y (an untilted camera).
    """
    p = validate_points(points)
    up = _unit_up(up_camera)
    # Orthonormal horizontal basis (e1, e2) with e1 near P1→P2, and 2D coordinates of all points.
    d12 = p["P2"] - p["P1"]
    e1 = d12 - up * (d12 @ up)
    if np.linalg.norm(e1) < 1e-9:
        raise GeometryError("degenerate points: P1→P2 is vertical")
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    xy = {n: np.array([p[n] @ e1, p[n] @ e2]) for n in POINT_NAMES}
    h = {n: float(p[n] @ up) for n in POINT_NAMES}

    front = np.array([xy[n] for n in ("P0", "P1", "Aux1", "Aux2", "P2")])
    left = np.array([xy["P0"], xy["P1"]])
    right = np.array([xy["P2"], xy["P3"]])
    # Normal n of the front edge minimises nᵀS_front n + mᵀS_sides m with m ⟂ n; for 2×2 forms
    # mᵀSm = nᵀ(tr(S)·I − S)n, so n is the smallest eigenvector of the sum.
    S_sides = _scatter_2d(left) + _scatter_2d(right)
    M = _scatter_2d(front) + np.trace(S_sides) * np.eye(2) - S_sides
    _, vecs = np.linalg.eigh(M)
    n = vecs[:, 0]
    if n @ (xy["P3"] - xy["P2"]) < 0:
        n = -n                                     # n points from the front edge towards P3
    m = np.array([n[1], -n[0]])                    # along the length, so that (m, n, up) is right-handed
    y_front = float(np.mean(front @ n))
    y_back = float(xy["P3"] @ n)
    x_left = float(np.mean(left @ m))
    x_right = float(np.mean(right @ m))
    if x_right < x_left:                           # P1→P2 runs along −m: swap so length > 0
        x_left, x_right = x_right, x_left
    length, width = x_right - x_left, y_back - y_front
    h_top = float(np.mean([h[k] for k in TOP_NAMES]))
    height = h_top - h["P0"]
    if width <= MIN_SEPARATION_M:
        raise GeometryError("degenerate points: P3 is not behind the P1→P2 edge (zero width)")
    if length <= MIN_SEPARATION_M:
        raise GeometryError("degenerate points: zero length along P1→P2")
    if height <= MIN_SEPARATION_M:
        raise GeometryError("degenerate points: P0 is not below the top face (zero or negative height)")

    x_axis = m[0] * e1 + m[1] * e2
    y_axis = n[0] * e1 + n[1] * e2
    R = np.column_stack([x_axis, y_axis, up])
    c2 = np.array([(x_left + x_right) / 2.0, (y_front + y_back) / 2.0])
    centre_2d = c2[0] * m + c2[1] * n
    centre = centre_2d[0] * e1 + centre_2d[1] * e2 + up * ((h_top + h["P0"]) / 2.0)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, centre
    return Cuboid(np.array([length, width, height]), T, "default")


def fit(points: FeaturePoints, method: str = "default", up_camera: npt.ArrayLike | None = None) -> Cuboid:
    """Fit with ``method`` in ``METHODS``; ``up_camera`` is used by ``default`` only."""
    if method == "default":
        return fit_default(points, up_camera)
    if method == "paper":
        return fit_paper(points)
    raise ValueError(f"unknown fit method {method!r}, choose one of {', '.join(METHODS)}")
