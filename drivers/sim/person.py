"""The simulated person: a body, two 21-landmark hands, gestures and speech that follow the dialog.

Frames: world (REP-103, metres). The hand model is built in a hand frame (origin at the wrist,
+y wrist→middle knuckle, +z out of the palm, +x towards the thumb of a right hand; a left hand
mirrors x). Landmark order is MediaPipe's: 0 wrist, 1-4 thumb, 5-8 index, 9-12 middle,
13-16 ring, 17-20 little.

Behaviour per dialog state (``set_dialog_state``):

* ``P0..P3, Aux1, Aux2``: the right index fingertip moves (``move_s``, minimum-jerk) onto the
  feature point plus Gaussian ``pointing_noise_m`` (in the touched face's plane; across the P1→P2
  edge only ``across_edge_noise_ratio`` of it, as a finger finds a physical edge; at P0, the bottom
  corner on the support, never below it: a downward miss is mirrored up) and a slight
  tremor, approaching from above/outside; after ``settle_s`` the left hand closes to a fist for
  ``hold_s + confirm_margin_s`` and opens again; the confirmation repeats every ``retry_s``
  while the state lasts. ``mistake`` displaces that point once by ``mistake_offset_m``.
* ``ready``: right thumb up + the same left-fist confirmation (the start-scan command).
* ``clash`` (the label names a known object): the scene's ``on_clash`` answer with the right
  hand raised towards the camera, an open hand (``keep`` both) or a fist (``replace``), and the
  same left-fist confirmation.
* ``name``: speaks the utterance (word-by-word partials, then one final), repeated after
  ``retry_s`` while the state lasts.
* ``idle`` after :meth:`SimPerson.ask_for_known_scan`: right thumb up + the same left-fist
  confirmation (scan the known objects), no speech.
* ``scan``, ``save``, ``done``: the person has stepped out of view (no hands, no body).
* anything else (``idle``, ``validate``, ``rejected``, ``paused``, unknown names): hands hang relaxed.

The fingertip landmark is the centre of the finger's tip sphere, one finger radius (~8 mm) behind
the contact point along the finger, and the camera sees the finger's front surface: the depth read
at the fingertip pixel is the finger's, about one radius nearer than the contact point.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import open3d as o3d

from labelbot.drivers.sim.geometry import inv_T, project_points, rotation_between, transform_points
from labelbot.drivers.sim.render import PersonBody, PersonMesh
from labelbot.drivers.sim.scene import FEATURE_NAMES, ObjectTruth, PersonSpec, feature_points_world
from labelbot.drivers.sim.touch_person import Touch, answer, next_touch
from labelbot.wire.types import CameraIntrinsics, Hand, Handedness, HandsObservation, Utterance

UP = np.array([0.0, 0.0, 1.0])
SKIN = (0.86, 0.67, 0.55)
SHIRT = (0.22, 0.30, 0.52)
TROUSERS = (0.18, 0.18, 0.22)
ABSENT_STATES = {"scan", "save", "done"}
# one touch per object: the states the right hand shows something in (the left fist confirms)
TOUCH_ANSWER_STATES = ("proposal", "more")
WORD_S = 0.4          # speaking time per word
SPEECH_DELAY_S = 0.5  # from entering "name" to the first word

# --- hand model (hand frame, metres, for a hand of 0.18 m wrist→middle tip) ---------------------
# finger: (knuckle x, knuckle y, three phalanx lengths)
_FINGERS = {
    "index": (0.022, 0.085, (0.040, 0.024, 0.020)),
    "middle": (0.000, 0.088, (0.044, 0.027, 0.021)),
    "ring": (-0.020, 0.082, (0.041, 0.026, 0.020)),
    "little": (-0.038, 0.072, (0.032, 0.019, 0.018)),
}
_FLEX_DEG = {"straight": (5.0, 5.0, 5.0), "curled": (88.0, 100.0, 60.0), "relaxed": (15.0, 20.0, 10.0)}
_THUMB_CMC = np.array([0.024, 0.022, 0.0])
_THUMB_LEN = (0.036, 0.032, 0.027)
_THUMB_OUT = np.array([0.55, 0.83, 0.0])          # extended thumb direction
_THUMB_FOLD = [np.array([0.6, 0.7, 0.38]), np.array([-0.35, 0.6, 0.72]), np.array([-0.85, 0.2, 0.48])]
_POSES = {  # index, middle/ring/little, thumb extended?
    "open_palm": ("straight", "straight", True),
    "fist": ("curled", "curled", False),
    "pointing": ("straight", "curled", False),
    "thumb_up": ("curled", "curled", True),
    "relaxed": ("relaxed", "relaxed", True),
}
TIP_RADIUS_M = 0.0085   # finger radius for a 0.18 m hand


def hand_landmarks_local(pose: str, hand_size_m: float = 0.18, side: str = "right") -> np.ndarray:
    """21 landmarks ``(21, 3)`` of a posed hand in its hand frame (metres)."""
    if pose not in _POSES:
        raise ValueError(f"unknown hand pose {pose!r}; known: {', '.join(_POSES)}")
    index_flex, other_flex, thumb_out = _POSES[pose]
    pts = np.zeros((21, 3))
    # thumb
    pts[1] = _THUMB_CMC
    dirs = [_THUMB_OUT] * 3 if thumb_out else _THUMB_FOLD
    for k in range(3):
        d = dirs[k] / np.linalg.norm(dirs[k])
        pts[2 + k] = pts[1 + k] + d * _THUMB_LEN[k]
    # fingers: flexion about the hand x axis curls +y towards the palm (+z)
    for f_i, (name, (kx, ky, lengths)) in enumerate(_FINGERS.items()):
        base = 5 + 4 * f_i
        pts[base] = (kx, ky, 0.0)
        flex = np.radians(_FLEX_DEG[index_flex if name == "index" else other_flex])
        angle = 0.0
        for k in range(3):
            angle += flex[k]
            pts[base + 1 + k] = pts[base + k] + lengths[k] * np.array([0.0, np.cos(angle), np.sin(angle)])
    pts *= hand_size_m / 0.18
    if side == "left":
        pts[:, 0] *= -1.0
    return pts


# --- capsule meshes --------------------------------------------------------------------------
_CYL = o3d.geometry.TriangleMesh.create_cylinder(radius=1.0, height=1.0, resolution=10, split=1)
_CYL_V = np.asarray(_CYL.vertices) + [0.0, 0.0, 0.5]     # z from 0 to 1
_CYL_F = np.asarray(_CYL.triangles)
_SPH = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=6)
_SPH_V = np.asarray(_SPH.vertices)
_SPH_F = np.asarray(_SPH.triangles)
_BONES = [(0, 1), (1, 2), (2, 3), (3, 4), (0, 5), (5, 6), (6, 7), (7, 8), (0, 9), (9, 10), (10, 11), (11, 12),
          (0, 13), (13, 14), (14, 15), (15, 16), (0, 17), (17, 18), (18, 19), (19, 20), (5, 9), (9, 13), (13, 17),
          (1, 5), (0, 3)]


Color = tuple[float, float, float]


class _MeshBuilder:
    def __init__(self) -> None:
        self.v: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.c: list[np.ndarray] = []
        self.n = 0

    def _push(self, v: np.ndarray, f: np.ndarray, color: Color) -> None:
        self.v.append(v)
        self.f.append(f + self.n)
        self.c.append(np.tile(np.asarray(color, np.float32), (len(f), 1)))
        self.n += len(v)

    def cylinder(self, a: np.ndarray, b: np.ndarray, radius: float, color: Color) -> None:
        axis = np.asarray(b, float) - np.asarray(a, float)
        length = float(np.linalg.norm(axis))
        if length < 1e-6:
            return
        R = rotation_between(UP, axis / length)
        self._push((_CYL_V * [radius, radius, length]) @ R.T + a, _CYL_F, color)

    def sphere(self, centre: np.ndarray, radius: float, color: Color) -> None:
        self._push(_SPH_V * radius + centre, _SPH_F, color)

    def capsule(self, a: np.ndarray, b: np.ndarray, radius: float, color: Color) -> None:
        self.cylinder(a, b, radius, color)
        self.sphere(a, radius, color)
        self.sphere(b, radius, color)

    def mesh(self) -> PersonMesh:
        return PersonMesh(np.concatenate(self.v).astype(np.float32), np.concatenate(self.f).astype(np.uint32),
                          np.concatenate(self.c).astype(np.float32))


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s)


@dataclass
class _Motion:
    """Right-hand landmarks moving from one pose to another over [t0, t1]."""

    t0: float
    t1: float
    start: np.ndarray   # (21, 3) world
    end: np.ndarray     # (21, 3) world

    def at(self, t: float) -> np.ndarray:
        s = _min_jerk((t - self.t0) / max(self.t1 - self.t0, 1e-9))
        return self.start + (self.end - self.start) * s


class SimPerson:
    """The person who teaches the robot; all behaviour is a function of sim time (seconds)."""

    def __init__(self, spec: PersonSpec, target: ObjectTruth, camera_position_world: npt.ArrayLike, seed: int = 0,
                 noise: bool = True, start_s: float = 0.0) -> None:
        self.spec = spec
        self.target = target
        self.noise = noise
        self.seed = seed
        self.features = feature_points_world(target, camera_position_world)
        self._place_body(np.asarray(camera_position_world, float))
        self.state = "idle"
        self.state_since_s = 0.0
        self.present = True
        self._attempts = 0
        self.mistake_made = False
        self.contact_world: np.ndarray | None = None   # where the fingertip touches now (with errors)
        self._right = _Motion(0.0, 0.0, self._rest_pose("right"), self._rest_pose("right"))
        self._left_pose_world = {p: self._left_hand(p) for p in ("open_palm", "fist", "relaxed")}
        self._confirm_from_s: float | None = None
        self._asking = False       # idle: asking for a scan of the known objects (ask_for_known_scan)
        self.neighbours: list[ObjectTruth] = []        # objects touching the target (the world sets them)
        self.touch: Touch | None = None                # the one touch of this object (state "touch")
        self.shown_box_2d: list[float] | None = None   # the robot's proposal, as the screen shows it
        self.answers: list[dict] = []                  # each proposal answered: IoU, thumb up or not
        self._view: tuple[np.ndarray, CameraIntrinsics, float] | None = None   # see keep_left_hand_in_view
        # speaking episodes (start_s, end_s or inf): the person starts in idle by saying the label
        self._speech: list[tuple[float, float]] = [(float(start_s), np.inf)]
        self.state_since_s = float(start_s)
        self._utter_cursor_s = -np.inf if start_s == 0.0 else float(start_s)
        rng = np.random.default_rng([seed, 31])
        self._tremor_freq = rng.uniform(3.0, 9.0, size=(3, 3))
        self._tremor_phase = rng.uniform(0, 2 * np.pi, size=(3, 3))

    # --- where the person stands --------------------------------------------------
    def _place_body(self, cam: np.ndarray) -> None:
        centre = self.target.T_world_object[:3, 3]
        to_cam = cam[:2] - centre[:2]
        to_cam /= max(np.linalg.norm(to_cam), 1e-9)
        f = np.array([to_cam[0], to_cam[1], 0.0])
        right = np.cross(-f, UP)               # the camera's right, on the ground plane
        if self.spec.position_m is not None:
            pos = np.array([*self.spec.position_m, 0.0])
        else:
            half = np.abs(self.target.corners_world()[:, :2] - centre[:2]) @ np.abs(right[:2])
            pos = np.array([centre[0], centre[1], 0.0]) + right * (half.max() + 0.38) + f * 0.12
        self.position_world = pos
        self.camera_world = np.asarray(cam, float).copy()
        fwd = cam - pos
        fwd[2] = 0.0
        self.forward = fwd / np.linalg.norm(fwd)
        self.left = np.cross(UP, self.forward)
        # the person bends down to low objects: shoulders ~0.6 m above the target's top
        top = float(self.target.corners_world()[:, 2].max())
        self.shoulder_height_m = float(np.clip(top + 0.62, 0.95, 1.42))
        h = self.shoulder_height_m
        self.shoulder = {"right": pos - self.left * 0.19 + UP * h, "left": pos + self.left * 0.19 + UP * h}

    # --- hand placement -----------------------------------------------------------
    def _place(self, pose: str, side: str, R_world_hand: np.ndarray, anchor_world: np.ndarray,
               anchor_index: int = 0) -> np.ndarray:
        local = hand_landmarks_local(pose, self.spec.hand_size_m, side)
        world = local @ R_world_hand.T
        return world - world[anchor_index] + anchor_world

    @staticmethod
    def _frame(y_dir: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
        y = y_dir / np.linalg.norm(y_dir)
        z = z_hint - y * (z_hint @ y)
        z /= np.linalg.norm(z)
        return np.column_stack([np.cross(y, z), y, z])

    def _rest_pose(self, side: str) -> np.ndarray:
        lateral = -self.left if side == "right" else self.left
        wrist = self.shoulder[side] + lateral * 0.06 - UP * 0.60 + self.forward * 0.05
        return self._place("relaxed", side, self._frame(-UP, -lateral), wrist)

    def _left_hand(self, pose: str, shift_m: np.ndarray | None = None) -> np.ndarray:
        if pose == "relaxed":
            return self._rest_pose("left")
        wrist = self.position_world + self.left * 0.30 + self.forward * 0.30
        # raised to about the chest, so the camera sees the fist from the front, not from above
        wrist[2] = self._left_wrist_height()
        if shift_m is not None:
            wrist = wrist + shift_m
        facing = self.camera_world - wrist          # the palm turned towards the camera, as people do
        facing[2] = 0.0
        facing /= max(np.linalg.norm(facing), 1e-9)
        return self._place(pose, "left", self._frame(UP, facing), wrist)

    def keep_left_hand_in_view(self, T_world_camera: np.ndarray, intr: CameraIntrinsics,
                               margin_px: float = 40.0) -> None:
        """Moves the raised left hand towards the object, and lower, until the camera sees all of it.

        A person standing beside a near object would otherwise hold the confirming hand outside
        the picture, and one beside a tall object (from a low camera close by) above it; a real
        person, watching the robot's display, brings it into view. The right thumb-up of the
        start-scan command is kept in the same view (:meth:`_thumb_up_pose`).
        """
        self._view = (np.asarray(T_world_camera, float).copy(), intr, margin_px)
        toward = self.target.T_world_object[:3, 3] - self.position_world
        toward[2] = 0.0
        toward /= max(np.linalg.norm(toward), 1e-9)
        for shift in self._view_shifts(toward, self._left_wrist_height()):
            poses = {p: self._left_hand(p, shift) for p in ("open_palm", "fist")}
            if all(self._in_view(v) for v in poses.values()):
                self._left_pose_world.update(poses)
                return

    def _in_view(self, pts: np.ndarray) -> bool:
        """True when the camera of :meth:`keep_left_hand_in_view` sees all of ``pts`` (inside its margin)."""
        assert self._view is not None, "keep_left_hand_in_view() sets the camera"
        T_world_camera, intr, margin_px = self._view
        p_cam = transform_points(inv_T(T_world_camera), pts)
        if np.any(p_cam[:, 2] < 0.1):
            return False
        uv, _ = project_points(p_cam, intr)
        return bool(np.all((uv >= margin_px) & (uv <= [intr.width - margin_px, intr.height - margin_px])))

    @staticmethod
    def _view_shifts(toward: np.ndarray, wrist_height_m: float) -> Iterator[np.ndarray]:
        """Hand shifts to try, in order: towards the object (up to 0.8 m), then also lowered in 5 cm
        steps (not below 0.45 m above the floor)."""
        drops = int(max(0.0, wrist_height_m - 0.45) / 0.05)
        for drop in range(drops + 1):
            for step in range(16):
                yield toward * 0.05 * step - UP * 0.05 * drop

    def _left_wrist_height(self) -> float:
        top = float(self.target.corners_world()[:, 2].max())
        return min(max(top + 0.15, 0.55), self.shoulder_height_m - 0.20)

    def _pointing_pose(self, name: str, contact: np.ndarray) -> np.ndarray:
        centre = self.target.T_world_object[:3, 3]
        outward = contact - centre
        outward[2] = 0.0
        outward /= max(np.linalg.norm(outward), 1e-9)
        to_cam = self.camera_world - contact
        to_cam[2] = 0.0
        to_cam /= max(np.linalg.norm(to_cam), 1e-9)
        side = outward - to_cam * (outward @ to_cam)   # the part of "outward" across the view
        if name == "P0":   # bottom corner: from the person's side along the front face, the arm clear of it
            edge = self.features["P2"] - self.features["P1"]
            edge[2] = 0.0
            edge /= max(np.linalg.norm(edge), 1e-9)
            if (self.position_world - contact) @ edge < 0:
                edge = -edge
            back = 0.5 * UP + 0.8 * edge + 0.45 * to_cam
        else:              # top face: from above and from beyond the point, so the camera sees the tip
            back = 1.0 * UP + 0.35 * side - 0.35 * to_cam
        back /= np.linalg.norm(back)
        point_dir = -back                        # knuckle → tip
        R = self._frame(point_dir, self.forward)  # palm towards the camera side
        tip_landmark = contact - point_dir * TIP_RADIUS_M * self.spec.hand_size_m / 0.18
        return self._place("pointing", "right", R, tip_landmark, anchor_index=8)

    def _thumb_up_pose(self) -> np.ndarray:
        top = self.target.corners_world()[:, 2].max()
        wrist = self.shoulder["right"] - self.left * 0.05 + self.forward * 0.35
        wrist[2] = max(top + 0.20, 0.55)
        t = _THUMB_OUT / np.linalg.norm(_THUMB_OUT)
        z = np.array([0.0, 0.0, 1.0])
        local = np.column_stack([t, z, np.cross(t, z)])
        world = np.column_stack([UP, self.left, np.cross(UP, self.left)])  # thumb up, palm to the body centre
        pose = self._place("thumb_up", "right", world @ local.T, wrist)
        if self._view is None or self._in_view(pose):
            return pose
        toward = self.target.T_world_object[:3, 3] - self.position_world   # brought into view, as the left hand
        toward[2] = 0.0
        toward /= max(np.linalg.norm(toward), 1e-9)
        for shift in self._view_shifts(toward, float(wrist[2])):
            if self._in_view(pose + shift):
                return pose + shift
        return pose

    def _clash_answer_pose(self) -> np.ndarray:
        """The right hand raised beside the thumb-up place, palm to the camera: open (keep) or a fist (replace)."""
        wrist = self._thumb_up_pose()[0]
        facing = self.camera_world - wrist
        facing[2] = 0.0
        facing /= max(np.linalg.norm(facing), 1e-9)
        pose = "open_palm" if self.spec.on_clash == "keep" else "fist"
        return self._place(pose, "right", self._frame(UP, facing), wrist)

    # --- dialog ---------------------------------------------------------------------
    def ask_for_known_scan(self, t_s: float) -> None:
        """In idle, from ``t_s``: the right thumb up and the left fist held, repeated (scan the known objects); no words."""
        self._speech = []
        self._asking = True
        self._right = _Motion(t_s, t_s + self.spec.move_s, self._right.at(t_s), self._thumb_up_pose())
        self._confirm_from_s = t_s + self.spec.move_s + self.spec.settle_s

    def set_dialog_state(self, state_name: str, t_s: float) -> None:
        """React to the service's dialog state entered at sim time ``t_s``."""
        if state_name == self.state:
            return
        self._asking = False
        if self._speech and np.isinf(self._speech[-1][1]):
            self._speech[-1] = (self._speech[-1][0], t_s)
        now_right = self._right.at(t_s)
        self.state, self.state_since_s = state_name, t_s
        self.present = state_name not in ABSENT_STATES
        self._confirm_from_s = None
        move = self.spec.move_s
        if state_name in FEATURE_NAMES:
            contact = self._contact(state_name)
            self.contact_world = contact
            self._right = _Motion(t_s, t_s + move, now_right, self._pointing_pose(state_name, contact))
            self._confirm_from_s = t_s + move + self.spec.settle_s
        elif state_name in ("ready", "clash") + TOUCH_ANSWER_STATES:
            self.contact_world = None
            shown = self._answer_pose(state_name, t_s)
            # a thumb already up (the proposal just accepted) is only held again: no move, no settling
            again = state_name == "more" and bool(np.allclose(now_right, shown, atol=1e-3))
            self._right = _Motion(t_s, t_s + (0.0 if again else move), now_right, shown)
            self._confirm_from_s = t_s + (0.6 if again else move + self.spec.settle_s)
        elif state_name == "touch":
            self._attempts += 1
            self.touch = next_touch(self.spec, self.target, self.neighbours, self.camera_world, self.seed,
                                    self._attempts, self.noise)
            self.contact_world = self.touch.contact_world
            style = "P1" if self.touch.style == "top" else "P0"      # from above / along the face
            self._right = _Motion(t_s, t_s + move, now_right, self._pointing_pose(style, self.contact_world))
            self._confirm_from_s = t_s + move + self.spec.settle_s
        else:
            self.contact_world = None
            rest = self._rest_pose("right")
            start = now_right if self.present else rest
            self._right = _Motion(t_s, t_s + (move if self.present else 0.0), start, rest)
            if state_name in ("idle", "name"):  # the person starts by saying the label
                self._speech.append((t_s, np.inf))

    def _answer_pose(self, state_name: str, t_s: float) -> np.ndarray:
        """The right hand's answer: thumb up (ready; more: scan; a proposal that is the object) or the
        clash's answer, or a fist raised (a proposal that is not the object)."""
        if state_name == "clash":
            return self._clash_answer_pose()
        if state_name == "proposal" and self._view is not None:
            yes, overlap = answer(self.shown_box_2d, self.target, self._view[0], self._view[1], self.spec)
            self.answers.append({"t_s": t_s, "iou_2d": overlap, "accepted": yes, "attempt": self._attempts,
                                 "touched": self.touch and self.touch.where})
            if not yes:
                return self._raised_pose("fist")
        return self._thumb_up_pose()

    def _raised_pose(self, pose: str) -> np.ndarray:
        wrist = self._thumb_up_pose()[0]
        facing = self.camera_world - wrist
        facing[2] = 0.0
        facing /= max(np.linalg.norm(facing), 1e-9)
        return self._place(pose, "right", self._frame(UP, facing), wrist)

    def see_proposal(self, box_2d_px: list[float] | None) -> None:
        """The robot shows its proposed box (its 2D box in the robot's camera image)."""
        self.shown_box_2d = None if box_2d_px is None else [float(v) for v in box_2d_px]

    def _contact(self, name: str) -> np.ndarray:
        """Where the fingertip will touch: the feature point, human error, maybe the scene's mistake."""
        p = self.features[name].copy()
        self._attempts += 1
        if self.noise and self.spec.pointing_noise_m > 0:
            rng = np.random.default_rng([self.seed, 17, self._attempts])
            e = rng.normal(0.0, self.spec.pointing_noise_m, 3)
            normal = UP if name != "P0" else self._facing_normal()
            e -= normal * (e @ normal)          # stay on the touched face
            if name == "P0" and e @ UP < 0:     # P0 is on the support: a finger misses it upwards, not into the floor
                e -= 2.0 * UP * (e @ UP)
            if name in ("P1", "P2", "Aux1", "Aux2"):   # a finger on a physical edge strays little across it
                across = self._facing_normal()
                e -= across * (e @ across) * (1.0 - self.spec.across_edge_noise_ratio)
            p += e
        if self.spec.mistake == name and not self.mistake_made:
            self.mistake_made = True
            p += self._mistake_direction(name) * self.spec.mistake_offset_m
        return p

    def _facing_normal(self) -> np.ndarray:
        """Horizontal outward normal of the P1→P2 edge (towards the camera side), unit."""
        n = self.features["P2"] - self.features["P3"]
        n[2] = 0.0
        return n / max(np.linalg.norm(n), 1e-9)

    def _mistake_direction(self, name: str) -> np.ndarray:
        """Across the P1→P2 edge, into the top face (towards P3); P0 is moved along the edge."""
        if name == "P0":
            e = self.features["P2"] - self.features["P1"]
            return e / np.linalg.norm(e)
        return -self._facing_normal()

    # --- outputs ----------------------------------------------------------------------
    def _tremor(self, t: float) -> np.ndarray:
        if not self.noise or self.spec.tremor_m <= 0:
            return np.zeros(3)
        waves = np.sin(2 * np.pi * self._tremor_freq * t + self._tremor_phase).sum(axis=1) / 3.0
        return waves * self.spec.tremor_m

    def left_fist(self, t_s: float) -> bool:
        """True while the left hand is closed to confirm."""
        if self._confirm_from_s is None or t_s < self._confirm_from_s:
            return False
        hold = self.spec.hold_s + self.spec.confirm_margin_s
        period = hold + self.spec.retry_s
        return (t_s - self._confirm_from_s) % period < hold

    def landmarks_world(self, t_s: float) -> dict[Handedness, np.ndarray]:
        """Both hands' 21 landmarks in the world frame at ``t_s`` (empty while out of view)."""
        if not self.present:
            return {}
        right = self._right.at(t_s)
        if self.state in FEATURE_NAMES or self.state == "touch":
            right = right + self._tremor(t_s)
        if (self.state in FEATURE_NAMES or self.state in ("ready", "clash", "touch") + TOUCH_ANSWER_STATES
                or self._asking):
            left = self._left_pose_world["fist" if self.left_fist(t_s) else "open_palm"]
        else:
            left = self._left_pose_world["relaxed"]
        return {"right": right, "left": left}

    def fingertip_world(self, t_s: float) -> np.ndarray | None:
        hands = self.landmarks_world(t_s)
        return hands["right"][8] if hands else None

    def hands(self, t_s: float, T_world_camera: np.ndarray, intr: CameraIntrinsics, stamp_ns: int,
              frame_seq: int = 0) -> HandsObservation:
        """What a MediaPipe hand tracker would report for the color frame taken at ``t_s``."""
        T_camera_world = inv_T(T_world_camera)
        found = []
        for side, lm_world in self.landmarks_world(t_s).items():
            p_cam = transform_points(T_camera_world, lm_world)
            if np.any(p_cam[:, 2] < 0.1):
                continue
            uv, z = project_points(p_cam, intr)
            inside = (uv[:, 0] >= 0) & (uv[:, 0] <= intr.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= intr.height - 1)
            if inside.sum() < 15:
                continue
            if self.noise:
                rng = np.random.default_rng([self.seed, 23, frame_seq, 0 if side == "right" else 1])
                # tracker jitter: MediaPipe works on a crop scaled to the hand, so its landmark noise is
                # a fraction of the hand's size in the image (~0.7 px for an 80 px hand)
                extent_px = float(np.ptp(uv, axis=0).max())
                uv = uv + rng.normal(0.0, 0.7 * extent_px / 80.0, uv.shape)
            rel_z = (z - z[0]) * intr.fx / (z[0] * intr.width)
            world_m = p_cam - p_cam.mean(axis=0)
            found.append(Hand(handedness=side, score=0.97, landmarks_px=uv, landmarks_z=rel_z, world_m=world_m))
        return HandsObservation(stamp_ns=int(stamp_ns), hands=tuple(found), image_width=intr.width,
                                image_height=intr.height, frame_seq=frame_seq)

    def body(self) -> PersonBody | None:
        """Legs, torso and head (world, fixed while the person stands); None while out of view."""
        if not self.present:
            return None
        b = _MeshBuilder()
        pos, h = self.position_world, self.shoulder_height_m
        b.cylinder(pos, pos + UP * (h - 0.56), 0.14, TROUSERS)
        b.cylinder(pos + UP * (h - 0.56), pos + UP * (h + 0.04), 0.17, SHIRT)
        b.sphere(pos + UP * (h + 0.18), 0.10, SKIN)
        parts = tuple((v, f, c[0]) for v, f, c in zip(b.v, b.f, b.c))
        # faces were offset for one combined mesh; each part here is its own mesh
        parts = tuple((v, f - f.min(), c) for v, f, c in parts)
        return PersonBody(key=("body", *np.round(pos, 6), round(h, 6)), parts=parts)

    def mesh(self, t_s: float) -> PersonMesh | None:
        """Arms and hands as triangles (world) for the renderer; None while out of view."""
        if not self.present:
            return None
        s = self.spec.hand_size_m / 0.18
        b = _MeshBuilder()
        for side, lm in self.landmarks_world(t_s).items():
            b.capsule(self.shoulder[side], lm[0], 0.04, SHIRT)
            for i, j in _BONES:
                radius = (0.016 if (i == 0 or (i, j) in ((5, 9), (9, 13), (13, 17), (1, 5))) else TIP_RADIUS_M) * s
                b.capsule(lm[i], lm[j], radius, SKIN)
        return b.mesh()

    def utterances_between(self, t0_s: float, t1_s: float) -> list[Utterance]:
        """Speech events with stamps in ``(t0_s, t1_s]`` (partials per word, then a final)."""
        words = self.spec.utterance.split()
        duration = WORD_S * len(words) + 0.3
        out = []
        for start, end in self._speech:
            k = 0
            while True:
                t_begin = start + SPEECH_DELAY_S + k * (duration + self.spec.retry_s)
                if t_begin > min(end, t1_s):
                    break
                for i in range(len(words)):
                    t_w = t_begin + WORD_S * (i + 1)
                    if t0_s < t_w <= t1_s and t_w <= end:
                        out.append(Utterance(int(round(t_w * 1e9)), " ".join(words[:i + 1]), False, "sim"))
                t_f = t_begin + duration
                if t0_s < t_f <= t1_s and t_f <= end:
                    out.append(Utterance(int(round(t_f * 1e9)), " ".join(words), True, "sim", 0.95))
                k += 1
        return sorted(out, key=lambda u: u.stamp_ns)

    def utterances(self, t_s: float) -> list[Utterance]:
        """Speech events since the previous call, up to ``t_s``."""
        out = self.utterances_between(self._utter_cursor_s, t_s)
        self._utter_cursor_s = max(self._utter_cursor_s, t_s)
        return out
