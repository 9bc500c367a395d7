"""Simulated visual SLAM: the camera-base pose in the map with the paper's localisation error.

Error model (all in the ground plane, expressed along the *camera* axes x = right, z = forward,
as the paper's Fig. 10 reports; plus yaw about the vertical):

* per-stop error: zero at the start pose (the map origin is well known), then for every goal k a
  fresh Gaussian ``N(0, sigma_xy_m)`` / ``N(0, sigma_yaw_deg)``, blended in while the base drives
  to that goal (by distance fraction), constant while it stands;
* drift: a random walk in travelled distance, std ``drift_m_per_sqrt_m · sqrt(distance)``;
* jumps: per goal with ``jump_probability`` a sudden offset of ``jump_m`` in a random direction
  at a random point of the drive (like a loop closure), kept until the next goal;
* jitter: small independent noise on every report.

The corrected trajectory (what a pose-graph optimisation such as RTAB-Map's publishes after a loop
closure) is the true camera-base trajectory with a small residual error, drawn per goal from
``corrected_sigma_m`` / ``corrected_sigma_yaw_deg`` and blended while driving like the per-stop error
(:meth:`SimSlamModel.corrected_trajectory`; none with noise off).

Reports come at ``rate_hz``; the report of sample time ``ts`` is available at ``ts + latency_s``.
Inside ``lost_between`` the pose freezes and ``tracking`` is False. Everything is a pure function
of (seed, sample time, base motion), so queries in any order give the same answers.
"""
from __future__ import annotations

import numpy as np

from labelbot.drivers.sim.geometry import make_T, rot_z
from labelbot.drivers.sim.mobile_base import SimBaseModel
from labelbot.drivers.sim.scene import SlamSpec
from labelbot.wire.types import SlamPose

_GRID_M = 0.05      # random-walk grid spacing in travelled distance
_CHUNK = 256        # grid steps generated per seeded chunk


