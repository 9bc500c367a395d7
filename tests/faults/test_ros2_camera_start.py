"""A camera that only speaks ROS 2 starts the service (issue 27, item 5).

docs/ros2.md says the ``[ros2]`` colour/depth/camera_info topics feed the camera. Before,
``ServiceNode.start()`` started the service, whose camera waits 5 s for a camera_info, before it
created the bridge that relays them: the camera_info never came and ``labelbot run`` exited 1.
Now the start order follows the data: the bridge that relays the camera exists before the camera
waits. Here a ROS 2 node (rmw_zenoh's layout, another zenoh session) publishes only the camera's
ROS topics; the service starts and its camera delivers frames."""
from __future__ import annotations

import threading
import time
import uuid

import numpy as np
import scene_util as su

from labelbot.service.adapters.driver_factory import build_drivers
from labelbot.service.adapters.node import ServiceNode
from labelbot.service.config.loader import parse_config
from labelbot.wire import messages as msg
from labelbot.wire import rmw_zenoh as rz
from labelbot.wire.bus import Bus, free_port

INTR = su.intrinsics(64, 48, 60.0)


def test_a_ros2_only_camera_feeds_the_service_from_its_start(tmp_path):
    cfg = parse_config({"robot": {"name": f"c{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()},
                        "dataset": {"root": str(tmp_path / "data")},
                        "camera": {"driver": "zenoh"}, "hands": {"driver": "zenoh"}, "speech": {"driver": "zenoh"},
                        "slam": {"driver": "zenoh"}, "base": {"driver": "none"},
                        "ros2": {"enabled": True, "domain_id": 43}})
    stop = threading.Event()
    with Bus(cfg) as service_bus, Bus(cfg, listen=[], connect=service_bus.endpoints) as camera_bus:
        camera = rz.Node(camera_bus.session, "camera_driver", "/", 43)
        pubs = {"info": camera.publisher(cfg.ros2.camera_info_topic, msg.CAMERA_INFO),
                "depth": camera.publisher(cfg.ros2.depth_topic, msg.IMAGE),
                "color": camera.publisher(cfg.ros2.color_topic, msg.IMAGE)}

        def publish() -> None:            # a ROS 2 camera: 10 Hz, nothing on labelbot's own keys
            color = np.full((INTR.height, INTR.width, 3), 90, np.uint8)
            depth = np.full((INTR.height, INTR.width), 1000, np.uint16)
            while not stop.wait(0.1):
                t = time.time_ns()
                pubs["info"].put(msg.camera_info_to_cdr(t, INTR))
                pubs["depth"].put(msg.depth_to_cdr(t, depth))
                pubs["color"].put(msg.color_to_cdr(t, color))
        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        node = ServiceNode(cfg, service_bus, build_drivers(cfg, service_bus))
        try:
            node.start()                  # was: DriverError "no camera_info ... within 5 s"
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and node.service.frames.latest() is None:
                time.sleep(0.05)
            assert node.service.frames.latest() is not None
            assert node.service.frames.latest().color_rgb.shape == (INTR.height, INTR.width, 3)
            assert node.ros2 is not None and node.ros2.relayed.get(cfg.ros2.camera_info_topic, 0) > 0
        finally:
            stop.set()
            thread.join(timeout=5)
            node.stop()
