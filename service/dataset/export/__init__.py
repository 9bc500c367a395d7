"""Dataset exporters: YOLO, COCO, KITTI, Objectron. ``export_session`` is the one entry point."""
from __future__ import annotations

import os
import pathlib

from labelbot.service.dataset.export.common import ExportOptions, ExportSummary

FORMATS = ("yolo", "coco", "kitti", "objectron")


def export_session(session_path: str | os.PathLike, fmt: str, out_dir: str | os.PathLike,
                   options: ExportOptions | None = None, force: bool = False) -> ExportSummary:
    """Export the session folder ``session_path`` to ``out_dir`` in format ``fmt`` (one of FORMATS)."""
    from labelbot.service.dataset.export.common import prepare_out_dir
    from labelbot.service.dataset.session import load_session

    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    options = options or ExportOptions()
    session = load_session(session_path)
    out = prepare_out_dir(pathlib.Path(out_dir), force)
    if fmt == "yolo":
        from labelbot.service.dataset.export.yolo import export_yolo as run
    elif fmt == "coco":
        from labelbot.service.dataset.export.coco import export_coco as run
    elif fmt == "kitti":
        from labelbot.service.dataset.export.kitti import export_kitti as run
    else:
        from labelbot.service.dataset.export.objectron import export_objectron as run
    return run(session, out, options)


__all__ = ["FORMATS", "ExportOptions", "ExportSummary", "export_session"]
