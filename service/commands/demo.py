"""`labelbot demo [--scene NAME|FILE] [--seed N] [--out DIR]` — the whole product in a simulated world.

Runs the real service, dialog, zenoh sessions and dataset writer against a simulated robot (RGB-D
rendering, a person who speaks and points, a base and a SLAM with the paper's error), then
compares the labels with the simulation's ground truth and writes a report and a contact sheet.
"""
from __future__ import annotations

import argparse
import pathlib
import shutil
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:   # imported when a screen starts
    from labelbot.service.screen.launch import ScreenProcess

# what a demo run writes into --out (a folder holding any of these is a previous run)
PREVIOUS_RUN = ("report.txt", "report.json", "contact_sheet.jpg", "sim_truth.json")
EXAMPLE = """example:
  labelbot demo --scene tiny --out demo-out/run1 --robot sim1

exit codes: 0 done, every view saved; 1 the demo failed (e.g. the disk is full at the start: no dataset);
  2 usage (e.g. --out holds a previous run); 3 the session lost views (a save failed, e.g. the disk
  filled up): the report covers the views saved and the last line says 'lost N of M views'"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default="paper_workspace",
                        help="a built-in scene name (see --list-scenes) or a scene TOML file")
    parser.add_argument("--seed", type=int, default=0, help="random seed (a run is deterministic for a seed)")
    parser.add_argument("--out", default="demo-out", help="output folder (dataset, sim_truth.json, report); "
                        "one that holds a previous run is refused unless --force (default: demo-out)")
    parser.add_argument("--force", action="store_true", help="write into an --out folder that holds a previous run")
    parser.add_argument("--method", default="default", choices=["default", "paper"], help="box fitting method")
    parser.add_argument("--teach", default="touch", choices=["touch", "corners"],
                        help="how the person teaches: one touch and a thumb up ([dialog] teach = \"touch\") or the "
                             "paper's six corners")
    parser.add_argument("--target", help="the object to label (overrides the scene's [person] target)")
    parser.add_argument("--list-scenes", action="store_true", help="print the built-in scenes and exit")
    parser.add_argument("--robot", help="robot name on the bus (default: demo-<pid>, a name `labelbot run` never "
                        "has; `labelbot ctl status` finds the demo when it is the only service here)")
    parser.add_argument("--quiet", action="store_true", help="print only the report")
    parser.add_argument("--screen", nargs="?", type=int, const=8470, metavar="PORT",
                        help="also start the robot's screen (`labelbot screen`) and print its address "
                             "(default port 8470)")
    parser.add_argument("--ros2", action="store_true",
                        help="the service also joins the ROS 2 graph as rmw_zenoh does (docs/ros2.md)")
    parser.add_argument("--foxglove", nargs="?", type=int, const=8765, metavar="PORT",
                        help="also serve a live Foxglove WebSocket on 127.0.0.1 (default port 8765; docs/foxglove.md)")
    parser.add_argument("--record", action="store_true",
                        help="also record the session as a rosbag2 (MCAP) in OUT/recording, for `labelbot replay` "
                             "(docs/record.md)")
    parser.add_argument("--plan", choices=("coverage", "circle", "list"), default="coverage",
                        help="the scan's stops ([scan] plan): coverage (the next-best view on the floor grid, the "
                             "default), circle, or list (the scene's own stops); docs/scan-plan.md")
    parser.add_argument("--no-map", action="store_true",
                        help="the simulated robot publishes no map of its room: the scan plans on what the camera "
                             "sees")
    parser.add_argument("--capture", choices=("halts", "continuous"), default=None,
                        help="views at the halts only (the default, as [scan] capture) or also while driving "
                             "slowly between them (docs/benchmarks.md, continuous capture)")


def _extra_config(args: argparse.Namespace, out: pathlib.Path, overwrite: bool) -> dict[str, Any]:
    """The service's config sections the flags add (ROS 2, recording, capture, Foxglove)."""
    extra: dict[str, Any] = {}
    if args.ros2:
        extra["ros2"] = {"enabled": True}
    if args.record:
        bag = out / "recording"
        if bag.exists() and overwrite and args.force:
            shutil.rmtree(bag)      # part of the previous run --force overwrites
        extra["record"] = {"enabled": True, "path": str(bag)}
    if args.capture is not None:
        extra["scan"] = {"capture": args.capture}
    if args.foxglove is not None:
        extra["foxglove"] = {"enabled": True, "port": args.foxglove}
        print(f"labelbot demo: Foxglove at ws://127.0.0.1:{args.foxglove}", flush=True)
    return extra


