"""Zenoh key expressions of labelbot, one per *role*, under ``labelbot/<robot>/``.

Every role has a default key below the robot prefix; the ``[keys]`` config section maps a role to any
other key (e.g. ``slam_pose = "rtabmap/localization_pose"`` or the bare topic key a
zenoh-bridge-ros2dds publishes). Liveliness tokens live at ``labelbot/<robot>/alive/<kind>``; each
running service answers its identity at ``labelbot/<robot>/instance/<id>`` and its control and status
also at ``labelbot/<robot>/instance/<id>/{control,status}`` (wire/instances.py).
"""
from __future__ import annotations

from collections.abc import Mapping

PREFIX = "labelbot"
DEFAULT_ROBOT = "robot"

# role -> key below labelbot/<robot>/ ; the wire format of each is in docs/messages.md
DEFAULT_KEYS: dict[str, str] = {
    "camera_color": "camera/color/image_raw",
    "camera_color_jpeg": "camera/color/image_raw/compressed",   # a camera's own JPEG (Kinect MJPEG), as it came
    "camera_depth": "camera/depth/image_raw",
    "camera_info": "camera/color/camera_info",
    "hands": "hands",
    "speech": "speech/text",
    "slam_pose": "slam/pose",
    "slam_trajectory": "slam/trajectory",   # the corrected (optimized) trajectory, nav_msgs/Path
    "base_odom": "base/odom",
    "base_goal": "base/goal",
    "base_goal_status": "base/goal_status",  # the base's verdict on its goals, action_msgs/GoalStatusArray (Nav2's)
    "map": "map",                            # the robot's own map, nav_msgs/OccupancyGrid (a map server, a costmap)
    "floor_grid": "scan/floor_grid",         # the floor grid the scan plans on, nav_msgs/OccupancyGrid
    "scan_plan": "scan/plan",                # the scan's plan: stops, path, coverage (JSON)
    "dialog_state": "dialog/state",
    "prompt": "dialog/prompt",
    "countdown": "dialog/countdown",
    "preview": "preview/compressed",
    "status": "status",
    "control": "control",
}
ROLES: tuple[str, ...] = tuple(DEFAULT_KEYS)

_FORBIDDEN_CHARS = set("*$#?, \t\n")


class KeyExprError(ValueError):
    """A robot name, role or key expression is not usable."""


def check_key(key: str, what: str = "key") -> str:
    """A concrete zenoh key (no wildcards): non-empty chunks separated by single slashes."""
    if not isinstance(key, str) or not key:
        raise KeyExprError(f"{what}: must be a non-empty string, got {key!r}")
    bad = sorted(set(key) & _FORBIDDEN_CHARS)
    if bad:
        raise KeyExprError(f"{what}: {key!r} contains {''.join(bad)!r}; keys are plain chunks joined by '/'")
    if key.startswith("/") or key.endswith("/") or "//" in key:
        raise KeyExprError(f"{what}: {key!r} has an empty chunk (leading, trailing or double '/')")
    return key


class Keys:
    """Resolves roles to key expressions for one robot.

    >>> Keys("r2").key("slam_pose")
    'labelbot/r2/slam/pose'
    """

    def __init__(self, robot: str = DEFAULT_ROBOT, overrides: Mapping[str, str] | None = None) -> None:
        if "/" in str(robot):
            raise KeyExprError(f"robot name {robot!r} must not contain '/'")
        self.robot = check_key(robot, "robot name")
        self.prefix = f"{PREFIX}/{self.robot}"
        self._keys = {role: f"{self.prefix}/{suffix}" for role, suffix in DEFAULT_KEYS.items()}
        for role, key in (overrides or {}).items():
            if role not in DEFAULT_KEYS:
                raise KeyExprError(f"unknown role {role!r}; roles are {', '.join(ROLES)}")
            self._keys[role] = check_key(key, f"key of role {role}")

    def key(self, role: str) -> str:
        try:
            return self._keys[role]
        except KeyError:
            raise KeyExprError(f"unknown role {role!r}; roles are {', '.join(ROLES)}") from None

    def all(self) -> dict[str, str]:
        return dict(self._keys)

    def alive(self, kind: str) -> str:
        """The liveliness token key of one node kind (camera, hands, speech, slam, base, service, ...)."""
        check_key(kind, "alive kind")
        if "/" in kind:
            raise KeyExprError(f"alive kind {kind!r} must be one chunk")
        return f"{self.prefix}/alive/{kind}"

    def alive_pattern(self) -> str:
        return f"{self.prefix}/alive/*"

    def instance(self, instance_id: str) -> str:
        """Where one service instance answers with its identity (wire/instances.py)."""
        return f"{self.prefix}/instance/{check_key(instance_id, 'instance id')}"

    def instance_pattern(self) -> str:
        """Every instance's identity key of this robot (``*``: one chunk, the id)."""
        return f"{self.prefix}/instance/*"

    def of_instance(self, role: str, instance_id: str) -> str:
        """A role (``control``, ``status``) served by one instance only: ``.../instance/<id>/<role>``."""
        if role not in ("control", "status"):
            raise KeyExprError(f"role {role!r} is not served per instance (control, status are)")
        return f"{self.instance(instance_id)}/{role}"

    def kind_of_alive(self, key: str) -> str | None:
        """``labelbot/<robot>/alive/<kind>`` -> kind; None for other keys."""
        head = f"{self.prefix}/alive/"
        return key[len(head):] if key.startswith(head) and "/" not in key[len(head):] else None
