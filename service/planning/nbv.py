"""The next-best-view plan: stops chosen by the area of the objects' faces they still add, per metre driven.

:func:`plan_coverage` takes the target boxes (one taught object, or several known ones at once), the other
known boxes, the floor grid, the robot's pose and its camera, and returns the stops in the order the robot
drives them. Every stop

* lies on a free cell at least the robot's radius from every obstacle (the grid's and every known box's
  footprint), and the robot reaches it on the grid from where it stands (8-connected search over free cells);
* faces a target's centre, at a distance where that whole box is in the image (``CameraModel.fits``; a box too
  large to fit anywhere is taken in parts, and so is a side face that no stop sees with the whole box in the
  image, a large table's end in a small room: from the stops that see it; the plan says so);
* adds the most not-yet-seen face area (samples seen within ``max_incidence_deg`` of their normal, not hidden by
  another box or an obstacle of the grid) per metre of the path to it (plus ``stop_cost_m`` for the halt), each
  face's area counted as its share of that face, so a small object's faces weigh as much as a large one's.

It stops once every side face of every target has ``coverage_target`` of its area seen (by the views already
taken, ``seen``, and the planned ones), when ``views_max`` stops are planned, or when no stop adds at least
``min_gain`` of a face's area; ``reason`` says which, in words, and ``best`` what the reachable free floor could
give each face at most (a face against a wall stays uncovered whatever the plan).
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from labelbot.service.geometry.cuboid import FACE_NAMES, SIDE_FACES
from labelbot.service.planning.faces import (
    Box,
    CameraModel,
    FaceSamples,
    face_samples,
    footprint_cells,
    visible,
)
from labelbot.service.planning.grid import (
    OCCUPIED,
    FloorGrid,
    clearance_m,
    footprint,
    path_fields,
    path_graph,
    path_lengths,
    traversable,
)

_SIDES = {FACE_NAMES.index(f) for f in SIDE_FACES}
MAX_CANDIDATES = 1500
JOINT_STOPS = 3       # sets of up to this many stops are searched whole (with every order of each)
JOINT_POOL = 60       # ... among this many candidates, spread around the targets
JOINT_BEARINGS = 24   # the pool: the best candidate per bearing sector (of this many) and ring of distance
JOINT_RING_M = 0.3


@dataclass(frozen=True)
class CoverageSettings:
    """How the next-best-view plan is made (``[scan]`` keys of the same names; docs/scan-plan.md)."""

    views_max: int = 8                  # stops after the labeling spot (the view budget)
    coverage_target: float = 0.9        # a face is covered with this share of its area seen ...
    max_incidence_deg: float = 60.0     # ... by a view within this angle of its normal
    max_distance_m: float = 2.0         # a stop's camera at most this far from the target's centre
    stop_cost_m: float = 0.5            # a halt costs as much as driving this far
    candidate_spacing_m: float = 0.1    # candidate stops on a lattice this fine
    robot_radius_m: float = 0.25        # the robot's footprint: no stop nearer an obstacle
    min_gain: float = 0.1               # a stop must add this share of a face's area
    sample_spacing_m: float = 0.1       # face samples about this far apart


@dataclass(frozen=True)
class PlannedView:
    """One planned stop: where the robot stands and faces, the target it faces, the metres of the path to it
    (from the stop before) and the face area it adds (m²)."""

    x_m: float
    y_m: float
    yaw_rad: float
    object_id: str
    path_m: float
    gain_m2: float


@dataclass(frozen=True)
class CoveragePlan:
    stops: tuple[PlannedView, ...]
    coverage: dict[str, dict[str, float]]   # per target and face: the share seen after the planned stops
    best: dict[str, dict[str, float]]       # ... at most, from every candidate stop together
    candidates: int                         # safe, reachable candidate stops considered
    reason: str | None                      # why the plan ends short of covering every side face (None: it covers)

    @property
    def path_m(self) -> float:
        return float(sum(s.path_m for s in self.stops))


@dataclass(frozen=True)
class _Candidates:
    xy_yaw: np.ndarray       # (M, 3)
    target: np.ndarray       # (M,) index of the box it faces
    cells: np.ndarray        # (M, 2) row, col


def _planning_grid(grid: FloorGrid, boxes: Sequence[Box]) -> FloorGrid:
    """The grid with every known box's footprint an obstacle (seen by the camera or not), each as high as its
    box where nobody measured the cell's height."""
    state, top = grid.state.copy(), grid.top_m.copy()
    for box in boxes:
        cells = footprint_cells(grid, [box], grid.resolution_m / 2.0)
        box_top = float(box.corners()[:, 2].max())
        unmeasured = cells & ((state != OCCUPIED) | ~np.isfinite(top))
        top[unmeasured] = box_top
        state[cells] = OCCUPIED
    return replace(grid, state=state, top_m=top)


