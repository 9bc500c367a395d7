"""Nav2's messages (wire/navigation.py) and the simulated base's navigation (drivers/sim/navigation.py).

The occupancy grid round-trips and refuses what a broken or hostile publisher could send; a goal's status
travels as Nav2's action status does and reaches the service as a BaseState (over real zenoh on loopback);
the simulated base aborts a goal in an obstacle, as Nav2 does, and drives around furniture to one beyond it.
"""
from __future__ import annotations

import math
import threading
import uuid

import numpy as np
import pytest

from labelbot.drivers.sim.navigation import SimNavigator, room_map
from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld
from labelbot.wire import navigation as nav
from labelbot.wire.messages import MessageError, typestore
from labelbot.wire.types import BaseGoal, BaseState


def grid(w: int = 7, h: int = 5) -> nav.OccupancyGrid:
    cells = np.arange(w * h).reshape(h, w).astype(np.int8) % 101
    cells[0, 0] = -1
    return nav.OccupancyGrid(1_700_000_000_000_000_001, 0.05, (-1.5, 2.25, 0.3), cells)


def test_the_grid_round_trips_as_a_map_server_sends_it():
    g = grid()
    back = nav.grid_from_cdr(nav.grid_to_cdr(g))
    assert back.stamp_ns == g.stamp_ns and back.frame_id == "map" and back.resolution_m == pytest.approx(0.05)
    assert np.array_equal(back.cells, g.cells) and back.origin_xy_yaw == pytest.approx(g.origin_xy_yaw)
    m = typestore().deserialize_cdr(nav.grid_to_cdr(g), nav.OCCUPANCY_GRID)
    assert (m.info.width, m.info.height) == (7, 5) and int(m.data[1]) == int(g.cells[0, 1])   # row-major from (0, 0)


def test_cell_lookup_follows_the_origin_and_its_yaw():
    cells = np.zeros((4, 10), np.int8)
    cells[1, 7] = 100
    g = nav.OccupancyGrid(0, 0.1, (1.0, 2.0, math.pi / 2), cells)   # the grid's x runs along the map's y
    assert g.values_at(np.array([[1.0 - 0.15, 2.0 + 0.75]]))[0] == 100
    assert g.values_at(np.array([[0.0, 0.0]]))[0] == -1                # outside: unknown


def _tampered(**changes: object) -> bytes:
    store = typestore()
    m = store.deserialize_cdr(nav.grid_to_cdr(grid()), nav.OCCUPANCY_GRID)
    for key, value in changes.items():
        obj, attr = (m.info, key[5:]) if key.startswith("info_") else (m, key)
        setattr(obj, attr, value)
    return bytes(store.serialize_cdr(m, nav.OCCUPANCY_GRID))


@pytest.mark.parametrize("changes, words", [
    ({"info_width": 8}, "data holds 35 cells"),
    ({"info_width": 100_000, "info_height": 100_000}, "must be 1 .."),
    ({"info_resolution": float("nan")}, "resolution"),
    ({"info_resolution": 0.0}, "resolution"),
])
def test_a_broken_grid_is_refused_in_one_line(changes, words):
    with pytest.raises(MessageError, match=words):
        nav.grid_from_cdr(_tampered(**changes))
    with pytest.raises(MessageError, match="not a CDR-encoded"):
        nav.grid_from_cdr(b"\x00\x01\x00\x00garbage")


def test_a_tilted_grid_is_refused():
    store = typestore()
    m = store.deserialize_cdr(nav.grid_to_cdr(grid()), nav.OCCUPANCY_GRID)
    o = m.info.origin.orientation
    o.x, o.y, o.z, o.w = math.sin(0.2), 0.0, 0.0, math.cos(0.2)
    with pytest.raises(MessageError, match="tilted"):
        nav.grid_from_cdr(bytes(store.serialize_cdr(m, nav.OCCUPANCY_GRID)))


def test_goal_status_carries_labelbots_goal_id_and_the_reason():
    payload, att = nav.goal_status_to_cdr([nav.GoalStatus(7, b"", "aborted", 5_000_000_123, "in an obstacle")])
    (s,) = nav.goal_status_from_cdr(payload, att)
    assert (s.goal_id, s.status, s.accepted_ns, s.reason) == (7, "aborted", 5_000_000_123, "in an obstacle")
    m = typestore().deserialize_cdr(payload, nav.GOAL_STATUS_ARRAY)
    assert int(m.status_list[0].status) == 6            # action_msgs' STATUS_ABORTED, as Nav2 sends it
    nav2 = nav.GoalStatus(None, bytes(range(16)), "succeeded", 1, None)
    (t,) = nav.goal_status_from_cdr(nav.goal_status_to_cdr([nav2])[0])
    assert t.goal_id is None and t.uuid == bytes(range(16))


