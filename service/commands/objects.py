"""`labelbot objects [--json]`, `labelbot objects remove ID`, `labelbot objects rename ID NAME`,
`labelbot objects complete`.

The object map of one robot in one SLAM map (``objects-<robot>-<map>.json`` under the dataset
root). A running service may hold the same map: each edit is read-modify-write under the map's lock,
and the service reads the file again before it uses it, so neither loses the other's change.
Exit codes: 0 done, 1 no object with that id, 2 bad input (config, bad text, a damaged map).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

EXAMPLE = """example:
  labelbot objects --config /etc/labelbot/labelbot.toml
  labelbot objects rename storage_box "blue storage box" --owner park
  labelbot objects remove storage_box
  labelbot objects complete --root ~/labelbot-data   # label objects taught later in the earlier views

exit codes: 0 done, 1 no object with that id, 2 bad input (config or an unreadable map file)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="labelbot TOML config ([robot] name, [dataset] root and map)")
    parser.add_argument("--robot", help="robot name (overrides [robot] name)")
    parser.add_argument("--root", help="dataset root (overrides [dataset] root)")
    parser.add_argument("--map", dest="map_id", help="SLAM map id (overrides [dataset] map)")
    parser.add_argument("--json", action="store_true", help="print the map as JSON")
    parser.add_argument("action", nargs="?", choices=("list", "remove", "rename", "complete"), default="list",
                        help="list (default), remove ID, rename ID NAME, or complete (carry the map into every "
                             "session's labels now, as a running service does in the background)")
    parser.add_argument("object_id", nargs="?", metavar="ID", help="the object's id (remove, rename)")
    parser.add_argument("name", nargs="?", metavar="NAME", help="the new name (rename)")
    parser.add_argument("--owner", help="rename: the new owner")
    parser.add_argument("--place", help="rename: the new place")


def _fail(text: str, code: int = 2) -> int:
    print(f"labelbot objects: {text}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    from labelbot.service.config.loader import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ConfigError,
        load_config,
    )
    from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
        DatasetError,
    )
    from labelbot.service.dataset.objects_map import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ObjectMap,
    )

    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        return _fail(str(exc))
    robot = args.robot or cfg.robot.name
    root = args.root or str(cfg.dataset.root_path)
    map_id = args.map_id or cfg.dataset.map
    try:
        objects = ObjectMap.open(root, robot, map_id)
    except DatasetError as exc:
        return _fail(f"the object map is damaged: {exc} (nothing changed; fix the file, or the service keeps "
                     "it aside at its next start)")
    if args.action in ("remove", "rename") and not args.object_id:
        return _fail(f"{args.action} needs an object ID")
    if args.action == "rename" and args.name is None and args.owner is None and args.place is None:
        return _fail("rename needs a NAME, --owner or --place")
    try:
        if args.action == "remove":
            gone = objects.remove(args.object_id)
            print(f"removed {gone.id} ({gone.name})", file=sys.stderr)
        elif args.action == "rename":
            obj = objects.rename(args.object_id, args.name, args.owner, args.place)
            print(f"{obj.id} is now '{obj.name}' / {obj.owner or '-'} / {obj.place or '-'}", file=sys.stderr)
    except KeyError as exc:
        return _fail(str(exc.args[0]), 1)
    except (ValueError, DatasetError) as exc:
        return _fail(str(exc))
    if args.action != "list":     # remove, rename, complete: the labels follow the map
        return _carry_into_labels(root, robot, map_id, not args.json)
    if args.json:
        print(json.dumps(objects.to_json(), indent=1))
        return 0
    print(f"{objects.path} ({len(objects)} object{'' if len(objects) == 1 else 's'}, robot {objects.robot}, map {objects.map_id})")
    if not len(objects) and not args.root:
        for hint in _demo_maps():
            print(f"labelbot objects: a demo's map is here: labelbot objects --root {hint[0]} --robot {hint[1]}",
                  file=sys.stderr)
    for o in objects:
        d = o.dimensions_m
        x, y, z = o.T_world_object[:3, 3]
        boxes = [h for h in o.history if h.get("what") == "box"]
        since = f"  (box of its labels: {boxes[-1].get('reason', '')})" if boxes else ""
        print(f"  {o.id:<24} {o.name!r:<26} {o.owner or '-':<10} {o.place or '-':<14} "
              f"{d[0]:.3f} x {d[1]:.3f} x {d[2]:.3f} m at ({x:.3f}, {y:.3f}, {z:.3f})  {o.taught_at} {o.session}{since}")
    return 0


def _carry_into_labels(root: str, robot: str, map_id: str, show: bool) -> int:
    """The edit carried into every session's labels (dataset.complete; a running service would do
    it too, in the background): one revision per session it changes."""

    from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
        DatasetError,
    )
    from labelbot.service.dataset.complete import (  # lazy: start-up cost (the command's parser and --help need none of it)
        complete_root,
    )
    try:
        done, left = complete_root(pathlib.Path(root), robot, map_id, show_progress=show)
    except DatasetError as exc:
        return _fail(f"the map is changed, the labels not yet: {exc}")
    for c in done:
        print(f"  {c.session}: revision {c.revision} ({c.changes})", file=sys.stderr)
    for line in left:
        print(f"  left for the service to carry into the labels: {line}", file=sys.stderr)
    return 0


def _demo_maps(folder: str = "demo-out") -> list[tuple[str, str]]:
    """(root, robot) of the object maps `labelbot demo` wrote under ``folder`` here (at most 3 deep)."""
    found = []
    base = pathlib.Path(folder)
    for pattern in ("objects-*.json", "*/objects-*.json", "*/*/objects-*.json"):
        for path in sorted(base.glob(pattern)):
            try:
                robot = json.loads(path.read_text(encoding="utf-8"))["robot"]
            except (OSError, ValueError, KeyError, TypeError):
                continue
            found.append((str(path.parent), str(robot)))
    return found[:5]