def _candidates(grid: FloorGrid, passable: np.ndarray, dist: np.ndarray, targets: Sequence[Box],
                camera: CameraModel, s: CoverageSettings) -> _Candidates:
    step = max(1, int(round(s.candidate_spacing_m / grid.resolution_m)))
    while True:
        rows, cols = np.nonzero(passable[::step, ::step] & np.isfinite(dist[::step, ::step]))
        rows, cols = rows * step, cols * step
        if len(rows) * len(targets) <= MAX_CANDIDATES * 4 or step > 64:
            break
        step *= 2
    xy = grid.centres(rows, cols)
    cam_off = camera.T_base_camera[:2, 3]
    out_xy, out_t, out_c = [], [], []
    for t, box in enumerate(targets):
        c = box.centre[:2]
        r = np.linalg.norm(xy - c, axis=1)
        keep = (r <= s.max_distance_m + float(np.linalg.norm(cam_off))) & (r > 1e-6)
        yaw = np.arctan2(c[1] - xy[keep, 1], c[0] - xy[keep, 0])
        out_xy.append(np.column_stack([xy[keep], yaw]))
        out_t.append(np.full(int(keep.sum()), t))
        out_c.append(np.column_stack([rows[keep], cols[keep]]))
    xy_yaw = np.concatenate(out_xy) if out_xy else np.zeros((0, 3))
    target = np.concatenate(out_t) if out_t else np.zeros(0, int)
    cells = np.concatenate(out_c) if out_c else np.zeros((0, 2), int)
    if len(xy_yaw) > MAX_CANDIDATES:
        pick = np.linspace(0, len(xy_yaw) - 1, MAX_CANDIDATES).astype(int)
        xy_yaw, target, cells = xy_yaw[pick], target[pick], cells[pick]
    return _Candidates(xy_yaw, target, cells)


def _needed_weights(samples: FaceSamples, seen: np.ndarray, goals: dict[tuple[int, int], float]) -> tuple[np.ndarray, list[str]]:
    """Per sample: its share of its face's area where it is unseen and its side face has not reached its goal
    share yet, else 0 (so a small object's face counts as much as a large one's); and the names (``id face``)
    of those side faces. ``goals``: (box, face) -> the share wanted."""
    w = np.zeros(len(samples.area_m2))
    open_faces = []
    for b, f, mine in samples.face_masks():
        if f not in _SIDES:
            continue
        total = samples.area_m2[mine].sum()
        share = samples.area_m2[mine & seen].sum() / total
        if share < goals.get((b, f), 1.0) - 1e-9:
            w[mine & ~seen] = samples.area_m2[mine & ~seen] / total
            open_faces.append(f"{samples.boxes[b].id} {FACE_NAMES[f]}")
    return w, open_faces


PLAN_MARGIN = 0.05    # the plan aims this much above the target: a view's depth may show a little less than planned
PARTS_GAIN = 0.25     # a side face is taken in parts where that shows this much more of it than any whole-box view


def _goals(samples: FaceSamples, best_seen: np.ndarray, target: float) -> dict[tuple[int, int], float]:
    """Per side face: the share the plan aims at: ``target`` and :data:`PLAN_MARGIN` more where the candidates can
    see that much, else a little less than the most they can (a face no safe stop sees well enough is done once
    the plan has what can be had)."""
    out = {}
    for b, f, mine in samples.face_masks():
        best = samples.area_m2[mine & best_seen].sum() / samples.area_m2[mine].sum()
        out[(b, f)] = max(target, min(target + PLAN_MARGIN, best - 0.02)) if best >= target else best - 0.02
    return out


