"""labelbot as a native ROS 2 node (rmw_zenoh's layout), checked against an independent implementation of
that protocol (the zenoh-ros2-sdk package) on loopback: the graph shows labelbot, and messages flow both ways."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import threading
import time

import demo_util
import numpy as np
import pytest
import service_util as su_run

from labelbot.wire import messages as msg
from labelbot.wire import rmw_zenoh as rz
from labelbot.wire import ros_msgs
from labelbot.wire.bus import free_port

BIN = pathlib.Path(sys.executable).with_name("labelbot")

# published RIHS01 hashes (type_description_hash of ROS 2 Jazzy, as rosbag2 metadata files record them)
KNOWN_HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "std_msgs/msg/Header": "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
}
SPOKEN = ("std_msgs/msg/String", "geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/CompressedImage",
          "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "nav_msgs/msg/Odometry",
          "geometry_msgs/msg/PoseWithCovarianceStamped", ros_msgs.MARKER_ARRAY, ros_msgs.DETECTION3D_ARRAY,
          "nav_msgs/msg/OccupancyGrid", "action_msgs/msg/GoalStatusArray")


@pytest.mark.parametrize("msgtype", sorted(KNOWN_HASHES))
def test_type_hash_is_the_published_one(msgtype):
    assert rz.type_hash(msgtype) == KNOWN_HASHES[msgtype]


def test_tokens_keys_qos_and_attachment():
    h = rz.type_hash("std_msgs/msg/String")
    ent = rz.Entity(0, "e4a06dccf5e5168f8118040eb3a690d7", 0, 3, rz.PUBLISHER, "/", "/", "labelbot",
                    "/labelbot/state", "std_msgs/msg/String", h, rz.Qos())
    assert ent.token() == ("@ros2_lv/0/e4a06dccf5e5168f8118040eb3a690d7/0/3/MP/%/%/labelbot/%labelbot%state/"
                           f"std_msgs::msg::dds_::String_/{h}/::,10:,:,:,,")
    assert rz.Entity.parse(ent.token()) == ent
    assert rz.topic_key(7, "/labelbot/state", "std_msgs/msg/String") == f"7/labelbot/state/std_msgs::msg::dds_::String_/{h}"
    assert rz.Qos.decode("::,7:,:,:,,") == rz.Qos(depth=7)
    assert rz.Qos.decode("::,:,:,:,,") == rz.Qos(depth=42)           # an empty field is rmw_zenoh's default
    assert rz.Qos.decode("2:1:2,5:,:,:,,") == rz.Qos(rz.BEST_EFFORT, rz.TRANSIENT_LOCAL, rz.KEEP_ALL, 5)
    latched = rz.Qos(durability=rz.TRANSIENT_LOCAL, depth=1)
    assert latched.encode() == ":1:,1:,:,:,," and rz.Qos.decode(latched.encode()) == latched and latched.transient_local
    att = rz.Attachment(5, 1_700_000_000_000_000_000, bytes(range(16)))
    data = att.encode()
    assert len(data) == 33 and data[16] == 16 and rz.Attachment.decode(data) == att
    with pytest.raises(rz.Ros2Error):
        rz.check_topic("relative/name")


def test_a_transient_local_publisher_serves_a_late_subscriber_of_the_same_node():
    """Both sides in labelbot's Node on two sessions: a reliable transient-local publisher (sequence numbers,
    no timestamping needed) and a transient-local subscription declared after the put get the sample;
    a best-effort transient-local publisher needs timestamping and says so."""
    from labelbot.wire.bus import Bus
    with Bus(listen=(f"tcp/127.0.0.1:{free_port()}",)) as a:
        with Bus(listen=(), connect=a.endpoints, connect_timeout_s=2.0) as b:
            pub_node, sub_node = rz.Node(a.session, "talker", domain_id=9), rz.Node(b.session, "late", domain_id=9)
            pub = pub_node.publisher("/latched", ros_msgs.STRING, rz.Qos(durability=rz.TRANSIENT_LOCAL, depth=1))
            pub.put(ros_msgs.string_to_cdr("first"))
            pub.put(ros_msgs.string_to_cdr("second"))
            time.sleep(0.3)
            got: list[str] = []
            arrived = threading.Event()
            sub_node.subscribe("/latched", ros_msgs.STRING,
                               lambda payload, _att: (got.append(ros_msgs.string_from_cdr(payload)), arrived.set()),
                               rz.Qos(durability=rz.TRANSIENT_LOCAL, depth=1))
            assert arrived.wait(10) and got == ["second"]
            with pytest.raises(rz.Ros2Error, match="timestamping"):
                pub_node.publisher("/best_effort", ros_msgs.STRING,
                                   rz.Qos(reliability=rz.BEST_EFFORT, durability=rz.TRANSIENT_LOCAL, depth=1))
            sub_node.close()
            pub_node.close()


def test_box_messages_decode():
    boxes = [ros_msgs.Box("o1", "mug", (0.1, 0.2, 0.3), np.eye(4))]
    store = rz.typestore()
    ma = store.deserialize_cdr(ros_msgs.boxes_to_cdr(boxes, 5, ros_msgs.MARKER_ARRAY), ros_msgs.MARKER_ARRAY)
    assert [m.type for m in ma.markers] == [1, 9] and ma.markers[1].text == "mug"
    d = store.deserialize_cdr(ros_msgs.boxes_to_cdr(boxes, 5, ros_msgs.DETECTION3D_ARRAY), ros_msgs.DETECTION3D_ARRAY)
    assert d.detections[0].results[0].hypothesis.class_id == "mug" and d.detections[0].bbox.size.z == pytest.approx(0.3)


# --- against the independent implementation ------------------------------------------------------

sdk = pytest.importorskip("zenoh_ros2_sdk")


def write_msg_dir(root: pathlib.Path, types) -> None:
    """The .msg files the peer needs, written from the definitions rosbags ships (no download)."""
    store = rz.typestore()
    sep = "=" * 80 + "\nMSG: "
    for t in types:
        text, _ = store.generate_msgdef(t, ros_version=2)
        first, *rest = text.split(sep)
        for name, body in [(t, first)] + [tuple(p.split("\n", 1)) for p in rest]:
            pkg, base = name.split("/")[0], name.split("/")[-1]
            path = root / pkg / "msg" / f"{base}.msg"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(body)


def test_the_independent_peer_computes_the_same_hashes(tmp_path):
    from zenoh_ros2_sdk.message_registry import MessageRegistry
    from zenoh_ros2_sdk.utils import get_type_hash, load_dependencies_recursive
    write_msg_dir(tmp_path, SPOKEN)
    reg = MessageRegistry(str(tmp_path))
    for t in SPOKEN:
        text = reg.get_msg_file_path(t).read_text()
        assert get_type_hash(t, text, load_dependencies_recursive(t, text, reg)) == rz.type_hash(t), t


@pytest.fixture()
def ros_service(tmp_path, data_dir):
    port = free_port()
    robot = f"r{os.getpid()}"
    cfg = su_run.replay_config(tmp_path, data_dir, robot, port, rate_hz=5.0, extra="""[ros2]