def run(args: argparse.Namespace) -> int:
    from labelbot.service.adapters.logs import (  # lazy: start-up cost (the command's parser and --help need none of it)
        setup_logging,
    )

    setup_logging("warning")
    if args.list_scenes:
        from labelbot.service.demo.run import (  # lazy: start-up cost (the command's parser and --help need none of it)
            describe_scenes,
        )
        for line in describe_scenes():
            print(line)
        return 0
    from labelbot.service.demo.run import (  # lazy: start-up cost (the command's parser and --help need none of it)
        DemoError,
        SceneError,
        run_demo,
    )

    out = pathlib.Path(args.out).expanduser()
    previous = [name for name in PREVIOUS_RUN if (out / name).exists()]
    if previous and not args.force:
        print(f"labelbot demo: {out} already holds a demo run ({', '.join(previous)}); "
              "choose another --out or add --force to overwrite it", file=sys.stderr)
        return 2

    from labelbot.wire.instances import demo_robot_name  # lazy: start-up cost (the command's parser and --help need none of it)

    robot = args.robot or demo_robot_name()
    overrides = {"person": {"target": args.target}} if args.target else None
    say = (lambda text: None) if args.quiet else (lambda text: print(text, flush=True))
    screens: list[ScreenProcess] = []

    def start_screen(endpoints: tuple[str, ...]) -> None:
        from labelbot.service.screen.launch import (  # lazy: start-up cost (the command's parser and --help need none of it)
            ScreenProcess,
        )
        screens.append(ScreenProcess(robot, endpoints, args.screen, mute=False).start())
        print(f"labelbot demo: the robot's screen is at {screens[0].url}", flush=True)

    extra = _extra_config(args, out, bool(previous))
    try:
        result = run_demo(args.scene, seed=args.seed, out_dir=args.out, method=args.method,
                          overrides=overrides, robot=robot, progress=say,
                          on_ready=start_screen if args.screen is not None else None, config=extra or None,
                          teach=args.teach, plan=args.plan, publish_map=not args.no_map)
    except (SceneError, DemoError, OSError, ValueError, RuntimeError) as exc:
        for name in PREVIOUS_RUN:   # no partial output: the report files this run began go again
            if name not in previous:
                (out / name).unlink(missing_ok=True)
        print(f"labelbot demo: {exc}", file=sys.stderr)
        return 1
    finally:
        for s in screens:
            s.stop()
    print()
    print(result.text, end="")
    print(f"\n{result.views} views in {result.session_dir}")
    for line in where_it_is(result, robot, screens[0].url if screens else None):
        print(line)
    print(f"done in {result.wall_s:.1f} s wall clock for {result.sim_s:.1f} s of simulated time")
    if result.recording is not None:
        r = result.recording
        print(f"recorded {r['written']} messages, {r['bytes'] / 1e6:.1f} MB "
              f"({r['bytes'] / 1e6 / max(result.sim_s / 60, 1e-9):.1f} MB per simulated minute; {r['thinned']} frames "
              f"thinned, {r['dropped']} dropped) in {r['path']}")
    if result.views_lost:
        total = result.views + result.views_lost
        print(f"labelbot demo: the session lost {result.views_lost} of {total} views ({result.lost_reason})",
              file=sys.stderr)
        return 3
    return 0


def where_it_is(result: Any, robot: str, screen_url: str | None) -> list[str]:
    """Where the labels, the report, the object map and the screen are, with the commands to look."""
    from labelbot.service.dataset.objects_map import (  # lazy: start-up cost (the command's parser and --help need none of it)
        map_path,
    )

    session, out = result.session_dir, result.out_dir
    objects = map_path(out, robot, "default")
    lines = [f"  labels:   {session}/views/<id>/labels.json, the labeled image beside it (preview.jpg); "
             f"`labelbot export {session} --format coco --out coco/` for training",
             f"  report:   {out / 'report.txt'} (report.json), contact sheet {out / 'contact_sheet.jpg'}"]
    if objects.exists():
        lines.append(f"  objects:  `labelbot objects --root {out} --robot {robot}` (the robot's object map, {objects})")
    lines.append(f"  screen:   {screen_url} (served while the demo ran)" if screen_url else
                 "  screen:   `labelbot demo --screen` shows the robot's screen at http://127.0.0.1:8470/")
    return lines