def _views(grid: FloorGrid, plan_grid: FloorGrid, cand: _Candidates, targets: Sequence[Box],
           occluders: Sequence[Box], camera: CameraModel, samples: FaceSamples,
           s: CoverageSettings) -> tuple[np.ndarray, list[str]]:
    """(M, N) what each candidate sees (nothing of its target from a candidate where that box does not fit the
    image, but a side face no fitting candidate sees is taken from the others: in parts), and the notes on
    targets too large to fit the image from any stop and on faces taken in parts."""
    T = camera.poses(cand.xy_yaw)
    ignore = footprint_cells(grid, targets, 2.0 * grid.resolution_m)
    V_any = visible(camera, T, samples, occluders, plan_grid, ignore, s.max_incidence_deg)
    fits = np.zeros(len(T), bool)
    notes = []
    for t, box in enumerate(targets):
        mine = cand.target == t
        if not mine.any():
            continue
        f = camera.fits(T[mine], box)
        if not f.any():
            notes.append(f"{box.id} does not fit the camera's image from any safe stop: views show parts of it")
            f[:] = True
        fits[mine] = f
    V = V_any & fits[:, None]
    in_parts = []
    for b, k, face in samples.face_masks():
        if k not in _SIDES:
            continue
        area = samples.area_m2[face]
        whole = float((V[:, face] * area).sum(axis=1).max(initial=0.0)) / area.sum()
        part = float((V_any[:, face] * area).sum(axis=1).max(initial=0.0)) / area.sum()
        if whole < s.coverage_target and part >= whole + PARTS_GAIN:
            V[:, face] |= V_any[:, face]
            in_parts.append(f"{samples.boxes[b].id} {FACE_NAMES[k]}")
    if in_parts:
        notes.append(f"{', '.join(in_parts)} seen only from stops where the whole box does not fit the image: "
                     f"views show parts of it")
    return V, notes


@dataclass
class _Problem:
    """What a plan is searched over: the samples and what is seen of them, the candidates and what each sees,
    each side face's goal, the drives between them (or, without any candidate, why)."""

    samples: FaceSamples
    seen: np.ndarray
    cand: _Candidates
    V: np.ndarray
    goals: dict[tuple[int, int], float]
    tour: "_Tour"
    notes: list[str]
    reason_empty: str | None


def _problem(targets: Sequence[Box], occluders: Sequence[Box], grid: FloorGrid,
             robot_xy_yaw: tuple[float, float, float], camera: CameraModel, s: CoverageSettings,
             seen: np.ndarray | None, samples: FaceSamples | None, avoid_xy: Sequence[tuple[float, float]] = (),
             avoid_m: float = 0.3) -> _Problem:
    samples = samples if samples is not None else face_samples(targets, s.sample_spacing_m)
    seen = np.zeros(len(samples.area_m2), bool) if seen is None else np.asarray(seen, bool).copy()
    boxes = list({b.id: b for b in [*occluders, *targets]}.values())
    plan_grid = _planning_grid(grid, boxes)
    clear = clearance_m(plan_grid)
    robot = np.asarray(robot_xy_yaw[:2], float)
    passable = traversable(plan_grid, s.robot_radius_m, clear)
    passable |= footprint(plan_grid, robot, s.robot_radius_m) & (plan_grid.state != OCCUPIED)
    r0, c0 = (int(v[0]) for v in plan_grid.cells_of(robot))
    dist = path_lengths(passable, (r0, c0), grid.resolution_m)
    stand_ok = traversable(plan_grid, s.robot_radius_m, clear)
    cand = _candidates(plan_grid, stand_ok, dist, targets, camera, s)
    if len(avoid_xy) and len(cand.xy_yaw):
        near = np.linalg.norm(cand.xy_yaw[:, None, :2] - np.asarray(avoid_xy, float)[None], axis=2).min(axis=1)
        cand = _Candidates(cand.xy_yaw[near > avoid_m], cand.target[near > avoid_m], cand.cells[near > avoid_m])
    tour = _Tour(passable, plan_grid, (r0, c0), cand)
    tour._fields[(r0, c0)] = dist
    if len(cand.xy_yaw) == 0:
        return _Problem(samples, seen, cand, np.zeros((0, len(seen)), bool), {}, tour, [],
                        _no_floor_reason(grid, plan_grid, robot, stand_ok, dist, s))
    V, notes = _views(grid, plan_grid, cand, targets, boxes, camera, samples, s)
    goals = _goals(samples, seen | V.any(axis=0), s.coverage_target)
    return _Problem(samples, seen, cand, V, goals, tour, notes, None)