enabled = true
domain_id = 42
pose_topic = "/slam/pose"
pose_msgtype = "geometry_msgs/msg/PoseStamped"
""")
    proc, env = su_run.start(cfg, tmp_path)
    yield proc, robot, env, port
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
    proc.wait(timeout=10)


def _status(env, robot):
    out = subprocess.run([str(BIN), "ctl", "status", "--json", "--robot", robot, "--timeout", "5"], env=env,
                         capture_output=True, text=True, timeout=60)
    return json.loads(out.stdout) if out.returncode == 0 else None


def _late_joiner_gets_the_cached_state(peer) -> None:
    """A transient-local subscription declared as rmw_zenoh declares one (an advanced subscriber that
    detects late publishers and asks for ``depth`` samples of history) gets the state at once from the
    publisher's cache: a sample stamped before the subscription existed."""
    import zenoh.ext as zext
    got: list[tuple[float, rz.Attachment, str]] = []
    arrived = threading.Event()

    def on_sample(sample) -> None:
        att = rz.Attachment.decode(sample.attachment.to_bytes())
        got.append((time.monotonic(), att, ros_msgs.string_from_cdr(sample.payload.to_bytes())))
        arrived.set()
    key = f"42/labelbot/state/{rz.dds_type_name('std_msgs/msg/String')}/*"
    # the publisher's token is there before its first sample (the subscription then got the
    # service's first state live, published after it: 3 of 7 runs): wait for a sample with a plain
    # subscriber (no history; the state is sent at least once a second), so the one below is late
    first = threading.Event()
    last_live = [time.monotonic()]

    def on_live(_sample) -> None:
        last_live[0] = time.monotonic()
        first.set()
    plain = peer.session.declare_subscriber(key, on_live)
    try:
        assert first.wait(30), "the service published no state"
        quiet_by = time.monotonic() + 10      # join in a lull (0.2 s without a state): no live state is due at once
        while time.monotonic() < quiet_by and time.monotonic() - last_live[0] < 0.2:
            time.sleep(0.02)
    finally:
        plain.undeclare()
    joined_ns, joined = time.time_ns(), time.monotonic()
    sub = zext.declare_advanced_subscriber(peer.session, key, on_sample, subscriber_detection=True,
                                           history=zext.HistoryConfig(detect_late_publishers=True, max_samples=1),
                                           recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True))
    try:
        assert arrived.wait(10), "the late joiner got no state"
        # the cached sample: published before the subscription (a live one published just after the join
        # may come first; the cache's answer still arrives)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not any(a.source_timestamp_ns < joined_ns for _, a, _ in got):
            time.sleep(0.05)
        cached = [(at, a, text) for at, a, text in got if a.source_timestamp_ns < joined_ns]
        assert cached, f"only live states after the join: {[a.source_timestamp_ns - joined_ns for _, a, _ in got]} ns"
        at, att, text = cached[0]
        print(f"late joiner: the cached state after {1000 * (at - joined):.1f} ms, "
              f"published {(joined_ns - att.source_timestamp_ns) / 1e6:.1f} ms before it joined")
        assert json.loads(text)["schema"] == "labelbot/dialog_state/v1"
    finally:
        sub.undeclare()


