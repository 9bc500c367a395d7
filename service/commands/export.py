"""`labelbot export SESSION|DATASET_ROOT --format yolo|coco|kitti|objectron|mcap|ply --out DIR [--session ID ...]`."""
from __future__ import annotations

import argparse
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
    parser.add_argument("--force", action="store_true", help="write into a non-empty output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")


def run(args: argparse.Namespace) -> int:
    from labelbot.service.dataset.atomic import DatasetError
    from labelbot.service.dataset.export import ExportOptions, export_session

    if not 0.0 <= args.min_visibility <= 1.0:
        print(f"labelbot export: --min-visibility must be within 0..1, got {args.min_visibility}", file=sys.stderr)
        return 2
    if args.task != "detect" and args.format != "yolo":
        print(f"labelbot export: --task {args.task} is for --format yolo only", file=sys.stderr)
        return 2
    options = ExportOptions(min_visibility=args.min_visibility, link=args.link, progress=not args.quiet,
                            task=args.task)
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
    if not args.quiet:
        print(summary.describe(), file=sys.stderr)
    return 0
