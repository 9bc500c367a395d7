"""`labelbot dataset ROOT|SESSION [--out DIR] [--json]`: the dataset card (docs/dataset.md, "The dataset card").

Reads a dataset root (every session of one robot and map, as `labelbot export` merges them) or one
session folder and writes DATASET_CARD.md, card.json and card/*.png into DIR (default: ROOT/card,
or card-<session> beside a session folder). Exit codes: 0 written, 2 bad input.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

EXAMPLE = """examples:
  labelbot dataset ~/labelbot-data
  labelbot dataset ~/labelbot-data/20261214T031500Z-mug --out mug-card/ --json

exit codes: 0 written, 2 bad input (not a session or root, several robots or maps without --map)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", metavar="ROOT|SESSION", help="a dataset root or one session folder")
    parser.add_argument("--out", metavar="DIR", help="where the card goes (default: ROOT/card or card-<session>)")
    parser.add_argument("--map", dest="robot_map", metavar="ROBOT/MAP",
                        help="with a root holding several robots or maps: the one to describe")
    parser.add_argument("--session", dest="sessions", action="append", default=[], metavar="ID",
                        help="with a root: only this session (repeatable)")
    parser.add_argument("--min-visibility", type=float, default=0.0,
                        help="count an object in a view only from this visibility on, 0..1 (default 0: every label)")
    parser.add_argument("--json", action="store_true", help="print the card's numbers as JSON (no progress bar)")


def _fail(text: str) -> int:
    print(f"labelbot dataset: {text}", file=sys.stderr)
    return 2


def _default_out(path: pathlib.Path, is_session: bool) -> pathlib.Path:
    return path.parent / f"card-{path.name}" if is_session else path / "card"


def run(args: argparse.Namespace) -> int:
    from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
        DatasetError,
    )
    from labelbot.service.dataset.card import (  # lazy: start-up cost (the command's parser and --help need none of it)
        CARD_FILE,
        write_card,
    )
    from labelbot.service.dataset.export.root import (  # lazy: start-up cost (the command's parser and --help need none of it)
        is_session,
        merge_root,
    )
    from labelbot.service.dataset.session import (  # lazy: start-up cost (the command's parser and --help need none of it)
        load_session,
    )

    path = pathlib.Path(args.path)
    if not 0.0 <= args.min_visibility <= 1.0:
        return _fail(f"--min-visibility must be within 0..1, got {args.min_visibility}")
    robot_map = None
    if args.robot_map is not None:
        robot, _, map_id = args.robot_map.partition("/")
        if not robot or not map_id:
            return _fail(f"--map must be ROBOT/MAP, got {args.robot_map!r}")
        robot_map = (robot, map_id)
    single = is_session(path)
    try:
        if single and (args.sessions or robot_map):
            return _fail(f"{path} is one session: --session and --map choose sessions of a dataset root")
        session = load_session(path) if single else merge_root(path, tuple(args.sessions), robot_map)
        out = pathlib.Path(args.out) if args.out else _default_out(path, single)
        card = write_card(session, out, title=f"labelbot dataset {path.name}", min_visibility=args.min_visibility,
                          show_progress=not args.json)
    except DatasetError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"could not write the card: {exc.strerror or exc}")
    if args.json:
        print(json.dumps(card.to_json(), indent=1))
    else:
        print(f"{out / CARD_FILE}: {card.views} views, {card.instances} labeled instances of {len(card.objects)} "
              f"objects in {len(card.sessions)} sessions; figures in {out / 'figures'}", file=sys.stderr)
    return 0
