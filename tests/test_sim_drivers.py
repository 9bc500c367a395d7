"""Driver wrappers on a lockstep SimClock: interfaces, delivery order, goals, determinism."""
from __future__ import annotations

import numpy as np

from labelbot.drivers.interfaces import Base, Camera, Slam, Speech
from labelbot.drivers.sim.drivers import SimHandTracker, make_sim_drivers
from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld
from labelbot.wire.types import BaseGoal, BaseState, HandsObservation, RGBDFrame, SlamPose, Utterance


def _setup(seed=0):
    scene = Scene.load("tiny", overrides={"camera": {"resolution_scale": 0.125, "fps": 5.0}})
    world = SimWorld(scene, seed)
    d = make_sim_drivers(world)
    got: dict[str, list] = {k: [] for k in ("camera", "hands", "speech", "slam", "base")}
    for k in got:
        d[k].start(got[k].append)
    return world, d, got


def test_lockstep_delivers_each_kind_at_its_rate():
    world, d, got = _setup()
    assert isinstance(d["camera"], Camera) and isinstance(d["slam"], Slam)
    assert isinstance(d["speech"], Speech) and isinstance(d["base"], Base)
    world.set_dialog_state("name", 0.0)
    clock = d["clock"]
    for _ in range(60):
        clock.advance(0.1)
    assert clock.now_s == np.float64(clock.now_s) and abs(clock.now_s - 6.0) < 1e-9
    assert len(got["camera"]) == 31 and all(isinstance(f, RGBDFrame) for f in got["camera"])
    assert [h.frame_seq for h in got["hands"]] == [f.seq for f in got["camera"]]
    assert all(isinstance(h, HandsObservation) for h in got["hands"])
    assert all(isinstance(p, SlamPose) for p in got["slam"]) and 58 <= len(got["slam"]) <= 60
    assert all(isinstance(b, BaseState) for b in got["base"]) and len(got["base"]) == 121
    finals = [u for u in got["speech"] if isinstance(u, Utterance) and u.is_final]
    assert [u.text for u in finals] == [world.scene.person.utterance]
    for k in got:
        d[k].stop()
    clock.advance(1.0)
    assert len(got["camera"]) == 31


def test_goal_through_the_base_driver_and_halt():
    world, d, got = _setup()
    d["clock"].advance(1.0)
    d["base"].send_goal(BaseGoal(7, 1.4, 0.6, np.radians(35.0)))
    d["clock"].advance(0.5)
    assert not got["base"][-1].halted
    for _ in range(40):
        d["clock"].advance(0.5)
    last = got["base"][-1]
    assert last.halted and last.goal_id == 7
    assert np.allclose(world.base.pose(d["clock"].now_s)[:2], (1.4, 0.6))


def test_sim_hand_tracker_reports_the_person_at_that_stamp():
    world, d, _ = _setup()
    world.set_dialog_state("P1", 0.0)
    tracker = SimHandTracker(world)
    obs = tracker.detect(None, int(2.0e9), 0)
    assert obs.hand("right") is not None
    np.testing.assert_array_equal(obs.hand("right").landmarks_px, world.hands(2.0).hand("right").landmarks_px)


def test_same_seed_same_streams():
    def run(seed):
        world, d, got = _setup(seed)
        world.set_dialog_state("P2", 0.0)
        for _ in range(10):
            d["clock"].advance(0.25)
        return got
    a, b = run(11), run(11)
    assert all(np.array_equal(x.depth_mm, y.depth_mm) for x, y in zip(a["camera"], b["camera"]))
    assert all(np.array_equal(x.T_world_camerabase, y.T_world_camerabase) for x, y in zip(a["slam"], b["slam"]))