def plan_coverage(targets: Sequence[Box], occluders: Sequence[Box], grid: FloorGrid,
                  robot_xy_yaw: tuple[float, float, float], camera: CameraModel,
                  settings: CoverageSettings = CoverageSettings(), seen: np.ndarray | None = None,
                  samples: FaceSamples | None = None, avoid_xy: Sequence[tuple[float, float]] = (),
                  avoid_m: float = 0.3) -> CoveragePlan:
    """The stops of a next-best-view scan (module docstring). ``occluders``: every known box (the targets may
    be among them); ``seen``: the samples the views taken so far show (``samples`` must then be the same); no
    stop within ``avoid_m`` of a place in ``avoid_xy`` (a goal the base refused, a view already taken)."""
    s = settings
    pb = _problem(targets, occluders, grid, robot_xy_yaw, camera, s, seen, samples, avoid_xy, avoid_m)
    samples, seen = pb.samples, pb.seen
    if pb.reason_empty is not None:
        return CoveragePlan((), samples.fractions(seen), samples.fractions(seen), 0, pb.reason_empty)
    V, cand, goals, tour, notes = pb.V, pb.cand, pb.goals, pb.tour, pb.notes
    best = samples.fractions(seen | V.any(axis=0))
    seen0 = seen.copy()
    chosen = _shorten(V, _greedy(V, cand, samples, seen, goals, tour, s), samples, seen0, tour)
    chosen = _joint(V, chosen, samples, seen0, goals, tour, s)
    order, legs = tour.order(chosen)
    seen = seen0 | (V[order].any(axis=0) if order else np.zeros_like(seen0))
    gains = _gains(V, order, samples, seen0)
    stops = [PlannedView(float(cand.xy_yaw[m, 0]), float(cand.xy_yaw[m, 1]), float(cand.xy_yaw[m, 2]),
                         samples.boxes[int(cand.target[m])].id, leg, gain) for m, leg, gain in zip(order, legs, gains)]
    _, open_faces = _needed_weights(samples, seen, {k: s.coverage_target for k in goals})
    reason = None
    if open_faces:
        reason = _short_reason(open_faces, best, len(stops), s)
    if notes:
        reason = "; ".join([*notes, *([reason] if reason else [])])
    return CoveragePlan(tuple(stops), samples.fractions(seen), best, len(cand.xy_yaw), reason)


@dataclass(frozen=True)
class DriveBounds:
    """How far a coverage scan must drive at least, and the shortest drive found (:func:`drive_bounds`)."""

    lower_m: float      # every plan that adds to each open side face drives at least this far
    best_m: float       # the shortest drive found that brings every side face to its target (inf: none does)
    best_stops: int     # ... with this many stops
    open_faces: int     # side faces short of the target before the drive (what is seen already counts)


