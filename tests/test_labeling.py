"""label_view on ray-cast RGB-D frames: corners, 2D box, truncation, visibility and the cloud crop."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import scene_util as su

from labelbot.service.dataset.labeling import label_view
from labelbot.wire.spatial import apply_T, invert_T

INTR = su.intrinsics()


def _object_pixels(objects, target, T_world_camera):
    """Pixels where ``target`` is the nearest surface: depth with and without it differ."""
    with_it = su.render(objects, T_world_camera, INTR).depth_mm
    without = su.render([o for o in objects if o is not target], T_world_camera, INTR).depth_mm
    return with_it != without


def test_corners_and_box_match_an_independent_projection_and_the_rendered_pixels():
    cup = su.box_on_floor("cup", [0.4, 0.3, 0.25], 2.0, 0.1, 0.3, owner="Ann", place="kitchen")
    T_wc = su.camera_pose(0.5, 0.0, 1.0, 0.05, 0.4)
    frame = su.render([cup], T_wc, INTR, stamp_ns=42)
    labels = label_view([cup], frame, T_wc)
    assert labels.stamp_ns == 42 and len(labels.objects) == 1
    lab = labels.objects[0]

    np.testing.assert_allclose(lab.T_camera_object, invert_T(T_wc) @ cup.T_world_object, atol=1e-12)
    np.testing.assert_allclose(lab.corners_world_m, cup.cuboid_world.corners(), atol=1e-12)
    np.testing.assert_allclose(lab.corners_camera_m, apply_T(invert_T(T_wc), lab.corners_world_m), atol=1e-12)
    ref_px, _ = cv2.projectPoints(lab.corners_camera_m, np.zeros(3), np.zeros(3), INTR.K, np.zeros(5))
    np.testing.assert_allclose(lab.corners_px, ref_px.reshape(8, 2), atol=1e-6)
    assert lab.in_front.all()

    mask = _object_pixels([cup], cup, T_wc)
    rows, cols = np.nonzero(mask)
    rendered = [cols.min(), rows.min(), cols.max(), rows.max()]
    np.testing.assert_allclose(lab.box_2d_px, rendered, atol=1.5)
    assert lab.truncation == 0.0
    assert lab.visibility > 0.95

    # The crop holds every point of the box surface and nothing outside box + margin.
    assert lab.points_in_box >= int(mask.sum())
    local = apply_T(invert_T(lab.T_camera_object), lab.crop_points_m.astype(np.float64))
    assert np.all(np.abs(local) <= cup.dimensions_m / 2 + np.array([0.03, 0.03, 0.02]) + 1e-5)
    assert lab.crop_colors.shape == lab.crop_points_m.shape and lab.crop_colors.dtype == np.uint8
    assert labels.scene_points_m.shape[0] == int((frame.depth_mm > 0).sum())


def test_occluded_object_has_low_visibility():
    back = su.box_on_floor("shelf", [0.3, 0.3, 0.3], 3.0, 0.0, 0.0)
    front = su.box_on_floor("crate", [0.6, 0.6, 0.8], 2.0, 0.0, 0.0)
    T_wc = su.camera_pose(0.0, 0.0, 0.6, 0.0, 0.0)
    frame = su.render([back, front], T_wc, INTR)
    labels = label_view([back, front], frame, T_wc)
    by_name = {lab.object.name: lab for lab in labels.objects}
    assert by_name["crate"].visibility > 0.9
    assert by_name["shelf"].visibility < 0.2
    assert by_name["shelf"].box_2d_px is not None  # occluded, but still inside the image


def test_object_behind_the_camera_and_at_the_image_edge():
    behind = su.box_on_floor("bin", [0.4, 0.4, 0.4], -1.0, 0.0, 0.0)
    edge = su.box_on_floor("chair", [0.5, 0.5, 0.5], 2.0, 1.0, 0.0)
    T_wc = su.camera_pose(0.0, 0.0, 0.8, 0.0, 0.2)
    frame = su.render([behind, edge], T_wc, INTR)
    labels = label_view([behind, edge], frame, T_wc)
    lab_behind, lab_edge = labels.objects
    assert np.isnan(lab_behind.corners_px).all() and not lab_behind.in_front.any()
    assert lab_behind.box_2d_px is None and lab_behind.truncation == 1.0 and lab_behind.points_in_box == 0
    assert 0.05 < lab_edge.truncation < 0.95
    x0, y0, x1, y1 = lab_edge.box_2d_px
    assert x0 == -0.5 and x1 <= INTR.width - 0.5  # clipped at the left image border


def test_bad_frames_are_named():
    cup = su.box_on_floor("cup", [0.2, 0.2, 0.2], 2.0, 0.0, 0.0)
    T_wc = su.camera_pose(0.0, 0.0, 1.0, 0.0, 0.3)
    frame = su.render([cup], T_wc, INTR)
    bad = type(frame)(0, frame.color_rgb, frame.depth_mm.astype(np.float32), INTR)
    with pytest.raises(ValueError, match="depth must be uint16"):
        label_view([cup], bad, T_wc)
    with pytest.raises(ValueError, match="T_world_camera"):
        label_view([cup], frame, np.eye(3))


def test_preview_draws_boxes_edges_and_label_text():
    from labelbot.service.dataset.preview import TEXT_BG_RGB, box_colours, draw_preview

    cup = su.box_on_floor("Tür", [0.4, 0.3, 0.25], 2.0, 0.1, 0.3, owner="Ann", place="kitchen")
    T_wc = su.camera_pose(0.5, 0.0, 1.0, 0.05, 0.4)
    frame = su.render([cup], T_wc, INTR)
    labels = label_view([cup], frame, T_wc)
    out = draw_preview(frame.color_rgb, labels)
    assert out.shape == frame.color_rgb.shape and out is not frame.color_rgb
    assert not np.array_equal(out, frame.color_rgb) and frame.color_rgb.max() > 0
    c3d, c2d = box_colours(frame.color_rgb, labels.objects[0].box_2d_px)
    assert c3d != c2d
    x0, y0, x1, y1 = (int(round(v)) for v in labels.objects[0].box_2d_px)
    # the 2D box's line (2 px) in its colour, around most of the box (the label and the 3D edges cover some)
    region = out[max(0, y0 - 2):y1 + 3, max(0, x0 - 2):x1 + 3]
    assert np.all(region == c2d, axis=2).sum() >= 2 * (x1 - x0 + y1 - y0) * 0.6
    # solid 3D edges: the midpoints of edge pieces well inside the 2D box have the 3D box's colour
    mids = [np.round((np.array(a) + np.array(b)) / 2).astype(int) for a, b in labels.objects[0].edges_px]
    inner = [(u, v) for u, v in mids if x0 + 4 <= u <= x1 - 4 and y0 + 4 <= v <= y1 - 4]
    near = [(np.abs(out[v - 1:v + 2, u - 1:u + 2].astype(int) - c3d).max(axis=2) <= 40).any() for u, v in inner]
    assert len(inner) >= 5 and np.mean(near) > 0.9
    # The label background sits just above the box.
    band = out[max(0, y0 - 12):y0 - 2, x0 + 2:x0 + 20].reshape(-1, 3)
    assert np.mean(np.all(band == TEXT_BG_RGB, axis=1)) > 0.3


def _delta_e(a, b) -> float:
    from labelbot.service.dataset.preview import _lab
    return float(np.linalg.norm(_lab(np.asarray([a], np.uint8)) - _lab(np.asarray([b], np.uint8))))


@pytest.mark.parametrize("object_rgb", [(40, 90, 220), (250, 210, 20), (240, 240, 240), (30, 30, 30), (220, 40, 200)])
def test_the_box_colour_contrasts_with_the_object_under_it(object_rgb):
    """A blue box over a blue object was hard to see: the colour is chosen per view against the object."""
    from labelbot.service.dataset.preview import MIN_APART_DELTA_E, PALETTE_RGB, box_colours
    img = np.full((120, 160, 3), (120, 110, 100), np.uint8)           # a brownish floor
    img[30:90, 40:120] = object_rgb                                    # the object fills most of its 2D box
    c3d, c2d = box_colours(img, [30.0, 20.0, 130.0, 100.0])
    worst = min(_delta_e(c, object_rgb) for c in PALETTE_RGB)
    assert _delta_e(c3d, object_rgb) >= 50 > worst or _delta_e(c3d, object_rgb) >= 70
    assert _delta_e(c3d, c2d) >= MIN_APART_DELTA_E


def test_the_box_colour_on_a_real_yellow_object(data_dir):
    """The yellow die of the TUM frame: its box is not drawn yellow (nor white on the white desk)."""
    import cv2

    from labelbot.service.dataset.preview import box_colours
    rgb = cv2.cvtColor(cv2.imread(str(data_dir / "rgbd_tum_single_frame" / "TUM_color.png")), cv2.COLOR_BGR2RGB)
    die = [124.0, 196.0, 174.0, 246.0]                                 # the die's 2D box in that frame
    c3d, _ = box_colours(rgb, die)
    mean = rgb[196:246, 124:174].reshape(-1, 3).mean(axis=0)
    assert _delta_e(c3d, mean.astype(np.uint8)) > 60, c3d
