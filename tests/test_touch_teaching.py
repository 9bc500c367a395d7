"""The service's side of one touch (service/core/touch_teaching.py), without a robot: the six points a
proposal's box is kept with, the hands left out of the frame, the frame chosen once the hand has gone."""
from __future__ import annotations

import numpy as np

from labelbot.service.core.touch_teaching import box_feature_points, hands_mask
from labelbot.service.geometry.cuboid import Cuboid, fit
from labelbot.wire.spatial import make_T, rot_x, rot_z
from labelbot.wire.types import CameraIntrinsics, Hand, HandsObservation, RGBDFrame


def test_the_six_points_of_a_proposed_box_fit_back_to_the_same_box():
    for yaw_deg, tilt_deg in ((0.0, 0.0), (20.0, 25.0), (-35.0, 15.0), (80.0, 30.0)):
        R = rot_x(-np.radians(tilt_deg)) @ rot_x(-np.pi / 2) @ rot_z(np.radians(yaw_deg))
        T = make_T(R, [0.1, 0.3, 1.6])
        box = Cuboid(np.array([0.42, 0.28, 0.31]), T, "touch")
        points = box_feature_points(box.corners())
        up = R @ np.array([0.0, 0.0, 1.0])
        refit = fit(points, method="default", up_camera=up)
        np.testing.assert_allclose(np.sort(refit.dimensions_m[:2]), np.sort(box.dimensions_m[:2]), atol=1e-9)
        np.testing.assert_allclose(refit.dimensions_m[2], box.dimensions_m[2], atol=1e-9)
        np.testing.assert_allclose(refit.center_m, box.center_m, atol=1e-9)
        # P1 -> P2 is the top edge facing the camera, left to right
        assert points["P1"][0] < points["P2"][0]


def test_the_hands_and_forearms_are_left_out():
    intr = CameraIntrinsics.from_pinhole(320, 240, 260.0, 260.0, 159.5, 119.5)
    lm = np.array([[160.0 + 10 * np.cos(a), 100.0 + 10 * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 21)])
    lm[0] = [160.0, 125.0]           # the wrist below the fingers
    lm[9] = [160.0, 95.0]
    hand = Hand("right", 0.9, lm, np.zeros(21))
    frame = RGBDFrame(0, np.zeros((240, 320, 3), np.uint8), np.full((240, 320), 1000, np.uint16), intr)
    mask = hands_mask(HandsObservation(0, (hand,), 320, 240), frame, 1.0)
    assert mask[100, 160] and mask[125, 160]
    assert mask[180, 160]            # the forearm, below the wrist
    assert not mask[60, 160] and not mask[120, 40]


def test_the_screen_draws_the_proposal_from_the_status():
    from labelbot.service.screen.bridge import overlay_of, proposal_mask
    box = {"dimensions_m": [0.1, 0.1, 0.1], "T_camera_object": np.eye(4).tolist()}
    box["T_camera_object"][2][3] = 1.0
    status = {"proposal": {"name": "mug", "question": "Is this the mug?", "image_size": [640, 480], "box_camera": box,
                           "mask_polygon_px": [[64.0, 48.0], [128.0, 48.0], [128.0, 96.0]]}}
    assert proposal_mask(status["proposal"]) == [[0.1, 0.1], [0.2, 0.1], [0.2, 0.2]]
    assert proposal_mask({}) == [] and proposal_mask({"image_size": [0, 0], "mask_polygon_px": [[1, 2]]}) == []
    intr = CameraIntrinsics.from_pinhole(640, 480, 500.0, 500.0, 319.5, 239.5)
    ov = overlay_of(status, intr)
    assert ov["proposal_mask"] == [[0.1, 0.1], [0.2, 0.1], [0.2, 0.2]]
    assert ov["proposal_edges"]                # the box's wireframe, projected like the fitted box
    assert overlay_of({}, intr)["proposal_mask"] == []
