"""Continuous capture: the moving-frame policy (service/core/capture.py), the goal's speed limits on
the wire and in the simulated base, and the simulator's motion blur."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.drivers.sim.mobile_base import SimBaseModel
from labelbot.drivers.sim.render import exposure_flow_px, motion_blur
from labelbot.drivers.sim.scene import RobotSpec, Scene, SceneError
from labelbot.service.config.loader import ConfigError, parse_config
from labelbot.service.config.sections import ScanConfig
from labelbot.service.core.capture import ContinuousCapture, capture_targets, in_view, sharpness, visible_fraction
from labelbot.service.core.settings import capture_settings
from labelbot.wire import messages as msg
from labelbot.wire.spatial import R_CAMERABASE_OPTICAL, make_T, rot_z
from labelbot.wire.types import BaseGoal, BaseState, CameraIntrinsics, RGBDFrame, SlamPose

INTR = CameraIntrinsics.from_pinhole(320, 240, 250.0, 250.0, 159.5, 119.5)
T_CB_C = make_T(R_CAMERABASE_OPTICAL, np.zeros(3))


def _texture(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)
    return np.kron(small, np.ones((8, 8, 1), np.uint8))      # 8-pixel blocks: sharp edges


def _frame(stamp_ns: int, color: np.ndarray | None = None) -> RGBDFrame:
    color = _texture() if color is None else color
    return RGBDFrame(stamp_ns, color, np.full((240, 320), 2000, np.uint16), INTR)


def _pose(stamp_ns: int, x: float = 0.0, yaw_deg: float = 0.0, quality: float = 1.0) -> SlamPose:
    return SlamPose(stamp_ns, make_T(rot_z(np.radians(yaw_deg)), [x, 0.0, 0.9]), quality=quality)


def _policy(**scan) -> ContinuousCapture:
    c = ContinuousCapture(capture_settings(ScanConfig(capture="continuous", **scan)), T_CB_C)
    # a 30 cm box 2 m in front of the camera-base origin (x forward): in view of every pose below
    c.reset([(make_T(np.eye(3), [2.0, 0.0, 0.9]), np.array([0.3, 0.3, 0.3]))])
    c.on_halt_view(_frame(0), _pose(0))
    c.on_base(BaseState(0, linear_mps=0.05, angular_radps=0.0, halted=False))   # driving slowly
    return c


def test_a_view_is_due_after_the_set_travel_or_rotation():
    c = _policy(capture_every_m=0.15, capture_every_deg=10.0)
    assert c.judge(_frame(1), _pose(1, x=0.10), "interpolated") is None          # 10 cm: not yet
    assert c.counts.considered == 0
    taken = c.judge(_frame(2), _pose(2, x=0.16), "interpolated")
    assert taken is not None and taken.record()["mode"] == "moving"
    assert c.judge(_frame(3), _pose(3, x=0.20), "interpolated") is None          # 4 cm since that view
    assert c.judge(_frame(4), _pose(4, x=0.20, yaw_deg=11.0), "interpolated") is not None   # turned 11 deg
    assert c.counts.taken == 2


def test_pose_uncertainty_rejects_a_nearest_pose_a_lost_or_poor_slam():
    c = _policy()
    assert c.judge(_frame(1), _pose(1, x=0.3), "nearest") is None               # not interpolated
    assert c.judge(_frame(2), _pose(2, x=0.3, quality=0.2), "interpolated") is None
    assert c.judge(_frame(3), None, "no SLAM pose within 0.050 s of the stamp") is None
    assert c.counts.rejected_pose == 3 and c.counts.taken == 0
    assert c.judge(_frame(4), _pose(4, x=0.3), "interpolated") is not None


def test_motion_above_the_capture_limits_is_rejected():
    c = _policy(capture_speed_mps=0.1)
    c.on_base(BaseState(5, linear_mps=0.2, angular_radps=0.0, halted=False))
    assert c.judge(_frame(6), _pose(6, x=0.3), "interpolated") is None
    assert c.counts.rejected_motion == 1
    c.on_base(BaseState(7, linear_mps=0.1, angular_radps=0.0, halted=False))
    taken = c.judge(_frame(8), _pose(8, x=0.3), "interpolated")
    assert taken is not None and taken.linear_mps == pytest.approx(0.1)


def test_a_blurred_frame_is_rejected_against_the_halt_frame():
    c = _policy(capture_min_sharpness=0.6)
    blurred = motion_blur(_texture(), (24.0, 0.0))
    assert sharpness(blurred) < 0.6 * sharpness(_texture())
    assert c.judge(_frame(1, blurred), _pose(1, x=0.3), "interpolated") is None
    assert c.counts.rejected_blur == 1
    slight = motion_blur(_texture(), (2.0, 0.0))
    taken = c.judge(_frame(2, slight), _pose(2, x=0.3), "interpolated")
    assert taken is not None and 0.6 <= taken.sharpness_ratio < 1.0


def test_a_frame_without_the_object_in_view_is_rejected():
    c = _policy()
    assert c.judge(_frame(1), _pose(1, x=0.3, yaw_deg=90.0), "interpolated") is None   # looking away
    assert c.counts.rejected_out_of_view == 1
    T_wc = _pose(0).T_world_camerabase @ T_CB_C
    assert in_view(T_wc, INTR, make_T(np.eye(3), [2.0, 0.0, 0.9]), np.array([0.3] * 3), 0.5)
    assert not in_view(T_wc, INTR, make_T(np.eye(3), [-2.0, 0.0, 0.9]), np.array([0.3] * 3), 0.5)


def test_a_frame_where_the_object_is_hidden_behind_something_nearer_is_rejected():
    # the box is in view (nothing cut off) but a nearer surface (another object, the person) covers the
    # middle of the image, where the box is: its visible fraction from the depth is too small
    c = _policy(capture_min_visible=0.8)
    depth = np.full((240, 320), 2000, np.uint16)
    depth[60:180, 80:240] = 1000                      # 1 m in front of the camera, the box at 1.85 m
    hidden = RGBDFrame(1, _texture(), depth, INTR)
    assert c.judge(hidden, _pose(1, x=0.3), "interpolated") is None
    assert c.counts.rejected_hidden == 1 and c.counts.rejected_out_of_view == 0
    T_wc = _pose(1, x=0.3).T_world_camerabase @ T_CB_C
    box = (make_T(np.eye(3), [2.0, 0.0, 0.9]), np.array([0.3] * 3))
    assert visible_fraction(T_wc, hidden, *box) < 0.1
    assert visible_fraction(T_wc, _frame(2), *box) == pytest.approx(1.0)
    assert c.judge(_frame(2), _pose(2, x=0.3), "interpolated") is not None      # the same view, unhidden
    # the rule off: in view is enough
    off = _policy(capture_min_visible=0.0)
    assert off.judge(RGBDFrame(3, _texture(), depth, INTR), _pose(3, x=0.3), "interpolated") is not None


def test_a_teaching_scan_takes_moving_views_for_the_taught_object_a_known_scan_for_any_known():
    from types import SimpleNamespace
    taught = SimpleNamespace(T_world_object=make_T(np.eye(3), [2.0, 0.0, 0.9]), dimensions_m=[0.3, 0.3, 0.3])
    known = [SimpleNamespace(T_world_object=make_T(np.eye(3), [0.3, 1.5, 0.9]), dimensions_m=[0.4, 0.4, 0.4]),
             SimpleNamespace(T_world_object=make_T(np.eye(3), [0.3, -1.5, 0.9]), dimensions_m=[0.5, 0.5, 0.5])]
    teaching = capture_targets(taught, known)
    assert len(teaching) == 1 and np.allclose(teaching[0][0][:3, 3], [2.0, 0.0, 0.9])
    assert [float(d[0]) for _, d in capture_targets(None, known)] == [0.4, 0.5]
    # a known object alone in view is no reason for a moving view of a teaching scan
    c = _policy()
    c.reset(teaching)
    c.on_base(BaseState(0, linear_mps=0.05, angular_radps=0.0, halted=False))
    assert c.judge(_frame(1), _pose(1, x=0.3, yaw_deg=90.0), "interpolated") is None   # looks at known[0]
    assert c.counts.rejected_out_of_view == 1
    c.reset(capture_targets(None, known))
    c.on_base(BaseState(0, linear_mps=0.05, angular_radps=0.0, halted=False))
    assert c.judge(_frame(2), _pose(2, x=0.3, yaw_deg=90.0), "interpolated") is not None


def test_a_frame_while_the_base_stands_is_no_moving_view():
    c = _policy()
    c.on_base(BaseState(10, linear_mps=0.0, angular_radps=0.0, halted=False))    # stopped, settling
    assert c.judge(_frame(11), _pose(11, x=0.3), "interpolated") is None
    assert c.counts.considered == 0
    c.on_base(BaseState(12, linear_mps=0.0, angular_radps=0.2, halted=False))    # turning again
    assert c.judge(_frame(13), _pose(13, x=0.3), "interpolated") is not None


def test_candidates_are_the_frames_not_judged_yet_oldest_first():
    c = _policy()
    frames = [_frame(30), _frame(10), _frame(20)]
    assert [f.stamp_ns for f in c.candidates(frames)] == [10, 20, 30]
    c.judge(_frame(20), _pose(20, x=0.01), "interpolated")
    assert [f.stamp_ns for f in c.candidates(frames)] == [30]


def test_the_goal_speed_limits_cross_the_wire():
    goal = BaseGoal(3, 1.0, 2.0, 0.5, max_speed_mps=0.1, max_yaw_rate_radps=0.26)
    payload, att = msg.base_goal_to_cdr(goal, 123)
    assert msg.base_goal_from_cdr(payload, att) == goal
    plain = BaseGoal(4, 1.0, 2.0, 0.5)
    assert msg.base_goal_from_cdr(*msg.base_goal_to_cdr(plain, 1)) == plain      # no limits: none
    with pytest.raises(msg.MessageError, match="max_speed_mps"):
        msg.base_goal_from_cdr(payload, b'{"goal_id": 3, "max_speed_mps": -1}')


def test_the_simulated_base_keeps_the_goal_speed_limits():
    fast, slow = SimBaseModel(RobotSpec()), SimBaseModel(RobotSpec())
    fast.send_goal(BaseGoal(1, 1.0, 0.0, np.radians(90.0)), 0.0)
    slow.send_goal(BaseGoal(1, 1.0, 0.0, np.radians(90.0), max_speed_mps=0.1, max_yaw_rate_radps=np.radians(15)), 0.0)
    assert slow._motion_end_s > fast._motion_end_s
    speeds = [slow.velocity(t) for t in np.arange(0.0, slow._motion_end_s, 0.05)]
    assert max(abs(v) for v, _ in speeds) <= 0.1 + 1e-9
    assert max(abs(w) for _, w in speeds) <= np.radians(15) + 1e-9
    assert np.allclose(slow.pose(slow._motion_end_s + 1), fast.pose(fast._motion_end_s + 1))


def test_exposure_flow_of_a_turn_is_focal_length_times_angle():
    depth = np.full((240, 320), 2000, np.uint16)
    angle = np.radians(1.0)
    T_start = make_T(np.eye(3), np.zeros(3))
    R = np.array([[np.cos(angle), 0, -np.sin(angle)], [0, 1, 0], [np.sin(angle), 0, np.cos(angle)]])
    du, dv = exposure_flow_px(depth, INTR.K, T_start, make_T(R, np.zeros(3)))   # a turn about the camera's y
    # fx·tan(angle) at the image centre, up to (1 + x²) times that off it: the median lies between
    assert 250.0 * np.tan(angle) <= abs(du) < 1.15 * 250.0 * np.tan(angle) and abs(dv) < 0.5
    assert exposure_flow_px(depth, INTR.K, T_start, T_start) == (0.0, 0.0)


def test_motion_blur_is_none_below_half_a_pixel_and_keeps_the_mean():
    img = _texture(3)
    assert motion_blur(img, (0.3, 0.2)) is img
    out = motion_blur(img, (9.0, 4.0))
    assert out.shape == img.shape and out.dtype == np.uint8
    assert abs(float(out.mean()) - float(img.mean())) < 2.0
    assert np.array_equal(out, motion_blur(img, (9.0, 4.0)))      # deterministic


def test_the_world_blurs_frames_while_the_base_moves_only():
    from labelbot.drivers.sim.world import SimWorld
    sc = Scene.load("tiny", {"camera": {"resolution_scale": 0.25}, "noise": False})
    still, moving = SimWorld(sc, 0), SimWorld(sc, 0)
    moving.send_goal(BaseGoal(1, *moving.base.pose(0.0)[:2], moving.base.pose(0.0)[2] + 1.0), 0.0)
    t = 0.8                             # turning at full rate by then
    assert moving.base.velocity(t)[1] != 0.0
    a = still.render(t)
    b = SimWorld(Scene.load("tiny", {"camera": {"resolution_scale": 0.25, "exposure_s": 0.0}, "noise": False}), 0)
    b.send_goal(BaseGoal(1, *b.base.pose(0.0)[:2], b.base.pose(0.0)[2] + 1.0), 0.0)
    sharp_moving, blurred = b.render(t), moving.render(t)
    assert np.array_equal(a.depth_mm, still.render(t).depth_mm)
    assert sharpness(blurred.color_rgb) < 0.9 * sharpness(sharp_moving.color_rgb)
    assert np.array_equal(blurred.depth_mm, sharp_moving.depth_mm)            # depth is not blurred


def test_bad_capture_config_and_scene_keys_are_named():
    with pytest.raises(ConfigError, match=r"\[scan\] capture"):
        parse_config({"scan": {"capture": "sometimes"}}, "test")
    with pytest.raises(ConfigError, match=r"capture_speed_mps"):
        parse_config({"scan": {"capture_speed_mps": 0}}, "test")
    with pytest.raises(SceneError, match=r"camera.exposure_s"):
        Scene.load("tiny", {"camera": {"exposure_s": -1}})


def test_a_moving_frame_whose_color_does_not_decode_is_passed_over_and_counted():
    import cv2

    from labelbot.wire.messages import jpeg_to_rgb
    from labelbot.wire.types import EncodedColorFrame
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(_texture(), cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok

    def encoded(stamp_ns: int, data: bytes) -> EncodedColorFrame:
        return EncodedColorFrame(stamp_ns=stamp_ns, encoded=data, decode=jpeg_to_rgb,
                                 depth_mm=np.full((240, 320), 2000, np.uint16), intrinsics=INTR)
    c = _policy()
    torn = encoded(1, buf.tobytes()[:200])
    assert c.judge(torn, _pose(1, x=0.3), "interpolated") is None
    assert c.counts.rejected_color == 1 and c.counts.considered == 1
    whole = encoded(2, buf.tobytes())
    assert c.judge(whole, _pose(2, x=0.3), "interpolated") is not None and whole.decoded
    # a frame the policy turns down before it needs the color is never decoded
    late = encoded(3, buf.tobytes())
    assert c.judge(late, _pose(3, x=0.31), "interpolated") is None and not late.decoded
    assert c.counts.to_json()["rejected_color"] == 1
