"""The simulated mobile base: turn-drive-turn to planar goals with speed and acceleration limits.

Poses are planar ``(x_m, y_m, yaw_rad)`` of the base frame in the world (REP-103, z up, the base
origin on the floor). Motion is analytic in sim time (seconds): each goal becomes up to three
segments with trapezoidal velocity profiles. ``halted`` becomes true ``settle_s`` after the motion
ends. A new goal while moving replans from the pose at that instant (the velocity restarts from 0);
``cancel`` stops at once.

With a navigator (``navigation.py``, the room's map inflated by the robot's radius) a goal is treated as
Nav2 treats one: a goal in an obstacle, or with no path to it, is aborted at once (the base stays where it
is), and the base drives the planned path around the obstacles, turn and drive per leg. ``state`` reports
each goal's end as Nav2's action status does (``goal_status`` "succeeded", "aborted", "canceled").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labelbot.drivers.sim.navigation import SimNavigator
from labelbot.drivers.sim.scene import RobotSpec
from labelbot.wire.types import BaseGoal, BaseState

TURN_EQUIVALENT_M_PER_RAD = 0.25   # how much a turn counts as travelled distance (for SLAM drift)


def wrap_angle(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


@dataclass
class _Segment:
    t0: float
    kind: str            # "turn" or "drive"
    pose0: tuple[float, float, float]
    amount: float        # signed metres (drive) or radians (turn)
    vmax: float
    accel: float
    goal_index: int
    cut_s: float = np.inf  # segment stopped early at t0 + cut_s

    def __post_init__(self) -> None:
        d = abs(self.amount)
        if d * self.accel < self.vmax ** 2:       # triangular profile
            self.t_acc = np.sqrt(d / self.accel)
            self.t_cruise = 0.0
        else:
            self.t_acc = self.vmax / self.accel
            self.t_cruise = (d - self.vmax ** 2 / self.accel) / self.vmax
        self.duration = min(2 * self.t_acc + self.t_cruise, self.cut_s)

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    def progress(self, t: float) -> tuple[float, float]:
        """Unsigned distance covered and speed at time t."""
        tau = min(max(t - self.t0, 0.0), self.duration)
        a, ta, tc = self.accel, self.t_acc, self.t_cruise
        vpeak = a * ta
        if tau < ta:
            s, v = 0.5 * a * tau ** 2, a * tau
        elif tau < ta + tc:
            s, v = 0.5 * a * ta ** 2 + vpeak * (tau - ta), vpeak
        else:
            r = min(tau - ta - tc, ta)
            s, v = 0.5 * a * ta ** 2 + vpeak * tc + vpeak * r - 0.5 * a * r ** 2, vpeak - a * r
        if t - self.t0 >= self.duration or t < self.t0:
            v = 0.0
        return s, v

    def pose(self, t: float) -> tuple[float, float, float]:
        s, _ = self.progress(t)
        x, y, yaw = self.pose0
        sign = 1.0 if self.amount >= 0 else -1.0
        if self.kind == "turn":
            return x, y, wrap_angle(yaw + sign * s)
        return x + sign * s * np.cos(yaw), y + sign * s * np.sin(yaw), yaw


class SimBaseModel:
    """Base kinematics over sim time. ``pose(t)``, ``state(t)``, ``send_goal(goal, t)``."""

    def __init__(self, spec: RobotSpec, navigator: SimNavigator | None = None):
        self.spec = spec
        self.navigator = navigator
        x, y, yaw_deg = spec.start
        self._start = (float(x), float(y), float(np.radians(yaw_deg)))
        self._segments: list[_Segment] = []
        self._motion_end_s = 0.0
        self.goals: list[tuple[float, BaseGoal]] = []   # (sent at s, goal)
        self.ended: dict[int, tuple[str, str | None]] = {}   # goal index -> (status, reason) when it did not succeed

    # --- commands -----------------------------------------------------------------
    def send_goal(self, goal: BaseGoal, t_s: float) -> None:
        if not all(np.isfinite([goal.x_m, goal.y_m, goal.yaw_rad])):
            raise ValueError(f"base goal {goal.goal_id} has a non-finite coordinate: {goal}")
        self._cut(t_s)
        x, y, yaw = self.pose(t_s)
        k = len(self.goals)
        self.goals.append((t_s, goal))
        lin, ang = self.spec.linear_mps, np.radians(self.spec.angular_degps)
        if goal.max_speed_mps is not None:      # the goal's own limits (continuous capture drives slowly)
            lin = min(lin, float(goal.max_speed_mps))
        if goal.max_yaw_rate_radps is not None:
            ang = min(ang, float(goal.max_yaw_rate_radps))
        lin_a, ang_a = self.spec.linear_accel_mps2, np.radians(self.spec.angular_accel_degps2)
        waypoints = [(goal.x_m, goal.y_m)]
        if self.navigator is not None:
            why = self.navigator.refusal(goal.x_m, goal.y_m)
            path = None if why else self.navigator.path((x, y), (goal.x_m, goal.y_m))
            if why or path is None:
                self.ended[k] = ("aborted", why or f"no path from ({x:.2f}, {y:.2f}) to the goal")
                self._motion_end_s = max(self._last_end(), t_s - self.spec.settle_s)
                return
            waypoints = path
        plan: list[tuple[str, float]] = []
        for wx, wy in waypoints:
            dx, dy = wx - x, wy - y
            dist = float(np.hypot(dx, dy))
            if dist > 0.005:
                heading = float(np.arctan2(dy, dx))
                plan += [("turn", wrap_angle(heading - yaw)), ("drive", dist)]
                x, y, yaw = wx, wy, heading
        plan.append(("turn", wrap_angle(goal.yaw_rad - yaw)))
        self._run(plan, self.pose(t_s), t_s, k, (lin, ang, lin_a, ang_a))

    def _run(self, plan: list[tuple[str, float]], pose: tuple[float, float, float], t: float, k: int,
             limits: tuple[float, float, float, float]) -> None:
        lin, ang, lin_a, ang_a = limits
        for kind, amount in plan:
            if abs(amount) < 1e-6:
                continue
            seg = _Segment(t, kind, pose, amount, lin if kind == "drive" else ang,
                           lin_a if kind == "drive" else ang_a, k)
            self._segments.append(seg)
            t = seg.t1
            pose = seg.pose(t)
        self._motion_end_s = t

    def cancel(self, t_s: float) -> None:
        if self.goals and len(self.goals) - 1 not in self.ended and self.moving(t_s):
            self.ended[len(self.goals) - 1] = ("canceled", None)
        self._cut(t_s)
        self._motion_end_s = min(self._motion_end_s, max(t_s, self._last_end()))

    def _last_end(self) -> float:
        return self._segments[-1].t1 if self._segments else 0.0

    def _cut(self, t_s: float) -> None:
        """Drop motion planned after t_s; the segment running at t_s ends there."""
        kept = []
        for seg in self._segments:
            if seg.t0 >= t_s and seg.duration > 0:
                continue
            if seg.t1 > t_s:
                pose_then = seg.pose(t_s)
                seg = _Segment(seg.t0, seg.kind, seg.pose0, seg.amount, seg.vmax, seg.accel, seg.goal_index,
                               cut_s=t_s - seg.t0)
                assert np.allclose(seg.pose(t_s), pose_then)
            kept.append(seg)
        self._segments = kept
        self._motion_end_s = min(self._motion_end_s, max(t_s, self._last_end()))

    # --- queries ------------------------------------------------------------------
    def _segment_at(self, t_s: float) -> _Segment | None:
        found = None
        for seg in self._segments:
            if seg.t0 <= t_s:
                found = seg
            else:
                break
        return found

    def pose(self, t_s: float) -> tuple[float, float, float]:
        """True planar pose ``(x_m, y_m, yaw_rad)`` at ``t_s``."""
        seg = self._segment_at(t_s)
        return self._start if seg is None else seg.pose(t_s)

    def velocity(self, t_s: float) -> tuple[float, float]:
        """``(linear_mps, angular_radps)`` at ``t_s``."""
        seg = self._segment_at(t_s)
        if seg is None or t_s >= seg.t1:
            return 0.0, 0.0
        _, v = seg.progress(t_s)
        sign = 1.0 if seg.amount >= 0 else -1.0
        return (sign * v, 0.0) if seg.kind == "drive" else (0.0, sign * v)

    def moving(self, t_s: float) -> bool:
        return t_s < self._motion_end_s

    def distance_travelled(self, t_s: float) -> float:
        """Metres driven plus turns (``TURN_EQUIVALENT_M_PER_RAD``) up to ``t_s``."""
        total = 0.0
        for seg in self._segments:
            if seg.t0 > t_s:
                break
            s, _ = seg.progress(t_s)
            total += s * (1.0 if seg.kind == "drive" else TURN_EQUIVALENT_M_PER_RAD)
        return total

    def driven_m(self, t_s: float) -> float:
        """Metres driven (turns not counted) up to ``t_s``."""
        return float(sum(seg.progress(t_s)[0] for seg in self._segments if seg.kind == "drive" and seg.t0 <= t_s))

    def turned_rad(self, t_s: float) -> float:
        """Radians turned (on the spot) up to ``t_s``."""
        return float(sum(seg.progress(t_s)[0] for seg in self._segments if seg.kind == "turn" and seg.t0 <= t_s))

    def goal_progress(self, t_s: float) -> tuple[int, float]:
        """Index of the latest goal sent at or before ``t_s`` (-1: none) and its distance fraction 0..1."""
        k = -1
        for i, (t_sent, _) in enumerate(self.goals):
            if t_sent <= t_s:
                k = i
        if k < 0:
            return -1, 1.0
        segs = [s for s in self._segments if s.goal_index == k]
        w = lambda s: 1.0 if s.kind == "drive" else TURN_EQUIVALENT_M_PER_RAD  # noqa: E731
        total = sum(abs(s.progress(s.t1)[0]) * w(s) for s in segs)
        if total <= 0:
            return k, 1.0
        done = sum(s.progress(t_s)[0] * w(s) for s in segs if s.t0 <= t_s)
        return k, min(done / total, 1.0)

    def state(self, t_s: float) -> BaseState:
        lin, ang = self.velocity(t_s)
        halted_at = self._motion_end_s + self.spec.settle_s if self.goals else 0.0
        halted = t_s >= halted_at and not self.moving(t_s)
        sent = [i for i, (t_sent, _) in enumerate(self.goals) if t_sent <= t_s]
        goal_id = status = reason = None
        if sent:
            k = sent[-1]
            goal_id = self.goals[k][1].goal_id
            status, reason = self.ended.get(k, ("succeeded" if halted else None, None))
        return BaseState(stamp_ns=int(round(t_s * 1e9)), linear_mps=lin, angular_radps=ang, halted=halted,
                         halted_since_ns=int(round(halted_at * 1e9)) if halted else None, goal_id=goal_id,
                         goal_status=status, goal_reason=reason)
