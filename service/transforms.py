"""Rigid transforms (4×4 homogeneous, float64) and the box re-placement of the iterative labeling stage.

Naming follows docs/conventions.md: ``T_a_b`` maps a point expressed in frame b into frame a,
``p_a = T_a_b @ p_b``. Points are ``(N, 3)`` arrays in metres. Quaternions are ``(x, y, z, w)``.
"""
from __future__ import annotations

import numpy as np

from labelbot.drivers.slam import matrix_from_quat, quat_from_matrix


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4×4 transform from a 3×3 matrix ``R`` and a translation ``t`` (3,) in metres."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"make_T needs R (3,3) and t (3,), got {R.shape} and {t.shape}")
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _check_T(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"expected a 4x4 transform, got shape {T.shape}")
    return T


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a transform: ``invert_T(T_a_b) = T_b_a``.

    Uses the closed form (Rᵀ, −Rᵀt) for a proper rotation, a general matrix inverse otherwise
    (the paper's box pose may carry a non-orthonormal 3×3 part).
    """
    T = _check_T(T)
    R, t = T[:3, :3], T[:3, 3]
    if is_rotation(R, tol=1e-9) and np.allclose(T[3], [0, 0, 0, 1]):
        return make_T(R.T, -R.T @ t)
    return np.linalg.inv(T)


def apply_T(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points ``(N, 3)`` (or one point ``(3,)``) from frame b into frame a with ``T_a_b``."""
    T = _check_T(T)
    p = np.asarray(points, dtype=np.float64)
    single = p.ndim == 1
    p = p.reshape(-1, 3)
    out = p @ T[:3, :3].T + T[:3, 3]
    return out[0] if single else out


def rot_x(a_rad: float) -> np.ndarray:
    """Rotation by ``a_rad`` about the x axis (right-handed)."""
    c, s = np.cos(a_rad), np.sin(a_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a_rad: float) -> np.ndarray:
    """Rotation by ``a_rad`` about the y axis (right-handed)."""
    c, s = np.cos(a_rad), np.sin(a_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a_rad: float) -> np.ndarray:
    """Rotation by ``a_rad`` about the z axis (right-handed)."""
    c, s = np.cos(a_rad), np.sin(a_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> bool:
    """True when ``R`` is 3×3, orthonormal (‖RᵀR − I‖∞ ≤ tol) and has det +1."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.max(np.abs(R.T @ R - np.eye(3))) <= tol and abs(np.linalg.det(R) - 1.0) <= tol)


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation closest to ``M`` in the Frobenius norm (SVD projection onto SO(3), det +1)."""
    M = np.asarray(M, dtype=np.float64)
    if M.shape != (3, 3) or not np.all(np.isfinite(M)):
        raise ValueError(f"nearest_rotation needs a finite 3x3 matrix, got shape {M.shape}")
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def T_from_xyz_quat(xyz: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """Transform from a translation (metres) and a quaternion (x, y, z, w); the quaternion is normalised."""
    return make_T(matrix_from_quat(quat_xyzw), xyz)


def xyz_quat_from_T(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translation (3,), unit quaternion (x, y, z, w) with w ≥ 0) of a rigid transform."""
    T = _check_T(T)
    if not is_rotation(T[:3, :3], tol=1e-5):
        raise ValueError("xyz_quat_from_T needs a proper rotation in T[:3,:3]")
    return T[:3, 3].copy(), quat_from_matrix(T[:3, :3])


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic angle (degrees, 0..180) between two rotations: the angle of ``R_aᵀ R_b``."""
    R = np.asarray(R_a, dtype=np.float64).T @ np.asarray(R_b, dtype=np.float64)
    # atan2 of (sin, cos) stays accurate near 0 and 180 degrees where acos does not.
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.degrees(np.arctan2(0.5 * np.linalg.norm(axis), 0.5 * (np.trace(R) - 1.0))))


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
    D = make_T(np.eye(3), [dx_m, 0.0, dz_m])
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
