"""The box: the robust points the person showed, the 3-degree check, the fit and its world anchor.

:class:`Placement` answers the dialog's ``LabelSet``, ``MeasurePoint``, ``ForgetPoint`` and
``CheckBox``: it keeps the label and the accepted fingertip samples, fits the box in the camera
frame and anchors it in the world with the SLAM pose of the newest frame SLAM has a pose for. The
result is the :class:`~labelbot.service.dataset.labeling.LabeledObject` a scan labels.

Threads: only the service's worker thread calls it.
"""
from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.inbox import FrameBuffer
from labelbot.service.core.settings import ServiceSettings
from labelbot.service.dataset.labeling import LabeledObject
from labelbot.service.geometry.cuboid import Cuboid, fit, orientation_check, up_from_tilt
from labelbot.service.geometry.sampler import robust_point

log = logging.getLogger("labelbot.service")


class Placement:
    """The label, the measured points and, once the box is accepted, the labeled object."""

    def __init__(self, settings: ServiceSettings, frames: FrameBuffer, slam: SlamTracker,
                 now_s: Callable[[], float], imu_up: Callable[[], np.ndarray | None] | None = None) -> None:
        """``imu_up``: the camera's up vector from its own accelerometer (``up_camera`` of a Kinect, live or
        recorded), for ``up_from = "imu"``."""
        self.settings = settings
        self._imu_up = imu_up
        self._now_s = now_s
        self._frames = frames
        self._slam = slam
        self.label: tuple[str, str, str] | None = None
        self._samples: dict[str, np.ndarray] = {}
        self.object: LabeledObject | None = None        # once the box is accepted
        self.last_check: dict | None = None             # the newest orientation check (for displays)

    def set_label(self, a: ev.LabelSet) -> None:
        self.label = (a.name, a.owner or "", a.place or "")

    def named(self) -> tuple[str, str, str]:
        """The label (name, owner, place) of the object being taught."""
        return self.label or ("object", "", "")

    def measure(self, a: ev.MeasurePoint) -> tuple[ev.PointMeasured, str | None]:
        """The robust point of ``a.samples_m``, as the dialog's answer, and the refusal (None: accepted)."""
        samples = np.asarray(a.samples_m, dtype=float).reshape(-1, 3)
        result = robust_point(samples, min_inliers=self.settings.geometry.min_inliers,
                              max_spread_m=self.settings.geometry.max_spread_m)
        error = None
        if result.accepted and result.point_m is not None:
            self._samples[a.name] = samples
            log.info("%s at %s m (%d of %d samples, spread %.1f mm)", a.name, np.round(result.point_m, 3),
                     result.n_inliers, result.n_samples, result.spread_m * 1000)
        else:
            error = f"{a.name}: {result.reason}"
            log.info("%s refused: %s", a.name, result.reason)
        answer = ev.PointMeasured(stamp_s=self._now_s(), name=a.name, point_m=result.point_m, spread_m=result.spread_m,
                                  n_inliers=result.n_inliers, reason=result.reason)
        return answer, error

    def forget(self, a: ev.ForgetPoint) -> None:
        self._samples.pop(a.name, None)

    def check_box(self, a: ev.CheckBox) -> ev.BoxChecked:
        """The 3-degree check and, if it passes, the box placed in the world (the dialog's answer)."""
        points = {k: np.asarray(v, float) for k, v in a.points.items()}
        now_s = self._now_s()
        try:
            check = orientation_check(points, tolerance_deg=self.settings.geometry.tolerance_deg)
        except ValueError as exc:
            return ev.BoxChecked(stamp_s=now_s, accepted=False, angle_p1p2_deg=float("nan"),
                                 angle_aux_deg=float("nan"), reason=str(exc))
        reason = None if check.accepted else (
            f"P1->P2 is at {check.angle_p1p2_deg:.1f} deg, Aux1->Aux2 at {check.angle_aux_deg:.1f} deg "
            f"(more than {check.tolerance_deg:g} deg apart)")
        accepted = check.accepted
        log.info("orientation check: P1->P2 %.2f deg, Aux1->Aux2 %.2f deg -> %s", check.angle_p1p2_deg,
                 check.angle_aux_deg, "accepted" if accepted else "rejected")
        if accepted:
            reason = self._place_object(points)
            accepted = reason is None
        self.last_check = {"accepted": bool(accepted), "angle_p1p2_deg": float(check.angle_p1p2_deg),
                           "angle_aux_deg": float(check.angle_aux_deg), "tolerance_deg": float(check.tolerance_deg),
                           "reason": reason}
        return ev.BoxChecked(stamp_s=now_s, accepted=accepted, angle_p1p2_deg=check.angle_p1p2_deg,
                             angle_aux_deg=check.angle_aux_deg, reason=reason)

    def box_camera(self) -> dict | None:
        """The fitted box in the camera frame at the labeling spot (for the robot's screen), or None."""
        return None if self.object is None else self.object.details.get("cuboid_camera_at_label")

    def clear(self) -> None:
        """The session is over: forget the object and the samples (the label stays for the status)."""
        self.object = None
        self._samples.clear()
        self.last_check = None

    def _place_object(self, points: dict[str, np.ndarray]) -> str | None:
        """Fits the box in the camera frame and anchors it in the world with the SLAM pose."""
        frames = self._frames.newest_first()
        if not frames:
            return "no camera frame yet"
        # the person held still on the points: the newest frame that SLAM has a pose for will do
        why = "no SLAM pose yet"
        for frame in frames:
            pose, why = self._slam.pose_at(frame.stamp_ns, self.settings.sync.max_skew_s)
            if pose is not None:
                break
        else:
            return f"cannot place the box in the world: {why}"
        T_world_camera = pose.T_world_camerabase @ self.settings.T_camerabase_camera
        cuboid_cam = fit(points, method=self.settings.geometry.method, up_camera=self._up_camera(T_world_camera))
        cuboid_world = Cuboid(dimensions_m=cuboid_cam.dimensions_m,
                              T_frame_object=T_world_camera @ cuboid_cam.T_frame_object,
                              method=cuboid_cam.method)
        name, owner, place = self.label or ("object", "", "")
        samples = {k: v.tolist() for k, v in self._samples.items()}
        self.object = LabeledObject(id=name, name=name, owner=owner, place=place, cuboid_world=cuboid_world,
                                    method=cuboid_cam.method,
                                    feature_points_camera={k: v.tolist() for k, v in points.items()},
                                    T_world_camera_at_label=T_world_camera,
                                    details={"fingertip_samples_m": samples,
                                             # when T_world_camera_at_label held (relabel re-derives the box)
                                             "stamp_ns_at_label": int(frame.stamp_ns),
                                             "cuboid_camera_at_label": {
                                                 "dimensions_m": cuboid_cam.dimensions_m.tolist(),
                                                 "T_camera_object": cuboid_cam.T_frame_object.tolist()}})
        return None

    def up_camera(self, T_world_camera: np.ndarray) -> np.ndarray | None:
        """Gravity-up in the camera frame as ``[camera] up_from`` says (the proposal's too)."""
        return self._up_camera(T_world_camera)

    def _up_camera(self, T_world_camera: np.ndarray) -> np.ndarray | None:
        """Gravity-up in the camera frame, for upright boxes (None: the camera's -y)."""
        if self.settings.camera.up_from == "slam":
            return T_world_camera[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        if self.settings.camera.up_from == "tilt":
            return up_from_tilt(self.settings.camera.tilt_deg)
        if self.settings.camera.up_from == "imu":
            up = self._imu_up() if self._imu_up is not None else None
            if up is None:
                log.warning("up_from = 'imu': the camera gave no accelerometer reading; the box stands along "
                            "the camera's -y")
            return up
        return None