def drive_bounds(targets: Sequence[Box], occluders: Sequence[Box], grid: FloorGrid,
                 robot_xy_yaw: tuple[float, float, float], camera: CameraModel,
                 settings: CoverageSettings = CoverageSettings(), seen: np.ndarray | None = None,
                 samples: FaceSamples | None = None, pool: int = 3 * JOINT_POOL) -> DriveBounds:
    """On the candidates of :func:`plan_coverage` (same grid, safety, image and incidence): a lower bound of
    the drive that covers the side faces still open (:func:`_tour_lower_bound`), and the shortest drive found
    that brings each to ``coverage_target`` (or the most the candidates can), by the whole-set search over a
    pool of ``pool`` candidates."""
    s = settings
    pb = _problem(targets, occluders, grid, robot_xy_yaw, camera, s, seen, samples)
    samples, seen, V, tour = pb.samples, pb.seen, pb.V, pb.tour
    faces = [f for f in samples.face_masks() if f[1] in _SIDES]
    goals = {k: min(g, s.coverage_target) for k, g in pb.goals.items()}
    shares = _face_shares(samples, faces, seen) if faces else np.zeros(0)
    open_f = [i for i, (b, f, _) in enumerate(faces) if shares[i] < goals.get((b, f), 1.0) - 1e-9]
    if pb.reason_empty is not None or not open_f:
        return DriveBounds(0.0 if not open_f else math.inf, 0.0 if not open_f else math.inf, 0, len(open_f))
    reach = tour.field(tour.robot_cell)[tour.cand.cells[:, 0], tour.cand.cells[:, 1]]
    xy = tour.cand.xy_yaw[:, :2]
    adds = [np.flatnonzero((V[:, faces[i][2] & ~seen]).any(axis=1) & np.isfinite(reach)) for i in open_f]
    lower = _tour_lower_bound(reach, xy, adds)
    work = seen.copy()
    chosen = _shorten(V, _greedy(V, pb.cand, samples, work, goals, tour, s), samples, seen, tour)
    chosen = _joint(V, chosen, samples, seen, goals, tour, s, pool)
    reached = _face_shares(samples, faces, seen | (V[chosen].any(axis=0) if chosen else np.zeros_like(seen)))
    if any(reached[i] < goals.get(faces[i][:2], 1.0) - 1e-9 for i in open_f):
        return DriveBounds(lower, math.inf, 0, len(open_f))
    return DriveBounds(lower, float(sum(tour.order(chosen)[1])), len(chosen), len(open_f))


def _tour_lower_bound(reach: np.ndarray, xy: np.ndarray, adds: list[np.ndarray], max_faces: int = 6) -> float:
    """Each open face needs a stop that adds to it, so a plan reaches, in some order of the faces, a stop adding
    to each: at least the grid path to the first such stop and the straight lines on from one to the next.
    The least of that over the stops, for the order of the faces that makes it least (every order up to
    ``max_faces`` faces; more: the most over the pairs of faces)."""
    if not adds or any(len(a) == 0 for a in adds):
        return math.inf if adds else 0.0
    E = {(i, j): np.linalg.norm(xy[adds[i]][:, None] - xy[adds[j]][None], axis=2)
         for i in range(len(adds)) for j in range(len(adds)) if i != j}
    orders = (itertools.permutations(range(len(adds))) if len(adds) <= max_faces
              else ((i, j) for i in range(len(adds)) for j in range(len(adds)) if i != j))
    best = math.inf if len(adds) <= max_faces else 0.0
    pairs: dict[tuple[int, int], float] = {}
    for order in orders:
        cost = reach[adds[order[0]]]
        for a, b in zip(order, order[1:]):
            cost = (cost[:, None] + E[(a, b)]).min(axis=0)
        c = float(cost.min())
        if len(adds) <= max_faces:
            best = min(best, c)
        else:
            pairs[(min(order), max(order))] = min(pairs.get((min(order), max(order)), math.inf), c)
    return best if len(adds) <= max_faces else max(pairs.values(), default=0.0)


def _greedy(V: np.ndarray, cand: _Candidates, samples: FaceSamples, seen: np.ndarray,
            goals: dict[tuple[int, int], float], tour: "_Tour", s: CoverageSettings) -> list[int]:
    """Stop after stop, the candidate with the best gain per metre from where the robot is (plus the halt's
    cost); ``seen`` is updated in place. Returns the candidates' indices in the order chosen."""
    chosen: list[int] = []
    used = np.zeros(len(cand.xy_yaw), bool)
    here = tour.field(tour.robot_cell)
    for _ in range(s.views_max):
        weights, open_faces = _needed_weights(samples, seen, goals)
        if not open_faces:
            break
        gain = V.astype(float) @ weights
        metres = here[cand.cells[:, 0], cand.cells[:, 1]]
        ok = ~used & np.isfinite(metres) & (gain >= max(s.min_gain, 1e-12))
        if not ok.any():
            break
        m = int(np.argmax(np.where(ok, gain / (np.where(ok, metres, 0.0) + s.stop_cost_m + 1e-6), -np.inf)))
        used[m] = True
        seen |= V[m]
        chosen.append(m)
        here = tour.field(tour.cell(m))
    return chosen


