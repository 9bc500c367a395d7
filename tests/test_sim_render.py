"""Rendering: analytic depth of a known face, lens model, truth ids, depth noise, determinism."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.drivers.sim.geometry import (
    distort_normalized,
    inv_T,
    project_points,
    transform_points,
    undistort_normalized,
)
from labelbot.drivers.sim.render import ID_NONE, ID_PERSON, ID_ROOM
from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld

SMALL = {"camera": {"resolution_scale": 0.25}}


def _world(noise: bool, seed: int = 0, **extra) -> SimWorld:
    over = {**SMALL, "noise": noise, **extra}
    return SimWorld(Scene.load("tiny", overrides=over), seed)


def test_lens_model_round_trip():
    intr = Scene.load("tiny").camera.intrinsics
    xy = np.random.default_rng(1).uniform([-1.0, -0.6], [1.0, 0.6], (500, 2))
    back = undistort_normalized(distort_normalized(xy, intr.distortion), intr.distortion)
    np.testing.assert_allclose(back, xy, atol=1e-6)


def test_front_face_depth_equals_analytic_distance_without_noise():
    w = _world(noise=False)
    w.set_dialog_state("scan", 0.0)         # the person is out of view
    frame = w.render(0.0)
    intr = frame.intrinsics
    T_cw = inv_T(w.T_world_camera_true(0.0))
    box = w.objects[0]
    # sample points on the box's front face (world x = 2.35), project them, read the depth there
    ys, zs = np.meshgrid(np.linspace(1.35, 1.65, 7), np.linspace(0.03, 0.22, 5))
    p_world = np.column_stack([np.full(ys.size, 2.35), ys.ravel(), zs.ravel()])
    assert np.all(np.abs(box.corners_world()[:, 0] - 2.5) <= 0.15 + 1e-9)
    p_cam = transform_points(T_cw, p_world)
    uv, _ = project_points(p_cam, intr)
    u, v = np.rint(uv).astype(int).T
    # the analytic depth of the face plane along each pixel's own ray
    from labelbot.drivers.sim.geometry import pixel_ray_directions
    d_cam = pixel_ray_directions(intr)[v * intr.width + u]
    R, c = w.T_world_camera_true(0.0)[:3, :3], w.T_world_camera_true(0.0)[:3, 3]
    d_world = d_cam @ R.T
    z_expected_mm = (2.35 - c[0]) / d_world[:, 0] * 1000.0
    np.testing.assert_allclose(frame.depth_mm[v, u].astype(float), z_expected_mm, atol=0.6)
    ids = w.render_truth_ids(0.0)
    assert np.all(ids[v, u] == 0)
    assert (ids == ID_ROOM).any() and ID_PERSON not in ids


def test_depth_range_and_outputs():
    w = _world(noise=False)
    w.set_dialog_state("scan", 0.0)
    f = w.render(0.0)
    assert f.color_rgb.dtype == np.uint8 and f.color_rgb.shape == (180, 320, 3)
    assert f.depth_mm.dtype == np.uint16 and f.depth_mm.shape == (180, 320)
    valid = f.depth_mm[f.depth_mm > 0]
    assert valid.min() >= 500 and valid.max() <= 3860
    assert (f.depth_mm == 0).any()          # beyond the depth FOV / range
    # shading: the box's top and front faces differ in brightness
    ids = w.render_truth_ids(0.0)
    box_pixels = f.color_rgb[ids == 0].astype(float).sum(axis=1)
    assert box_pixels.std() > 5


def test_kinect_depth_noise_statistics_on_the_face():
    w = _world(noise=True, seed=5)
    w.set_dialog_state("scan", 0.0)
    clean = _world(noise=False)
    clean.set_dialog_state("scan", 0.0)
    ids = clean.render_truth_ids(0.0)
    z0 = clean.render(0.0).depth_mm.astype(float)
    noisy = w.render(0.0).depth_mm.astype(float)
    inner = (ids == 0) & (z0 > 0) & (noisy > 0)
    inner &= np.roll(inner, 1, 0) & np.roll(inner, -1, 0) & np.roll(inner, 1, 1) & np.roll(inner, -1, 1)
    err = noisy[inner] - z0[inner]
    z_m = z0[inner] / 1000.0
    dn = w.scene.camera.depth_noise
    assert err.mean() == pytest.approx(np.mean(dn.bias_mm + dn.bias_mm_per_m * z_m), abs=0.6)
    assert err.std() == pytest.approx(np.mean(dn.sigma_mm + dn.sigma_mm_per_m2 * z_m ** 2), rel=0.2)
    # depth edges get dropouts or flying pixels
    edges = (np.abs(np.diff(z0, axis=1)) > 100)
    assert (noisy[:, 1:][edges] == 0).mean() > 0.2


def test_same_seed_same_frame_other_seed_differs():
    a = _world(True, seed=3).render(0.5)
    b = _world(True, seed=3).render(0.5)
    c = _world(True, seed=4).render(0.5)
    assert np.array_equal(a.color_rgb, b.color_rgb) and np.array_equal(a.depth_mm, b.depth_mm)
    assert not np.array_equal(a.depth_mm, c.depth_mm)


def test_nothing_hit_above_the_walls_is_none():
    over = {"robot": {"camera_tilt_deg": -60.0}}
    w = _world(noise=False, **over)
    ids = w.render_truth_ids(0.0, with_person=False)
    assert (ids == ID_NONE).any()


def _pointing_world(noise: bool, scale: float) -> tuple[SimWorld, float]:
    w = SimWorld(Scene.load("tiny", overrides={"camera": {"resolution_scale": scale}, "noise": noise}), 2)
    w.set_dialog_state("P1", 0.0)
    t = w.scene.person.move_s + 0.3
    w.step(t)
    return w, t


@pytest.mark.parametrize("noise", [True, False])
def test_cached_fast_path_equals_a_from_scratch_render(noise):
    """Frames at a held pose (static scene cached, unmoved person parts reused, person cast only
    where it projects) equal bit for bit a full-frame render by a fresh uncached Renderer."""
    from labelbot.drivers.sim.render import Renderer
    w, t = _pointing_world(noise, 0.5)
    T, body = w.T_world_camera_true(t), w.person.body()
    fast = Renderer(w.scene, seed=2)
    for k in range(4):           # the right hand trembles, the left one rests: later frames reuse it
        seq = 100 + k
        mesh = w.person.mesh(t + k / 15)
        got = fast.render(T, seq=seq, person=mesh, body=body)
        ref = Renderer(w.scene, seed=2, cache=False).render(T, seq=seq, person=mesh, body=body)
        assert np.array_equal(got.color_rgb, ref.color_rgb), k
        assert np.array_equal(got.depth_mm, ref.depth_mm), k
        ids = fast.render_truth_ids(T, mesh, body)
        assert np.array_equal(ids, Renderer(w.scene, seed=2, cache=False).render_truth_ids(T, mesh, body))
        assert (ids == ID_PERSON).sum() > 500
    assert fast._person._prev is not None and fast._person._prev.stable is not None
    # the person leaves the view: the static frame, still identical
    got = fast.render(T, seq=200)
    ref = Renderer(w.scene, seed=2, cache=False).render(T, seq=200)
    assert np.array_equal(got.depth_mm, ref.depth_mm) and np.array_equal(got.color_rgb, ref.color_rgb)


def test_noise_is_fresh_per_frame_and_set_by_seed_and_seq():
    w, t = _pointing_world(True, 0.25)
    T = w.T_world_camera_true(t)
    r = w.renderer
    a, b, a2 = r.render(T, seq=1), r.render(T, seq=2), r.render(T, seq=1)
    assert np.array_equal(a.depth_mm, a2.depth_mm) and np.array_equal(a.color_rgb, a2.color_rgb)
    both = (a.depth_mm > 0) & (b.depth_mm > 0)
    diff = a.depth_mm[both].astype(float) - b.depth_mm[both]
    assert np.mean(diff != 0) > 0.5
    # two frames' random errors (minus the systematic bias) are uncorrelated pixel by pixel
    clean, _ = _pointing_world(False, 0.25)
    z0 = clean.renderer.render(T).depth_mm.astype(float)
    inner = both & (z0 > 0)     # away from depth edges (flying pixels err the same way every frame)
    inner &= np.roll(inner, 1, 0) & np.roll(inner, -1, 0) & np.roll(inner, 1, 1) & np.roll(inner, -1, 1)
    dn = w.scene.camera.depth_noise
    bias = dn.bias_mm + dn.bias_mm_per_m * z0[inner] / 1000.0
    ea, eb = a.depth_mm[inner] - z0[inner] - bias, b.depth_mm[inner] - z0[inner] - bias
    assert abs(np.corrcoef(ea, eb)[0, 1]) < 0.1
