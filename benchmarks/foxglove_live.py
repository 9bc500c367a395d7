"""What the live Foxglove server costs: a 30 fps 1280x720 RGB-D camera with hands, through the real server.

Run: python benchmarks/foxglove_live.py [--seconds 10]

Pinned inputs: 12 consecutive frames of the simulated ``paper_workspace`` scene (seed 0, the person
pointing at P1, both hands in view) with the simulator's hands, one known box in front of the camera and
the six feature points of the status. Prints:

1. per message, back to back in one process: decoding the color CDR (what any reader of the image
   pays: the baseline), the JPEG at ``[foxglove] jpeg_quality``, the ImageAnnotations, the point cloud
   at ``cloud_stride`` 8 and 4;
2. the server in this process on a real zenoh session, fed by a second session at 30 fps, for
   ``--seconds`` each: (a) no client, (b) a WebSocket client (its own process) subscribed to the image,
   the annotations and the cloud, at the defaults (image at most 10/s, cloud at most 2/s): this
   process' CPU (% of one core) in each, messages received, and (b) - (a) = what the live view costs.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import pathlib
import statistics
import struct
import subprocess
import sys
import threading
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
FRAMES = 12
FPS = 30.0


def pinned():
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld

    world = SimWorld(Scene.load("paper_workspace"), seed=0)
    world.set_dialog_state("P1", 0.0)
    t0 = world.scene.person.move_s + world.scene.person.settle_s * 0.5
    frames = [world.render(t0 + k / 15.0) for k in range(FRAMES)]
    hands = [world.hands(t0 + k / 15.0) for k in range(FRAMES)]
    intr = frames[0].intrinsics
    # feature points and one box 1.2 m in front of the camera
    points_m = {n: [0.1 * (i - 2.5), 0.05, 1.2] for i, n in enumerate(("P0", "P1", "P2", "P3", "Aux1", "Aux2"))}
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.1, 1.2]
    return frames, hands, intr, points_m, [("box", "box", T, (0.4, 0.3, 0.25))]


def restamp(cdr: bytes, stamp_ns: int) -> bytes:
    """The same message with another header stamp (sec, nanosec right after the 4-byte CDR header)."""
    return cdr[:4] + struct.pack("<iI", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000) + cdr[12:]


def ms(fn, n: int = 30) -> float:
    fn()
    out = []
    for _ in range(n):
        t0 = time.process_time()
        fn()
        out.append((time.process_time() - t0) * 1e3)
    return statistics.median(out)


def stages(frames, hands, intr, points_m, boxes) -> None:
    import cv2
    from foxglove.messages import Timestamp

    from labelbot.service.adapters.foxglove_live import cloud_bytes, image_annotations
    from labelbot.wire import messages as msg

    payload = msg.rgbd_to_cdr(frames[0])[0]
    rgb = frames[0].color_rgb
    base = ms(lambda: msg.color_from_cdr(payload))
    rows = [("decode the color CDR (baseline)", base)]
    for q in (80, 60):
        rows.append((f"JPEG quality {q}", ms(lambda q=q: cv2.imencode(".jpg", rgb[:, :, ::-1],
                                                                      [cv2.IMWRITE_JPEG_QUALITY, q]))))
    ts = Timestamp(0, 0)
    rows.append(("ImageAnnotations (2 hands, 6 points, 1 box)",
                 ms(lambda: image_annotations(0, hands[0], intr, points_m, boxes, ts).encode())))
    for stride in (8, 4):
        rows.append((f"point cloud, stride {stride} ({cloud_bytes(rgb, frames[0].depth_mm, intr, stride)[1]} points)",
                     ms(lambda s=stride: cloud_bytes(rgb, frames[0].depth_mm, intr, s), 10)))
    print(f"1. per message, CPU ms (median), {intr.width}x{intr.height}")
    for name, v in rows:
        print(f"   {name:<48} {v:7.2f} ms   {v / base:6.1f} x baseline")


def client(port: int, seconds: float) -> None:
    """The WebSocket client (own process): subscribes to image, annotations and cloud; prints the counts."""
    sys.path.insert(0, str(ROOT / "tests"))
    import foxglove_client as fc
    topics = {"/camera/image", "/camera/annotations", "/camera/points"}

    async def run() -> dict:
        http, ws = await fc.connect(port, 30)
        channels = await fc.channels_of(ws, topics)
        subs = await fc.subscribe(ws, channels, topics)
        counts = dict.fromkeys(topics, 0)
        sizes = dict.fromkeys(topics, 0)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                m = await asyncio.wait_for(ws.receive(), 1)
            except TimeoutError:
                continue
            parsed = fc.parse_message(m.data) if isinstance(m.data, bytes) else None
            if parsed:
                counts[subs[parsed[0]]] += 1
                sizes[subs[parsed[0]]] += len(parsed[2])
        await ws.close()
        await http.close()
        return {"counts": counts, "bytes": sizes}
    print(json.dumps(asyncio.run(run())), flush=True)


def served(frames, hands, seconds: float, with_client: bool) -> dict:
    from labelbot.service.adapters.foxglove_live import FoxgloveLive
    from labelbot.service.config.loader import parse_config
    from labelbot.wire import messages as msg
    from labelbot.wire.bus import Bus, free_port
    from labelbot.wire.types import HandsObservation

    ws_port = free_port()
    cfg = parse_config({"robot": {"name": f"bench{os.getpid()}"}, "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
                        "foxglove": {"enabled": True, "port": ws_port}}, "benchmark")
    with Bus(cfg) as service_bus, Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_bus.endpoints,
                                      connect_timeout_s=2.0) as feeder:
        live = FoxgloveLive(cfg, service_bus).start()
        parts = [msg.rgbd_to_cdr(f) for f in frames]
        stop = threading.Event()

        def feed() -> None:
            k, t_next = 0, time.monotonic()
            while not stop.is_set():
                stamp = time.time_ns()
                for role, payload in zip(("camera_color", "camera_depth", "camera_info"), parts[k % FRAMES]):
                    feeder.publish(role, restamp(payload, stamp))
                h = hands[k % FRAMES]
                feeder.publish("hands", msg.hands_to_json(HandsObservation(stamp, h.hands, h.image_width,
                                                                            h.image_height, k)), msg.JSON)
                k += 1
                t_next += 1.0 / FPS
                stop.wait(max(0.0, t_next - time.monotonic()))

        proc = None
        if with_client:
            proc = subprocess.Popen([sys.executable, __file__, "--client", str(live.port),
                                     "--seconds", str(seconds + 6.0)], stdout=subprocess.PIPE, text=True)
            time.sleep(2.0)       # the client connects and subscribes
        feeder_thread = threading.Thread(target=feed, daemon=True)
        feeder_thread.start()
        time.sleep(1.0)
        sent0 = dict(live.sent)
        cpu0, t0 = time.process_time(), time.monotonic()
        time.sleep(seconds)
        cpu, wall = time.process_time() - cpu0, time.monotonic() - t0
        rates = {k: round((v - sent0.get(k, 0)) / wall, 1) for k, v in live.sent.items()}
        stop.set()
        feeder_thread.join()
        out = {"cpu_pct": 100.0 * cpu / wall, "sent_per_s": rates}
        if proc is not None:
            out["client"] = json.loads(proc.communicate(timeout=60)[0].strip().splitlines()[-1])
        live.stop()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--client", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client:
        client(args.client, args.seconds)
        return
    frames, hands, intr, points_m, boxes = pinned()
    stages(frames, hands, intr, points_m, boxes)
    print(f"2. the server fed at {FPS:g} fps for {args.seconds:g} s (this process: server + the 30 fps feeder)")
    idle = served(frames, hands, args.seconds, with_client=False)
    busy = served(frames, hands, args.seconds, with_client=True)
    print(f"   (a) no client:         {idle['cpu_pct']:5.1f} % of one core, sent per second {idle['sent_per_s']}")
    c = busy["client"]
    kb = {k: round(c["bytes"][k] / max(1, v) / 1024, 1) for k, v in c["counts"].items()}
    print(f"   (b) client subscribed: {busy['cpu_pct']:5.1f} % of one core, sent per second {busy['sent_per_s']}, "
          f"kB per message {kb}")
    print(f"   the live view costs {busy['cpu_pct'] - idle['cpu_pct']:.1f} % of one core ((b) - (a))")

if __name__ == "__main__":
    main()
