"""Train / val / test splits that do not leak: views are split in groups, never one by one.

Views of one scan are near-duplicates (continuous capture takes dozens a minute), so a random split
of views puts the same picture in training and validation. Every view therefore belongs to one
group and a group goes whole into one split:

* ``session`` (default): the group is the session (one scan);
* ``object``: the group is the object the view is of: its session's taught object (every session
  that teaches or re-teaches it is one group), or in a scan of known objects the view's most visible
  labeled object (its largest 2D box), so a held-out object is never seen in training as the
  subject of a view;
* ``viewpoint``: the group is a connected set of nearby camera poses: two views whose cameras are
  within ``near_m`` of each other and whose optical axes differ by at most ``near_deg`` are always in
  one group (single linkage, across sessions of the map), so no view has a close neighbour in
  another split.

``--min-view-change METRES,DEGREES`` first drops the near-duplicates: a view is left out when a view
kept before it in the same session is within METRES *and* DEGREES of it.

The groups are shuffled with ``seed`` and dealt to the splits so that each split's share of views
comes as close to its fraction as whole groups allow (every split with a fraction above 0 gets a
group first, while there are groups). A previous export's assignment (its ``sessions.json``) can be
kept: the groups holding a view it assigned keep that split; the new ones are dealt as above.
Pure: no file is written here (``SplitPlan.to_json`` is what ``sessions.json`` holds).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from labelbot.service.dataset.atomic import DatasetError

__all__ = ["SPLIT_BY", "SPLIT_NAMES", "SplitPlan", "SplitSpec", "ViewInfo", "drop_near_duplicates",
           "parse_fractions", "parse_pair", "plan_split"]

SPLIT_NAMES = ("train", "val", "test")
SPLIT_BY = ("session", "object", "viewpoint")
DEFAULT_FRACTIONS = (0.8, 0.2)
VIEWPOINT_NEAR = (0.5, 30.0)          # metres, degrees: views this near are one viewpoint group


@dataclass(frozen=True)
class SplitSpec:
    """How to split: fractions (train, val[, test]), the grouping, the seed, near-duplicate removal
    (metres, degrees; None keeps every view) and the viewpoint grouping's nearness."""

    fractions: tuple[float, ...] = DEFAULT_FRACTIONS
    by: str = "session"
    seed: int = 0
    min_view_change: tuple[float, float] | None = None
    viewpoint_near: tuple[float, float] = VIEWPOINT_NEAR

    def __post_init__(self) -> None:
        if self.by not in SPLIT_BY:
            raise DatasetError(f"--split-by must be one of {', '.join(SPLIT_BY)}, got {self.by!r}")
        check_fractions(self.fractions)

    @property
    def names(self) -> tuple[str, ...]:
        return SPLIT_NAMES[: len(self.fractions)]


@dataclass(frozen=True)
class ViewInfo:
    """What the split needs of one view: its exported name, session, camera pose and the object it
    is of (``subject``: the taught object, or the most visible labeled one; None: no object)."""

    name: str
    session: str
    T_world_camera: np.ndarray
    subject: str | None


@dataclass
class SplitPlan:
    """Which split each kept view is in (``views``: exported name -> split), the views dropped as
    near-duplicates, the groups, and the spec that made it."""

    spec: SplitSpec
    views: dict[str, str]
    dropped: list[str] = field(default_factory=list)
    groups: dict[str, str] = field(default_factory=dict)     # group key -> split
    kept_from_previous: int = 0                             # groups whose split a previous export fixed

    def of(self, name: str) -> str | None:
        return self.views.get(name)

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(self.spec.names, 0)
        for split in self.views.values():
            out[split] += 1
        return out

    def empty(self) -> list[str]:
        """The splits with a fraction above 0 that got no view."""
        counts = self.counts()
        return [n for n, f in zip(self.spec.names, self.spec.fractions) if f > 0 and counts[n] == 0]

    def to_json(self) -> dict:
        counts = self.counts()
        total = max(1, sum(counts.values()))
        return {"by": self.spec.by, "seed": self.spec.seed, "fractions": list(self.spec.fractions),
                "min_view_change": None if self.spec.min_view_change is None else list(self.spec.min_view_change),
                "viewpoint_near": list(self.spec.viewpoint_near) if self.spec.by == "viewpoint" else None,
                "counts": counts, "achieved": {k: round(v / total, 4) for k, v in counts.items()},
                "groups": len(self.groups), "kept_from_previous": self.kept_from_previous,
                "dropped_near_duplicates": list(self.dropped)}


def check_fractions(fractions: Sequence[float]) -> None:
    if len(fractions) not in (2, 3):
        raise DatasetError(f"--split takes TRAIN,VAL or TRAIN,VAL,TEST, got {len(fractions)} numbers")
    if any(not math.isfinite(f) or f < 0 or f > 1 for f in fractions):
        raise DatasetError(f"--split fractions must be within 0..1, got {','.join(f'{f:g}' for f in fractions)}")
    if abs(sum(fractions) - 1.0) > 1e-6:
        raise DatasetError(f"--split fractions must add up to 1, got {sum(fractions):g}")
    if fractions[0] <= 0:
        raise DatasetError("--split: the train fraction must be above 0")


