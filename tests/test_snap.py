"""Snapping the taught box to the object's points (service/geometry/snap.py): synthetic clouds with a
known box, depth-like noise, the support plane, a neighbour and a cylinder; and views ray-cast by
tests/scene_util fused from all sides."""
from __future__ import annotations

import numpy as np
from scene_util import box_on_floor, camera_pose, intrinsics, render

from labelbot.service.geometry.cloud import rgbd_to_cloud
from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.evaluation import corner_errors
from labelbot.service.geometry.snap import ObjectView, final_box, fuse_views, snap_box
from labelbot.wire.spatial import apply_T, invert_T, make_T, rot_z

RNG = np.random.default_rng(7)


def _face_points(dims, T, faces=("top", "+x", "-x", "+y", "-y"), step=0.004, noise=0.002) -> np.ndarray:
    """Points on the named faces of a box (dims, pose T in the object frame of the test), with noise."""
    h = np.asarray(dims, float) / 2.0
    out = []
    for f in faces:
        if f == "top":
            u, v = np.meshgrid(np.arange(-h[0], h[0], step), np.arange(-h[1], h[1], step))
            p = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, h[2])])
        else:
            axis, sign = "xy".index(f[1]), 1.0 if f[0] == "+" else -1.0
            other = 1 - axis
            u, z = np.meshgrid(np.arange(-h[other], h[other], step), np.arange(-h[2], h[2], step))
            p = np.zeros((u.size, 3))
            p[:, axis], p[:, other], p[:, 2] = sign * h[axis], u.ravel(), z.ravel()
        out.append(p)
    pts = apply_T(T, np.vstack(out))
    return pts + RNG.normal(0.0, noise, pts.shape)


def _floor(z_m: float, extent_m: float = 0.5, step=0.006, noise=0.002) -> np.ndarray:
    u, v = np.meshgrid(np.arange(-extent_m, extent_m, step), np.arange(-extent_m, extent_m, step))
    return np.column_stack([u.ravel(), v.ravel(), np.full(u.size, z_m) + RNG.normal(0, noise, u.size)])


def _corner_error(dims_a, T_a, dims_b, T_b) -> float:
    return float(np.mean(corner_errors(box_corners(T_a, dims_a), box_corners(T_b, dims_b))))


TRUE_DIMS = np.array([0.40, 0.30, 0.28])
# the true box in the taught frame: the taught box is 1-2 cm off in size and place, 3 deg in yaw
T_TRUE = make_T(rot_z(np.radians(3.0)), [0.008, -0.006, 0.0])
TAUGHT = np.array([0.38, 0.32, 0.30])   # its bottom 1 cm below the true one (P0 low)


def _true_in_taught() -> np.ndarray:
    return T_TRUE @ make_T(np.eye(3), [0.0, 0.0, (TRUE_DIMS[2] - TAUGHT[2]) / 2.0 + 0.0])


def test_all_faces_with_floor_and_neighbour_give_the_true_box():
    T_box = make_T(T_TRUE[:3, :3], T_TRUE[:3, 3] + [0.0, 0.0, -TAUGHT[2] / 2 + TRUE_DIMS[2] / 2 + 0.0])
    floor_z = T_box[2, 3] - TRUE_DIMS[2] / 2
    floor = _floor(floor_z)
    floor = floor[~((np.abs(floor[:, 0]) < 0.2) & (np.abs(floor[:, 1]) < 0.15))]
    # a neighbour 6 cm beyond the +x face, taller than the box
    neighbour = _face_points([0.2, 0.3, 0.4], make_T(np.eye(3), [0.2 + 0.06 + 0.1, 0.0, floor_z + 0.2]))
    pts = np.vstack([_face_points(TRUE_DIMS, T_box), floor, neighbour])
    res = snap_box(pts, TAUGHT)
    assert res.shape == "box", res
    assert all(v == "points" for v in res.faces.values()), res.faces
    assert np.allclose(res.dimensions_m, TRUE_DIMS, atol=0.003), res.dimensions_m
    assert abs(res.yaw_deg - 3.0) < 0.5, res.yaw_deg
    assert _corner_error(res.dimensions_m, res.T_prior_snapped, TRUE_DIMS, T_box) < 0.003
    # the taught box was 1-2 cm off
    assert _corner_error(TAUGHT, np.eye(4), TRUE_DIMS, T_box) > 0.01


