"""`labelbot export SESSION --format yolo|coco|kitti|objectron|mcap --out DIR`."""
from __future__ import annotations

import argparse
import sys

FORMATS = ("yolo", "coco", "kitti", "objectron", "mcap", "ply")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", help="session folder (the one holding dataset.json)")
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
    try:
        summary = export_session(args.session, args.format, args.out, options, force=args.force)
    except DatasetError as exc:
        print(f"labelbot export: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(f"exported {summary.images} images, {summary.annotations} objects as {summary.format} "
              f"to {summary.out_dir}", file=sys.stderr)
    return 0