@pytest.mark.slow
def test_run_joins_the_ros2_graph_and_talks_both_ways(ros_service, tmp_path):
    from zenoh_ros2_sdk import ROS2Publisher, ROS2Subscriber, ZenohSession
    from zenoh_ros2_sdk.discovery import _parse_liveliness_keyexpr, get_topic_info, get_topic_names_and_types
    from zenoh_ros2_sdk.message_registry import get_registry

    proc, robot, env, port = ros_service
    msgs = tmp_path / "msgs"
    write_msg_dir(msgs, SPOKEN)
    get_registry(str(msgs))      # the peer reads .msg files from here, never from the network
    status = demo_util.wait_for(lambda: _status(env, robot), 90, "the service to answer ctl")
    assert status["drivers"]["slam"] == "missing"

    peer = ZenohSession.get_instance("127.0.0.1", port)
    try:
        # the graph: labelbot's node token (the peer's parser reads endpoint tokens only, so the node token is
        # read here by rmw_zenoh's layout) and its topics, through the peer's own liveliness parsing
        def tokens():
            replies = peer.session.liveliness().get("@ros2_lv/42/**", timeout=1.0)
            return [str(r.ok.key_expr).split("/") for r in replies if r.ok is not None]
        # every entity of labelbot is in the graph (the boxes publisher is declared last)
        demo_util.wait_for(lambda: any(len(t) == 13 and t[9] == "%labelbot%boxes" for t in tokens()), 30, "labelbot's topics")
        nodes = [t for t in tokens() if t[5] == "NN" and t[8] == "labelbot"]
        assert len(nodes) == 1
        assert nodes[0][6:8] == ["%", "%"]               # enclave and namespace "/" mangled
        endpoints = [_parse_liveliness_keyexpr("/".join(t)) for t in tokens() if t[5] in ("MP", "MS")]
        assert {e["node_name"] for e in endpoints if e and e["session_id"] == nodes[0][2]} == {"labelbot"}
        topics = dict(get_topic_names_and_types(domain_id=42, router_port=port, timeout=1.0))
        assert topics["/labelbot/state"] == ["std_msgs/msg/String"]
        assert topics["/labelbot/preview/compressed"] == ["sensor_msgs/msg/CompressedImage"]
        assert topics["/labelbot/boxes"] == [ros_msgs.MARKER_ARRAY]
        assert topics["/slam/pose"] == ["geometry_msgs/msg/PoseStamped"]
        assert topics["/map"] == ["nav_msgs/msg/OccupancyGrid"]                         # subscribed: the robot's map
        assert topics["/labelbot/floor_grid"] == ["nav_msgs/msg/OccupancyGrid"]
        assert topics["/labelbot/scan_plan"] == [ros_msgs.MARKER_ARRAY]
        info = get_topic_info("/labelbot/state", domain_id=42, router_port=port, timeout=1.0, verbose=True)
        assert info.publisher_count == 1 and info.publishers[0].node_name == "labelbot"
        assert info.publishers[0].type_hash == KNOWN_HASHES["std_msgs/msg/String"]
        # the state and the boxes are latched (transient-local, depth 1), as the peer reads their tokens' QoS
        from zenoh_ros2_sdk.qos import QosDurability, QosProfile
        for topic in ("/labelbot/state", "/labelbot/boxes", "/labelbot/floor_grid", "/labelbot/scan_plan"):
            pub_info = get_topic_info(topic, domain_id=42, router_port=port, timeout=1.0, verbose=True).publishers[0]
            q = QosProfile.decode(pub_info.qos)
            assert (q.durability, q.history_depth) == (QosDurability.TRANSIENT_LOCAL, 1), (topic, pub_info.qos)
        _late_joiner_gets_the_cached_state(peer)

        # labelbot -> ROS: the dialog state
        states: list[dict] = []
        got = threading.Event()

        def on_state(m):
            states.append(json.loads(m.data))
            got.set()
        ROS2Subscriber("/labelbot/state", "std_msgs/msg/String", on_state, node_name="listener", domain_id=42,
                       router_port=port)
        assert got.wait(30), "no /labelbot/state received"
        assert states[-1]["schema"] == "labelbot/dialog_state/v1"

        # ROS -> labelbot: a PoseStamped on the configured pose topic
        pub = ROS2Publisher("/slam/pose", "geometry_msgs/msg/PoseStamped", node_name="fake_slam", domain_id=42,
                            router_port=port)
        stop = threading.Event()

        T = peer.store.types

        def send():
            while not stop.wait(0.1):
                t = time.time_ns()
                header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                                                  frame_id="map")
                pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0),
                                                   orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
                pub.publish(header=header, pose=pose)
        relayed: list = []
        arrived = threading.Event()

        def on_labelbot_pose(sample):
            relayed.append(msg.slam_pose_from_cdr(sample.payload.to_bytes()))
            arrived.set()
        peer.session.declare_subscriber(f"labelbot/{robot}/slam/pose", on_labelbot_pose)
        thread = threading.Thread(target=send, daemon=True)
        thread.start()
        try:
            st = demo_util.wait_for(lambda: (s := _status(env, robot)) and s["drivers"]["slam"] == "alive" and s, 60,
                       "slam alive in the status")
            print("status with a ROS pose:", json.dumps(st)[:600])
            assert arrived.wait(20), "the ROS pose never reached labelbot's slam_pose key"
            assert relayed[-1].T_world_camerabase[:3, 3].tolist() == [1.0, 2.0, 0.0] and "slam" not in st["stale_inputs"]
        finally:
            stop.set()
            thread.join(timeout=5)
        # ROS -> labelbot: a map server's /map (a subscription declared transient-local, as /map is latched)
        grid = ROS2Publisher("/map", "nav_msgs/msg/OccupancyGrid", node_name="map_server", domain_id=42,
                             router_port=port)

        def map_sent() -> bool:
            t = time.time_ns()
            header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                                              frame_id="map")
            origin = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=-1.0, y=-1.0, z=0.0),
                                                 orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            info = T["nav_msgs/msg/MapMetaData"](map_load_time=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                                 resolution=0.05, width=40, height=30, origin=origin)
            grid.publish(header=header, info=info, data=np.zeros(1200, np.int8))
            s = _status(env, robot)
            return bool(s and s["floor_grid"]["map"] == "fresh")
        demo_util.wait_for(map_sent, 60, "the ROS map in the floor grid")
        assert "the robot's map (40 x 30 cells of 0.05 m" in _status(env, robot)["floor_grid"]["text"]
        assert proc.poll() is None
    finally:
        peer.close()
        ZenohSession._instance = None