def test_faces_not_seen_stay_where_the_points_put_them():
    T_box = make_T(np.eye(3), [0.01, 0.0, -0.01])
    pts = np.vstack([_face_points(TRUE_DIMS, T_box, faces=("top", "-y")), _floor(-0.15)])
    taught = np.array([0.40, 0.33, 0.30])
    res = snap_box(pts, taught)
    # the front (-y) face and the top are measured; +y is not seen: it is where the top ends
    assert res.faces["-y"] == "points" and res.faces["top"] == "points" and res.faces["+y"] == "edge"
    lo_y = res.T_prior_snapped[1, 3] - res.dimensions_m[1] / 2
    hi_y = res.T_prior_snapped[1, 3] + res.dimensions_m[1] / 2
    # the edge is where the top's points stop, not a quantile of the whole top (which lies 2 % of
    # the top's 30 cm, 6 mm, inside it)
    assert abs(lo_y - (-0.15)) < 0.003 and abs(hi_y - 0.15) < 0.003, (lo_y, hi_y)
    top = res.T_prior_snapped[2, 3] + res.dimensions_m[2] / 2
    assert abs(top - 0.13) < 0.003 and abs(res.dimensions_m[2] - 0.28) < 0.004


def test_a_face_not_seen_moves_in_to_where_the_top_ends():
    # the person's far point put the unseen +y face 4 cm out (more than max_shift_m): the top's edge
    # still decides it, up to max_edge_shrink_m inside the taught face; never more than
    # max_edge_grow_m outside it
    T_box = make_T(np.eye(3), [0.0, -0.02, -0.01])
    pts = np.vstack([_face_points(TRUE_DIMS, T_box, faces=("top", "-y")), _floor(-0.15)])
    res = snap_box(pts, [0.40, 0.34, 0.30])
    hi_y = res.T_prior_snapped[1, 3] + res.dimensions_m[1] / 2
    assert res.faces["+y"] == "edge" and abs(hi_y - 0.13) < 0.003, (res.faces, hi_y)
    far = snap_box(pts, [0.40, 0.48, 0.30])      # the taught face 11 cm out: not this object's edge
    assert far.faces["+y"] == "prior"


def test_a_cylinder_keeps_its_bounding_cuboid():
    r, hgt = 0.12, 0.5
    a = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    z = np.arange(-hgt / 2, hgt / 2, 0.005)
    A, Z = np.meshgrid(a, z)
    side = np.column_stack([r * np.cos(A.ravel()), r * np.sin(A.ravel()), Z.ravel()])
    rr, aa = np.meshgrid(np.linspace(0, r, 25), a[::3])
    top = np.column_stack([(rr * np.cos(aa)).ravel(), (rr * np.sin(aa)).ravel(), np.full(rr.size, hgt / 2)])
    pts = np.vstack([side, top]) + RNG.normal(0, 0.002, (len(side) + len(top), 3)) + [0.01, -0.01, 0.0]
    floor = _floor(-hgt / 2)
    floor = floor[np.hypot(floor[:, 0] - 0.01, floor[:, 1] + 0.01) > r]
    # a cart's flat side 2 cm behind it (+x), within the taught box's reach
    yy, zz = np.meshgrid(np.arange(-0.2, 0.2, 0.005), np.arange(-hgt / 2, hgt / 2, 0.005))
    cart = np.column_stack([np.full(yy.size, 0.01 + r + 0.02), yy.ravel(), zz.ravel()])
    res = snap_box(np.vstack([pts, floor, cart]), [0.26, 0.26, 0.51])
    assert res.shape == "bounding", res
    assert all(res.faces[k] == "circle" for k in ("+x", "-x", "+y", "-y")), res.faces
    assert np.allclose(res.dimensions_m, [2 * r, 2 * r, hgt], atol=0.006), res.dimensions_m
    assert np.allclose(res.T_prior_snapped[:2, 3], [0.01, -0.01], atol=0.003)
    assert res.yaw_deg == 0.0


def test_a_face_nothing_shows_keeps_the_taught_position():
    # only the front face: no top, no sides across the back
    pts = np.vstack([_face_points(TRUE_DIMS, np.eye(4), faces=("-y",)), _floor(-0.14)])
    taught = np.array([0.40, 0.33, 0.28])
    res = snap_box(pts, taught)
    assert res.faces["-y"] == "points" and res.faces["+y"] == "prior" and res.faces["top"] == "prior"
    assert abs(res.T_prior_snapped[1, 3] + res.dimensions_m[1] / 2 - taught[1] / 2) < 1e-3   # not the true 0.15


def test_too_few_points_keep_the_taught_box():
    res = snap_box(RNG.normal(0, 0.01, (10, 3)), TAUGHT)
    assert res.shape == "prior" and "points" in res.reason
    assert np.array_equal(res.T_prior_snapped, np.eye(4)) and np.array_equal(res.dimensions_m, TAUGHT)


