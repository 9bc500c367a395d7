"""`labelbot repair SESSION [--json]` — tidy a session that a crash or a kill left behind.

Removes the temporary files and folders of writes that never completed (in the session, its views,
its objects and its revisions), rolls back a relabel that a kill or a full disk stopped half way (its
revision is undone, so the labels are the previous ones again), and adds complete view folders that
were written but not yet indexed (the process died between the two steps). A view enters the index
only when complete, so nothing half-written is ever adopted. Exit 0 when the
session is consistent (repaired or already fine), 1 when it cannot be repaired now (not a session,
open in a running service), 2 on bad usage.

Example: ``labelbot repair ~/labelbot-data/20261214T101500Z-mug``
"""
from __future__ import annotations

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = "example: labelbot repair ~/labelbot-data/20261214T101500Z-mug"
    parser.add_argument("session", help="session folder (the one holding dataset.json)")
    parser.add_argument("--json", action="store_true", help="print what was done as JSON")


def run(args: argparse.Namespace) -> int:
    from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
        DatasetError,
    )
    from labelbot.service.dataset.session import (  # lazy: start-up cost (the command's parser and --help need none of it)
        repair_session,
    )

    try:
        repair = repair_session(args.session)
    except DatasetError as exc:
        if args.json:
            print(json.dumps({"ok": False, "error": str(exc)}))
        print(f"labelbot repair: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps({"ok": True, **repair.to_json()}))
        return 0
    if not repair.changed and not repair.damaged:
        print(f"{args.session}: nothing to repair")
        return 0
    if repair.rolled_back is not None:
        print(f"rolled back revision {repair.rolled_back}: a relabel stopped half way (the labels before it are back)")
    for path, size in repair.removed:
        print(f"removed {path} ({size / 1e6:.1f} MB, an interrupted write)")
    for view_id in repair.adopted:
        print(f"adopted view {view_id} (complete, was not in the index)")
    for view_id, why in repair.damaged:
        print(f"left view {view_id} out: complete but unreadable ({why})")
    total = sum(size for _, size in repair.removed)
    print(f"{args.session}: removed {len(repair.removed)} leftovers ({total / 1e6:.1f} MB), "
          f"adopted {len(repair.adopted)} views")
    return 0
