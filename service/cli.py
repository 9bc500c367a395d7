"""The `labelbot` command line: a thin dispatcher over `labelbot.service.commands`.

Each command module is imported only when its command runs, so `labelbot --help`
stays fast and a command's heavy imports (mediapipe, open3d) cost nothing elsewhere.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module under labelbot.service.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "run the whole product in a simulated robot world and report label accuracy"),
    "run": ("run", "run the labeling service on the robot (drivers, dialog, dataset) over zenoh"),
    "ctl": ("ctl", "control a running service: status, cancel, abort, scan, label, shutdown"),
    "screen": ("screen", "serve the robot's screen (a web page: camera, prompt, progress, buttons)"),
    "driver": ("driver", "run one driver (camera, hands, speech, slam, base) as its own process"),
    "fit": ("fit", "fit the 3D box to six feature points and run the orientation check"),
    "inspect": ("inspect", "detect hands and gestures in images (check a camera set-up)"),
    "export": ("export", "export a labeling session to YOLO, COCO, KITTI or Objectron"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="labelbot",
        description="Teach a mobile robot the objects of its world by pointing and speaking.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        _load(module).add_arguments(p)
    return parser


def _load(module: str):
    return importlib.import_module(f"labelbot.service.commands.{module}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # Only the chosen command's module is imported before parsing.
    parser = argparse.ArgumentParser(prog="labelbot", add_help=False)
    parser.add_argument("command", nargs="?")
    known, _ = parser.parse_known_args(argv[:1])
    if known.command not in COMMANDS:
        build_parser().parse_args(argv)  # prints help or the error, exits
        build_parser().print_help()
        return 2
    module = COMMANDS[known.command][0]
    full = argparse.ArgumentParser(prog="labelbot")
    sub = full.add_subparsers(dest="command")
    p = sub.add_parser(known.command, description=COMMANDS[known.command][1])
    _load(module).add_arguments(p)
    args = full.parse_args(argv)
    try:
        return int(_load(module).run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