class SimSlamModel:
    def __init__(self, spec: SlamSpec, base: SimBaseModel, T_base_camerabase: np.ndarray, seed: int = 0,
                 noise: bool = True):
        self.spec = spec
        self.base = base
        self.T_base_camerabase = T_base_camerabase
        self.seed = seed
        self.noise = noise
        self._walk = np.zeros((1, 3))   # random walk at grid points (x_m, z_m, yaw_rad) for 1 m std = 1

    # --- error parts ----------------------------------------------------------------
    def _stop_error(self, k: int) -> np.ndarray:
        """Per-stop error of goal k (camera x m, camera z m, yaw rad) including a possible jump."""
        if k < 0:
            return np.zeros(3)
        s = self.spec
        rng = np.random.default_rng([self.seed, 41, k])
        e = rng.normal(0.0, 1.0, 3) * [s.sigma_xy_m[0], s.sigma_xy_m[1], np.radians(s.sigma_yaw_deg)]
        return e

    def _jump(self, k: int) -> tuple[float, np.ndarray]:
        """(distance fraction where goal k's jump happens or inf, offset)."""
        if k < 0 or self.spec.jump_probability <= 0:
            return np.inf, np.zeros(3)
        rng = np.random.default_rng([self.seed, 42, k])
        happens, where, angle = rng.random(), rng.uniform(0.1, 0.9), rng.uniform(0, 2 * np.pi)
        if happens >= self.spec.jump_probability:
            return np.inf, np.zeros(3)
        return where, np.array([np.cos(angle), np.sin(angle), 0.0]) * self.spec.jump_m

    def _drift(self, distance_m: float) -> np.ndarray:
        steps = int(distance_m / _GRID_M) + 2
        while len(self._walk) < steps:
            c = (len(self._walk) - 1) // _CHUNK
            inc = np.random.default_rng([self.seed, 43, c]).normal(0.0, np.sqrt(_GRID_M), (_CHUNK, 3))
            self._walk = np.vstack([self._walk, self._walk[-1] + np.cumsum(inc, axis=0)])
        g = distance_m / _GRID_M
        i = int(g)
        w = self._walk[i] + (self._walk[i + 1] - self._walk[i]) * (g - i)
        s = self.spec
        return w * [s.drift_m_per_sqrt_m, s.drift_m_per_sqrt_m, np.radians(s.drift_yaw_deg_per_sqrt_m)]

    def error(self, t_s: float) -> np.ndarray:
        """Localisation error at ``t_s``: (camera x m, camera z m, yaw rad), before jitter."""
        if not self.noise:
            return np.zeros(3)
        k, frac = self.base.goal_progress(t_s)
        blend = frac * frac * (3 - 2 * frac)
        e = self._stop_error(k - 1) + (self._stop_error(k) - self._stop_error(k - 1)) * blend
        where, jump = self._jump(k)
        if frac >= where:
            e = e + jump
        return e + self._drift(self.base.distance_travelled(t_s))

    # --- poses ------------------------------------------------------------------------
    def T_world_base_slam(self, ts: float, index: int = 0) -> np.ndarray:
        x, y, yaw = self.base.pose(ts)
        e = self.error(ts)
        if self.noise and (self.spec.jitter_m > 0 or self.spec.jitter_deg > 0):
            j = np.random.default_rng([self.seed, 47, index]).normal(0.0, 1.0, 3)
            e = e + j * [self.spec.jitter_m, self.spec.jitter_m, np.radians(self.spec.jitter_deg)]
        right = np.array([np.sin(yaw), -np.cos(yaw)])
        forward = np.array([np.cos(yaw), np.sin(yaw)])
        xy = np.array([x, y]) + e[0] * right + e[1] * forward
        return make_T(rot_z(yaw + e[2]), [xy[0], xy[1], 0.0])

    def sample_index(self, t_s: float) -> int:
        """Index of the newest report available at ``t_s`` (sample time index / rate_hz)."""
        return int(np.floor((t_s - self.spec.latency_s) * self.spec.rate_hz + 1e-9))

    def report(self, index: int) -> SlamPose:
        """The report for sample ``index`` (stamp = its sample time)."""
        ts = index / self.spec.rate_hz
        lost = self.spec.lost_between
        tracking = lost is None or not lost[0] <= ts < lost[1]
        t_eval, i_eval = (ts, index) if lost is None or tracking else (lost[0], int(np.floor(lost[0] * self.spec.rate_hz)))
        T = self.T_world_base_slam(max(t_eval, 0.0), i_eval) @ self.T_base_camerabase
        return SlamPose(stamp_ns=int(round(ts * 1e9)), T_world_camerabase=T, tracking=tracking,
                        quality=1.0 if tracking else 0.0)

    def latest(self, t_s: float) -> SlamPose:
        """The newest report available at ``t_s``."""
        return self.report(max(self.sample_index(t_s), 0))

    # --- the corrected (optimized) trajectory ---------------------------------------------------
    def _residual(self, k: int) -> np.ndarray:
        if k < 0:
            return np.zeros(3)
        s = self.spec
        rng = np.random.default_rng([self.seed, 51, k])
        return rng.normal(0.0, 1.0, 3) * [s.corrected_sigma_m, s.corrected_sigma_m, np.radians(s.corrected_sigma_yaw_deg)]

    def T_world_camerabase_corrected(self, t_s: float) -> np.ndarray:
        """The corrected trajectory's camera-base pose at ``t_s``: the true one with the residual error."""
        x, y, yaw = self.base.pose(t_s)
        e = np.zeros(3)
        if self.noise:
            k, frac = self.base.goal_progress(t_s)
            blend = frac * frac * (3 - 2 * frac)
            e = self._residual(k - 1) + (self._residual(k) - self._residual(k - 1)) * blend
        right = np.array([np.sin(yaw), -np.cos(yaw)])
        forward = np.array([np.cos(yaw), np.sin(yaw)])
        xy = np.array([x, y]) + e[0] * right + e[1] * forward
        return make_T(rot_z(yaw + e[2]), [xy[0], xy[1], 0.0]) @ self.T_base_camerabase

    def corrected_trajectory(self, t_end_s: float) -> tuple[list[int], list[np.ndarray]]:
        """``(stamps_ns, T_world_camerabase)`` of the corrected trajectory from 0 to ``t_end_s`` at
        ``rate_hz`` (the stamps of the SLAM reports)."""
        n = int(np.floor(t_end_s * self.spec.rate_hz + 1e-9))
        stamps = [int(round(i / self.spec.rate_hz * 1e9)) for i in range(n + 1)]
        return stamps, [self.T_world_camerabase_corrected(i / self.spec.rate_hz) for i in range(n + 1)]
