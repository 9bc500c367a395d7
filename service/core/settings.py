"""The service's settings: what the labeling core reads of the configuration.

The core takes the validated sections as they are (each key has one home, its declaration in
:mod:`labelbot.service.config.sections`) and derives the few values it needs in another form (the
camera mount as a matrix, the scan stops as goals, the continuous-capture policy). Built once
(``node.settings_from_config``) and never changed, so every thread of the service may read it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from labelbot.dialogs.config import DialogConfig
from labelbot.service.config.sections import (
    CameraConfig,
    DatasetConfig,
    GeometryConfig,
    MapConfig,
    ScanConfig,
    SlamConfig,
    SyncConfig,
)
from labelbot.service.core.capture import CaptureSettings
from labelbot.service.core.scan_plan import stops_from_list
from labelbot.service.planning.nbv import CoverageSettings
from labelbot.wire.keys import DEFAULT_ROBOT
from labelbot.wire.spatial import R_CAMERABASE_OPTICAL
from labelbot.wire.types import BaseGoal

NS = 1_000_000_000
TICK_S = 0.1          # the dialog's clock tick (not configurable)


@dataclass(frozen=True)
class ServiceSettings:
    """The sections the labeling core reads, as validated, and the object map's owner."""

    geometry: GeometryConfig = GeometryConfig()
    scan: ScanConfig = ScanConfig()
    map: MapConfig = MapConfig()
    sync: SyncConfig = SyncConfig()
    slam: SlamConfig = SlamConfig()
    camera: CameraConfig = CameraConfig()
    dataset: DatasetConfig = DatasetConfig()
    dialog: DialogConfig = DialogConfig()
    robot: str = DEFAULT_ROBOT       # with dataset.map: whose object map (dataset root/objects-<robot>-<map>.json)
    _derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def dataset_root(self) -> str:
        """``[dataset] root`` with ``~`` expanded."""
        return str(self.dataset.root_path)

    @property
    def T_camerabase_camera(self) -> np.ndarray:
        """The color optical frame in the frame SLAM reports (``[camera] T_camerabase_camera``, else the ROS
        camera_link -> optical rotation)."""
        if "T" not in self._derived:
            T = np.eye(4)
            if self.camera.T_camerabase_camera:
                T = np.asarray(self.camera.T_camerabase_camera, float)
            else:
                T[:3, :3] = R_CAMERABASE_OPTICAL
            T.setflags(write=False)
            self._derived["T"] = T
        return self._derived["T"]

    @property
    def stops(self) -> tuple[BaseGoal, ...]:
        """``[scan] stops`` as goals in the world frame (after the labeling spot)."""
        return stops_from_list(self.scan.stops)

    @property
    def capture(self) -> CaptureSettings:
        """The continuous-capture policy's settings from the ``[scan] capture*`` keys."""
        return capture_settings(self.scan)

    @property
    def views_per_session(self) -> int:
        """Views the dialog saves before a session is finished: ``[dialog] stops``, else one per scan stop
        and the labeling spot (coverage: the view budget; a plan that needs fewer stops ends the scan itself)."""
        if self.dialog.stops is not None:
            return self.dialog.stops
        counts = {"list": len(self.scan.stops), "circle": self.scan.count, "coverage": self.scan.views_max}
        return counts[self.scan.plan_kind] + 1


def capture_settings(scan: ScanConfig) -> CaptureSettings:
    """The continuous-capture policy's settings from the ``[scan] capture*`` keys."""
    return CaptureSettings(mode=scan.capture, every_m=scan.capture_every_m, every_deg=scan.capture_every_deg,
                           speed_mps=scan.capture_speed_mps, yaw_rate_degps=scan.capture_yaw_rate_degps,
                           min_sharpness=scan.capture_min_sharpness, min_quality=scan.capture_min_quality,
                           max_truncation=scan.capture_max_truncation, min_visible=scan.capture_min_visible)


def coverage_settings(s: ServiceSettings) -> CoverageSettings:
    """The next-best-view plan's settings from ``[scan]`` and the robot's radius from ``[map]``."""
    scan = s.scan
    return CoverageSettings(views_max=scan.views_max, coverage_target=scan.coverage_target,
                            max_incidence_deg=scan.max_incidence_deg, max_distance_m=scan.max_distance_m,
                            stop_cost_m=scan.stop_cost_m, robot_radius_m=s.map.robot_radius_m)
