"""`--format ply`: each view's whole-scene point cloud as a PLY file (camera optical frame, metres,
colors), the paper's "whole scene" cloud. Views written with ``[dataset] scene_cloud = "ply"`` have
it already and it is copied; otherwise it is rebuilt from depth.png + color.png + the intrinsics,
point for point what the labeling built (tests/test_scene_cloud.py)."""
from __future__ import annotations

import pathlib

from labelbot.service.dataset.export.common import ExportOptions, ExportSummary, iter_views
from labelbot.service.dataset.ply import write_ply
from labelbot.service.dataset.session import Session


def export_ply(session: Session, out_dir: pathlib.Path, options: ExportOptions) -> ExportSummary:
    summary = ExportSummary("ply", out_dir)
    for view, _ in iter_views(session, options, "ply"):
        points, colors = view.scene_cloud(session.camera)
        write_ply(out_dir / f"{view.id}.ply", points, colors,
                  comment=f"labelbot scene of view {view.id}, camera optical frame, metres")
        summary.images += 1
    return summary
