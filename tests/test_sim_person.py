"""The simulated person: landmarks where the 3D hand is, the finger's depth at the fingertip pixel,
the dialog-driven gestures, the scripted mistake and the utterance."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.drivers.sim.geometry import inv_T, project_points, transform_points
from labelbot.drivers.sim.person import TIP_RADIUS_M, hand_landmarks_local
from labelbot.drivers.sim.render import ID_PERSON
from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld


def _world(noise=False, seed=0, **over) -> SimWorld:
    return SimWorld(Scene.load("tiny", overrides={"camera": {"resolution_scale": 0.5}, "noise": noise, **over}), seed)


def _settled(w: SimWorld, state: str, t0: float = 0.0) -> float:
    w.set_dialog_state(state, t0)
    t = t0 + w.scene.person.move_s + 0.3
    w.step(t)
    return t


def test_poses_have_the_expected_finger_shapes():
    def extended(lm, tip, pip):
        return np.linalg.norm(lm[tip] - lm[0]) > np.linalg.norm(lm[pip] - lm[0])
    point = hand_landmarks_local("pointing")
    fist = hand_landmarks_local("fist")
    open_ = hand_landmarks_local("open_palm")
    assert extended(point, 8, 6) and not extended(point, 12, 10) and not extended(point, 20, 18)
    assert not any(extended(fist, t, p) for t, p in ((8, 6), (12, 10), (16, 14), (20, 18)))
    assert all(extended(open_, t, p) for t, p in ((8, 6), (12, 10), (16, 14), (20, 18)))
    assert np.linalg.norm(open_[12] - open_[0]) == pytest.approx(0.18, abs=0.01)
    left = hand_landmarks_local("open_palm", side="left")
    np.testing.assert_allclose(left[:, 0], -open_[:, 0])
    with pytest.raises(ValueError, match="unknown hand pose"):
        hand_landmarks_local("wave")


@pytest.mark.parametrize("point", ["P1", "Aux2", "P0"])
def test_landmarks_project_where_the_fingertip_is(point):
    w = _world()
    t = _settled(w, point)
    obs = w.hands(t)
    right = obs.hand("right")
    assert right is not None and obs.hand("left") is not None
    tip = w.person.fingertip_world(t)
    uv, z = project_points(transform_points(inv_T(w.T_world_camera_true(t)), tip[None]), w.intrinsics)
    np.testing.assert_allclose(right.landmarks_px[8], uv[0], atol=1e-6)
    assert right.landmarks_z[0] == 0.0 and right.world_m.shape == (21, 3)
    # the fingertip touches the feature point: contact one finger radius ahead of the tip landmark
    contact = w.person.contact_world
    np.testing.assert_allclose(contact, w.person.features[point], atol=1e-9)   # noise off
    assert np.linalg.norm(tip - contact) == pytest.approx(TIP_RADIUS_M, abs=1e-6)


def test_fingertip_pixel_depth_is_the_fingers():
    w = _world()
    t = _settled(w, "P2")
    frame = w.render(t)
    ids = w.render_truth_ids(t)
    u, v = np.rint(w.hands(t).hand("right").landmarks_px[8]).astype(int)
    assert ids[v, u] == ID_PERSON
    tip = w.person.fingertip_world(t)
    z_tip_mm = transform_points(inv_T(w.T_world_camera_true(t)), tip[None])[0, 2] * 1000
    z_px = float(frame.depth_mm[v, u])
    # the finger's front surface: nearer than the landmark by at most one finger radius (+ pixel rounding)
    assert z_tip_mm - TIP_RADIUS_M * 1000 - 3 <= z_px <= z_tip_mm + 1
    # without the person, the same pixel sees the box or the floor behind the finger
    ids_bg = w.render_truth_ids(t, with_person=False)
    assert ids_bg[v, u] != ID_PERSON


def test_left_fist_confirms_after_settling_then_opens():
    w = _world()
    p = w.scene.person
    w.set_dialog_state("P0", 0.0)
    t_fist = p.move_s + p.settle_s
    assert not w.person.left_fist(t_fist - 0.05)
    assert w.person.left_fist(t_fist + 0.05)
    assert w.person.left_fist(t_fist + p.hold_s + p.confirm_margin_s - 0.05)
    assert not w.person.left_fist(t_fist + p.hold_s + p.confirm_margin_s + 0.05)
    left = w.hands(t_fist + 0.1).hand("left")
    tips_to_wrist = np.linalg.norm(left.landmarks_px[[8, 12, 16, 20]] - left.landmarks_px[0], axis=1)
    open_left = w.hands(t_fist - 0.1).hand("left")
    open_tips = np.linalg.norm(open_left.landmarks_px[[8, 12, 16, 20]] - open_left.landmarks_px[0], axis=1)
    assert np.all(tips_to_wrist < open_tips)


def test_ready_is_thumb_up_and_scan_is_out_of_view():
    w = _world()
    t = _settled(w, "ready")
    lm = w.person.landmarks_world(t)["right"]
    assert lm[4, 2] > lm[3, 2] > lm[2, 2]                # thumb points up
    assert np.linalg.norm(lm[8] - lm[0]) < np.linalg.norm(lm[6] - lm[0]) + 0.01  # index curled
    w.set_dialog_state("scan", t + 1.0)
    assert w.hands(t + 1.5).hands == ()
    assert w.person.mesh(t + 1.5) is None


def _orientation_check_deg(f: dict, R_world_camera: np.ndarray) -> float:
    x_cam = R_world_camera[:, 0]
    ang = lambda v: np.degrees(np.arccos(np.clip(v @ x_cam / np.linalg.norm(v), -1, 1)))  # noqa: E731
    return abs(ang(f["P2"] - f["P1"]) - ang(f["Aux2"] - f["Aux1"]))


def test_mistake_fails_the_3_degree_check_once():
    w = _world(noise=True, seed=2, person={"mistake": "Aux2"})
    R = w.T_world_camera_true(0.0)[:3, :3]
    placed, t = {}, 0.0
    for name in ("P0", "P1", "P2", "P3", "Aux1", "Aux2"):
        w.set_dialog_state(name, t)
        placed[name] = w.person.contact_world.copy()
        t += 5.0
    assert _orientation_check_deg(placed, R) > 3.0
    w.set_dialog_state("rejected", t)
    for name in ("P0", "P1", "P2", "P3", "Aux1", "Aux2"):
        t += 5.0
        w.set_dialog_state(name, t)
        placed[name] = w.person.contact_world.copy()
    assert _orientation_check_deg(placed, R) < 3.0
    err = np.linalg.norm(placed["Aux2"] - w.person.features["Aux2"])
    assert err < 0.04


def test_pointing_noise_matches_the_configured_std():
    w = _world(noise=True, seed=9)
    errs = []
    for i in range(300):
        name = ("P1", "P2")[i % 2]
        w.set_dialog_state(name, float(i))
        errs.append(w.person.contact_world - w.person.features[name])
    errs = np.array(errs)
    assert np.all(np.abs(errs[:, 2]) < 1e-12)         # stays on the top face
    sigma, ratio = w.scene.person.pointing_noise_m, w.scene.person.across_edge_noise_ratio
    # tiny: the P1→P2 edge runs along world y, across it is world x
    assert errs[:, 1].std() == pytest.approx(sigma, rel=0.15)
    assert errs[:, 0].std() == pytest.approx(sigma * ratio, rel=0.15)


def test_p0_is_never_touched_below_the_support():
    # the bottom corner stands on the floor: the finger can miss it sideways or upwards, not into the
    # floor (the contact 1-2 cm below it hid the finger under the floor in the rendered depth)
    w = _world(noise=True, seed=9)
    errs = []
    for i in range(200):
        w.set_dialog_state("P0", float(i))
        errs.append(w.person.contact_world - w.person.features["P0"])
        w.set_dialog_state("idle", float(i) + 0.5)
    errs = np.array(errs)
    assert errs[:, 2].min() >= 0.0
    sigma = w.scene.person.pointing_noise_m
    assert errs[:, 2].mean() == pytest.approx(sigma * np.sqrt(2 / np.pi), rel=0.25)   # a half-normal upwards
    assert np.hypot(errs[:, 0], errs[:, 1]).std() > 0.3 * sigma                    # still spread sideways


def test_name_state_speaks_partials_then_the_final():
    w = _world()
    w.set_dialog_state("name", 1.0)
    events = w.utterances(6.0)
    finals = [u for u in events if u.is_final]
    assert len(finals) == 1 and finals[0].text == w.scene.person.utterance
    assert [u.text for u in events if not u.is_final][0] == "start"
    assert all(u.source == "sim" for u in events)
    assert all(a.stamp_ns <= b.stamp_ns for a, b in zip(events, events[1:]))
    assert w.utterances(6.0) == []                     # delivered once
    w.set_dialog_state("P0", 6.5)
    assert w.utterances(60.0) == []                    # silent outside "name"


def test_landmarks_are_deterministic_per_seed():
    def run(seed):
        w = _world(noise=True, seed=seed)
        w.set_dialog_state("P1", 0.0)
        return np.concatenate([h.landmarks_px for t in (0.4, 1.3, 2.2) for h in w.hands(t).hands])
    assert np.array_equal(run(4), run(4))
    assert not np.array_equal(run(4), run(5))


@pytest.mark.parametrize("answer, gesture", [("keep", "open_palm"), ("replace", "fist")])
def test_clash_is_answered_with_the_right_hand_and_confirmed_by_the_left_fist(answer, gesture):
    from labelbot.dialogs.gestures import classify
    w = _world(person={"on_clash": answer})
    t = _settled(w, "clash") + w.scene.person.settle_s
    seen = w.hands(t)
    assert classify(seen.hand("right").landmarks_px).name == gesture
    assert classify(seen.hand("left").landmarks_px).name == "fist"


def test_a_tall_target_from_a_low_close_camera_keeps_both_hands_in_view():
    """room_objects' cabinet taught from the last scan stop: the raised hands are lowered into the picture."""
    import dataclasses

    from labelbot.drivers.sim.geometry import make_T, rot_z
    from labelbot.drivers.sim.person import SimPerson
    sc = Scene.load("room_objects", {"noise": False})
    w = SimWorld(sc, 0)
    x, y, yaw = sc.robot.stops[-1]
    cam = make_T(rot_z(np.radians(yaw)), [x, y, 0.0]) @ w.T_base_camerabase @ w.T_camerabase_camera
    cabinet = w.objects[sc.object_index("cabinet")]
    p = SimPerson(dataclasses.replace(sc.person, target="cabinet"), cabinet, cam[:3, 3], 0, False)
    p.keep_left_hand_in_view(cam, sc.camera.intrinsics)
    for state in ("P0", "ready"):
        p.set_dialog_state(state, 10.0)
        t = 10.0 + sc.person.move_s + sc.person.settle_s + 0.1
        seen = p.hands(t, cam, sc.camera.intrinsics, 0)
        assert {h.handedness for h in seen.hands} == {"left", "right"}, state
