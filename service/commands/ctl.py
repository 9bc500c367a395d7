"""`labelbot ctl status|cancel|abort|scan [--objects ID ...]|label "…"|resume|shutdown` — control a running
service over zenoh.

Finds the service without flags: the runtime file the service writes (see labelbot.wire.bus), else
the default endpoint of the config. Exit codes: 0 ok, 1 the service refused/failed, 2 usage or
config error, 3 no service found, 4 timeout. With ``--json`` an error is printed as
``{"ok": false, "op", "error", "exit_code"}`` on stdout too (the message also goes to stderr).
"""
from __future__ import annotations

import argparse
import json
import sys

from labelbot.dialogs.scanning import scan_refusal

OPS = ("status", "cancel", "abort", "scan", "label", "resume", "shutdown")
EXAMPLE = """examples:
  labelbot ctl status
  labelbot ctl label "start multimeter space park space room one zero four end" --robot turtle
  labelbot ctl scan --json
  labelbot ctl scan --objects storage_bin cabinet

`scan` in state ready scans the checked box; in idle it scans the known objects (all, or those
--objects names by id, see `labelbot objects`) with no new object taught, into a new session.
An unknown id, an empty object map or a busy dialog: exit 1 with one line saying why.

`resume` scans the stops the most recent interrupted session (repaired at start-up, see `status`)
still lacks, with its saved box: only right while the SLAM map is the one it was labeled in.
`label` waits for the dialog's verdict: exit 0 "label set: NAME; OWNER; PLACE", or exit 1
"label refused: <the dialog's reason>" (e.g. no 'end', a field too long, a scan running).

exit codes: 0 ok, 1 refused or failed, 2 usage or config error, 3 no service found, 4 timeout"""


class Refused(Exception):
    """The op makes no sense in the service's state; the message says why."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("op", choices=OPS, help="what to ask the service")
    parser.add_argument("text", nargs="?", help='label text for `label`, e.g. "start toolbox space park end"')
    parser.add_argument("--objects", nargs="+", metavar="ID",
                        help="scan: the known objects to scan, by id (from idle; default: all of them)")
    parser.add_argument("--json", action="store_true", help="print the reply as JSON")
    parser.add_argument("--robot", help="robot name (default: from the config, else 'robot')")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint of the service, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--config", help="a labelbot TOML config (robot name, keys, zenoh settings)")
    parser.add_argument("--timeout", type=float, default=3.0, metavar="S", help="seconds to wait (default: 3)")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from labelbot.service.adapters.remote import (
        ControlClient,
        ControlError,
        ControlRefused,
        ControlTimeout,
        NoServiceError,
        format_status,
    )
    from labelbot.service.config.loader import ConfigError, check_zenoh, load_config
    from labelbot.wire.bus import Bus, BusError, service_endpoints

    def fail(code: int, message: str) -> int:
        print(f"labelbot ctl: {message}", file=sys.stderr)
        if args.json:
            print(json.dumps({"ok": False, "op": args.op, "error": message, "exit_code": code}, sort_keys=True))
        return code

    if args.op == "label" and not (args.text and args.text.strip()):
        return fail(2, "label needs the label text, e.g. labelbot ctl label \"start toolbox end\"")
    if args.op != "label" and args.text:
        return fail(2, f"{args.op} takes no text")
    objects = tuple(args.objects or ())
    if objects and args.op != "scan":
        return fail(2, f"--objects is for scan, not {args.op}")
    if not args.timeout > 0:
        return fail(2, "--timeout must be > 0")
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        return fail(2, str(exc))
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
            client = ControlClient(bus, where)
            if args.op == "scan":
                _check_scan(client.request("status", None, args.timeout), objects)
            result = client.request(args.op, args.text, args.timeout, objects=objects or None)
    except NoServiceError as exc:
        return fail(3, str(exc))
    except ControlTimeout as exc:
        return fail(4, str(exc))
    except (Refused, ControlRefused) as exc:
        return fail(1, f"{args.op} refused: {exc}")
    except (ControlError, BusError) as exc:
        return fail(1, f"{args.op} failed: {exc}")
    except ValueError as exc:  # a bad robot name / key
        return fail(2, str(exc))
    if args.json:
        print(json.dumps(result, sort_keys=True))
    elif args.op == "status":
        print(format_status(result))
    else:
        print(f"{args.op}: " + (result.get("message") or "ok"))
    return 0


def _check_scan(status: dict, objects: tuple[str, ...] = ()) -> None:
    """The dialog's one rule (``dialogs.scanning.scan_refusal``), asked of the status before the request:
    a scan starts from a fitted, checked box (``ready``) or, of known objects, from ``idle``."""
    state = str(status.get("state"))
    if state == "idle" and "known_objects" not in status:
        return                      # an older service: it answers for itself
    known = [str(o.get("id")) for o in status.get("known_objects") or []]
    refusal = scan_refusal(state, known, objects)
    if refusal is None:
        return
    if refusal.kind == "no_box":
        points = status.get("points", 0)
        what = f"{points}/6 points" + (f" of {status['object']}" if status.get("object") else "")
        raise Refused(f"no box is fitted yet (state {state}, {what}); a scan starts once all six points "
                      "are taken and the box is checked (state ready)")
    raise Refused(refusal.text() + (" (state idle)" if refusal.kind == "no_objects" else ""))
