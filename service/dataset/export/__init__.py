"""Dataset exporters: YOLO, COCO, KITTI, Objectron, MCAP, the scene clouds (PLY). ``export_session`` is the one
entry point: a session folder, or a dataset root (every session of one robot and map, ``export.root``)."""
from __future__ import annotations

import os
import pathlib
import shutil

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.export.common import ExportOptions, ExportSummary
from labelbot.service.dataset.session import Session

FORMATS = ("yolo", "coco", "kitti", "objectron", "mcap", "ply")


def export_session(session_path: str | os.PathLike, fmt: str, out_dir: str | os.PathLike,
                   options: ExportOptions | None = None, force: bool = False, sessions: tuple[str, ...] = (),
                   robot_map: tuple[str, str] | None = None) -> ExportSummary:
    """Export the session folder ``session_path`` to ``out_dir`` in format ``fmt`` (one of FORMATS).

    ``session_path`` may also be a dataset root: then every session of its robot and map (or of
    ``robot_map``, or the ``sessions`` named) is one dataset. ``sessions.json`` in ``out_dir`` says
    which exported view came from which session and which split it is in (``options.split``), and
    the dataset card goes beside it (``options.card``)."""
    from labelbot.service.dataset.export.common import prepare_out_dir  # lazy: only the chosen format's module is loaded
    from labelbot.service.dataset.export.root import (  # lazy: only the chosen format's module is loaded
        is_session,
        merge_root,
        session_index,
    )
    from labelbot.service.dataset.session import load_session  # lazy: only the chosen format's module is loaded

    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    options = options or ExportOptions()
    merged = pathlib.Path(session_path).is_dir() and not is_session(session_path)
    if not merged and (sessions or robot_map):
        raise DatasetError(f"{session_path} is one session: --session and --map choose sessions of a dataset root")
    session = merge_root(session_path, sessions, robot_map) if merged else load_session(session_path)
    preflight(session)
    from labelbot.service.dataset.export.plan import (  # lazy: only the chosen format's module is loaded
        empty_split_lines,
        incomplete_lines,
        make_plan,
    )
    session, options, plan = make_plan(session, options)
    target = pathlib.Path(out_dir)
    created = not target.exists() or (target.is_dir() and not any(target.iterdir()))
    out = prepare_out_dir(target, force)
    if fmt == "yolo":
        from labelbot.service.dataset.export.yolo import export_yolo as run  # lazy: only the chosen format's module is loaded
    elif fmt == "coco":
        from labelbot.service.dataset.export.coco import export_coco as run  # lazy: only the chosen format's module is loaded
    elif fmt == "kitti":
        from labelbot.service.dataset.export.kitti import export_kitti as run  # lazy: only the chosen format's module is loaded
    elif fmt == "objectron":
        from labelbot.service.dataset.export.objectron import (
            export_objectron as run,  # lazy: only the chosen format's module is loaded
        )
    elif fmt == "mcap":
        from labelbot.service.dataset.export.mcap import export_mcap as run  # lazy: only the chosen format's module is loaded
    else:
        from labelbot.service.dataset.export.ply import export_ply as run  # lazy: only the chosen format's module is loaded
    try:
        summary = run(session, out, options)
        summary.splits = plan.counts()
        summary.notes = empty_split_lines(plan) + incomplete_lines(session)
        if plan.dropped:
            summary.notes.append(f"{len(plan.dropped)} near-duplicate views left out (--min-view-change "
                                 f"{','.join(f'{v:g}' for v in plan.spec.min_view_change or ())})")
        from labelbot.service.dataset.atomic import atomic_write_json  # lazy: optional dependency (tried, its absence handled)
        atomic_write_json(out / "sessions.json", session_index(session, plan, options.classes))
        if options.card:
            from labelbot.service.dataset.card import write_card  # lazy: only the chosen format's module is loaded
            write_card(session, out, plan=plan, options=options, title=f"{fmt} export of {session_path}")
        return summary
    except BaseException as exc:
        # no partial output: a folder this export created (or found empty) is emptied again
        if created:
            for entry in out.iterdir():
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry, ignore_errors=True)
                else:
                    entry.unlink(missing_ok=True)
        if isinstance(exc, (OSError, ValueError, TypeError, KeyError)) and not isinstance(exc, DatasetError):
            raise DatasetError(f"export stopped ({type(exc).__name__}: {exc}); "
                               f"{'nothing was written' if created else 'the output folder may be incomplete'}") from None
        raise


def preflight(session: Session) -> None:
    """Every listed view has its color image and readable labels before anything is written."""
    for view in session.views:
        if not view.color_path.is_file():
            raise DatasetError(f"view {view.id}: {view.color_path} is missing (the session is damaged); "
                               "nothing was exported")
        view.labels()


__all__ = ["FORMATS", "ExportOptions", "ExportSummary", "export_session"]
