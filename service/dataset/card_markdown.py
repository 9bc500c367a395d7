"""The dataset card as Markdown (``DATASET_CARD.md``): the numbers of card.py and its figures."""
from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from labelbot.service.dataset.card import DatasetCard, ObjectStats, SessionStats

__all__ = ["render_markdown"]

SCAN_SHOWN = ("capture", "views_planned", "views_saved", "views_lost", "views_moving", "finished",
              "known_objects_scan")


def _cell(text: object) -> str:
    """Table cell text: no pipes or line breaks (object names are spoken text)."""
    return str(text).replace("|", "/").replace("\n", " ")


def _med(values: list[float], unit: str = "", scale: float = 1.0, digits: int = 2) -> str:
    if not values:
        return "–"
    a = np.asarray(values, float) * scale
    return f"{np.median(a):.{digits}f}{unit} ({a.min():.{digits}f}–{a.max():.{digits}f})"


def _overview(card: DatasetCard) -> list[str]:
    lines = [f"# {card.title}", "", f"Source: `{card.source}`. {card.views} views, {card.instances} labeled "
             f"object instances, {len(card.objects)} objects in {len(card.classes)} classes, "
             f"{len(card.sessions)} sessions.", "",
             f"An object counts in a view when its label has a 2D box (it is in the image) and its visibility is at "
             f"least {card.min_visibility:g}.", ""]
    if card.figures.get("overview"):
        lines += [f"![views per object and split]({card.figures['overview']})", ""]
    lines += ["## Classes", "", "| id | class |", "|---|---|"]
    lines += [f"| {k} | {_cell(n)} |" for k, n in enumerate(card.classes)]
    return lines + [""]


def _split(card: DatasetCard) -> list[str]:
    if card.split is None:
        return ["## Split", "", "No split (the card of a dataset as it is on disk; every export makes one).", ""]
    s = card.split
    counts = ", ".join(f"{k} {v} ({s['achieved'][k]:.0%})" for k, v in s["counts"].items())
    lines = ["## Split", "", f"By **{s['by']}**, seed **{s['seed']}**, fractions "
             f"**{', '.join(f'{f:g}' for f in s['fractions'])}**: {counts} views in {s['groups']} groups"
             + (f" ({s['kept_from_previous']} kept from a previous export)" if s.get("kept_from_previous") else "")
             + "."]
    if s.get("min_view_change"):
        m, d = s["min_view_change"]
        lines.append(f"Near-duplicates left out first (`--min-view-change {m:g},{d:g}`): "
                     f"{len(s['dropped_near_duplicates'])} views.")
    if s.get("viewpoint_near"):
        m, d = s["viewpoint_near"]
        lines.append(f"Cameras within {m:g} m and {d:g}° of each other are in one group.")
    empty = [k for k, f in zip(s["counts"], s["fractions"]) if f > 0 and s["counts"][k] == 0]
    if empty:
        lines.append(f"**Empty: {', '.join(empty)}** — the groups could not fill every split.")
    return lines + [""]


def _object(o: ObjectStats, figures: dict[str, str]) -> list[str]:
    d = o.dimensions_m
    splits = ", ".join(f"{k} {v}" for k, v in sorted(o.splits.items())) or "–"
    lines = [f"### {_cell(o.name)} (`{o.id}`)", "",
             "| views | sessions | per split | box L × W × H | distance m | visibility | truncation | azimuth seen |",
             "|---|---|---|---|---|---|---|---|",
             f"| {o.views} | {len(o.sessions)} | {splits} | {d[0]:.3f} × {d[1]:.3f} × {d[2]:.3f} m | "
             f"{_med(o.distance_m)} | {_med(o.visibility)} | {_med(o.truncation)} | "
             f"{o.summary()['azimuth_coverage_deg']:.0f}° of 360° |", ""]
    for what, alt in (("views", "viewpoints, distances, visibility, truncation"), ("sheet", "labeled views")):
        key = f"{o.id}:{what}"
        if key in figures:
            lines += [f"![{alt} of {_cell(o.name)}]({figures[key]})", ""]
    return lines


def _session_rows(sessions: list[SessionStats]) -> list[str]:
    lines = ["## Sessions", "", "| session | robot | map | date | taught | views | views lost | revisions | split |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in sessions:
        lost = "–" if s.views_lost is None else str(s.views_lost)
        revs = "; ".join(f"{r['number']}: {_cell(r['reason'])}" for r in s.revisions) or "none"
        lines.append(f"| `{s.id}` | {_cell(s.robot) or '–'} | {_cell(s.map) or '–'} | {s.created} | "
                     f"{s.taught or '(known objects)'} | {s.views} | {lost} | {revs} | {', '.join(s.splits) or '–'} |")
    return lines + [""]


def _scan_value(value: Any) -> str:
    text = json.dumps(value, ensure_ascii=False) if not isinstance(value, str) else value
    return _cell(text if len(text) <= 80 else text[:77] + "...")


def _scans(sessions: list[SessionStats]) -> list[str]:
    """What each session's scan.json holds: the known keys, then every other key as it is (the hook
    for what later scans add, e.g. per-face coverage)."""
    lines = ["## What each scan reports (scan.json)", ""]
    for s in sessions:
        if s.scan is None:
            lines.append(f"- `{s.id}`: no scan.json (a session written before it, or interrupted at once)")
            continue
        shown = ", ".join(f"{k} {_scan_value(s.scan[k])}" for k in SCAN_SHOWN if k in s.scan)
        lines.append(f"- `{s.id}`: {shown or 'nothing known'}")
        coverage = s.scan.get("coverage")
        if isinstance(coverage, dict):
            lines += _coverage_lines(coverage)
        rest = [k for k in s.scan if k not in SCAN_SHOWN and k not in ("coverage", "stops", "saved_stops", "session")]
        for k in rest:
            lines.append(f"  - {_cell(k)}: {_scan_value(s.scan[k])}")
    return lines + [""]


def _coverage_lines(coverage: dict[str, Any]) -> list[str]:
    """Each target's faces as its scan saw them (share of each face's area seen well enough), then the rest."""
    objects = coverage.get("objects")
    lines = []
    if isinstance(objects, dict):
        for oid, c in objects.items():
            faces = c.get("faces") if isinstance(c, dict) else None
            if not isinstance(faces, dict):
                continue
            seen = ", ".join(f"{_cell(str(k))} {float(v):.2f}" for k, v in faces.items() if isinstance(v, (int, float)))
            sides = f" ({c.get('sides_covered')} of {c.get('sides')} sides covered)" if "sides" in c else ""
            lines.append(f"  - faces seen of {_cell(str(oid))}: {seen}{sides}")
    rest = {k: v for k, v in coverage.items() if k not in ("objects", "views")}
    if rest:
        lines.append("  - coverage: " + ", ".join(f"{_cell(k)} {_scan_value(v)}" for k, v in rest.items()))
    return lines


def render_markdown(card: DatasetCard) -> str:
    lines = _overview(card) + _split(card) + ["## Objects", ""]
    for o in card.objects:
        lines += _object(o, card.figures)
    lines += _session_rows(card.sessions) + _scans(card.sessions)
    lines += ["The numbers of this card are in `card.json` beside it (written by labelbot)."]
    return "\n".join(lines) + "\n"
