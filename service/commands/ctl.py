"""`labelbot ctl status|cancel|abort|scan|label "…"|shutdown` — control a running service over zenoh.

Finds the service without flags: the runtime file the service writes (see labelbot.service.bus), else
the default endpoint of the config. Exit codes: 0 ok, 1 the service refused/failed, 2 usage or
config error, 3 no service found, 4 timeout.
"""
from __future__ import annotations

import argparse
import json
import sys

OPS = ("status", "cancel", "abort", "scan", "label", "shutdown")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("op", choices=OPS, help="what to ask the service")
    parser.add_argument("text", nargs="?", help='label text for `label`, e.g. "start toolbox space park end"')
    parser.add_argument("--json", action="store_true", help="print the reply as JSON")
    parser.add_argument("--robot", help="robot name (default: from the config, else 'robot')")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint of the service, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--config", help="a labelbot TOML config (robot name, keys, zenoh settings)")
    parser.add_argument("--timeout", type=float, default=3.0, metavar="S", help="seconds to wait (default 3)")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from labelbot.service.runtime.config import ConfigError, check_zenoh, load_config
    from labelbot.service.runtime.remote import (
        ControlClient,
        ControlError,
        ControlTimeout,
        NoServiceError,
        format_status,
    )
    from labelbot.wire.bus import Bus, BusError, service_endpoints

    if args.op == "label" and not (args.text and args.text.strip()):
        print("labelbot ctl: label needs the label text, e.g. labelbot ctl label \"start toolbox end\"",
              file=sys.stderr)
        return 2
    if args.op != "label" and args.text:
        print(f"labelbot ctl: {args.op} takes no text", file=sys.stderr)
        return 2
    if not args.timeout > 0:
        print("labelbot ctl: --timeout must be > 0", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"labelbot ctl: {exc}", file=sys.stderr)
        return 2
    if args.robot:
        cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=args.robot))
    if args.connect:
        endpoints, where = tuple(args.connect), f"--connect {', '.join(args.connect)}"
        try:
            check_zenoh(cfg.zenoh, listen=(), connect=endpoints)   # --connect obeys the remote-access rule
        except ConfigError as exc:
            print(f"labelbot ctl: --connect: {exc}", file=sys.stderr)
            return 2
    else:
        endpoints, where = service_endpoints(cfg)
    try:
        with Bus(cfg, listen=[], connect=endpoints, connect_timeout_s=min(args.timeout, 2.0)) as bus:
            result = ControlClient(bus, where).request(args.op, args.text, args.timeout)
    except NoServiceError as exc:
        print(f"labelbot ctl: {exc}", file=sys.stderr)
        return 3
    except ControlTimeout as exc:
        print(f"labelbot ctl: {exc}", file=sys.stderr)
        return 4
    except (ControlError, BusError) as exc:
        print(f"labelbot ctl: {args.op} failed: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:  # a bad robot name / key
        print(f"labelbot ctl: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, sort_keys=True))
    elif args.op == "status":
        print(format_status(result))
    else:
        print(f"{args.op}: " + (result.get("message") or "ok"))
    return 0