def test_the_base_drivers_goal_status_reaches_the_service_over_zenoh(tmp_path):
    """publish_driver sends a goal's end as Nav2's action status; ZenohBase delivers it once, as a BaseState."""
    from labelbot.drivers.interfaces import Base
    from labelbot.drivers.zenoh_io import ZenohBase, publish_driver
    from labelbot.service.config.loader import parse_config
    from labelbot.wire.bus import Bus, free_port

    class FakeBase(Base):
        def start(self, sink):
            self.sink = sink

        def stop(self):
            pass

        def send_goal(self, goal):
            self.sink(BaseState(10, 0.0, 0.0, True, goal_id=goal.goal_id, goal_status="aborted",
                                goal_reason="the goal lies in an obstacle"))

        def cancel(self):
            pass

    cfg = parse_config({"robot": {"name": f"t{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()}})
    got: list[BaseState] = []
    done = threading.Event()
    with Bus(cfg) as a, Bus(cfg, listen=[], connect=a.endpoints) as b:
        pub = publish_driver(a, FakeBase())
        base = ZenohBase(b)
        base.start(lambda s: (got.append(s), done.set() if s.goal_status else None))
        assert b.wait_alive("base", 5.0)
        base.send_goal(BaseGoal(3, 1.0, 2.0, 0.0))
        assert done.wait(5.0)
        pub.stop()
        base.stop()
    ended = [s for s in got if s.goal_status]
    assert len(ended) == 1 and ended[0].goal_id == 3 and ended[0].goal_status == "aborted"
    assert "obstacle" in (ended[0].goal_reason or "")


def test_nav2s_own_goal_ids_map_to_the_goal_labelbot_sent_last():
    from labelbot.drivers.zenoh_io import ZenohBase

    class NoBus:
        def publish(self, *a, **k):
            pass

    base = ZenohBase(NoBus())  # type: ignore[arg-type]
    got: list[BaseState] = []
    base._sink = got.append
    base.send_goal(BaseGoal(5, 0.0, 0.0, 0.0))
    older = nav.GoalStatus(None, b"A" * 16, "aborted", 1, None)
    newest = nav.GoalStatus(None, b"B" * 16, "aborted", 2, None)
    base._on_status([older, newest])
    base._on_status([older, newest])        # Nav2 repeats its status list: each end once
    assert [(s.goal_id, s.goal_status) for s in got] == [(5, "aborted")]


# --- the simulated base ---------------------------------------------------------------------------------

def test_the_room_map_has_walls_and_floor_objects():
    sc = Scene.load("room_objects")
    g = room_map(sc)
    assert g.values_at(np.array([[1.9, 1.35]]))[0] == 100          # the storage bin
    assert g.values_at(np.array([[2.2, 2.95]]))[0] == 100          # the table (the tea box on it is inside)
    assert g.values_at(np.array([[0.6, 1.5]]))[0] == 0             # where the robot starts
    assert g.values_at(np.array([[-0.1, 1.0]]))[0] == 100          # the wall


def test_the_simulated_base_aborts_a_goal_in_an_obstacle_and_stays():
    w = SimWorld(Scene.load("room_objects"), 0)
    w.send_goal(BaseGoal(1, 2.3, 3.0, 0.0), 1.0)                  # in the table
    st = w.base_state(1.5)
    assert st.goal_id == 1 and st.goal_status == "aborted" and "obstacle" in st.goal_reason
    assert w.base.pose(5.0) == pytest.approx(w.base.pose(0.0)) and st.halted


def test_the_simulated_base_drives_around_what_stands_in_the_way():
    w = SimWorld(Scene.load("room_objects"), 0)
    start = np.array(w.base.pose(0.0)[:2])
    w.send_goal(BaseGoal(1, 2.9, 1.5, 0.0), 0.0)                  # beyond the storage bin and the crate
    t_end = 60.0
    assert w.base_state(t_end).goal_status == "succeeded"
    assert w.base.pose(t_end)[:2] == pytest.approx((2.9, 1.5), abs=1e-6)
    nav_ = SimNavigator(room_map(w.scene), w.scene.robot.radius_m)
    for t in np.arange(0.0, t_end, 0.1):                        # never within the robot's radius of an obstacle
        x, y, _ = w.base.pose(float(t))
        assert nav_.refusal(x, y) is None, (t, x, y)
    assert w.base.driven_m(t_end) > np.linalg.norm(np.array([2.9, 1.5]) - start) + 0.05


def test_a_goal_id_used_again_by_the_next_scan_is_reported_again():
    """Stop numbers restart with every scan: goal 5 of the second scan ends too, and is said so."""
    from labelbot.drivers.zenoh_io import ZenohBase

    class NoBus:
        def publish(self, *a, **k):
            pass

    base = ZenohBase(NoBus())  # type: ignore[arg-type]
    got: list[BaseState] = []
    base._sink = got.append
    for _ in range(2):
        base.send_goal(BaseGoal(5, 0.0, 0.0, 0.0))
        base._on_status(nav.goal_status_from_cdr(nav.goal_status_to_cdr([nav.GoalStatus(5, b"", "aborted", 1)])[0]))
    assert [(s.goal_id, s.goal_status) for s in got] == [(5, "aborted"), (5, "aborted")]
