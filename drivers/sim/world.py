"""The simulated robot world: scene + renderer + person + base + SLAM, all on explicit sim time.

Time ``t`` is sim seconds (stamps are ``round(t · 1e9)`` ns). Nothing here reads the wall clock
or starts threads; the same scene, seed and call sequence give identical outputs.

Camera mounting: the base frame sits on the floor (x forward, y left, z up); the camerabase frame
``{CB}`` is ``camera_height_m`` above it, pitched down by ``camera_tilt_deg``
(``T_base_camerabase``); the optical color frame follows from ``T_camerabase_camera``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import replace
from typing import TYPE_CHECKING, TypedDict

import numpy as np

from labelbot.drivers.sim.geometry import R_CAMERABASE_OPTICAL, inv_T, make_T, rot_y, rot_z
from labelbot.drivers.sim.mobile_base import SimBaseModel
from labelbot.drivers.sim.navigation import SimNavigator, room_map
from labelbot.drivers.sim.person import SimPerson
from labelbot.drivers.sim.render import exposure_flow_px, motion_blur
from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.slam import SimSlamModel
from labelbot.drivers.sim.touch_person import touching_neighbours
from labelbot.wire.navigation import OccupancyGrid
from labelbot.wire.types import BaseGoal, BaseState, CameraIntrinsics, HandsObservation, RGBDFrame, SlamPose, Utterance

if TYPE_CHECKING:   # the renderer loads Open3D: imported on the first render
    from labelbot.drivers.sim.render import Renderer


class ObjectTruthRecord(TypedDict):
    name: str
    shape: str
    T_world_object: np.ndarray
    dimensions_m: np.ndarray


class WorldTruth(TypedDict):
    """The world's truth at one sim time (:meth:`SimWorld.truth`)."""

    t_s: float
    objects: list[ObjectTruthRecord]
    target: str
    feature_points_world: dict[str, np.ndarray]
    fingertip_contact_world: np.ndarray | None
    T_world_camera: np.ndarray
    T_world_camerabase: np.ndarray
    T_camerabase_camera: np.ndarray