def test_views_from_all_sides_fuse_into_the_true_box():
    """Ray-cast views around a box on the floor, each labeled with the same (wrong) taught box."""
    intr = intrinsics(320, 240, 260.0)
    box = box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, np.radians(20.0))
    T_wo_true = box.T_world_object
    # the taught box: 1.5 cm shift, 2 deg yaw, 2 cm too long, its bottom 1 cm under the floor
    taught_dims = np.array([0.42, 0.30, 0.29])
    T_wo_taught = T_wo_true @ make_T(rot_z(np.radians(2.0)), [0.012, -0.009, -0.005])
    views = []
    for ang in np.radians([0.0, 90.0, 180.0, 270.0]):
        x, y = 1.0 - 1.4 * np.cos(ang), 0.5 - 1.4 * np.sin(ang)
        T_wc = camera_pose(x, y, 1.0, ang, 0.5)
        frame = render([box], T_wc, intr)
        pts, _ = rgbd_to_cloud(frame.color_rgb, frame.depth_mm, intr)
        views.append(ObjectView(pts, T_wc, T_wo_taught))
    fused, _ = fuse_views(views)
    assert len(fused) == sum(len(v.points_camera_m) for v in views)
    fb = final_box(views, taught_dims)
    assert fb.snap.shape == "box" and all(v == "points" for v in fb.snap.faces.values()), fb.snap.faces
    assert np.allclose(fb.dimensions_m, box.dimensions_m, atol=0.004), fb.dimensions_m
    for v, T_new in zip(views, fb.T_world_object_per_view):
        est = apply_T(invert_T(v.T_world_camera) @ T_new, box_corners(np.eye(4), fb.dimensions_m))
        true = apply_T(invert_T(v.T_world_camera) @ T_wo_true, box_corners(np.eye(4), box.dimensions_m))
        assert np.mean(corner_errors(est, true)) < 0.004
    taught = apply_T(T_wo_taught, box_corners(np.eye(4), taught_dims))
    assert np.mean(corner_errors(taught, apply_T(T_wo_true, box_corners(np.eye(4), box.dimensions_m)))) > 0.01


def test_a_round_shape_keeps_the_yaw_slam_gave_each_view():
    """A cylinder's points fix its axis, not its yaw: each view's bounding cuboid turns back to the
    yaw SLAM gave that view (its refined position stays), so a yaw the refinement took from a
    neighbour does not turn the labels."""
    r, hgt, centre = 0.12, 0.5, np.array([1.0, 0.5, 0.25])
    a = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    A, Z = np.meshgrid(a, np.arange(-hgt / 2, hgt / 2, 0.005))
    side = np.column_stack([r * np.cos(A.ravel()), r * np.sin(A.ravel()), Z.ravel()])
    rr, aa = np.meshgrid(np.linspace(0, r, 25), a[::3])
    top = np.column_stack([(rr * np.cos(aa)).ravel(), (rr * np.sin(aa)).ravel(), np.full(rr.size, hgt / 2)])
    floor = _floor(-hgt / 2)
    floor = floor[np.hypot(floor[:, 0], floor[:, 1]) > r]
    world = np.vstack([side, top, floor]) + centre + RNG.normal(0, 0.002, (len(side) + len(top) + len(floor), 3))
    views = []
    for refined_yaw, slam_yaw in ((4.0, 1.0), (-6.0, 0.5), (9.0, -1.0)):
        T_wo = make_T(rot_z(np.radians(refined_yaw)), centre)
        T_slam = make_T(rot_z(np.radians(slam_yaw)), centre + [0.02, -0.01, 0.0])
        views.append(ObjectView(world, np.eye(4), T_wo, (), T_slam))
    fb = final_box(views, [0.25, 0.25, 0.51])
    assert fb.snap.shape == "bounding" and fb.alignment is not None
    assert np.allclose(fb.alignment.turns_deg, [-3.0, 6.5, -10.0], atol=1e-6), fb.alignment.turns_deg
    for T_new, (_, slam_yaw) in zip(fb.T_world_object_per_view, ((4.0, 1.0), (-6.0, 0.5), (9.0, -1.0))):
        assert abs(np.degrees(np.arctan2(T_new[1, 0], T_new[0, 0])) - slam_yaw) < 1e-6
        assert np.allclose(T_new[:2, 3], centre[:2], atol=0.003)        # the axis where the points put it
    # without the SLAM pose a view keeps its own yaw
    bare = final_box([ObjectView(world, np.eye(4), make_T(rot_z(np.radians(4.0)), centre))], [0.25, 0.25, 0.51])
    assert bare.alignment is not None and bare.alignment.turns_deg == [0.0]


def test_a_box_seen_through_noisy_depth_is_still_a_box():
    # depth noise this large (about 3x the simulated Kinect's at 2 m) spreads the side normals so
    # that their 4θ resultant falls to ~0.4; a cylinder's is under 0.1 (test above: "bounding")
    T_box = make_T(rot_z(np.radians(3.0)), [0.0, 0.0, 0.0])
    pts = np.vstack([_face_points(TRUE_DIMS, T_box, noise=0.007), _floor(-0.14, noise=0.007)])
    res = snap_box(pts, TRUE_DIMS + [0.01, -0.01, 0.0])
    assert res.shape == "box", res
    assert np.allclose(res.dimensions_m[:2], TRUE_DIMS[:2], atol=0.006), res.dimensions_m
