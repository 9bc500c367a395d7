"""Spatial maths at the bottom of labelbot: rigid transforms (4×4 homogeneous, float64) and quaternions.

Naming follows docs/conventions.md: ``T_a_b`` maps a point expressed in frame b into frame a,
``p_a = T_a_b @ p_b``. Points are ``(N, 3)`` arrays in metres. Quaternions are ``(x, y, z, w)``.
"""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

# The color camera's optical frame (x right, y down, z forward) in the ROS camera_link frame
# "camerabase" (x forward, y left, z up); columns are the optical axes (docs/conventions.md).
R_CAMERABASE_OPTICAL = np.array([[0.0, 0.0, 1.0],
                                 [-1.0, 0.0, 0.0],
                                 [0.0, -1.0, 0.0]])


def make_T(R: npt.ArrayLike, t: npt.ArrayLike) -> np.ndarray:
    """4×4 transform from a 3×3 matrix ``R`` and a translation ``t`` (3,) in metres."""
    rotation = np.asarray(R, dtype=np.float64)
    translation = np.asarray(t, dtype=np.float64).reshape(-1)
    if rotation.shape != (3, 3) or translation.shape != (3,):
        raise ValueError(f"make_T needs R (3,3) and t (3,), got {rotation.shape} and {translation.shape}")
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def check_T(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"expected a 4x4 transform, got shape {T.shape}")
    return T


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a transform: ``invert_T(T_a_b) = T_b_a``.

    Uses the closed form (Rᵀ, −Rᵀt) for a proper rotation, a general matrix inverse otherwise
    (the paper's box pose may carry a non-orthonormal 3×3 part).
    """
    T = check_T(T)
    R, t = T[:3, :3], T[:3, 3]
    if is_rotation(R, tol=1e-9) and np.allclose(T[3], [0, 0, 0, 1]):
        return make_T(R.T, -R.T @ t)
    return np.linalg.inv(T)


def apply_T(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points ``(N, 3)`` (or one point ``(3,)``) from frame b into frame a with ``T_a_b``."""
    T = check_T(T)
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
    T = check_T(T)
    if not is_rotation(T[:3, :3], tol=1e-5):
        raise ValueError("xyz_quat_from_T needs a proper rotation in T[:3,:3]")
    return T[:3, 3].copy(), quat_from_matrix(T[:3, :3])


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic angle (degrees, 0..180) between two rotations: the angle of ``R_aᵀ R_b``."""
    R = np.asarray(R_a, dtype=np.float64).T @ np.asarray(R_b, dtype=np.float64)
    # atan2 of (sin, cos) stays accurate near 0 and 180 degrees where acos does not.
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.degrees(np.arctan2(0.5 * np.linalg.norm(axis), 0.5 * (np.trace(R) - 1.0))))


# --- quaternions -----------------------------------------------------------------------------

def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3×3) -> unit quaternion (x, y, z, w) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)[:3, :3]
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    qa = np.array(q)
    qa /= np.linalg.norm(qa)
    return -qa if qa[3] < 0 else qa


def matrix_from_quat(q: npt.ArrayLike) -> np.ndarray:
    """Quaternion (x, y, z, w), normalised here, -> rotation matrix 3×3. Raises ValueError on a zero quaternion."""
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    if q.shape != (4,):
        raise ValueError(f"quaternion must be 4 numbers (x, y, z, w), got {q}")
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion ({x}, {y}, {z}, {w}) has no rotation (zero or non-finite norm)")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (x, y, z, w), shortest arc, t in [0, 1]."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 1.0 - 1e-12:  # (nearly) equal: avoid 0/0
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(1.0, dot))
    s = math.sin(theta)
    return (math.sin((1 - t) * theta) * q0 + math.sin(t * theta) * q1) / s


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, t: float) -> np.ndarray:
    """Pose between T0 (t=0) and T1 (t=1): linear in translation, SLERP in rotation."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat(slerp(quat_from_matrix(T0), quat_from_matrix(T1), t))
    T[:3, 3] = (1 - t) * np.asarray(T0)[:3, 3] + t * np.asarray(T1)[:3, 3]
    return T