def parse_fractions(text: str) -> tuple[float, ...]:
    """``"0.8,0.2"`` or ``"0.7,0.2,0.1"`` -> the fractions (DatasetError names what is wrong)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise DatasetError(f"--split must be fractions TRAIN,VAL[,TEST] such as 0.8,0.2, got {text!r}") from None
    check_fractions(values)
    return values


def parse_pair(text: str, what: str) -> tuple[float, float]:
    """``"0.05,5"`` -> (0.05, 5.0): metres and degrees, both finite and at least 0."""
    parts = text.split(",")
    try:
        m, d = (float(v) for v in parts) if len(parts) == 2 else (math.nan, math.nan)
    except ValueError:
        m = d = math.nan
    if not (math.isfinite(m) and math.isfinite(d) and m >= 0 and d >= 0):
        raise DatasetError(f"{what} must be METRES,DEGREES (two numbers >= 0) such as 0.05,5, got {text!r}")
    return m, d


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angles (deg) between the optical axes (camera z) of Ra (3, 3) and each of Rb (N, 3, 3)."""
    za, zb = Ra[:, 2], Rb[:, :, 2]
    return np.degrees(np.arccos(np.clip(zb @ za, -1.0, 1.0)))


def drop_near_duplicates(views: Sequence[ViewInfo], metres: float, degrees: float) -> tuple[list[ViewInfo], list[str]]:
    """The views kept (in order) and the names dropped: a view is dropped when a view kept before it
    in the same session is within ``metres`` and ``degrees`` (optical axis) of it."""
    kept: list[ViewInfo] = []
    dropped: list[str] = []
    by_session: dict[str, list[np.ndarray]] = {}
    for v in views:
        T = np.asarray(v.T_world_camera, float)
        earlier = by_session.setdefault(v.session, [])
        if earlier:
            stack = np.stack(earlier)
            near = (np.linalg.norm(stack[:, :3, 3] - T[:3, 3], axis=1) <= metres) & \
                (_angle_deg(T[:3, :3], stack[:, :3, :3]) <= degrees)
            if near.any():
                dropped.append(v.name)
                continue
        earlier.append(T)
        kept.append(v)
    return kept, dropped


def _viewpoint_groups(views: Sequence[ViewInfo], near_m: float, near_deg: float) -> list[str]:
    """Connected components of the 'near' graph (single linkage), one key per view."""
    n = len(views)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if n:
        T = np.stack([np.asarray(v.T_world_camera, float) for v in views])
        for i in range(n):
            d = np.linalg.norm(T[i + 1:, :3, 3] - T[i, :3, 3], axis=1)
            a = _angle_deg(T[i, :3, :3], T[i + 1:, :3, :3])
            for j in np.flatnonzero((d <= near_m) & (a <= near_deg)) + i + 1:
                ri, rj = find(i), find(int(j))
                if ri != rj:
                    parent[max(ri, rj)] = min(ri, rj)
    return [f"viewpoint:{views[find(i)].name}" for i in range(n)]


def group_keys(views: Sequence[ViewInfo], spec: SplitSpec) -> list[str]:
    """The group of each view under ``spec.by``."""
    if spec.by == "session":
        return [f"session:{v.session}" for v in views]
    if spec.by == "object":
        return [f"object:{v.subject}" if v.subject else f"session:{v.session}" for v in views]
    return _viewpoint_groups(views, *spec.viewpoint_near)


def _deal(sizes: Mapping[str, int], order: Sequence[str], spec: SplitSpec, fixed: Mapping[str, str]) -> dict[str, str]:
    """Each group's split: the fixed ones as given, the others in ``order``, each to the split whose
    share lags its fraction most (every split with a fraction above 0 first gets one group)."""
    names, fractions = spec.names, spec.fractions
    total = sum(sizes.values())
    have = dict.fromkeys(names, 0)
    out: dict[str, str] = {}
    for g, split in fixed.items():
        if g in sizes:
            out[g] = split
            have[split] += sizes[g]
    todo = [g for g in order if g not in out]
    for name in (n for n, f in zip(names, fractions) if f > 0):     # train first: one group alone trains
        if have[name] == 0 and todo:
            g = todo.pop(0)
            out[g] = name
            have[name] += sizes[g]
    for g in todo:
        deficit = [(fractions[i] * total - have[n], -i) for i, n in enumerate(names) if fractions[i] > 0]
        best = names[-max(deficit)[1]]
        out[g] = best
        have[best] += sizes[g]
    return out


def plan_split(views: Sequence[ViewInfo], spec: SplitSpec, previous: Mapping[str, str] | None = None) -> SplitPlan:
    """The split of ``views`` (in export order) under ``spec``; ``previous``: view name -> split of an
    earlier export (its sessions.json), kept for every group that holds such a view."""
    dropped: list[str] = []
    if spec.min_view_change is not None:
        views, dropped = drop_near_duplicates(views, *spec.min_view_change)
    keys = group_keys(views, spec)
    sizes: dict[str, int] = {}
    for k in keys:
        sizes[k] = sizes.get(k, 0) + 1
    fixed: dict[str, str] = {}
    for v, k in zip(views, keys):
        split = (previous or {}).get(v.name)
        if split in spec.names and k not in fixed:
            fixed[k] = split
    order = sorted(sizes)
    rng = np.random.default_rng(spec.seed)
    order = [order[i] for i in rng.permutation(len(order))]
    dealt = _deal(sizes, order, spec, fixed)
    return SplitPlan(spec, {v.name: dealt[k] for v, k in zip(views, keys)}, dropped, dealt, len(fixed))
