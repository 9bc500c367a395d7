"""`labelbot run --config FILE` — the labeling service on the robot (what systemd starts).

Loads and validates the config, opens the zenoh session (loopback only unless the config opts in to
remote access), starts the configured drivers and the dialog, serves `labelbot ctl`, and runs until
SIGTERM/SIGINT or a remote `shutdown`. On SIGTERM the view being written completes first.

Exit codes: 0 stopped cleanly (or ``--check-config`` passed), 1 a driver or the bus failed at run time,
2 a configuration error (one line naming the key).
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
import threading
from types import FrameType
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # imported where they are used (start-up cost of `labelbot run --help`)
    from labelbot.service.config.sections import Config
    from labelbot.wire.bus import Bus

EXAMPLE = """example:
  labelbot run --config deploy/examples/replay.toml     # no hardware: replayed frames, typed speech
  labelbot run --config /etc/labelbot/labelbot.toml --check-config

exit codes: 0 stopped cleanly / config valid, 1 a driver or zenoh failed, 2 configuration error"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="labelbot TOML config (default: the built-in defaults, "
                        "every key listed in service/config/default_config.toml)")
    parser.add_argument("--robot", help="robot name (overrides [robot] name; default 'robot')")
    parser.add_argument("--check-config", action="store_true",
                        help="validate the config and what its drivers need (options, extras, hand model, "
                        "PortAudio) without opening a device, then exit 0, or 2 with the problem")
    parser.add_argument("--ros2", action="store_true",
                        help="also join the ROS 2 graph as rmw_zenoh does (as [ros2] enabled = true; docs/ros2.md)")
    parser.add_argument("--foxglove", action="store_true",
                        help="also serve a live Foxglove WebSocket (as [foxglove] enabled = true; docs/foxglove.md)")
    parser.add_argument("--record", action="store_true",
                        help="also record the session as a rosbag2 (MCAP) for `labelbot replay` (as [record] "
                        "enabled = true; docs/record.md)")
    parser.add_argument("--waiting-every", type=float, default=10.0, metavar="S",
                        help="repeat the 'waiting for ...' line every S seconds while nothing changes (default: 10)")
    parser.add_argument("--log-level", default="info", type=str.lower,
                        choices=["debug", "info", "warning", "error"],
                        help="log level (default: info; debug also shows the INFO of MediaPipe, "
                        "LiteRT and the state machine library)")


def run(args: argparse.Namespace) -> int:
    # the command's imports are here, not at the top: `labelbot run --help` needs none of them (start-up cost)

    from labelbot.drivers.interfaces import DriverError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.adapters.logs import (  # lazy: start-up cost (the command's parser and --help need none of it)
        setup_logging,
    )
    from labelbot.service.config.loader import ConfigError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.wire.bus import Bus, BusError  # lazy: start-up cost (the command's parser and --help need none of it)

    setup_logging(args.log_level)
    log = logging.getLogger("labelbot.run")
    try:
        cfg = _config(args)
    except ConfigError as exc:
        print(f"labelbot run: {exc}", file=sys.stderr)
        return 2
    if args.check_config:
        print(f"labelbot run: config OK ({cfg.source or 'built-in defaults'}): camera {cfg.camera.driver}, "
              f"hands {cfg.hands.driver}, speech {cfg.speech.driver}, slam {cfg.slam.driver}, base {cfg.base.driver}; "
              f"datasets in {cfg.dataset.root_path}")
        return 0
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        log.info("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        with Bus(cfg) as bus:
            bus.advertise()
            return _serve(cfg, bus, stop, args.waiting_every)
    except (BusError, ValueError, DriverError) as exc:
        print(f"labelbot run: {exc}", file=sys.stderr)
        return 1


def _config(args: argparse.Namespace) -> Config:
    """The config file with the command line's overrides, checked (ConfigError names the key)."""

    from labelbot.service.adapters.driver_factory import (  # lazy: start-up cost (the command's parser and --help need none of it)
        check_config,
    )
    from labelbot.service.config.loader import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ConfigError,
        load_config,
    )
    from labelbot.wire.instances import is_demo_robot_name  # lazy: start-up cost (the command's parser and --help need none of it)

    cfg = load_config(args.config)
    if args.robot:
        cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=args.robot))
    if args.ros2:
        cfg = dataclasses.replace(cfg, ros2=dataclasses.replace(cfg.ros2, enabled=True))
    if args.foxglove:
        cfg = dataclasses.replace(cfg, foxglove=dataclasses.replace(cfg.foxglove, enabled=True))
    if args.record:
        cfg = dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, enabled=True))
    check_config(cfg)
    if is_demo_robot_name(cfg.robot.name):
        raise ConfigError(f"[robot] name: {cfg.robot.name!r} has the form of labelbot demo's robot names "
                          "(demo-<pid>); choose another, so that ctl never mistakes a demo for this robot")
    return cfg


def _serve(cfg: Config, bus: Bus, stop: threading.Event, waiting_every_s: float) -> int:
    """Builds the drivers, starts the service on ``bus`` and runs it until ``stop``; the exit code."""

    from labelbot.drivers.interfaces import DriverError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.adapters import systemd  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.adapters.driver_factory import (  # lazy: start-up cost (the command's parser and --help need none of it)
        build_drivers,
    )
    from labelbot.service.adapters.node import ServiceNode  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.adapters.recorder import (  # lazy: start-up cost (the command's parser and --help need none of it)
        RecordError,
    )
    from labelbot.service.adapters.waiting import (  # lazy: start-up cost (the command's parser and --help need none of it)
        WaitingReporter,
    )
    from labelbot.service.config.loader import ConfigError  # lazy: start-up cost (the command's parser and --help need none of it)

    try:
        drivers = build_drivers(cfg, bus)
    except ConfigError as exc:
        print(f"labelbot run: {exc}", file=sys.stderr)
        return 2
    node = ServiceNode(cfg, bus, drivers)
    try:
        node.start()
    except DriverError as exc:
        print(f"labelbot run: a driver could not start: {exc}", file=sys.stderr)
        node.stop()
        return 1
    except RecordError as exc:
        print(f"labelbot run: {exc}", file=sys.stderr)
        node.stop()
        return 2
    logging.getLogger("labelbot.run").info("labelbot service for robot %r listening on %s; datasets in %s (instance %s)",
                                           cfg.robot.name, ", ".join(bus.endpoints), cfg.dataset.root_path,
                                           bus.identity().instance)
    systemd.notify("READY=1", f"STATUS=listening on {', '.join(bus.endpoints)}")

    def status(text: str) -> None:
        systemd.notify(f"STATUS={text}")

    reporter = WaitingReporter(node.service.status, cfg.key_map(), repeat_s=waiting_every_s, on_change=status).start()
    beat = systemd.watchdog_interval_s()
    while not stop.is_set() and not node.wait(beat or 1.0):
        if beat:
            systemd.notify("WATCHDOG=1")
    reporter.stop()
    systemd.notify("STOPPING=1")
    node.stop()
    return 0
