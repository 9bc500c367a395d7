"""`labelbot run --config FILE` — the labeling service on the robot (what systemd starts).

Loads and validates the config, opens the zenoh session (loopback only unless the config opts in to
remote access), starts the configured drivers and the dialog, serves `labelbot ctl`, and runs until
SIGTERM/SIGINT or a remote `shutdown`. On SIGTERM the view being written completes first.
"""
from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="labelbot TOML config (default: built-in defaults; "
                        "see service/default_config.toml)")
    parser.add_argument("--robot", help="robot name (overrides [robot] name)")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import logging
    import signal
    import threading

    from labelbot.drivers.interfaces import DriverError
    from labelbot.service.runtime import systemd
    from labelbot.service.runtime.config import ConfigError, load_config
    from labelbot.service.runtime.drivers import build_drivers
    from labelbot.service.runtime.node import ServiceNode
    from labelbot.wire.bus import Bus, BusError

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    log = logging.getLogger("labelbot.run")
    try:
        cfg = load_config(args.config)
        if args.robot:
            cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=args.robot))
    except ConfigError as exc:
        print(f"labelbot run: {exc}", file=sys.stderr)
        return 2

    stop = threading.Event()

    def on_signal(signum, _frame) -> None:
        log.info("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        with Bus(cfg) as bus:
            bus.advertise()
            drivers = build_drivers(cfg, bus)
            node = ServiceNode(cfg, bus, drivers)
            try:
                node.start()
            except DriverError as exc:
                print(f"labelbot run: a driver could not start: {exc}", file=sys.stderr)
                node.stop()
                return 1
            log.info("labelbot service for robot %r listening on %s; datasets in %s", cfg.robot.name,
                     ", ".join(bus.endpoints), cfg.dataset.root_path)
            systemd.notify("READY=1", f"STATUS=listening on {', '.join(bus.endpoints)}")
            beat = systemd.watchdog_interval_s()
            while not stop.is_set() and not node.wait(beat or 1.0):
                if beat:
                    systemd.notify("WATCHDOG=1", f"STATUS={node.service.status()['state']}")
            systemd.notify("STOPPING=1")
            node.stop()
    except (BusError, ValueError, DriverError) as exc:
        print(f"labelbot run: {exc}", file=sys.stderr)
        return 1
    return 0
