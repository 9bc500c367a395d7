"""Box fits: the paper's eq. 1-7 on hand-worked numbers, exact input, noise trials, validation, check."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.service.geometry.cuboid import (
    METHODS,
    PAPER_BBO_ROW_OF_CORNER,
    Cuboid,
    GeometryError,
    fit,
    fit_default,
    fit_paper,
    orientation_check,
    paper_bba,
    up_from_tilt,
    validate_points,
)
from labelbot.wire.spatial import is_rotation, make_T, rot_x, rot_z

# A camera-frame case worked out by hand (y down): P1→P2 = (0.3, 0, 0.4), |.| = 0.5;
# P2→P3 = (-0.2, 0, 0.15), |.| = 0.25; P0 0.2 m below P1; Aux heights +0.01 / -0.02.
HAND = {
    "P0": [0.0, 0.2, 2.0], "P1": [0.0, 0.0, 2.0], "P2": [0.3, 0.0, 2.4], "P3": [0.1, 0.0, 2.55],
    "Aux1": [0.1, 0.01, 2.1333], "Aux2": [0.2, -0.02, 2.2667],
}


def test_paper_equations_on_hand_worked_case():
    box = fit_paper(HAND)
    np.testing.assert_allclose(box.dimensions_m, [0.5, 0.25, 0.2], atol=1e-12)          # eq. 1
    # eq. 2: x = (0 + 0.1)/2, y = (0.2 + (0 + 0 + 0 + 0.01 - 0.02)/5)/2, z = (2 + 2.55)/2
    np.testing.assert_allclose(box.center_m, [0.05, 0.099, 2.275], atol=1e-12)
    bba = paper_bba(HAND)
    # eq. 4: x = (0.6, 0, 0.8), z = (-0.8, 0, 0.6), y = z × x = (0, 1, 0);
    # eq. 7, row 0 (-L/2, +H/2, -W/2): (0.05 - 0.15 + 0.1, 0.099 + 0.1, 2.275 - 0.2 - 0.075)
    np.testing.assert_allclose(bba[0], [0.0, 0.199, 2.0], atol=1e-12)
    # row 3 (+L/2, -H/2, +W/2): (0.05 + 0.15 - 0.1, 0.099 - 0.1, 2.275 + 0.2 + 0.075)
    np.testing.assert_allclose(bba[3], [0.1, -0.001, 2.55], atol=1e-12)
    # Our corner order is the BBA rows reordered.
    np.testing.assert_allclose(box.corners(), bba[list(PAPER_BBO_ROW_OF_CORNER)], atol=1e-15)


def test_paper_keeps_non_orthonormal_rotation():
    pts = dict(HAND, P3=[0.2, 0.0, 2.7])          # P2→P3 no longer perpendicular to P1→P2
    box = fit_paper(pts)
    R = box.rotation
    assert not is_rotation(R, tol=1e-3)
    x = (np.array(pts["P2"]) - pts["P1"]) / 0.5
    np.testing.assert_allclose(R[:, 0], x, atol=1e-12)


def true_box(rng, tilt_deg: float) -> tuple[Cuboid, np.ndarray]:
    """A random upright box in front of a camera pitched down by tilt_deg; returns it and world up."""
    dims = rng.uniform([0.25, 0.15, 0.1], [0.8, 0.5, 0.6])
    yaw = rng.uniform(-0.6, 0.6)
    # Object frame in a level camera-like frame: object x -> right, y -> forward, z -> up (-y).
    R_level_obj = np.column_stack([[1, 0, 0], [0, 0, 1], [0, -1, 0]]).astype(float) @ rot_z(yaw)
    centre_level = np.array([rng.uniform(-0.3, 0.3), 0.5, rng.uniform(1.2, 2.5)])
    R_cam_level = rot_x(np.radians(tilt_deg))        # level frame seen from the tilted camera
    T = make_T(R_cam_level @ R_level_obj, R_cam_level @ centre_level)
    return Cuboid(dims, T, "truth"), up_from_tilt(tilt_deg)


def feature_points(box: Cuboid, rng, noise_m: float = 0.0) -> dict:
    c = box.corners()
    a1, a2 = rng.uniform(0.15, 0.45), rng.uniform(0.55, 0.85)
    pts = {"P0": c[0], "P1": c[4], "P2": c[5], "P3": c[6],
           "Aux1": (1 - a1) * c[4] + a1 * c[5], "Aux2": (1 - a2) * c[4] + a2 * c[5]}
    return {k: v + rng.normal(scale=noise_m, size=3) for k, v in pts.items()}


@pytest.mark.parametrize("method", METHODS)
def test_exact_points_give_exact_box_level_camera(method):
    rng = np.random.default_rng(11)
    for _ in range(5):
        truth, up = true_box(rng, 0.0)
        box = fit(feature_points(truth, rng), method, up_camera=up)
        np.testing.assert_allclose(box.dimensions_m, truth.dimensions_m, atol=1e-12)
        np.testing.assert_allclose(box.corners(), truth.corners(), atol=1e-12)
        np.testing.assert_allclose(box.center_m, truth.center_m, atol=1e-12)


def test_exact_points_tilted_camera_default_exact_paper_centre_biased():
    rng = np.random.default_rng(12)
    truth, up = true_box(rng, 25.0)
    pts = feature_points(truth, rng)
    np.testing.assert_allclose(fit_default(pts, up).corners(), truth.corners(), atol=1e-12)
    paper = fit_paper(pts)
    # Eq. 1 and 4 still hold exactly, but eq. 2 averages camera-y heights, which is only right
    # for a level camera: the paper's centre moves along camera y.
    np.testing.assert_allclose(paper.dimensions_m, truth.dimensions_m, atol=1e-12)
    np.testing.assert_allclose(paper.rotation, truth.rotation, atol=1e-12)
    offset = paper.center_m - truth.center_m
    assert abs(offset[1]) > 0.005
    np.testing.assert_allclose(offset[[0, 2]], 0.0, atol=1e-12)


def test_up_from_tilt():
    np.testing.assert_allclose(up_from_tilt(0), [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(up_from_tilt(90), [0, 0, -1], atol=1e-15)   # looking straight down
    assert up_from_tilt(20)[2] < 0                                         # forward axis points below horizon


def errors(box: Cuboid, truth: Cuboid) -> tuple[float, float, float]:
    corner = float(np.mean(np.linalg.norm(box.corners() - truth.corners(), axis=1)))
    dim = float(np.mean(np.abs(box.dimensions_m - truth.dimensions_m)))
    R = box.rotation
    ortho = float(np.linalg.norm(R.T @ R - np.eye(3)))
    return corner, dim, ortho


def test_default_beats_paper_with_noise_tilt_and_rotation():
    rng = np.random.default_rng(2024)
    err = {m: [] for m in METHODS}
    for _ in range(300):
        truth, up = true_box(rng, rng.uniform(0.0, 30.0))
        pts = feature_points(truth, rng, noise_m=0.01)
        for m in METHODS:
            box = fit(pts, m, up_camera=up)
            err[m].append(errors(box, truth))
            if m == "default":
                assert is_rotation(box.rotation, tol=1e-9)
                np.testing.assert_allclose(box.rotation[:, 2], up, atol=1e-12)
    d, p = np.mean(err["default"], axis=0), np.mean(err["paper"], axis=0)
    assert d[0] < p[0], f"corner error default {d[0]:.4f} m vs paper {p[0]:.4f} m"
    assert d[1] < p[1], f"dimension error default {d[1]:.4f} m vs paper {p[1]:.4f} m"
    assert d[2] < 1e-9 < p[2]


def test_default_without_up_assumes_level_camera():
    rng = np.random.default_rng(5)
    truth, _ = true_box(rng, 0.0)
    np.testing.assert_allclose(fit_default(feature_points(truth, rng)).corners(), truth.corners(), atol=1e-12)


def test_default_handles_reversed_pointing_order():
    # The user walks the front edge right-to-left: same box, proper rotation.
    rng = np.random.default_rng(6)
    truth, up = true_box(rng, 10.0)
    c = truth.corners()
    pts = {"P0": c[1], "P1": c[5], "P2": c[4], "P3": c[7], "Aux1": 0.7 * c[5] + 0.3 * c[4],
           "Aux2": 0.3 * c[5] + 0.7 * c[4]}
    box = fit_default(pts, up)
    assert is_rotation(box.rotation)
    np.testing.assert_allclose(box.dimensions_m, truth.dimensions_m, atol=1e-12)
    np.testing.assert_allclose(np.sort(box.corners(), axis=0), np.sort(c, axis=0), atol=1e-12)


@pytest.mark.parametrize("change, message", [
    ({"Aux2": None}, "missing feature point"),
    ({"P1": [0.0, np.nan, 2.0]}, "NaN"),
    ({"P2": [0.3, 0.0]}, "shape"),
    ({"P3": "far"}, "not numeric"),
    ({"Aux1": [0.0, 0.0, 2.0]}, "coincide"),
    ({"P3": [0.6, 0.0, 2.8]}, "collinear"),
    ({"P0": [0.6, 0.0, 2.8]}, "collinear"),
])
def test_validation_errors_name_the_problem(change, message):
    pts = dict(HAND)
    for k, v in change.items():
        if v is None:
            del pts[k]
        else:
            pts[k] = v
    with pytest.raises(GeometryError, match=message):
        validate_points(pts)
    with pytest.raises(GeometryError):
        fit(pts)


def test_default_rejects_p0_above_top_face():
    pts = dict(HAND, P0=[0.0, -0.2, 2.0])
    with pytest.raises(GeometryError, match="height"):
        fit_default(pts)


def test_unknown_method():
    with pytest.raises(ValueError, match="unknown fit method"):
        fit(HAND, "magic")


def test_orientation_check_accepts_and_rejects():
    r = orientation_check(HAND)
    # P1→P2 = (0.3, 0, 0.4): angle to x = acos(0.6) = 53.13 deg; Aux1→Aux2 = (0.1, -0.03, 0.1334).
    assert r.angle_p1p2_deg == pytest.approx(53.1301, abs=1e-4)
    assert r.angle_aux_deg == pytest.approx(np.degrees(np.arccos(0.1 / np.sqrt(0.01 + 0.0009 + 0.1334 ** 2))))
    assert r.accepted == (r.difference_deg < 3.0) and r.tolerance_deg == 3.0
    bad = dict(HAND, Aux2=[0.2, 0.0, 2.15])      # Aux1→Aux2 swings away from the edge
    r = orientation_check(bad)
    assert not r.accepted and r.difference_deg > 3.0
    good = dict(HAND, Aux1=[0.1, 0.0, 2.1333333333], Aux2=[0.2, 0.0, 2.2666666667])
    assert orientation_check(good).accepted and orientation_check(good).difference_deg < 1e-6


def test_orientation_check_is_blind_to_mirrored_directions():
    # The paper compares unsigned angles to camera x only: Aux1→Aux2 = (0.1, 0, -0.133) makes the
    # same 53.13 deg as P1→P2 = (0.3, 0, 0.4) though it points the other way in depth. Kept as in the paper.
    mirrored = dict(HAND, Aux1=[0.1, 0.0, 2.1333333333], Aux2=[0.2, 0.0, 2.0])
    assert orientation_check(mirrored).accepted