class _Tour:
    """Path lengths on the grid from the robot and from candidate stops (cached, over one graph of the passable
    cells), and the shortest order of a set of stops (every order tried up to 7 stops; beyond, the given order
    improved by reversing runs)."""

    def __init__(self, passable: np.ndarray, grid: FloorGrid, robot_cell: tuple[int, int], cand: _Candidates) -> None:
        self.passable, self.grid, self.robot_cell, self.cand = passable, grid, robot_cell, cand
        self._graph = path_graph(passable, grid.resolution_m)
        self._fields: dict[tuple[int, int], np.ndarray] = {}

    def cell(self, m: int) -> tuple[int, int]:
        return (int(self.cand.cells[m, 0]), int(self.cand.cells[m, 1]))

    def field(self, cell: tuple[int, int]) -> np.ndarray:
        return self.fields([cell])[0]

    def fields(self, cells: Sequence[tuple[int, int]]) -> list[np.ndarray]:
        """The path lengths from each of ``cells`` (those not cached searched together)."""
        todo = list(dict.fromkeys(c for c in cells if c not in self._fields))
        if todo:
            for c, f in zip(todo, path_fields(self.passable, self._graph, todo)):
                self._fields[c] = f
        return [self._fields[c] for c in cells]

    def order(self, stops: Sequence[int]) -> tuple[list[int], list[float]]:
        """``(stops in the shortest drive order, each leg's metres)``."""
        cells = [self.robot_cell] + [self.cell(m) for m in stops]
        D = np.array([[self.field(a)[b] for b in cells] for a in cells])
        D = np.where(np.isfinite(D), D, 1e6)
        n = len(stops)

        def length(order: Sequence[int]) -> float:
            seq = (0, *order)
            return float(sum(D[a, b] for a, b in zip(seq, seq[1:])))
        if n <= 7:
            best = min(itertools.permutations(range(1, n + 1)), key=length) if n else ()
        else:
            best = tuple(range(1, n + 1))
            improved = True
            while improved:
                improved = False
                for i, j in itertools.combinations(range(n), 2):
                    trial = (*best[:i], *reversed(best[i:j + 1]), *best[j + 1:])
                    if length(trial) < length(best) - 1e-9:
                        best, improved = tuple(trial), True
        legs = [float(D[a, b]) for a, b in zip((0, *best), best)]
        return [stops[k - 1] for k in best], legs


def _face_shares(samples: FaceSamples, faces: list[tuple[int, int, np.ndarray]], seen: np.ndarray) -> np.ndarray:
    """(..., F): the share of each face in ``faces`` among the ``seen`` samples (seen: (..., N))."""
    A = np.stack([np.where(mine, samples.area_m2, 0.0) for _, _, mine in faces])       # (F, N)
    return np.asarray(seen.astype(float) @ A.T / A.sum(axis=1), float)


def _shorten(V: np.ndarray, chosen: list[int], samples: FaceSamples, seen0: np.ndarray, tour: _Tour,
             tries: int = 4) -> list[int]:
    """The chosen stops with every face's share kept (at least what they reach together, or its goal) on a
    shorter drive: a stop left out where the others see enough without it, or moved to a candidate that sees
    what only it saw and makes the tour shorter (the ``tries`` best by the straight-line detour, each checked
    on the grid). Repeated while it gains 5 cm or more."""
    faces = [f for f in samples.face_masks() if f[1] in _SIDES]
    if not chosen or not faces:
        return chosen
    need = _face_shares(samples, faces, seen0 | V[chosen].any(axis=0)) - 1e-9
    best, best_len = chosen, sum(tour.order(chosen)[1])
    for _ in range(6):
        options: list[list[int]] = []
        for k, m in enumerate(best):
            rest = best[:k] + best[k + 1:]
            base = seen0 | (V[rest].any(axis=0) if rest else np.zeros_like(seen0))
            if (_face_shares(samples, faces, base) >= need).all():
                options.append(rest)
                continue
            ok = np.asarray((_face_shares(samples, faces, base[None, :] | V) >= need).all(axis=1), bool)
            ok[m] = False
            here = tour.cand.xy_yaw[m, :2]
            detour = np.linalg.norm(tour.cand.xy_yaw[:, :2] - here, axis=1)
            for c in np.flatnonzero(ok)[np.argsort(detour[ok])][:tries]:
                options.append(rest[:k] + [int(c)] + rest[k:])
        lengths = [sum(tour.order(o)[1]) for o in options]
        if not options or min(lengths) > best_len - 0.05:
            break
        i = int(np.argmin(lengths))
        best, best_len = options[i], lengths[i]
    return best


