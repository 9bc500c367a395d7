"""`labelbot relabel SESSION --trajectory FILE [--format tum] [--frame camerabase|camera]` and `--undo`.

Relabels a saved session from a corrected SLAM trajectory (docs/dataset.md, Relabel): each view's
pose at its stamp, each object's box from its corrected teaching pose, per-view refinement again,
every label rewritten as a new revision (the previous labels kept); prints per view how far each
label moved. ``--undo`` restores the labels before the last revision.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # imported where they are used (start-up cost of `labelbot relabel --help`)
    from labelbot.service.dataset.relabel import Relabeled
    from labelbot.service.dataset.session import Session

EXAMPLE = """examples:
  labelbot relabel ~/labelbot-data/20261214T101500Z-mug --trajectory rtabmap_poses.txt
  labelbot relabel ~/labelbot-data/20261214T101500Z-mug --undo

The trajectory: TUM lines 't x y z qx qy qz qw' (seconds, metres, quaternion x y z w), the format
RTAB-Map and most SLAM tools export. Poses of T_world_camerabase (the frame SLAM reports) unless --frame camera (the
color camera's optical frame); the camera-base to camera mount comes from [camera] T_camerabase_camera
of --config (default: the ROS camera_link convention).

exit codes: 0 relabeled (or undone); 1 nothing done now (the session is open in a running service, no
view inside the trajectory's time span, no revision to undo); 2 bad input (not a session, a malformed
trajectory: the line is named, a bad --config)"""

NAME = "labelbot relabel"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", help="session folder (the one holding dataset.json)")
    parser.add_argument("--trajectory", metavar="FILE", help="the corrected trajectory")
    parser.add_argument("--format", choices=("tum",), default="tum", help="trajectory format (default: tum)")
    parser.add_argument("--frame", choices=("camerabase", "camera"), default="camerabase",
                        help="what the trajectory's poses are: T_world_camerabase (default) or T_world_camera")
    parser.add_argument("--config", metavar="FILE", help="the robot's config ([camera] T_camerabase_camera)")
    refine = parser.add_mutually_exclusive_group()
    refine.add_argument("--refine", dest="refine", action="store_true", default=None,
                        help="refine the box in each view (default: as the session was written)")
    refine.add_argument("--no-refine", dest="refine", action="store_false",
                        help="label with the corrected poses only (the default for a session written without "
                             "refinement)")
    parser.add_argument("--dry-run", action="store_true", help="print how far the labels would move; write nothing")
    parser.add_argument("--undo", action="store_true", help="restore the labels before the last revision")


def _fail(code: int, text: str) -> int:
    print(f"{NAME}: {text}", file=sys.stderr)
    return code


def _undo(session_dir: str) -> int:

    from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
        DatasetError,
    )
    from labelbot.service.dataset.revisions import (  # lazy: start-up cost (the command's parser and --help need none of it)
        list_revisions,
        undo_last,
    )
    from labelbot.service.dataset.session import INDEX  # lazy: start-up cost (the command's parser and --help need none of it)
    if not (pathlib.Path(session_dir) / INDEX).is_file():
        return _fail(2, f"{session_dir} is not a labelbot session (no {INDEX})")
    try:
        if not list_revisions(session_dir):
            return _fail(1, f"{session_dir} has no label revision to undo")
        rev = undo_last(session_dir)
    except DatasetError as exc:
        return _fail(1, str(exc))
    from labelbot.service.dataset.map_sync import (  # lazy: start-up cost (the command's parser and --help need none of it)
        sync_quietly,
    )
    sync_quietly(session_dir, f"undo of revision {rev.number}")     # the map keeps the box on disk
    print(f"{session_dir}: restored the labels before revision {rev.number} ({rev.reason}, {rev.at}); "
          f"{len(rev.files)} files")
    return 0


def _session_refined(session: Session, configured: bool) -> bool:
    """Whether the session was refined: its taught object has refinement records (a scan of known
    objects keeps none: ``configured``, the config's ``[geometry] refine``)."""
    from labelbot.service.dataset.relabel import (  # lazy: start-up cost (the command's parser and --help need none of it)
        read_details,
    )
    taught = session.taught
    return bool(read_details(session, taught.id).get("refinement")) if taught is not None else configured


def _print_moves(relabeled: Relabeled) -> None:
    """One line per object of each relabeled view: how far its label moved, or that it (dis)appeared."""
    for v in relabeled.views:
        for m in v.moves:
            if m.change != "moved":
                print(f"view {v.view.id}  {m.object_id}: {'now labeled' if m.change == 'new' else 'no longer labeled'}")
            else:
                px = "n/a (behind the camera)" if m.px is None else f"{m.px:.1f} px"
                print(f"view {v.view.id}  {m.object_id}: moved {px}, {m.m * 100:.1f} cm")


def run(args: argparse.Namespace) -> int:


    import numpy as np  # lazy: start-up cost (the command's parser and --help need none of it)

    from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
        DatasetError,
    )
    from labelbot.service.dataset.relabel import (  # lazy: start-up cost (the command's parser and --help need none of it)
        corrections_from_trajectory,
        relabel_session,
        write_relabeled,
    )
    from labelbot.service.dataset.session import (  # lazy: start-up cost (the command's parser and --help need none of it)
        INDEX,
        load_session,
    )
    from labelbot.service.dataset.trajectory import (  # lazy: start-up cost (the command's parser and --help need none of it)
        TrajectoryError,
        read_tum,
    )

    if args.undo:
        if args.trajectory:
            return _fail(2, "--undo takes no --trajectory")
        return _undo(args.session)
    if not args.trajectory:
        return _fail(2, "--trajectory FILE is required (or --undo)")
    if not (pathlib.Path(args.session) / INDEX).is_file():
        return _fail(2, f"{args.session} is not a labelbot session (no {INDEX})")
    try:
        from labelbot.service.adapters.node import (  # lazy: start-up cost (the command's parser and --help need none of it)
            settings_from_config,
        )
        from labelbot.service.config.loader import (  # lazy: start-up cost (the command's parser and --help need none of it)
            ConfigError,
            load_config,
        )
        cfg = load_config(args.config)
        settings = settings_from_config(cfg)
    except ConfigError as exc:
        return _fail(2, str(exc))
    try:
        traj = read_tum(args.trajectory)
        session = load_session(args.session)
    except (TrajectoryError, DatasetError) as exc:
        return _fail(2, str(exc))
    fix = corrections_from_trajectory(session, traj, np.asarray(settings.T_camerabase_camera, float), args.frame)
    for view_id in fix.outside:
        print(f"view {view_id}: outside the trajectory's time span, left as it is")
    if not fix.poses:
        span = traj.span_ns or (0, 0)
        return _fail(1, f"no view of {args.session} is inside the trajectory's time span "
                        f"({span[0] / 1e9:.3f}..{span[1] / 1e9:.3f} s)")
    for note in fix.notes:
        print(f"box of {note}")
    refine = _session_refined(session, settings.geometry.refine) if args.refine is None else args.refine
    try:
        relabeled = relabel_session(session, fix.poses, fix.boxes, views=set(fix.poses), refine=refine,
                                    margin_m=settings.geometry.margin_m, show_progress=True)
    except DatasetError as exc:
        return _fail(2, str(exc))
    _print_moves(relabeled)
    moved, turned = fix.largest_move(session)
    summary = (f"{len(relabeled.views)} views relabeled (refinement {'on' if refine else 'off'}), "
               f"{len(fix.outside)} outside the trajectory; camera poses moved up to {moved * 100:.1f} cm, "
               f"{turned:.2f} deg")
    if args.dry_run:
        print(f"{args.session}: dry run, nothing written: {summary}")
        return 0
    span = traj.span_ns or (0, 0)
    try:
        rev = write_relabeled(relabeled, f"relabel --trajectory {pathlib.Path(args.trajectory).name} "
                                         f"({len(traj)} poses, {span[0] / 1e9:.3f}..{span[1] / 1e9:.3f} s, "
                                         f"frame {args.frame})")
    except DatasetError as exc:
        return _fail(1, str(exc))
    print(f"{args.session}: {summary}; revision {rev.number} keeps the previous labels (undo: --undo)")
    return 0
