"""The service's settings: what the labeling service needs beyond its drivers.

Built once from the validated config (``node.settings_from_config``) and never changed, so every
thread of the service may read it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from labelbot.wire.types import BaseGoal

NS = 1_000_000_000


@dataclass(frozen=True)
class ServiceSettings:
    """What the service needs beyond its drivers (built from the validated config)."""

    method: str = "default"
    tolerance_deg: float = 3.0
    margin_m: tuple[float, float, float] = (0.03, 0.03, 0.02)
    min_inliers: int = 10
    max_spread_m: float = 0.015
    refine: bool = True                       # align the box to the object's own points per view
    max_skew_s: float = 0.05
    pose_wait_s: float = 0.3            # at a halt: wait this long for a SLAM pose after the frame
    stale_after_s: float = 1.0
    save_timeout_s: float = 5.0
    tick_s: float = 0.1
    dataset_root: str = "labelbot-data"
    T_camerabase_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    up_from: str = "slam"                     # gravity: "slam" (map z), "tilt" (tilt_deg), "camera_y"
    tilt_deg: float = 0.0
    stops: tuple[BaseGoal, ...] = ()          # scan stops after the labeling location (world frame)
    plan: str = "stops"                       # "stops": the list above; "around": a circle (count, radius)
    plan_count: int = 7
    plan_radius_m: float = 1.2
    dialog: dict = field(default_factory=dict)