def _pool(V: np.ndarray, samples: FaceSamples, faces: list[tuple[int, int, np.ndarray]], seen0: np.ndarray,
          reach: np.ndarray, tour: _Tour, chosen: list[int], s: CoverageSettings, size: int = JOINT_POOL) -> np.ndarray:
    """The candidates the whole-set search looks at: per target, bearing sector and ring of distance the one
    that adds the most of the open side faces (ties: the nearer to the robot), and per open face the few that
    add the most of it; at most :data:`JOINT_POOL` (the largest adders first) and the stops already chosen."""
    added = _face_shares(samples, faces, V & ~seen0[None, :])           # (M, F) share of each face it adds
    total = added.sum(axis=1)
    ok = np.isfinite(reach) & (total >= s.min_gain)
    if not ok.any():
        return np.asarray(chosen, int)
    c = tour.cand
    centre = np.stack([samples.boxes[int(t)].centre[:2] for t in c.target])
    d = c.xy_yaw[:, :2] - centre
    sector = np.floor((np.arctan2(d[:, 1], d[:, 0]) + math.pi) / (2 * math.pi) * JOINT_BEARINGS).astype(int)
    ring = np.floor(np.linalg.norm(d, axis=1) / JOINT_RING_M).astype(int)
    score = total - 1e-3 * np.where(np.isfinite(reach), reach, 0.0)
    best: dict[tuple[int, int, int], int] = {}
    for m in np.flatnonzero(ok):
        key = (int(c.target[m]), int(sector[m]), int(ring[m]))
        if key not in best or score[m] > score[best[key]]:
            best[key] = int(m)
    picked = set(best.values())
    for f in range(added.shape[1]):
        col = np.where(ok, added[:, f], -1.0)
        picked |= {int(m) for m in np.argsort(-col)[:4] if col[m] > 0}
    pool = sorted(picked, key=lambda m: -score[m])[:size]
    return np.asarray(list(dict.fromkeys([*chosen, *pool])), int)


