"""The box re-placement of the iterative labeling stage: full SE(3) and the paper's eq. (8)-(9).

Naming follows docs/conventions.md: ``T_a_b`` maps a point expressed in frame b into frame a. The
generic transform helpers live in :mod:`labelbot.wire.spatial`.
"""
from __future__ import annotations

import numpy as np

from labelbot.wire.spatial import check_T as _check_T
from labelbot.wire.spatial import invert_T, make_T, rot_y


def replace_box(T_world_camera_at_label: np.ndarray, T_world_camera_now: np.ndarray,
                T_cameralabel_object: np.ndarray) -> np.ndarray:
    """Box pose in the current camera frame: ``T_cameranow_object`` (full SE(3)).

    ``T_now_obj = inv(T_world_camera_now) @ T_world_camera_at_label @ T_cameralabel_object``.
    The object is assumed not to move in the world between labeling and now.
    """
    T_cnow_clabel = invert_T(T_world_camera_now) @ _check_T(T_world_camera_at_label)
    return T_cnow_clabel @ _check_T(T_cameralabel_object)


def paper_pose_difference(dx_m: float, dz_m: float, dangle_rad: float) -> np.ndarray:
    """Eq. (8) of the paper, exactly: ``Pose_difference = R_difference · D_difference``.

    ``R_difference`` rotates by ``dangle_rad`` about the camera y axis, ``D_difference`` translates by
    (``dx_m``, 0, ``dz_m``). Applied to the labeled box corners (eq. 9, ``BBU = Pose_difference · BBA``)
    it gives them in the current camera frame, i.e. it plays the role of ``T_cameranow_cameralabel``.
    """
    D = make_T(np.eye(3), np.array([dx_m, 0.0, dz_m]))
    R = make_T(rot_y(dangle_rad), np.zeros(3))
    return R @ D


def paper_planar_delta(T_world_camera_at_label: np.ndarray,
                       T_world_camera_now: np.ndarray) -> tuple[float, float, float]:
    """(Δd_X, Δd_Z, Δangle) for eq. (8), from the two camera poses in the world.

    Sign convention (so that eq. 9 equals ``replace_box`` on planar motion):

    - ``Δangle`` is the rotation of ``T_cameranow_cameralabel`` about camera y. Camera y points down,
      so a robot turning left (world yaw +φ) gives ``Δangle = +φ``.
    - ``(Δd_X, Δd_Z) = R_y(Δangle)ᵀ · t`` with t the translation of ``T_cameranow_cameralabel``;
      that is minus the camera's displacement expressed in the *labeling* camera frame
      (driving 1 m straight ahead gives ``Δd_Z = −1``).

    Only the planar part is kept (the paper's model): the vertical displacement and the rotations
    about camera x and z are dropped. With a tilted camera or vertical motion that loses information.
    """
    T = invert_T(T_world_camera_now) @ _check_T(T_world_camera_at_label)
    R, t = T[:3, :3], T[:3, 3]
    dangle = float(np.arctan2(R[0, 2] - R[2, 0], R[0, 0] + R[2, 2]))
    d = rot_y(dangle).T @ t
    return float(d[0]), float(d[2]), dangle