def camera_mount(camera_height_m: float, camera_tilt_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """``(T_base_camerabase, T_camerabase_camera)`` for a camera at that height, pitched down."""
    T_base_camerabase = make_T(rot_y(np.radians(camera_tilt_deg)), [0.0, 0.0, camera_height_m])
    return T_base_camerabase, make_T(R_CAMERABASE_OPTICAL, [0.0, 0.0, 0.0])


class SimWorld:
    def __init__(self, scene: Scene, seed: int = 0) -> None:
        self.scene = scene
        self.seed = int(seed)
        self.t_s = 0.0
        self.T_base_camerabase, self.T_camerabase_camera = camera_mount(scene.robot.camera_height_m,
                                                                        scene.robot.camera_tilt_deg)
        self.navigator = SimNavigator(room_map(scene), scene.robot.radius_m)
        self.base = SimBaseModel(scene.robot, self.navigator)
        self.slam = SimSlamModel(scene.slam, self.base, self.T_base_camerabase, self.seed, scene.noise)
        self.objects = scene.object_truths()
        self.target = self.objects[scene.object_index(scene.person.target)]
        cam0 = self.T_world_camera_true(0.0)[:3, 3]
        self.person = SimPerson(scene.person, self.target, cam0, self.seed, scene.noise)
        self.person.keep_left_hand_in_view(self.T_world_camera_true(0.0), self.intrinsics)
        self.person.neighbours = touching_neighbours(self.target, self.objects)
        self.taught = 0          # how many of the person's targets have been taught (scanned to "done")
        self.scanned_known = False   # the person asked for the scan of the known objects ([person] then_scan_known)
        if not scene.person.teach:   # the robot is given its objects: the person asks for their scan at once
            self.taught = len(scene.person.targets)
            self.person.ask_for_known_scan(0.0)
            self.scanned_known = True
        self._renderer: Renderer | None = None   # built on first render (Open3D scene building costs ~0.1 s)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.scene.camera.intrinsics

    @property
    def renderer(self) -> Renderer:
        if self._renderer is None:
            from labelbot.drivers.sim.render import Renderer  # lazy: start-up cost (the renderer loads Open3D)
            self._renderer = Renderer(self.scene, self.seed)
        return self._renderer

    # --- time -----------------------------------------------------------------------
    def step(self, t_s: float) -> None:
        """Advance to sim time ``t_s`` (never backwards)."""
        if t_s < self.t_s - 1e-12:
            raise ValueError(f"sim time cannot go backwards: {t_s} < {self.t_s}")
        self.t_s = float(t_s)

    def _t(self, t_s: float | None) -> float:
        return self.t_s if t_s is None else float(t_s)

    # --- poses ----------------------------------------------------------------------
    def T_world_base_true(self, t_s: float | None = None) -> np.ndarray:
        x, y, yaw = self.base.pose(self._t(t_s))
        return make_T(rot_z(yaw), [x, y, 0.0])

    def T_world_camera_true(self, t_s: float | None = None) -> np.ndarray:
        return self.T_world_base_true(t_s) @ self.T_base_camerabase @ self.T_camerabase_camera

    def T_world_camera_slam(self, t_s: float | None = None) -> np.ndarray:
        """Color-camera pose from the newest SLAM report available at ``t_s``."""
        return self.slam_pose(t_s).T_world_camerabase @ self.T_camerabase_camera

    # --- sensors ------------------------------------------------------------------
    def frame_seq(self, t_s: float | None = None) -> int:
        return int(round(self._t(t_s) * self.scene.camera.fps))

    def render(self, t_s: float | None = None) -> RGBDFrame:
        t = self._t(t_s)
        frame = self.renderer.render(self.T_world_camera_true(t), stamp_ns=int(round(t * 1e9)),
                                     seq=self.frame_seq(t), person=self.person.mesh(t),
                                     body=self.person.body())
        return self._blurred(frame, t)

    def _blurred(self, frame: RGBDFrame, t: float) -> RGBDFrame:
        """A frame rendered while the base moves, blurred by the camera's motion over the exposure."""
        exposure = self.scene.camera.exposure_s
        if exposure <= 0 or self.base.velocity(t) == (0.0, 0.0):
            return frame

        T_w_c = self.T_world_camera_true(t)
        ends = [inv_T(self.T_world_camera_true(max(t + d, 0.0))) @ T_w_c for d in (-exposure / 2, exposure / 2)]
        flow = exposure_flow_px(frame.depth_mm, frame.intrinsics.K, *ends)
        return replace(frame, color_rgb=motion_blur(frame.color_rgb, flow))

    def render_truth_ids(self, t_s: float | None = None, with_person: bool = True) -> np.ndarray:
        t = self._t(t_s)
        if not with_person:
            return self.renderer.render_truth_ids(self.T_world_camera_true(t))
        return self.renderer.render_truth_ids(self.T_world_camera_true(t), self.person.mesh(t), self.person.body())

    def hands(self, t_s: float | None = None) -> HandsObservation:
        t = self._t(t_s)
        return self.person.hands(t, self.T_world_camera_true(t), self.intrinsics, int(round(t * 1e9)),
                                 self.frame_seq(t))

    def utterances(self, t_s: float | None = None) -> list[Utterance]:
        return self.person.utterances(self._t(t_s))

    def slam_pose(self, t_s: float | None = None) -> SlamPose:
        return self.slam.latest(self._t(t_s))

    def base_state(self, t_s: float | None = None) -> BaseState:
        return self.base.state(self._t(t_s))

    # --- commands -------------------------------------------------------------------
    def send_goal(self, goal: BaseGoal, t_s: float | None = None) -> None:
        self.base.send_goal(goal, self._t(t_s))

    def cancel_goal(self, t_s: float | None = None) -> None:
        self.base.cancel(self._t(t_s))

    @property
    def targets_left(self) -> int:
        return len(self.scene.person.targets) - self.taught

    @property
    def scan_known_next(self) -> bool:
        """Every target is taught and the person will still ask for a scan of the known objects."""
        return self.scene.person.then_scan_known and not self.scanned_known and self.targets_left <= 0

    def set_dialog_state(self, state_name: str, t_s: float | None = None) -> None:
        """The person reacts; after one target's scan (``done``) the next target is taught from where
        the robot stands (the person walks to it and starts by saying its label)."""
        t = self._t(t_s)
        if state_name == "done" and self.person.state != "done" and self.targets_left > 0:
            self.taught += 1
        if state_name == "more" and self.person.state != "more" and self.targets_left > 1:
            # a table of objects in one go: the next target's name is said at once, then touched
            self.taught += 1
            self._next_person(t)
            return
        if state_name == "idle" and self.person.state == "done" and 0 < self.targets_left:
            self._next_person(t)
            return
        if state_name == "idle" and self.person.state == "done" and self.scan_known_next:
            cam = self.T_world_camera_true(t)      # the person comes back to the robot and asks for the scan
            self.person = SimPerson(dataclasses.replace(self.scene.person, utterance=""), self.target, cam[:3, 3],
                                    self.seed + 1000 * (self.taught + 1), self.scene.noise, start_s=t)
            self.person.keep_left_hand_in_view(cam, self.intrinsics)
            self.person.ask_for_known_scan(t)
            self.scanned_known = True
            return
        self.person.set_dialog_state(state_name, t)

    def _next_person(self, t: float) -> None:
        """The person walks to the next target and starts by saying its label."""
        spec = self.scene.person
        name, said = spec.targets[self.taught], spec.utterances[self.taught]
        self.target = self.objects[self.scene.object_index(name)]
        cam = self.T_world_camera_true(t)
        self.person = SimPerson(dataclasses.replace(spec, target=name, utterance=said), self.target,
                                cam[:3, 3], self.seed + 1000 * self.taught, self.scene.noise, start_s=t)
        self.person.keep_left_hand_in_view(cam, self.intrinsics)
        self.person.neighbours = touching_neighbours(self.target, self.objects)

    def instance_image(self, t_s: float | None = None) -> np.ndarray:
        """The true instance image ``(H, W)`` uint8 at the true camera of ``t_s``: ``i + 1`` where
        scene object ``i`` is seen, 0 elsewhere (room, person, nothing), from the renderer's object ids."""
        ids = self.render_truth_ids(self._t(t_s))
        if len(self.objects) > 254:
            raise ValueError("an instance image of uint8 holds at most 254 objects")
        return np.where(ids >= 0, ids + 1, 0).astype(np.uint8)

    def object_visibility(self, t_s: float | None = None, instances: np.ndarray | None = None) -> list[float]:
        """Per object (scene order): visible pixels / pixels it would cover unoccluded, at the true
        camera of ``t_s`` (0 when it is out of view), from the renderer's object ids (``instances``:
        :meth:`instance_image` of ``t_s`` when the caller has it already)."""
        t = self._t(t_s)
        ids = (self.render_truth_ids(t) if instances is None else instances.astype(np.int32) - 1).ravel()
        alone = self.renderer.unoccluded_pixel_counts(self.T_world_camera_true(t))
        visible = np.bincount(ids[ids >= 0], minlength=len(self.objects))
        return [float(visible[i] / alone[i]) if alone[i] else 0.0 for i in range(len(self.objects))]

    def room_map(self, t_s: float | None = None) -> OccupancyGrid:
        """The room as the robot's map server publishes it (walls and the objects on the floor, 0 / 100)."""
        return room_map(self.scene, stamp_ns=int(round(self._t(t_s) * 1e9)))

    def stop_goals(self) -> list[BaseGoal]:
        """The scene's planned stops as base goals (ids 1..n)."""
        return [BaseGoal(i + 1, float(x), float(y), float(np.radians(yaw))) for i, (x, y, yaw)
                in enumerate(self.scene.robot.stops)]

    # --- ground truth -------------------------------------------------------------
    def truth(self, t_s: float | None = None) -> WorldTruth:
        """Objects (name, shape, T_world_object, dimensions_m), the target, its feature points, camera poses."""
        t = self._t(t_s)
        return {
            "t_s": t,
            "objects": [{"name": o.name, "shape": o.shape, "T_world_object": o.T_world_object.copy(),
                         "dimensions_m": o.dimensions_m.copy()} for o in self.objects],
            "target": self.target.name,
            "feature_points_world": {k: v.copy() for k, v in self.person.features.items()},
            "fingertip_contact_world": None if self.person.contact_world is None else self.person.contact_world.copy(),
            "T_world_camera": self.T_world_camera_true(t),
            "T_world_camerabase": self.T_world_base_true(t) @ self.T_base_camerabase,
            "T_camerabase_camera": self.T_camerabase_camera.copy(),
        }