def _joint(V: np.ndarray, chosen: list[int], samples: FaceSamples, seen0: np.ndarray,
           goals: dict[tuple[int, int], float], tour: _Tour, s: CoverageSettings,
           pool_size: int = JOINT_POOL) -> list[int]:
    """The set of stops and its order chosen together: among every set of up to :data:`JOINT_STOPS`
    candidates of the pool (:func:`_pool`) that brings each side face as far as ``chosen`` does (or to its
    goal), the one with the shortest drive from the robot plus ``stop_cost_m`` per halt; ``chosen`` where none
    is shorter by 5 cm or more. The greedy choice is made stop by stop, each for its own gain per metre: a near
    stop that sees a little may lead to a long way round, where two stops farther on see it all."""
    faces = [f for f in samples.face_masks() if f[1] in _SIDES]
    if not chosen or not faces or len(chosen) > 2 * JOINT_STOPS:
        return chosen
    reached = _face_shares(samples, faces, seen0 | V[chosen].any(axis=0))
    need = np.minimum(reached, [goals.get((b, f), 1.0) for b, f, _ in faces]) - 1e-9
    reach = tour.field(tour.robot_cell)[tour.cand.cells[:, 0], tour.cand.cells[:, 1]]
    pool = _pool(V, samples, faces, seen0, reach, tour, chosen, s, pool_size)
    P = len(pool)
    fields = tour.fields([tour.cell(int(m)) for m in pool])
    cells = tour.cand.cells[pool]
    D = np.stack([f[cells[:, 0], cells[:, 1]] for f in fields])           # (P, P) metres between pool stops
    D = np.where(np.isfinite(D), np.minimum(D, D.T), np.inf)
    start = reach[pool]
    A = np.stack([np.where(mine, samples.area_m2, 0.0) for _, _, mine in faces])         # (F, N)
    A = A / A.sum(axis=1, keepdims=True)
    Vp = V[pool] & ~seen0[None, :]
    base = _face_shares(samples, faces, seen0)
    best_cost = sum(tour.order(chosen)[1]) + s.stop_cost_m * len(chosen) - 0.05
    best: tuple[int, ...] | None = None
    for k in range(1, JOINT_STOPS + 1):
        if k * s.stop_cost_m >= best_cost:
            break
        combos = np.array(list(itertools.combinations(range(P), k)), int).reshape(-1, k)
        for chunk in np.array_split(combos, max(1, len(combos) // 4000)):
            union = Vp[chunk].any(axis=1)                                  # (C, N)
            ok = ((base + union.astype(float) @ A.T) >= need).all(axis=1)
            if not ok.any():
                continue
            sets = chunk[ok]
            lengths = np.full(len(sets), np.inf)
            orders = np.zeros_like(sets)
            for perm in itertools.permutations(range(k)):
                seq = sets[:, perm]
                length = start[seq[:, 0]] + sum(D[seq[:, i], seq[:, i + 1]] for i in range(k - 1))
                better = length < lengths
                lengths[better], orders[better] = length[better], seq[better]
            i = int(np.argmin(lengths))
            if lengths[i] + s.stop_cost_m * k < best_cost:
                best_cost, best = float(lengths[i] + s.stop_cost_m * k), tuple(int(pool[j]) for j in orders[i])
    return list(best) if best is not None else chosen


def _gains(V: np.ndarray, order: list[int], samples: FaceSamples, seen0: np.ndarray) -> list[float]:
    """The face area (m²) each stop adds to what was seen before it, in the drive order."""
    seen, out = seen0.copy(), []
    for m in order:
        out.append(float(samples.area_m2[V[m] & ~seen].sum()))
        seen |= V[m]
    return out


def _short_reason(open_faces: list[str], best: dict[str, dict[str, float]], planned: int,
                  s: CoverageSettings) -> str:
    unreachable = []
    for name in open_faces:
        oid, face = name.rsplit(" ", 1)
        top = best.get(oid, {}).get(face, 0.0)
        if top < s.coverage_target - 1e-9:
            unreachable.append(f"{name} ({top:.0%} at most)")
    if unreachable:
        return (f"no safe stop sees {', '.join(unreachable)} well enough (>= {s.coverage_target:.0%} of a face "
                f"within {s.max_incidence_deg:g} deg)")
    if planned >= s.views_max:
        return f"the view budget of {s.views_max} stops is spent; not covered yet: {', '.join(open_faces)}"
    return f"no stop adds {s.min_gain:.0%} of a face any more; not covered: {', '.join(open_faces)}"


def _no_floor_reason(grid: FloorGrid, plan_grid: FloorGrid, robot: np.ndarray, stand_ok: np.ndarray,
                     dist: np.ndarray, s: CoverageSettings) -> str:
    """Why there is no candidate stop at all, in words."""
    if int((grid.state != 0).sum()) == 0:
        return "the floor grid is empty: no map is published and the camera has seen no floor yet"
    if not stand_ok.any():
        return f"no free floor is {s.robot_radius_m:g} m (the robot's radius) from every obstacle"
    if np.isfinite(dist).sum() <= 1:
        return f"the robot at ({robot[0]:.2f}, {robot[1]:.2f}) has no free path on the floor grid"
    return f"no free floor it can reach is within {s.max_distance_m:g} m of the objects"


def coverage_summary(fractions: dict[str, dict[str, float]], target: float) -> dict[str, dict]:
    """scan.json's ``coverage.objects``: per object its faces' shares (rounded) and the side faces covered."""
    out = {}
    for oid, faces in fractions.items():
        sides = [f for f in SIDE_FACES if f in faces]
        covered = [f for f in sides if faces[f] >= target - 1e-9]
        out[oid] = {"faces": {f: round(float(v), 3) for f, v in faces.items()},
                    "sides_covered": len(covered), "sides": len(sides), "complete": len(covered) == len(sides)}
    return out

