"""The `labelbot` command line: a thin dispatcher over `labelbot.service.commands`.

Each command module is imported only when its command runs, so `labelbot --help`
stays fast and a command's heavy imports (mediapipe, open3d) cost nothing elsewhere.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pathlib
import subprocess
import sys
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as dist_version
from typing import Protocol, cast

# name -> (module under labelbot.service.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "run the whole product in a simulated robot world and report label accuracy"),
    "run": ("run", "run the labeling service on the robot (drivers, dialog, dataset) over zenoh"),
    "ctl": ("ctl", "control a running service: status, cancel, abort, scan, label, resume, shutdown"),
    "screen": ("screen", "serve the robot's screen (a web page: camera, prompt, progress, buttons)"),
    "driver": ("driver", "run one driver (camera, hands or speech) as its own process"),
    "fit": ("fit", "fit the 3D box to six feature points and run the orientation check"),
    "propose": ("propose", "propose the box of the object under one touched pixel of an RGB-D frame"),
    "inspect": ("inspect", "detect hands and gestures in images (check a camera set-up)"),
    "export": ("export", "export a session (or every session of a dataset root) to YOLO, COCO, KITTI, Objectron, "
                         "MCAP (Foxglove) or PLY scene clouds, split without leaks"),
    "dataset": ("dataset", "the dataset card of a session or dataset root: what is in it, in numbers and figures"),
    "objects": ("objects", "list the objects the robot knows in its map; remove or rename one"),
    "repair": ("repair", "tidy a session a crash left behind: remove temp leftovers, adopt complete views"),
    "relabel": ("relabel", "relabel a session from a corrected SLAM trajectory (or undo the last relabel)"),
    "replay": ("replay", "run the service offline on a recorded session (rosbag2, MCAP) and write a new dataset"),
}


# one example per command (a command module may give its own EXAMPLE)
EXAMPLES: dict[str, str] = {
    "demo": "example:\n  labelbot demo --scene tiny --out demo-out/run1 --robot sim1",
    "driver": "example:\n  labelbot driver camera --config deploy/examples/replay.toml\n\n"
              "SLAM poses and the base come from the robot through zenoh-bridge-ros2dds, not from a labelbot "
              "driver:\nmap their topics in the config's [keys] (slam_pose, base_odom, base_goal).",
    "fit": "POINTS.json maps each of P0, P1, P2, P3, Aux1, Aux2 to one point [x, y, z] or to a list of\n"
           "samples [[x, y, z], ...] (camera optical frame: x right, y down, z forward; metres), e.g.\n"
           '  {"P0": [0.1, 0.2, 1.0], "P1": [0.1, 0.0, 1.0], "P2": [0.4, 0.0, 1.0], "P3": [0.4, 0.0, 1.2],\n'
           '   "Aux1": [0.2, 0.0, 1.0], "Aux2": [0.3, 0.0, 1.0]}\n\n'
           "example:\n  labelbot fit points.json --json\n\n"
           "exit codes: 0 accepted, 1 rejected by the orientation check, 2 bad input",
    "inspect": "example:\n  labelbot inspect photo.jpg --draw annotated/",
    "export": "examples:\n  labelbot export ~/labelbot-data --format yolo --out yolo/ --split 0.8,0.2 --split-by session\n"
              "  labelbot export ~/labelbot-data --format coco --out coco2/ --split-from yolo/sessions.json\n"
              "  labelbot export ~/labelbot-data/<session> --format kitti --out kitti/ --split-by viewpoint\n\n"
              "exit codes: 0 exported (an empty split is said in one line), 2 bad input",
    "screen": "example:\n  labelbot screen --robot robot   # then open http://127.0.0.1:8470/ on the robot's screen\n\n"
              "It listens on loopback only unless [screen] remote_access, tls_cert/tls_key and a token are set "
              "(docs/screen.md).",
}


class Command(Protocol):
    """What each module of labelbot.service.commands offers (an ``EXAMPLE`` string too, if it likes)."""

    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the examples' line breaks and shows every default that the help text does not already."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default in (None, False, argparse.SUPPRESS, "", [], ()) or not action.option_strings
                or isinstance(action, argparse._HelpAction)):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else default
        return f"{text} (default: {shown})"


def version() -> str:
    """The distribution's version, and the commit it was installed from when it was a git checkout:
    the checkout itself (an editable install), else the ``commit.txt`` setup.sh writes into a plain
    install built from a checkout."""
    try:
        text = dist_version("labelbot")
    except PackageNotFoundError:
        text = "unknown"
    commit = _commit()
    return f"{text} (commit {commit})" if commit else text


def _commit(here: pathlib.Path | None = None) -> str | None:
    """The commit of the checkout above ``here`` (this package's folder), else of its ``commit.txt``."""
    here = pathlib.Path(__file__).resolve().parent if here is None else here
    if (here.parent / ".git").exists():
        try:
            head = subprocess.run(["git", "-C", str(here.parent), "rev-parse", "--short=10", "HEAD"],
                                  capture_output=True, text=True, timeout=5)
            dirty = subprocess.run(["git", "-C", str(here.parent), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=5)
        except (OSError, subprocess.SubprocessError):
            return None
        if head.returncode == 0 and head.stdout.strip():
            return head.stdout.strip() + (", modified" if dirty.returncode == 0 and dirty.stdout.strip() else "")
    stamp = here / "commit.txt"
    return stamp.read_text(encoding="utf-8").strip() or None if stamp.is_file() else None


class _VersionAction(argparse.Action):
    """``--version``: the version (and commit) worked out only when asked."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kwargs: object) -> None:
        super().__init__(option_strings, dest=dest, nargs=0, help="print the version (and commit) and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: object,
                 option_string: str | None = None) -> None:
        print(f"labelbot {version()}")
        parser.exit()


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="labelbot", formatter_class=HelpFormatter,
        description="Teach a mobile robot the objects of its world by pointing and speaking.",
        epilog="example:\n  labelbot run --config deploy/examples/replay.toml\n\n"
               "`labelbot COMMAND --help` shows each command's options, defaults and an example.")
    parser.add_argument("--version", action=_VersionAction)
    return parser


def _add_command(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str) -> argparse.ArgumentParser:
    module, help_text = COMMANDS[name]
    mod = _load(module)
    p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=HelpFormatter,
                       epilog=getattr(mod, "EXAMPLE", None) or EXAMPLES.get(name))
    p.set_defaults(_module=module)
    mod.add_arguments(p)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = _top_parser()
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        _add_command(sub, name)
    return parser


def _load(module: str) -> Command:
    # a module found by its name (tests/test_cli_help.py runs every command's --help)
    return cast(Command, importlib.import_module(f"labelbot.service.commands.{module}"))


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
    full = _top_parser()
    sub = full.add_subparsers(dest="command")
    _add_command(sub, known.command)
    args = full.parse_args(argv)
    try:
        code = int(_load(module).run(args) or 0)
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `labelbot fit --json | head`: the reader left; no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    raise SystemExit(main())
