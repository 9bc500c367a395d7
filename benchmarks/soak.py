"""Soak: teach-and-scan sessions one after another, with faults injected, for a bounded time.

Run: python benchmarks/soak.py [--minutes 3] [--out DIR]
Each session is the `tiny` scene through ``run_demo`` (the real service, dialog and zenoh on
loopback, half resolution) in one process. The faults cycle per session: none; SLAM lost while a
view is saved (simulated 21.0-22.5 s); SLAM lost while the base drives (25.0-26.5 s) and the
second save of the session fails (the writer raises, as on a full disk). Reported per session and
at the end: sessions completed, views saved, failed saves (injected, must all be reported), views
lost (a view reported saved that is not complete on disk, or a planned stop without a view that
no reported failure explains: must be 0), RSS and open files of the process. ``--gc`` (the
default) runs a full garbage collection after each session and reports RSS before and after it:
a finished demo's service, world and zenoh sessions sit in reference cycles, freed only by a full
collection, which allocation counts alone (big numpy buffers count little) trigger rarely.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import tempfile
import time

FAULTS = ("none", "slam lost in a save", "slam lost mid-drive + a failing save")
LOST = {1: [21.0, 22.5], 2: [25.0, 26.5]}


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def open_files() -> int:
    return len(os.listdir("/proc/self/fd"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=3.0, help="stop starting sessions after this long (default 3)")
    ap.add_argument("--out", help="keep the sessions here (default: a temporary folder)")
    ap.add_argument("--json", help="write the figures to this file")
    ap.add_argument("--no-gc", dest="gc", action="store_false", help="no full collection between sessions")
    args = ap.parse_args()
    if not 0 < args.minutes <= 120:
        print("soak: --minutes must be in (0, 120]", file=sys.stderr)
        return 2

    import logging

    from labelbot.service.adapters.logs import setup_logging
    from labelbot.service.dataset import session as session_mod
    from labelbot.service.dataset.session import load_session
    from labelbot.service.demo.run import DemoError, run_demo

    setup_logging("error")
    logging.getLogger("labelbot").setLevel(logging.ERROR)
    write_view = session_mod.SessionWriter.write_view
    fail_call = {"n": 0, "at": None}

    def failing_write(self, *a, **kw):
        fail_call["n"] += 1
        if fail_call["n"] == fail_call["at"]:
            raise session_mod.DatasetError("injected: could not save the view (No space left on device)")
        return write_view(self, *a, **kw)
    session_mod.SessionWriter.write_view = failing_write

    tmp = None
    if args.out:
        root = pathlib.Path(args.out)
        root.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="soak-")
        root = pathlib.Path(tmp.name)
    t0 = time.monotonic()
    rows, totals = [], {"sessions": 0, "completed": 0, "views_saved": 0, "failed_saves": 0, "views_lost": 0}
    print(f"soak: {args.minutes:g} min; faults cycle: {'; '.join(FAULTS)}", flush=True)
    print(f"{'#':>3} {'fault':<38} {'state':<6} {'saved':>5} {'failed':>6} {'lost':>4} {'wall s':>7} "
          f"{'RSS MB':>7} {'after gc':>8} {'fds':>4}", flush=True)
    rows.append({"session": 0, "rss_mb": round(rss_mb(), 1), "open_files": open_files()})
    k = 0
    while time.monotonic() - t0 < args.minutes * 60:
        k += 1
        fault = (k - 1) % 3
        overrides: dict = {"camera": {"resolution_scale": 0.5}}
        if fault in LOST:
            overrides["slam"] = {"lost_between": LOST[fault]}
        fail_call.update(n=0, at=2 if fault == 2 else None)
        w0 = time.monotonic()
        state, saved, failed, lost = "error", 0, 0, 0
        try:
            r = run_demo("tiny", plan="list", seed=0, out_dir=root / f"s{k:03d}", overrides=overrides, progress=None,
                         max_sim_s=200, teach="corners")
            state = r.events[-1]["state"] if r.events else "?"
            session = load_session(r.session_dir)
            complete = [v for v in session.views if all(v.file(n).is_file() for n in
                                                        ("color.png", "depth.png", "scene.ply", "labels.json"))]
            saved, failed = len(complete), r.views_lost
            planned = 3
            lost = (r.views - len(complete)) + max(0, planned - len(complete) - failed)
            totals["completed"] += state == "done"
        except DemoError as exc:
            print(f"    session {k} failed: {exc}", flush=True)
            lost = 3
        rss_live = rss_mb()
        if args.gc:
            import gc
            gc.collect()
        totals["sessions"] += 1
        totals["views_saved"] += saved
        totals["failed_saves"] += failed
        totals["views_lost"] += lost
        row = {"session": k, "fault": FAULTS[fault], "state": state, "saved": saved, "failed": failed, "lost": lost,
               "wall_s": round(time.monotonic() - w0, 1), "rss_live_mb": round(rss_live, 1),
               "rss_mb": round(rss_mb(), 1), "open_files": open_files()}
        rows.append(row)
        print(f"{k:>3} {FAULTS[fault]:<38} {state:<6} {saved:>5} {failed:>6} {lost:>4} {row['wall_s']:>7.1f} "
              f"{row['rss_live_mb']:>7.1f} {row['rss_mb']:>8.1f} {row['open_files']:>4}", flush=True)
    minutes = (time.monotonic() - t0) / 60
    injected = sum(1 for r in rows[1:] if r.get("fault") == FAULTS[2])
    print(f"\n{totals['sessions']} sessions in {minutes:.1f} min, {totals['completed']} completed (done); "
          f"{totals['views_saved']} views saved, {totals['failed_saves']} failed saves reported "
          f"({injected} injected), {totals['views_lost']} views lost")
    first = rows[1]["rss_mb"] if len(rows) > 1 else float("nan")
    print(f"RSS{' (after gc)' if args.gc else ''} {rows[0]['rss_mb']:.0f} MB before, {first:.0f} MB after the "
          f"first session, {rows[-1]['rss_mb']:.0f} MB at the end; open files {rows[0]['open_files']} before, "
          f"{rows[-1]['open_files']} at the end")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"totals": totals, "minutes": round(minutes, 2),
                                                       "rows": rows}, indent=1))
    if tmp is not None:
        tmp.cleanup()
    ok = totals["views_lost"] == 0 and totals["failed_saves"] == injected and totals["completed"] == totals["sessions"]
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