@pytest.mark.slow
def test_demo_ros2_is_a_node_the_independent_peer_sees(tmp_path):
    """`labelbot demo --ros2`: while the simulated session runs, zenoh-ros2-sdk lists labelbot's node and
    topics and receives /labelbot/state through the whole dialog."""
    import zenoh_ros2_sdk.message_registry as registry
    from zenoh_ros2_sdk import ROS2Subscriber, ZenohSession
    from zenoh_ros2_sdk.discovery import get_topic_names_and_types
    from zenoh_ros2_sdk.message_registry import get_registry
    msgs = tmp_path / "msgs"
    write_msg_dir(msgs, SPOKEN)
    registry._registry = None   # the peer's registry is a global that keeps types loaded by an earlier session
    get_registry(str(msgs))
    proc, port = demo_util.start_demo(tmp_path, f"d{os.getpid()}", "--ros2")
    states: list[str] = []
    try:
        topics = demo_util.wait_for(lambda: (t := dict(get_topic_names_and_types(domain_id=0, router_port=port, timeout=1.0)))
                       and "/labelbot/boxes" in t and t, 60, "labelbot's topics in the graph")
        assert topics["/labelbot/state"] == ["std_msgs/msg/String"]
        assert topics["/goal_pose"] == ["geometry_msgs/msg/PoseStamped"]
        ROS2Subscriber("/labelbot/state", "std_msgs/msg/String", lambda m: states.append(json.loads(m.data)["state"]),
                       node_name="listener", domain_id=0, router_port=port)
        out = demo_util.finish_demo(proc)
    finally:
        demo_util.kill(proc)
        ZenohSession.get_instance().close()
        ZenohSession._instance = None
    print("states seen over ROS 2:", list(dict.fromkeys(states)))
    assert "views in" in out and {"touch", "proposal", "scan", "done"} <= set(states), states
