"""The robot's screen: camera frame -> pixels on the page, measured in a real browser.

Run: python benchmarks/screen_latency.py [--seconds 20] [--fps 30] [--view-width 960 ...]

This process publishes synthetic 1280x720 rgb8 camera images at ``--fps`` on a zenoh session on
loopback (a textured picture that changes every frame, so JPEG has real work). Into each image it
writes the send time: 32 bits of the wall clock in ms, as black/white blocks of 1/40 of the width
along the top edge. ``labelbot screen`` runs as its own process, connected to that session, and
Debian's headless Chromium shows its page with ``?bench=1``: after drawing each frame onto the
canvas the page reads the blocks back from the canvas pixels and records ``Date.now() - stamp``.

Prints per view width: latency p50/p95/max (ms), page fps, frames published / encoded / drawn, and
the CPU of the screen process (% of one core, from its CPU time over the measured window), plus the
browser's CPU for reference. Target: p95 <= 150 ms, screen CPU <= 15 % of one core at 1280x720.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import sys
import tempfile
import threading
import time

import numpy as np
import psutil

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))

W, H = 1280, 720


def textures(n: int = 8) -> list[np.ndarray]:
    import cv2
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        small = rng.integers(0, 255, (H // 16, W // 16, 3), dtype=np.uint8)
        img = cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)
        cv2.putText(img, "labelbot", (300, 420), cv2.FONT_HERSHEY_SIMPLEX, 5, (255, 255, 255), 12)
        out.append(img)
    return out


def stamp_into(img: np.ndarray, ms32: int) -> None:
    bw, bh = W / 40, H // 24
    for i in range(32):
        bit = (ms32 >> (31 - i)) & 1
        img[:bh, int(i * bw):int((i + 1) * bw)] = 255 if bit else 0


def publisher(bus, fps: float, stop: threading.Event, count: list) -> None:
    from labelbot.wire import messages as msg
    tex = textures()
    period = 1.0 / fps
    t_next = time.monotonic()
    i = 0
    while not stop.is_set():
        img = tex[i % len(tex)].copy()
        now_ns = time.time_ns()
        stamp_into(img, (now_ns // 1_000_000) % (1 << 32))
        bus.publish("camera_color", msg.color_to_cdr(now_ns, img))
        count[0] += 1
        i += 1
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))


def tree_cpu_s(proc: psutil.Process) -> float:
    total = 0.0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def measure(view_width: int, seconds: float, fps: float, quality: int, max_fps: float = 30.0) -> dict:
    from playwright.sync_api import sync_playwright
    from screen_util import launch

    from labelbot.service.screen.launch import ScreenProcess
    from labelbot.wire.bus import Bus, free_port

    robot = f"bench{os.getpid()}"
    with tempfile.TemporaryDirectory() as tmp:
        cfg = pathlib.Path(tmp) / "screen.toml"
        cfg.write_text(f"[screen]\nview_width = {view_width}\njpeg_quality = {quality}\nmax_fps = {max_fps}\nmute = true\n")
        with Bus(listen=[f"tcp/127.0.0.1:{free_port()}"]) as bus:
            import dataclasses

            from labelbot.wire.bus import DefaultBusSettings
            bus.keys = dataclasses.replace(DefaultBusSettings(), robot=robot).key_map()
            stop, count = threading.Event(), [0]
            pub = threading.Thread(target=publisher, args=(bus, fps, stop, count), daemon=True)
            pub.start()
            with ScreenProcess(robot, bus.endpoints, free_port(), config=str(cfg)) as screen, \
                    sync_playwright() as pw:
                browser = launch(pw)
                page = browser.new_page(viewport={"width": 1280, "height": 800}, bypass_csp=True)
                page.goto(screen.url + "?bench=1")
                page.wait_for_function("window.screenStats && screenStats.frames > 10", timeout=60000)
                time.sleep(2.0)                                     # warm-up
                sp = psutil.Process(screen.proc.pid)
                bp = [p for p in psutil.process_iter(["name", "cmdline"])
                      if p.info["name"] and "chrom" in p.info["name"] and p.ppid() != 1]
                page.evaluate("screenStats.latencies = []")
                f0, p0 = page.evaluate("screenStats.frames"), count[0]
                c0, t0 = tree_cpu_s(sp), time.monotonic()
                b0 = sum(tree_cpu_s(p) for p in bp if p.is_running())
                time.sleep(seconds)
                c1, t1 = tree_cpu_s(sp), time.monotonic()
                b1 = sum(tree_cpu_s(p) for p in bp if p.is_running())
                lat = page.evaluate("screenStats.latencies")
                f1, p1 = page.evaluate("screenStats.frames"), count[0]
                state = json.loads(page.evaluate("fetch('/api/state').then(r => r.text())"))
                browser.close()
            stop.set()
            pub.join(timeout=5)
    lat = [x for x in lat if x < 60_000]       # a misread stamp would be absurd; none expected
    wall = t1 - t0
    q = statistics.quantiles(lat, n=20) if len(lat) >= 20 else [float("nan")] * 19
    return {"view_width": view_width, "max_fps": max_fps, "published_fps": round((p1 - p0) / wall, 1),
            "page_fps": round((f1 - f0) / wall, 1), "latency_ms_p50": statistics.median(lat) if lat else None,
            "latency_ms_p95": q[18], "latency_ms_max": max(lat) if lat else None, "samples": len(lat),
            "screen_cpu_pct": round(100 * (c1 - c0) / wall, 1), "browser_cpu_pct": round(100 * (b1 - b0) / wall, 1),
            "encode_ms_mean": state["screen"]["encode_ms_mean"], "dropped_before_encode": state["screen"]["dropped"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--view-width", type=int, nargs="+", default=[960, 1280, 640])
    ap.add_argument("--quality", type=int, default=75)
    ap.add_argument("--max-fps", type=float, nargs="+", default=[30.0], help="[screen] max_fps values to measure")
    args = ap.parse_args()
    print(f"{psutil.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; {W}x{H} rgb8 at {args.fps:g} fps, "
          f"JPEG quality {args.quality}, {args.seconds:g} s each")
    print("| view width | max_fps | published fps | page fps | latency p50 / p95 / max (ms) | screen CPU (% of a core) | "
          "encode (ms) | browser CPU |")
    print("|---|---|---|---|---|---|---|---|")
    for w in args.view_width:
        for mf in args.max_fps:
            r = measure(w, args.seconds, args.fps, args.quality, mf)
            print(f"| {w} | {mf:g} | {r['published_fps']} | {r['page_fps']} | {r['latency_ms_p50']:.0f} / "
                  f"{r['latency_ms_p95']:.0f} / {r['latency_ms_max']:.0f} | {r['screen_cpu_pct']} | "
                  f"{r['encode_ms_mean']} | {r['browser_cpu_pct']} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
