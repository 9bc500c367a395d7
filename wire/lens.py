"""The inverse of the lens model, shared by the drivers and the service's geometry.

The model itself has one home, :func:`labelbot.wire.types.distort_normalized` (pinhole + OpenCV's
rational Brown–Conrady, ``k1 k2 p1 p2 k3 k4 k5 k6``). It lives in the wire, the bottom layer, because
both a driver (the Kinect's depth registered to its colour camera on the CPU, ``drivers/registration.py``)
and the service (``labelbot.service.geometry.lens``: back-projection, pixel rays) invert it, and a
driver may not import the service. The simulator keeps an inverse of its own on purpose
(``drivers/sim/geometry.py``).
"""
from __future__ import annotations

import numpy as np

from labelbot.wire.types import distort_normalized

UNDISTORT_ITERATIONS = 20
UNDISTORT_TOL = 1e-12


def distortion_jacobian(x: np.ndarray, y: np.ndarray, distortion: np.ndarray) -> tuple[np.ndarray, ...]:
    """The Jacobian ``j11 j12 j21 j22`` of :func:`~labelbot.wire.types.distort_normalized` at ideal
    normalised coordinates ``(x, y)``, elementwise (its derivative, analytically)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = np.asarray(distortion, dtype=np.float64)
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    dradial_dr2 = (dnum * den - num * dden) / (den * den)
    dr_dx, dr_dy = dradial_dr2 * 2 * x, dradial_dr2 * 2 * y
    j11 = radial + x * dr_dx + 2 * p1 * y + 6 * p2 * x
    j12 = x * dr_dy + 2 * p1 * x + 2 * p2 * y
    j21 = y * dr_dx + 2 * p1 * x + 2 * p2 * y
    j22 = radial + y * dr_dy + 6 * p1 * y + 2 * p2 * x
    return j11, j12, j21, j22


def undistort_normalized(xy_distorted: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """Ideal normalised coordinates ``(N, 2)`` (x/z, y/z) of distorted ones ``(N, 2)``.

    Newton iterations with the analytic Jacobian, starting at the distorted coordinates; converges to
    ~1e-12 inside the lens' field of view. Where it does not converge (far outside it, where the rational
    polynomial folds over) the result is not a preimage: check it with ``distort_normalized``.
    """
    xyd = np.asarray(xy_distorted, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(distortion, dtype=np.float64)
    if not np.any(d):
        return xyd.copy()
    xy = xyd.copy()
    for _ in range(UNDISTORT_ITERATIONS):
        err = distort_normalized(xy, d) - xyd
        j11, j12, j21, j22 = distortion_jacobian(xy[:, 0], xy[:, 1], d)
        det = j11 * j22 - j12 * j21
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        step_x = (j22 * err[:, 0] - j12 * err[:, 1]) / det
        step_y = (-j21 * err[:, 0] + j11 * err[:, 1]) / det
        xy[:, 0] -= step_x
        xy[:, 1] -= step_y
        if np.nanmax(np.abs(step_x) + np.abs(step_y), initial=0.0) < UNDISTORT_TOL:
            break
    return xy
