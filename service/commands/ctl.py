"""`labelbot ctl status|cancel|abort|scan [--objects ID ...]|label "…"|resume|shutdown` — control a running
service over zenoh.

Finds the service without flags (labelbot.wire.instances.find_service): the discovery file of the
robot's running service, else the config's endpoint; ``--config FILE`` connects where that file's
service listens, ``--connect`` where it says, ``--instance`` to one service. Says which service
answered; with two services of one robot name reachable it refuses and lists them. Exit codes: 0 ok,
1 the service refused/failed, 2 usage or config error, 3 no service found, 4 timeout, 5 several
services could be meant. With ``--json`` an error is printed as ``{"ok": false, "op", "error",
"exit_code"}`` on stdout too (the message also goes to stderr).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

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

Which service: the one of --robot (or of the config's [robot] name) this machine runs (its discovery
file); with no robot named, the only labelbot service on this machine. --config FILE goes where the
service of FILE listens; --connect ENDPOINT there. Every answer says which service gave it (robot,
what it runs, pid, host, start, config, endpoint, instance id). Two services of one robot name:
exit 5 and the list; pick one with --instance ID (its id, a unique start of it, or its pid).

exit codes: 0 ok, 1 refused or failed, 2 usage or config error, 3 no service found, 4 timeout,
  5 several services could be meant"""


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
    parser.add_argument("--config", metavar="FILE",
                        help="a labelbot TOML config: its robot name, keys and zenoh settings; connects where "
                             "the service of that file listens")
    parser.add_argument("--instance", metavar="ID",
                        help="the service instance to talk to (an id `ctl` lists, a unique start of it, or a pid)")
    parser.add_argument("--timeout", type=float, default=3.0, metavar="S", help="seconds to wait (default: 3)")


def _usage_error(args: argparse.Namespace) -> str | None:
    if args.op == "label" and not (args.text and args.text.strip()):
        return "label needs the label text, e.g. labelbot ctl label \"start toolbox end\""
    if args.op != "label" and args.text:
        return f"{args.op} takes no text"
    if args.objects and args.op != "scan":
        return f"--objects is for scan, not {args.op}"
    if not args.timeout > 0:
        return "--timeout must be > 0"
    return None


def _target(args: argparse.Namespace) -> tuple[Any, Any]:
    """(config, Target) of the service meant; raises ConfigError, AmbiguousService, UnknownInstance."""

    from labelbot.service.config.loader import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ConfigError,
        check_zenoh,
        load_config,
    )
    from labelbot.wire.instances import find_service  # lazy: start-up cost (the command's parser and --help need none of it)

    cfg = load_config(args.config)
    if args.robot:
        cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=args.robot))
    if args.connect:
        try:
            check_zenoh(cfg.zenoh, listen=(), connect=tuple(args.connect))   # --connect obeys the remote-access rule
        except ConfigError as exc:
            raise ConfigError(f"--connect: {exc}") from None
    target = find_service(cfg.robot.name, bool(args.robot or args.config), cfg.zenoh.listen_endpoints,
                          connect=tuple(args.connect or ()), config=args.config, instance=args.instance)
    if target.robot != cfg.robot.name:
        cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=target.robot))
    return cfg, target


def _others_here(robot: str) -> str:
    """The services of other robots this machine runs (for a 'no service' message)."""
    from labelbot.wire.instances import local_instances  # lazy: start-up cost (the command's parser and --help need none of it)
    others = [i for i in local_instances() if i.robot != robot]
    if not others:
        return ""
    return "; running here: " + "; ".join(i.describe() for i in others)


def run(args: argparse.Namespace) -> int:
    from labelbot.service.adapters.remote import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ControlClient,
        ControlError,
        ControlRefused,
        ControlTimeout,
        NoServiceError,
        format_status,
    )
    from labelbot.service.config.loader import ConfigError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.wire.bus import Bus, BusError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.wire.instances import (  # lazy: start-up cost (the command's parser and --help need none of it)
        AmbiguousService,
        UnknownInstance,
    )

    client = None

    def fail(code: int, message: str) -> int:
        print(f"labelbot ctl: {message}", file=sys.stderr)
        if args.json:
            body = {"ok": False, "op": args.op, "error": message, "exit_code": code}
            who = getattr(client, "answered_by", None)
            if who is not None:
                body["instance"] = who.to_json()
            print(json.dumps(body, sort_keys=True))
        return code

    problem = _usage_error(args)
    if problem:
        return fail(2, problem)
    objects = tuple(args.objects or ())
    try:
        cfg, target = _target(args)
        with Bus(cfg, listen=[], connect=target.endpoints, connect_timeout_s=min(args.timeout, 2.0)) as bus:
            client = ControlClient(bus, target.where, target.instance or args.instance)
            if args.op == "scan":
                _check_scan(client.request("status", None, args.timeout), objects)
            result = client.request(args.op, args.text, args.timeout, objects=objects or None)
    except ConfigError as exc:
        return fail(2, str(exc))
    except AmbiguousService as exc:
        return fail(5, f"{exc}; choose one with --instance ID (or --connect ENDPOINT):\n{exc.listing()}")
    except UnknownInstance as exc:
        return fail(3, str(exc))
    except NoServiceError as exc:
        return fail(3, str(exc) + _others_here(target.robot))
    except ControlTimeout as exc:
        return fail(4, str(exc))
    except (Refused, ControlRefused) as exc:
        return fail(1, f"{args.op} refused: {exc}")
    except (ControlError, BusError) as exc:
        return fail(1, f"{args.op} failed: {exc}")
    except ValueError as exc:  # a bad robot name / key
        return fail(2, str(exc))
    _print(args, result, client.answered_by, format_status)
    return 0


def _print(args: argparse.Namespace, result: dict, who: Any, format_status: Any) -> None:
    """The answer, and which service gave it."""
    if args.json:
        body = dict(result)
        if who is not None:
            body.setdefault("instance", who.to_json())
        print(json.dumps(body, sort_keys=True))
        return
    answered = "service: " + (who.describe() if who is not None else "(a service too old to say which)")
    if args.op == "status":
        print(answered)
        print(format_status(result))
    else:
        print(f"{args.op}: " + (result.get("message") or "ok"))
        print(answered)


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
