"""`labelbot export SESSION|DATASET_ROOT --format yolo|coco|kitti|objectron|mcap|ply --out DIR [--session ID ...]
[--split TRAIN,VAL[,TEST]] [--split-by session|object|viewpoint] [--seed N] [--min-view-change M,DEG]`."""
from __future__ import annotations

import argparse
import pathlib
import sys

FORMATS = ("yolo", "coco", "kitti", "objectron", "mcap", "ply")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", metavar="SESSION|DATASET_ROOT",
                        help="a session folder (the one holding dataset.json), or a dataset root: every session "
                             "of its robot and map as one dataset (with sessions.json saying which view is whose)")
    parser.add_argument("--session", dest="sessions", action="append", default=[], metavar="ID",
                        help="with a dataset root: take only this session (its folder name; repeatable)")
    parser.add_argument("--map", dest="robot_map", metavar="ROBOT/MAP",
                        help="with a dataset root holding several robots or maps: the one to export")
    parser.add_argument("--format", required=True, choices=FORMATS, help="export format")
    parser.add_argument("--out", required=True, help="output folder (created; must be empty unless --force)")
    parser.add_argument("--min-visibility", type=float, default=0.1,
                        help="leave out objects less visible than this, 0..1 (default 0.1)")
    parser.add_argument("--link", action="store_true", help="hard-link images instead of copying them")
    parser.add_argument("--task", choices=("detect", "segment"), default="detect",
                        help="yolo only: box labels (detect, default) or instance-mask polygons (segment)")
    add_split_arguments(parser)
    parser.add_argument("--no-card", dest="card", action="store_false",
                        help="do not write the dataset card (DATASET_CARD.md and card/*.png) into the export folder")
    parser.add_argument("--force", action="store_true", help="write into a non-empty output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")


def add_split_arguments(parser: argparse.ArgumentParser) -> None:
    """--split, --split-by, --seed, --min-view-change, --viewpoint-near, --split-from (export.split)."""
    parser.add_argument("--split", default="0.8,0.2", metavar="TRAIN,VAL[,TEST]",
                        help="the split's fractions of the views (default 0.8,0.2; 1,0 for no validation split)")
    parser.add_argument("--split-by", default="session", choices=("session", "object", "viewpoint"),
                        help="what stays together in one split: a session's views (default), an object's "
                             "views, or nearby camera poses")
    parser.add_argument("--seed", type=int, default=0, help="the split's random seed (default 0)")
    parser.add_argument("--min-view-change", metavar="METRES,DEGREES",
                        help="leave out a view when an earlier view of its session is within METRES and DEGREES "
                             "of it (near-duplicates of continuous capture), before splitting")
    parser.add_argument("--viewpoint-near", default="0.5,30", metavar="METRES,DEGREES",
                        help="--split-by viewpoint: cameras this near are one group (default 0.5,30)")
    parser.add_argument("--split-from", metavar="SESSIONS_JSON",
                        help="keep the split and class ids of a previous export (its sessions.json or folder); "
                             "views it does not name are split as usual")


def split_options(args: argparse.Namespace) -> tuple:
    """(SplitSpec, previous path or None) from the arguments; DatasetError names a bad one."""

    from labelbot.service.dataset.export.split import (  # lazy: start-up cost (the command's parser and --help need none of it)
        SplitSpec,
        parse_fractions,
        parse_pair,
    )
    fractions = parse_fractions(args.split)
    change = None if args.min_view_change is None else parse_pair(args.min_view_change, "--min-view-change")
    near = parse_pair(args.viewpoint_near, "--viewpoint-near")
    spec = SplitSpec(fractions, args.split_by, args.seed, change, near)
    return spec, None if args.split_from is None else pathlib.Path(args.split_from)


def run(args: argparse.Namespace) -> int:
    from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
        DatasetError,
    )
    from labelbot.service.dataset.export import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ExportOptions,
        export_session,
    )

    if not 0.0 <= args.min_visibility <= 1.0:
        print(f"labelbot export: --min-visibility must be within 0..1, got {args.min_visibility}", file=sys.stderr)
        return 2
    if args.task != "detect" and args.format != "yolo":
        print(f"labelbot export: --task {args.task} is for --format yolo only", file=sys.stderr)
        return 2
    try:
        spec, previous = split_options(args)
    except DatasetError as exc:
        print(f"labelbot export: {exc}", file=sys.stderr)
        return 2
    options = ExportOptions(min_visibility=args.min_visibility, link=args.link, progress=not args.quiet,
                            task=args.task, split=spec, previous=previous, card=args.card)
    robot_map = None
    if args.robot_map is not None:
        robot, _, map_id = args.robot_map.partition("/")
        if not robot or not map_id or "/" in map_id:
            print(f"labelbot export: --map must be ROBOT/MAP, got {args.robot_map!r}", file=sys.stderr)
            return 2
        robot_map = (robot, map_id)
    try:
        summary = export_session(args.session, args.format, args.out, options, force=args.force,
                                 sessions=tuple(args.sessions), robot_map=robot_map)
    except DatasetError as exc:
        print(f"labelbot export: {exc}", file=sys.stderr)
        return 2
    for note in summary.notes:           # an empty split says so even with --quiet
        print(f"labelbot export: {note}", file=sys.stderr)
    if not args.quiet:
        print(summary.describe(), file=sys.stderr)
    return 0
