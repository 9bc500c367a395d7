"""The point the fingertip touches, not the finger's centre: measured on the simulator, whose finger
is a capsule of a real radius touching the feature point (benchmarks/pointing.py does all objects)."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld
from labelbot.service.geometry.fingertip import CONTACT_METHODS, finger_point
from labelbot.wire.spatial import apply_T, invert_T
from labelbot.wire.types import POINT_NAMES


@pytest.fixture(scope="module")
def errors() -> dict[str, np.ndarray]:
    world = SimWorld(Scene.load("tiny"), seed=3)
    spec = world.scene.person
    out: dict[str, list] = {m: [] for m in CONTACT_METHODS}
    t = 1.0
    for name in POINT_NAMES:
        world.set_dialog_state(name, t)
        per_frame: dict[str, list] = {m: [] for m in CONTACT_METHODS}
        for k in range(4):          # the service averages a held pointing's samples (sampler.py)
            tk = t + spec.move_s + spec.settle_s + k / world.scene.camera.fps
            frame, hands = world.render(tk), world.hands(tk)
            right = next(h for h in hands.hands if h.handedness == "right")
            truth = apply_T(invert_T(world.T_world_camera_true(tk)), world.person.contact_world)
            for m in CONTACT_METHODS:
                p = finger_point(frame.depth_mm, right.landmarks_px, right.world_m, frame.intrinsics, contact=m)
                assert p.point_m is not None, (name, m, p.reason)
                per_frame[m].append(np.asarray(p.point_m) - truth)
        for m in CONTACT_METHODS:
            out[m].append(np.mean(per_frame[m], axis=0))
        t = tk + 1.0
    return {m: np.array(e) for m, e in out.items()}


def test_the_finger_model_finds_the_touched_point(errors):
    centre = np.linalg.norm(errors["centre"], axis=1)
    finger = np.linalg.norm(errors["finger"], axis=1)
    # the tip's depth is the finger's front surface, ~one radius (8.5 mm) off the contact
    assert 0.006 < centre.mean() < 0.02
    assert finger.mean() < 0.5 * centre.mean() and finger.mean() < 0.006, (centre, finger)


def test_an_unknown_contact_method_is_refused():
    with pytest.raises(ValueError, match="contact"):
        finger_point(np.zeros((10, 10), np.uint16), np.zeros((21, 2)), None,
                     Scene.load("tiny").camera.intrinsics, contact="nail")
