"""The service's settings: what the labeling service needs beyond its drivers.

Built once from the validated config (``node.settings_from_config``) and never changed, so every
thread of the service may read it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from labelbot.service.runtime.capture import CaptureSettings
from labelbot.service.runtime.config import (
    CameraConfig,
    DatasetConfig,
    GeometryConfig,
    RobotConfig,
    ScanConfig,
    SlamConfig,
    SyncConfig,
)
from labelbot.wire.types import BaseGoal

NS = 1_000_000_000


_GEOMETRY, _SCAN, _SLAM, _SYNC, _CAMERA = GeometryConfig(), ScanConfig(), SlamConfig(), SyncConfig(), CameraConfig()
_DATASET = DatasetConfig()


@dataclass(frozen=True)
class ServiceSettings:
    """What the service needs beyond its drivers (built from the validated config by
    ``node.settings_from_config``). The defaults are the config's own (one source: the dataclasses
    of :mod:`labelbot.service.runtime.config`; tests/test_config_defaults.py checks it)."""

    method: str = _GEOMETRY.method
    tolerance_deg: float = _GEOMETRY.tolerance_deg
    margin_m: tuple[float, ...] = tuple(_GEOMETRY.margin_m)
    min_inliers: int = _GEOMETRY.min_inliers
    max_spread_m: float = _GEOMETRY.max_spread_m
    refine: bool = _GEOMETRY.refine           # align the box to the object's own points per view
    final_refit: bool = _GEOMETRY.final_refit  # with refine: the box refit from every view at the scan's end
    contact: str = _GEOMETRY.contact          # how the touched point is found (geometry.fingertip)
    max_skew_s: float = _SYNC.max_skew_s
    pose_wait_s: float = _SYNC.pose_wait_s    # at a halt: wait this long for a SLAM pose after the frame
    max_ahead_s: float = _SYNC.max_ahead_s    # driver stamps further ahead of / behind the clock are dropped
    max_behind_s: float = _SYNC.max_behind_s
    stale_after_s: float = _SLAM.stale_after_s
    save_timeout_s: float = _SCAN.save_timeout_s
    tick_s: float = 0.1                       # the dialog's clock tick (not configurable)
    dataset_root: str = "labelbot-data"       # the config's root, resolved (~ expanded) by the node
    scene_cloud: str = _DATASET.scene_cloud   # scene.ply per view, or rebuilt on demand
    masks: str = _DATASET.masks               # instance masks per view: grabcut | depth | off
    T_camerabase_camera: np.ndarray = field(default_factory=lambda: np.eye(4))   # the node sets the mount
    up_from: str = _CAMERA.up_from            # gravity: "slam" (map z), "tilt" (tilt_deg), "imu", "camera_y"
    tilt_deg: float = _CAMERA.tilt_deg
    stops: tuple[BaseGoal, ...] = ()          # scan stops after the labeling location (world frame)
    plan: str = _SCAN.plan                    # "stops": the list above; "around": a circle (count, radius)
    plan_count: int = _SCAN.count
    plan_radius_m: float = _SCAN.radius_m
    known_count: int = _SCAN.known_count      # a scan of known objects: stops per object (plan_radius_m away)
    clearance_m: float = _SCAN.clearance_m    # ... none nearer than this to a known footprint
    scan_area_m: tuple[float, ...] = tuple(_SCAN.area_m)   # ... and inside x_min, y_min, x_max, y_max (() = anywhere)
    dialog: dict = field(default_factory=dict)
    robot: str = RobotConfig().name          # with map_id: whose object map (dataset root/objects-<robot>-<map>.json)
    map_id: str = DatasetConfig().map
    capture: CaptureSettings = field(default_factory=lambda: capture_settings(_SCAN))   # [scan] capture*


def capture_settings(scan: ScanConfig) -> CaptureSettings:
    """The continuous-capture policy's settings from the ``[scan] capture*`` keys."""
    return CaptureSettings(mode=scan.capture, every_m=scan.capture_every_m, every_deg=scan.capture_every_deg,
                           speed_mps=scan.capture_speed_mps, yaw_rate_degps=scan.capture_yaw_rate_degps,
                           min_sharpness=scan.capture_min_sharpness, min_quality=scan.capture_min_quality,
                           max_truncation=scan.capture_max_truncation, min_visible=scan.capture_min_visible)
