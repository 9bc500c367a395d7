"""Long scan: hundreds of halts into one session; time per view and RSS must stay flat.

Run: python benchmarks/long_scan.py [--views 300 --width 640 --height 360]
Pinned input: the synthetic frame of save_view.py (seed 0) at reduced resolution, one object, a new
camera pose per halt (the box moves 1 mm per view), full ``label_view`` + ``SessionWriter.write_view``
into a temporary folder. Prints, per block of views, the median ms per view and the process RSS.
"""
from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from save_view import synthetic_frame  # noqa: E402

from labelbot.service.dataset.session import SessionWriter, load_session  # noqa: E402


def main() -> int:
    import psutil

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=300)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--block", type=int, default=50)
    args = ap.parse_args()
    frame, objects = synthetic_frame(args.width, args.height, 1)
    proc = psutil.Process()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        with SessionWriter(pathlib.Path(tmp), frame.intrinsics, objects, session_id="long") as w:
            times = []
            for k in range(args.views):
                T = np.eye(4)
                T[0, 3] = 0.001 * k
                t0 = time.perf_counter()
                w.write_view(frame, T)
                times.append(1e3 * (time.perf_counter() - t0))
                if (k + 1) % args.block == 0:
                    rows.append((k + 1, statistics.median(times[-args.block:]), max(times[-args.block:]),
                                 proc.memory_info().rss / 1e6, proc.num_fds()))
        n_listed = len(load_session(pathlib.Path(tmp) / "long").views)
    print(f"{args.views} views of {args.width}x{args.height} into one session ({n_listed} listed)")
    print(f"  {'views':>6s} {'median ms/view':>15s} {'max ms':>7s} {'RSS MB':>7s} {'open fds':>9s}")
    for n, med, mx, rss, fds in rows:
        print(f"  {n:6d} {med:15.1f} {mx:7.1f} {rss:7.1f} {fds:9d}")
    first, last = rows[0], rows[-1]
    print(f"  drift first->last block: time {last[1] - first[1]:+.1f} ms/view, RSS {last[3] - first[3]:+.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
