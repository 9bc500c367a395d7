"""The service as a ROS 2 node (``[ros2] enabled = true``, docs/ros2.md), on the service's own zenoh session.

Inputs: each ROS topic of ``[ros2]`` whose driver is ``zenoh`` is relayed onto that driver's labelbot
key (the CDR is the same), and the driver counts as alive while the ROS graph shows a publisher on the
topic; Nav2's goal status goes to base_goal_status with the base, the robot's map (``map_topic``,
subscribed transient-local as a map server latches it) to the map key. Outputs: the dialog state (repeated
every second, so a late subscriber has it at once), the preview, the base goal, the floor grid and the scan
plan (as markers; taken from their labelbot keys) and the known objects' boxes (on change and every 2 s) go
out as ROS topics. The state and the boxes are latched the ROS way: transient-local, depth
1, so a transient-local subscriber that joins late gets the last one from the publisher's cache at once
(``LATCHED``); the repeats serve volatile subscribers. labelbot's own key layout is untouched.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any

from labelbot.service.config.sections import Config
from labelbot.wire import messages as msg
from labelbot.wire import navigation as nav
from labelbot.wire import rmw_zenoh as rz
from labelbot.wire import ros_msgs
from labelbot.wire.bus import Bus, Received

log = logging.getLogger("labelbot.ros2")

BoxSource = Callable[[], Sequence[ros_msgs.Box]]
# the QoS of the state and the boxes (what a ROS user expects of a state topic, like /tf_static or a map)
LATCHED = rz.Qos(reliability=rz.RELIABLE, durability=rz.TRANSIENT_LOCAL, history=rz.KEEP_LAST, depth=1)


class Ros2Bridge:
    def __init__(self, cfg: Config, bus: Bus, boxes: BoxSource | None = None,
                 clock: Callable[[], int] | None = None) -> None:
        self.cfg, self.bus, self.r = cfg, bus, cfg.ros2
        self._boxes = boxes
        self._clock = clock
        self._node: rz.Node | None = None
        self._pubs: dict[str, rz.Publisher] = {}
        self._subs: list[Any] = []
        self._alive_topics: dict[str, str] = {}        # driver kind -> ROS topic that makes it alive
        self._tokens: dict[str, Any] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_boxes: bytes | None = None
        self._last_state: bytes | None = None
        self.relayed: dict[str, int] = {}             # ROS topic -> samples relayed (status / tests)

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> "Ros2Bridge":
        r = self.r
        node = self._node = rz.Node(self.bus.session, r.node_name, r.namespace, r.domain_id)
        self._inputs(node)
        for role, topic, msgtype, qos in (("dialog_state", r.state_topic, ros_msgs.STRING, LATCHED),
                                          ("preview", r.preview_topic, msg.COMPRESSED_IMAGE, None),
                                          ("base_goal", r.goal_topic, msg.POSE_STAMPED, None),
                                          ("floor_grid", r.grid_topic, nav.OCCUPANCY_GRID, LATCHED),
                                          ("scan_plan", r.plan_topic, ros_msgs.MARKER_ARRAY, LATCHED)):
            if topic:
                self._pubs[role] = node.publisher(topic, msgtype, qos)
                self._subs.append(self.bus.subscribe(role, self._make_output(role)))
        if r.boxes_topic:
            self._pubs["boxes"] = node.publisher(r.boxes_topic, r.boxes_msgtype, LATCHED)
        self._thread = threading.Thread(target=self._loop, name="labelbot-ros2", daemon=True)
        self._thread.start()
        log.info("ROS 2 node %s joined domain %d (zenoh session %s)", node.entity.fqn, r.domain_id, node.zid)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        for token in self._tokens.values():
            try:
                token.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        self._tokens.clear()
        if self._node is not None:
            self._node.close()
            self._node = None

    @property
    def node(self) -> rz.Node:
        if self._node is None:
            raise RuntimeError("the ROS 2 bridge is not started")
        return self._node

    # --- inputs --------------------------------------------------------------------------------
    def _inputs(self, node: rz.Node) -> None:
        r, cfg = self.r, self.cfg
        plan: list[tuple[str, str, str, str]] = []      # (driver kind, role, topic, ROS type)
        if cfg.camera.driver == "zenoh":
            plan += [("camera", "camera_color", r.color_topic, msg.IMAGE),
                     ("", "camera_depth", r.depth_topic, msg.IMAGE),
                     ("", "camera_info", r.camera_info_topic, msg.CAMERA_INFO)]
        if cfg.slam.driver == "zenoh":
            plan.append(("slam", "slam_pose", r.pose_topic, r.pose_msgtype))
        if cfg.base.driver == "zenoh":
            plan += [("base", "base_odom", r.odom_topic, msg.ODOMETRY),
                     ("", "base_goal_status", r.goal_status_topic, nav.GOAL_STATUS_ARRAY)]
        if cfg.map.use_published:     # a map server latches /map: a transient-local subscription gets it at once
            plan.append(("", "map", r.map_topic, nav.OCCUPANCY_GRID))
        for kind, role, topic, msgtype in plan:
            if not topic:
                continue
            convert = self._pose_converter() if role == "slam_pose" else None
            qos = LATCHED if role == "map" else None
            node.subscribe(topic, msgtype, self._make_input(role, topic, convert), qos)
            if kind:
                self._alive_topics[kind] = topic

    def _pose_converter(self) -> Callable[[bytes], bytes] | None:
        """The ROS pose type -> the type the SLAM driver reads (``[slam] msgtype``)."""
        src, dst = self.r.pose_msgtype, self.cfg.slam.msgtype
        if src == dst:
            return None
        if dst == msg.POSE_STAMPED:
            return lambda payload: msg.slam_pose_to_cdr(msg.slam_pose_from_cdr(payload, src))
        raise ValueError(f"[ros2] pose_msgtype {src} cannot feed [slam] msgtype {dst}")

    def _make_input(self, role: str, topic: str,
                    convert: Callable[[bytes], bytes] | None) -> Callable[[bytes, rz.Attachment | None], None]:
        def on_sample(payload: bytes, _att: rz.Attachment | None) -> None:
            try:
                data = convert(payload) if convert else payload
            except msg.MessageError as exc:
                log.warning("dropped a message on ROS topic %s: %s", topic, exc)
                return
            self.bus.publish(role, data)
            self.relayed[topic] = self.relayed.get(topic, 0) + 1
        return on_sample

    def _update_alive(self) -> None:
        graph = self.node.graph
        for kind, topic in self._alive_topics.items():
            present = any(e.zid != self.node.zid for e in graph.publishers_of(topic))
            if present and kind not in self._tokens:
                self._tokens[kind] = self.bus.declare_alive(kind)
                log.info("ROS 2: %s is alive (a publisher on %s)", kind, topic)
            elif not present and kind in self._tokens:
                self._tokens.pop(kind).undeclare()
                log.info("ROS 2: %s is gone (no publisher on %s)", kind, topic)

    # --- outputs -------------------------------------------------------------------------------
    def _make_output(self, role: str) -> Callable[[Received], None]:
        def on_sample(rec: Received) -> None:
            if rec.deleted:
                return
            pub = self._pubs[role]
            if role == "dialog_state":
                self._last_state = ros_msgs.string_to_cdr(rec.payload.decode("utf-8", "replace"))
                pub.put(self._last_state)
                self._publish_boxes(force=False)
            elif role == "scan_plan":
                plan = msg.decode_json(rec.payload, "scan_plan")
                pub.put(ros_msgs.plan_to_cdr(plan, self._clock() if self._clock else 0))
            else:
                pub.put(rec.payload)
        return on_sample

    def _publish_boxes(self, force: bool) -> None:
        pub = self._pubs.get("boxes")
        if pub is None or self._boxes is None:
            return
        boxes = list(self._boxes())
        stamp = self._clock() if self._clock else 0
        data = ros_msgs.boxes_to_cdr(boxes, 0, self.r.boxes_msgtype)
        if force or data != self._last_boxes:
            self._last_boxes = data
            pub.put(ros_msgs.boxes_to_cdr(boxes, stamp, self.r.boxes_msgtype) if stamp else data)

    def _loop(self) -> None:
        ticks = 0
        while not self._stop.wait(0.2):
            try:
                self._update_alive()
                ticks += 1
                if ticks % 5 == 0 and self._last_state is not None and "dialog_state" in self._pubs:
                    self._pubs["dialog_state"].put(self._last_state)     # late joiners get the state within 1 s
                if ticks % 10 == 0:
                    self._publish_boxes(force=True)
            except Exception:  # noqa: BLE001 - the bridge must never stop the service
                log.exception("ROS 2 bridge")
