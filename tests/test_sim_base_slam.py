"""Base kinematics and the SLAM error model (statistics over many seeds)."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.drivers.sim.mobile_base import SimBaseModel
from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld
from labelbot.wire.types import BaseGoal


def _drive_all_stops(w: SimWorld) -> list[float]:
    """Send each stop when the base has halted; return the times it halted at each stop."""
    t, halts = 0.0, []
    for goal in w.stop_goals():
        w.send_goal(goal, t)
        while not w.base_state(t + 0.05).halted or t < w.base.goals[-1][0] + 0.1:
            t += 0.05
        t += 0.05
        halts.append(t)
    return halts


def test_base_halts_at_the_goals_after_settling():
    w = SimWorld(Scene.load("paper_workspace"), 0)
    moving_seen = False
    t = 0.0
    for goal in w.stop_goals():
        w.send_goal(goal, t)
        t += 0.2
        s = w.base_state(t)
        moving_seen |= (not s.halted) and (abs(s.linear_mps) > 0 or abs(s.angular_radps) > 0)
        while not w.base_state(t).halted:
            t += 0.05
        x, y, yaw = w.base.pose(t)
        assert (x, y) == pytest.approx((goal.x_m, goal.y_m), abs=1e-6)
        assert np.cos(yaw - goal.yaw_rad) == pytest.approx(1.0, abs=1e-9)
        state = w.base_state(t)
        assert state.goal_id == goal.goal_id and state.linear_mps == 0 and state.angular_radps == 0
        assert state.halted_since_ns is not None and state.halted_since_ns <= state.stamp_ns
    assert moving_seen


def test_speed_and_acceleration_limits():
    spec = Scene.load("tiny").robot
    b = SimBaseModel(spec)
    b.send_goal(BaseGoal(1, 3.0, 1.5, 0.0), 0.0)       # straight ahead, 2 m
    ts = np.arange(0.0, 12.0, 0.01)
    v = np.array([b.velocity(t)[0] for t in ts])
    assert v.max() == pytest.approx(spec.linear_mps, rel=1e-6)
    assert np.abs(np.diff(v)).max() / 0.01 <= spec.linear_accel_mps2 * 1.01
    assert b.distance_travelled(12.0) == pytest.approx(2.0, abs=1e-9)
    b.cancel(20.0)
    assert b.pose(30.0)[0] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="non-finite"):
        b.send_goal(BaseGoal(2, float("nan"), 0.0, 0.0), 30.0)


def _stop_errors(scene: Scene, seeds) -> np.ndarray:
    """SLAM error at every stop along the camera x, camera z axes (m) and yaw (deg)."""
    out = []
    for seed in seeds:
        w = SimWorld(scene, seed)
        for t in _drive_all_stops(w):
            T_true = w.T_world_camera_true(t)
            T_slam = w.T_world_camera_slam(t)
            d = T_true[:3, :3].T @ (T_slam[:3, 3] - T_true[:3, 3])
            yaw = np.degrees(np.arctan2(T_slam[1, 2], T_slam[0, 2]) - np.arctan2(T_true[1, 2], T_true[0, 2]))
            out.append([d[0], d[2], (yaw + 180) % 360 - 180])
    return np.array(out)


def test_per_stop_error_matches_the_configured_sigmas():
    sx, sz, syaw = 0.03, 0.05, 0.5
    scene = Scene.load("paper_workspace", overrides={"slam": {
        "sigma_xy_m": [sx, sz], "sigma_yaw_deg": syaw, "drift_m_per_sqrt_m": 0.0,
        "drift_yaw_deg_per_sqrt_m": 0.0, "jump_probability": 0.0, "jitter_m": 0.0, "jitter_deg": 0.0}})
    e = _stop_errors(scene, range(40))
    # the camera is pitched down, so its z axis has a vertical part; compare on the ground plane
    tilt = np.radians(scene.robot.camera_tilt_deg)
    half_normal = np.sqrt(2 / np.pi)
    assert np.abs(e[:, 0]).mean() == pytest.approx(sx * half_normal, rel=0.15)
    assert np.abs(e[:, 1]).mean() / np.cos(tilt) == pytest.approx(sz * half_normal, rel=0.15)
    assert np.abs(e[:, 2]).mean() == pytest.approx(syaw * half_normal, rel=0.15)


def test_defaults_match_the_papers_mean_errors():
    scene = Scene.load("paper_workspace")
    e = _stop_errors(scene, range(40))
    tilt = np.radians(scene.robot.camera_tilt_deg)
    assert np.abs(e[:, 0]).mean() == pytest.approx(0.0336, rel=0.2)
    assert np.abs(e[:, 1]).mean() / np.cos(tilt) == pytest.approx(0.0393, rel=0.2)
    assert np.abs(e[:, 2]).mean() == pytest.approx(0.68, rel=0.2)


def test_drift_grows_with_distance_and_noise_off_is_exact():
    scene = Scene.load("tiny", overrides={"slam": {"sigma_xy_m": 0.0, "sigma_yaw_deg": 0.0, "jump_probability": 0.0,
                                                   "jitter_m": 0.0, "jitter_deg": 0.0, "drift_m_per_sqrt_m": 0.02}})
    near, far = [], []
    for seed in range(60):
        w = SimWorld(scene, seed)
        w.send_goal(BaseGoal(1, 3.5, 1.5, 0.0), 0.0)    # 2.5 m straight
        e_near = w.slam.error(2.0)   # ~0.3 m driven
        e_far = w.slam.error(30.0)   # 2.5 m driven
        near.append(e_near[:2])
        far.append(e_far[:2])
    assert np.std(far) > 2 * np.std(near)
    assert np.std(far) == pytest.approx(0.02 * np.sqrt(2.5), rel=0.25)
    exact = SimWorld(Scene.load("tiny", overrides={"noise": False}), 1)
    exact.send_goal(BaseGoal(1, 2.0, 1.0, 0.5), 0.0)
    np.testing.assert_allclose(exact.T_world_camera_slam(20.0), exact.T_world_camera_true(20.0 - 0.1), atol=1e-12)


def test_latency_rate_and_lost_tracking():
    scene = Scene.load("tiny", overrides={"slam": {"lost_between": [2.0, 3.0]}})
    w = SimWorld(scene, 0)
    p = w.slam_pose(1.27)
    assert p.stamp_ns == int(1.1e9) and p.tracking
    lost = w.slam_pose(2.6)
    assert not lost.tracking and lost.quality == 0.0
    assert w.slam_pose(3.5).tracking
