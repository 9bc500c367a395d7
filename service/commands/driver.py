"""`labelbot driver KIND [--config FILE]` — run one driver as its own process, publishing over zenoh.

KIND is camera, hands or speech (SLAM poses and the base come through zenoh-bridge-ros2dds); which
implementation comes from the config section of that kind. The process listens on a free loopback port
(so peers can reach it directly) and connects to the service (its discovery file, else the config's endpoint,
or ``--connect``). ``hands`` subscribes to the camera's color key. SIGTERM / SIGINT end it cleanly (exit 0).
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
import threading
from types import FrameType

# SLAM and the base come from the robot (RTAB-Map, its odometry) through zenoh-bridge-ros2dds
KINDS = ("camera", "hands", "speech")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kind", choices=KINDS, help="which driver to run")
    parser.add_argument("--config", help="a labelbot TOML config (default: built-in defaults)")
    parser.add_argument("--robot", help="robot name (overrides [robot] name)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint to connect to (repeatable; default: the service's)")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint to listen on (default tcp/127.0.0.1:0, a free loopback port)")
    parser.add_argument("--log-level", default="info", type=str.lower, choices=["debug", "info", "warning", "error"],
                        help="log level (default: info; debug adds third-party INFO)")
    parser.add_argument("--input", metavar="FILE", help="speech: WAV file (pocketsphinx/azure) instead of the "
                        "microphone; typed: a text file instead of stdin")


def run(args: argparse.Namespace) -> int:

    from labelbot.drivers.interfaces import DriverError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.drivers.zenoh_io import (  # lazy: start-up cost (the command's parser and --help need none of it)
        publish_driver,
        publish_hands,
    )
    from labelbot.service.adapters.driver_factory import (  # lazy: start-up cost (the command's parser and --help need none of it)
        build_driver,
        hands_rate,
    )
    from labelbot.service.adapters.logs import (  # lazy: start-up cost (the command's parser and --help need none of it)
        setup_logging,
    )
    from labelbot.service.config.loader import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ConfigError,
        load_config,
    )
    from labelbot.wire.bus import (  # lazy: start-up cost (the command's parser and --help need none of it)
        Bus,
        BusError,
        service_endpoints,
    )
    from labelbot.wire.instances import AmbiguousService  # lazy: start-up cost (the command's parser and --help need none of it)

    setup_logging(args.log_level)
    log = logging.getLogger(f"labelbot.driver.{args.kind}")
    try:
        cfg = load_config(args.config)
        if args.robot:
            cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=args.robot))
        driver = build_driver(args.kind, cfg, args.input)
    except (ConfigError, ValueError, TypeError, OSError, DriverError) as exc:
        print(f"labelbot driver {args.kind}: {exc}", file=sys.stderr)
        return 2
    try:
        connect = tuple(args.connect) if args.connect else service_endpoints(cfg)[0]
    except AmbiguousService as exc:
        print(f"labelbot driver {args.kind}: {exc}; name the service with --connect ENDPOINT:\n{exc.listing()}",
              file=sys.stderr)
        return 2
    listen = tuple(args.listen) if args.listen else ("tcp/127.0.0.1:0",)

    done = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        log.info("signal %d: stopping", signum)
        done.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        with Bus(cfg, listen=listen, connect=connect, connect_timeout_s=0.5) as bus:
            if args.kind == "hands":
                pub = publish_hands(bus, driver, hands_rate(cfg))
            else:
                pub = publish_driver(bus, driver)
            log.info("publishing %s under %s (listen %s, connect %s)", args.kind, bus.keys.prefix,
                     ", ".join(bus.endpoints), ", ".join(connect))
            print(f"ready: {args.kind} on {', '.join(bus.endpoints)}", flush=True)
            with pub:
                done.wait()
            log.info("published %d messages", pub.published)
    except (BusError, DriverError) as exc:
        print(f"labelbot driver {args.kind}: {exc}", file=sys.stderr)
        return 1
    return 0
