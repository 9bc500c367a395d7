"""`labelbot replay BAG [--config FILE] [--out DIR] [--realtime] [--compare SESSION]` — the real
service, offline, on a session recorded with `labelbot run --record` / `labelbot demo --record`.

It runs with the config recorded in the bag unless --config names another (its inputs are always the
bag, on one loopback port), writes a new dataset into --out and, with --compare, checks that its
labels are the recorded session's (docs/record.md).
"""
from __future__ import annotations

import argparse
import pathlib
import sys

EXAMPLE = """example:
  labelbot demo --scene tiny --out demo-out/run1 --record
  labelbot replay demo-out/run1/recording --out replay-out/run1 --compare demo-out/run1/<session>

exit codes: 0 replayed (and with --compare the labels match; a message that does not decode is skipped
  and counted, not fatal); 1 the replay failed (the service stalled, the bag broke off while read);
  2 usage or input error (--out is not empty, not a bag, a bag whose chunk index would not fit in
  bounded memory, an unreadable recorded config); 3 with --compare: the labels differ (each on a line)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="the recording: its folder (holding metadata.yaml) or its .mcap file")
    parser.add_argument("--config", metavar="FILE", help="labelbot TOML config for the service (default: the "
                        "config recorded in the bag; the inputs always come from the bag)")
    parser.add_argument("--out", default="replay-out", help="dataset folder for the new session (must be empty "
                        "or new: a known object there would change the dialog; default: replay-out)")
    parser.add_argument("--realtime", action="store_true",
                        help="publish each message at its recorded time (default: as fast as the service takes them)")
    parser.add_argument("--compare", metavar="SESSION", help="a session folder to compare the replayed labels with "
                        "(e.g. the recorded session)")
    parser.add_argument("--tolerance-m", type=float, default=1e-3,
                        help="with --compare: the largest corner difference that counts as equal, metres; 2D "
                        "boxes get 1000 times that in pixels (docs/record.md: why it is not 0)")
    parser.add_argument("--stall-s", type=float, default=60.0,
                        help="fail when the service has not handled a message for this long (default: 60)")
    parser.add_argument("--quiet", action="store_true", help="print only the result")


def run(args: argparse.Namespace) -> int:

    from labelbot.service.adapters.logs import (  # lazy: start-up cost (the command's parser and --help need none of it)
        setup_logging,
    )
    from labelbot.service.config.loader import ConfigError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.replay.run import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ReplayError,
        compare_sessions,
        replay,
        replay_config,
    )

    setup_logging("warning")
    out = pathlib.Path(args.out).expanduser()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        print(f"labelbot replay: --out {out} is not an empty folder (known objects there would change the "
              "dialog); choose a new one", file=sys.stderr)
        return 2
    if args.stall_s <= 0 or args.tolerance_m < 0:
        print("labelbot replay: --stall-s must be > 0 and --tolerance-m >= 0", file=sys.stderr)
        return 2
    try:
        cfg = replay_config(args.bag, args.config, out)
    except ConfigError as exc:
        print(f"labelbot replay: {exc}", file=sys.stderr)
        return 2
    except ReplayError as exc:
        print(f"labelbot replay: {exc}", file=sys.stderr)
        return 2
    say = (lambda text: None) if args.quiet else (lambda text: print(text, flush=True))
    try:
        result = replay(args.bag, cfg, realtime=args.realtime, stall_s=args.stall_s, progress=say,
                        show_bar=not args.quiet)
    except (ReplayError, OSError, ValueError, RuntimeError) as exc:
        print(f"labelbot replay: {exc}", file=sys.stderr)
        return 1
    print(f"replayed {result.messages} messages ({result.bag_s:.1f} s recorded) in {result.wall_s:.1f} s: "
          f"{result.views} views in {', '.join(map(str, result.sessions)) or 'no session'}; "
          f"the dialog ended in state {result.state}")
    if result.skipped:
        print("labelbot replay: skipped messages that do not decode: "
              + ", ".join(f"{role} {n}" for role, n in sorted(result.skipped.items())), file=sys.stderr)
    if args.compare:
        if len(result.sessions) != 1:
            print(f"labelbot replay: --compare needs one replayed session, got {len(result.sessions)}",
                  file=sys.stderr)
            return 3
        from labelbot.service.dataset.atomic import (  # lazy: start-up cost (the command's parser and --help need none of it)
            DatasetError,
        )
        try:
            diffs = compare_sessions(args.compare, result.sessions[0], args.tolerance_m)
        except (DatasetError, OSError, ValueError) as exc:
            print(f"labelbot replay: --compare {args.compare}: {exc}", file=sys.stderr)
            return 2
        if diffs:
            for line in diffs:
                print(f"labelbot replay: {line}", file=sys.stderr)
            return 3
        print(f"labels match {args.compare} (corners within {args.tolerance_m:g} m)")
    return 0
