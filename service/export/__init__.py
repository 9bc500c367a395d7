"""Dataset exporters: YOLO, COCO, KITTI, Objectron. ``export_session`` is the one entry point."""
from __future__ import annotations

import os
import pathlib

from .common import ExportOptions, ExportSummary

FORMATS = ("yolo", "coco", "kitti", "objectron")


def export_session(session_path: str | os.PathLike, fmt: str, out_dir: str | os.PathLike,
                   options: ExportOptions | None = None, force: bool = False) -> ExportSummary:
    """Export the session folder ``session_path`` to ``out_dir`` in format ``fmt`` (one of FORMATS)."""
    from ..dataset import load_session
    from .common import prepare_out_dir

    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    options = options or ExportOptions()
    session = load_session(session_path)
    out = prepare_out_dir(pathlib.Path(out_dir), force)
    if fmt == "yolo":
        from .yolo import export_yolo as run
    elif fmt == "coco":
        from .coco import export_coco as run
    elif fmt == "kitti":
        from .kitti import export_kitti as run
    else:
        from .objectron import export_objectron as run
    return run(session, out, options)


__all__ = ["FORMATS", "ExportOptions", "ExportSummary", "export_session"]
