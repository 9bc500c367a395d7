"""Frame pipeline: 1280x720 frames with two hands -> MediaPipe -> gestures + fingertip 3D -> dialog event.

Run: python benchmarks/frame_pipeline.py [--seconds 8] [--parts stages,feed,zenoh]

Pinned inputs: the photo tests/data/hand_gestures/two_hands_palm_and_fist.jpg (800x600, scaled to
960x720 and padded to 1280x720, flat depth 0.9 m) and 12 frames of the simulated ``paper_workspace``
scene (seed 0, person pointing at P1, both hands in view). Prints:

1. per-stage time, frames back to back in one process (video mode): the model (MediaPipe's
   ``detect_for_video``), our code around it (image check, result conversion, gesture
   classification, fingertip 3D, building the HandsSeen event) and its share of the 33.3 ms budget;
   then the same frames through ``SplitHandTracker`` (one one-hand tracker per image part, on two
   threads; the service's default, ``[hands] split``) next to MediaPipe's own two-hand tracker;
2. a 30 fps camera thread feeding the tracker in process, latest-frame-wins (``HandsWorker``) vs a
   naive unbounded FIFO, same run, for both trackers: fps, drops, p50/p99 latency capture stamp ->
   dialog event;
3. the same over zenoh between processes: a camera publisher process (``publish_driver``), the
   hands driver process (``labelbot driver hands``, split off and on) and this process receiving
   hands and building the event; CPU (all processes) and memory (RSS) per process.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import queue
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.dialogs.gestures import classify
from labelbot.drivers.hands import INDEX_FINGERTIP, HandsWorker, MediaPipeHandTracker
from labelbot.drivers.hands_split import SplitHandTracker
from labelbot.drivers.interfaces import Camera
from labelbot.service.geometry.fingertip import fingertip_point
from labelbot.wire.types import CameraIntrinsics, HandsObservation, RGBDFrame

ROOT = pathlib.Path(__file__).resolve().parents[1]
PHOTO = ROOT / "tests" / "data" / "hand_gestures" / "two_hands_palm_and_fist.jpg"
WIDTH, HEIGHT = 1280, 720
CAMERA_FPS = 30.0
BUDGET_MS = 1000.0 / CAMERA_FPS
WARMUP_S = 3.0   # zenoh runs: frames before this are not measured (model loading in the hands process)
SIM_FRAMES = 12
# The simulator's own hand observations of the sim frames (MediaPipe finds no hands in the
# sim's crude hand meshes, so gestures and fingertip 3D of sim frames run on these).
SIM_HANDS: list[HandsObservation] = []


# ------------------------------------------------------------------ pinned inputs

def photo_frames() -> list[RGBDFrame]:
    """The two-hands photo scaled to 720 rows and centred in a 1280x720 frame, flat depth 900 mm."""
    import cv2

    bgr = cv2.imread(str(PHOTO), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SystemExit(f"cannot read {PHOTO}")
    h, w = bgr.shape[:2]
    scaled = cv2.resize(bgr, (round(w * HEIGHT / h), HEIGHT), interpolation=cv2.INTER_LINEAR)
    canvas = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    x0 = (WIDTH - scaled.shape[1]) // 2
    canvas[:, x0:x0 + scaled.shape[1]] = scaled
    rgb = np.ascontiguousarray(canvas[:, :, ::-1])
    f = 0.9 * WIDTH
    intr = CameraIntrinsics.from_pinhole(WIDTH, HEIGHT, f, f, (WIDTH - 1) / 2, (HEIGHT - 1) / 2)
    depth = np.full((HEIGHT, WIDTH), 900, np.uint16)
    return [RGBDFrame(0, rgb, depth, intr)]


def sim_frames(n: int = SIM_FRAMES) -> list[RGBDFrame]:
    """``n`` consecutive 15 fps frames of the simulated person pointing at P1 (seed 0)."""
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld

    world = SimWorld(Scene.load("paper_workspace"), seed=0)
    world.set_dialog_state("P1", 0.0)
    t0 = world.scene.person.move_s + world.scene.person.settle_s * 0.5
    frames = [world.render(t0 + k / 15.0) for k in range(n)]
    SIM_HANDS.clear()
    SIM_HANDS.extend(world.hands(t0 + k / 15.0) for k in range(n))
    if (frames[0].intrinsics.width, frames[0].intrinsics.height) != (WIDTH, HEIGHT):
        raise SystemExit(f"sim camera is {frames[0].intrinsics.width}x{frames[0].intrinsics.height}")
    return frames


# ------------------------------------------------------------------ the stages

class TimedLandmarker:
    """Wraps MediaPipe's landmarker to time the model call alone."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.last_s = 0.0

    def detect_for_video(self, image, stamp_ms):
        t0 = time.perf_counter()
        out = self.inner.detect_for_video(image, stamp_ms)
        self.last_s = time.perf_counter() - t0
        return out

    def close(self) -> None:
        self.inner.close()


def timed_tracker() -> tuple[MediaPipeHandTracker, TimedLandmarker]:
    tracker = MediaPipeHandTracker(mode="video")
    tracker.open()
    timed = TimedLandmarker(tracker._landmarker)
    tracker._landmarker = timed
    return tracker, timed


def make_tracker(kind: str):
    """``two-hand``: MediaPipe's own tracker with num_hands=2; ``split``: SplitHandTracker."""
    return SplitHandTracker() if kind == "split" else MediaPipeHandTracker(mode="video")


def run_frames(tracker, name: str, frames: list[RGBDFrame], n: int, on_frame=None) -> dict[str, list]:
    """``n`` frames (after 5 warm-up ones) back to back: tracker call and post-model ms per frame.

    ``on_frame(laps)`` is called after each timed frame with the post-model stage seconds.
    """
    out: dict[str, list] = {"detect": [], "post": [], "hands": [], "gestures": []}
    stamp = time.time_ns()
    for k in range(n + 5):
        frame = frames[k % len(frames)]
        stamp += int(1e9 / CAMERA_FPS)
        t0 = time.perf_counter()
        obs = tracker.detect(frame.color_rgb, stamp, k)
        t1 = time.perf_counter()
        laps: dict[str, float] = {}
        _, gestures = dialog_event(obs, frame.depth_mm, frame.intrinsics,
                                   k % len(frames) if name == "sim" else None, laps)
        t2 = time.perf_counter()
        if k < 5:  # warm-up
            continue
        out["detect"].append((t1 - t0) * 1e3)
        out["post"].append((t2 - t1) * 1e3)
        out["hands"].append(len(obs.hands))
        out["gestures"].append(gestures)
        if on_frame is not None:
            on_frame(laps)
    tracker.close()
    return out


def bench_tracker(name: str, frames: list[RGBDFrame], n: int, kind: str) -> dict:
    """Whole tracker call (model + wrapper) per frame, back to back, plus the post-model stages."""
    r = run_frames(make_tracker(kind), name, frames, n)
    return {"detect_ms": statistics.median(r["detect"]), "p90_ms": pct(r["detect"], 90),
            "post_ms": statistics.median(r["post"]), "hands": statistics.mean(r["hands"]),
            "fps": 1000.0 / (statistics.mean(r["detect"]) + statistics.mean(r["post"]))}


def dialog_event(obs: HandsObservation, depth_mm: np.ndarray, intr: CameraIntrinsics,
                 sim_index: int | None = None, laps: dict[str, float] | None = None
                 ) -> tuple[ev.HandsSeen, dict[str, str]]:
    """What the service does after the model: fingertip 3D, each hand's gesture, the HandsSeen event.

    ``sim_index``: a sim frame whose model result had no hands uses the simulator's hands instead.
    ``laps`` accumulates seconds per stage (fingertip_3d, classify, event).
    """
    if sim_index is not None and not obs.hands and SIM_HANDS:
        sim = SIM_HANDS[sim_index % len(SIM_HANDS)]
        obs = HandsObservation(obs.stamp_ns, sim.hands, obs.image_width, obs.image_height, obs.frame_seq)
    laps = {} if laps is None else laps
    inputs, gestures = {}, {}
    for side in ("right", "left"):
        hand = obs.hand(side)
        if hand is None:
            inputs[side] = None
            continue
        t0 = time.perf_counter()
        tip_px = hand.landmarks_px[INDEX_FINGERTIP]
        tip = fingertip_point(depth_mm, tip_px, intr)
        t1 = time.perf_counter()
        gestures[side] = classify(hand.landmarks_px).name
        t2 = time.perf_counter()
        inputs[side] = ev.HandInput(hand.landmarks_px, hand.score, tip_px, tip.point_m)
        t3 = time.perf_counter()
        for k, v in (("fingertip_3d", t1 - t0), ("classify", t2 - t1), ("event", t3 - t2)):
            laps[k] = laps.get(k, 0.0) + v
    return ev.HandsSeen(obs.stamp_ns / 1e9, **inputs), gestures


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


# ------------------------------------------------------------------ 1. per stage, back to back

def bench_stages(name: str, frames: list[RGBDFrame], n: int) -> dict:
    tracker, timed = timed_tracker()
    model: list[float] = []
    laps_sum: dict[str, float] = {}

    def on_frame(laps: dict[str, float]) -> None:
        model.append(timed.last_s * 1e3)
        for key, v in laps.items():
            laps_sum[key] = laps_sum.get(key, 0.0) + v

    r = run_frames(tracker, name, frames, n, on_frame)
    m, detect, post = statistics.median(model), statistics.median(r["detect"]), statistics.median(r["post"])
    ours = detect - m + post
    return {"name": name, "model_ms": m, "wrap_ms": detect - m, "post_ms": post, "ours_ms": ours,
            "total_ms": m + ours, "fps": 1000.0 / (statistics.mean(r["detect"]) + statistics.mean(r["post"])),
            "hands": statistics.mean(r["hands"]), "gestures": r["gestures"][-1],
            "laps_ms": {key: 1e3 * v / n for key, v in laps_sum.items()}}


# ------------------------------------------------------------------ 2. 30 fps feed in process

class NaiveWorker:
    """The obvious alternative to HandsWorker: an unbounded FIFO, every frame processed in order."""

    def __init__(self, tracker, sink) -> None:
        self.q: queue.Queue = queue.Queue()
        self.tracker, self.sink = tracker, sink
        self.dropped = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def submit(self, frame: RGBDFrame) -> None:
        self.q.put(frame)

    def _run(self) -> None:
        while True:
            frame = self.q.get()
            if frame is None:
                return
            self.sink(self.tracker.detect(frame.color_rgb, frame.stamp_ns, frame.seq))

    def stop(self) -> None:
        """Stops at once; frames still queued are the backlog (reported, not processed)."""
        backlog = self.q.qsize()
        while not self.q.empty():
            self.q.get_nowait()
        self.q.put(None)
        self.thread.join()
        self.dropped = backlog


def camera_feed(frames: list[RGBDFrame], seconds: float, submit) -> int:
    """Calls ``submit`` with a fresh frame every 1/30 s for ``seconds``; stamps are capture times (ns)."""
    period = 1.0 / CAMERA_FPS
    n = int(seconds * CAMERA_FPS)
    t_start = time.perf_counter()
    for k in range(n):
        while time.perf_counter() < t_start + k * period:
            time.sleep(0.001)
        src = frames[k % len(frames)]
        submit(RGBDFrame(time.time_ns(), src.color_rgb, src.depth_mm, src.intrinsics, seq=k))
    return n


def bench_feed(kind: str, frames: list[RGBDFrame], seconds: float, sim: bool, tracker_kind: str = "two-hand") -> dict:
    import psutil

    tracker = make_tracker(tracker_kind)
    tracker.open()
    tracker.detect(frames[0].color_rgb, time.time_ns(), 0)   # warm-up
    latencies: list[float] = []
    by_seq = {}

    def sink(obs: HandsObservation) -> None:
        frame = by_seq[obs.frame_seq]
        dialog_event(obs, frame.depth_mm, frame.intrinsics, obs.frame_seq if sim else None)
        latencies.append((time.time_ns() - obs.stamp_ns) / 1e6)

    proc = psutil.Process()
    proc.cpu_percent(None)
    t0 = time.perf_counter()
    if kind == "latest-frame-wins":
        worker = HandsWorker(tracker, sink)
        worker.start()
        submit = worker.submit
    else:
        worker = NaiveWorker(tracker, sink)
        submit = worker.submit

    def remember(frame: RGBDFrame) -> None:
        by_seq[frame.seq] = frame
        submit(frame)

    n = camera_feed(frames, seconds, remember)
    elapsed = time.perf_counter() - t0
    cpu = proc.cpu_percent(None)
    worker.stop()
    tracker.close()
    first_half = latencies[: len(latencies) // 2]
    last_half = latencies[len(latencies) // 2:]
    return {"kind": kind, "sent": n, "processed": len(latencies), "dropped": worker.dropped,
            "fps": len(latencies) / elapsed, "p50": pct(latencies, 50), "p99": pct(latencies, 99),
            "p50_first": pct(first_half, 50), "p50_last": pct(last_half, 50),
            "max": max(latencies, default=float("nan")), "cpu": cpu,
            "rss_mb": proc.memory_info().rss / 1e6}


# ------------------------------------------------------------------ 3. over zenoh

class LoopCamera(Camera):
    """A camera driver replaying pinned frames at 30 fps with capture stamps (for the publisher process)."""

    def __init__(self, frames: list[RGBDFrame], seconds: float) -> None:
        self.frames, self.seconds = frames, seconds
        self.sent = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def intrinsics(self) -> CameraIntrinsics:
        return self.frames[0].intrinsics

    def start(self, sink) -> None:
        def run() -> None:
            def submit(frame: RGBDFrame) -> None:
                if not self._stop.is_set():
                    sink(frame)
                    self.sent += 1
            camera_feed(self.frames, self.seconds, submit)
            self._stop.set()
        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def wait(self) -> None:
        self._stop.wait()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def camera_process(cfg_path: str, seconds: float, source: str) -> int:
    """Role of the camera publisher child process: publish ``seconds`` of 30 fps frames, print the count."""
    from labelbot.drivers.zenoh_io import publish_driver
    from labelbot.service.config.loader import load_config
    from labelbot.wire.bus import Bus, service_endpoints

    cfg = load_config(cfg_path)
    frames = photo_frames() if source == "photo" else sim_frames()
    with Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_endpoints(cfg)[0]) as bus:
        if not bus.wait_alive("hands", 30.0):
            print("no hands driver", flush=True)
            return 1
        time.sleep(1.0)   # let the hands driver's subscriber settle
        cam = LoopCamera(frames, seconds)
        with publish_driver(bus, cam):
            cam.wait()
        print(f"sent {cam.sent}", flush=True)
    return 0


def bench_zenoh(source: str, seconds: float, split: bool = False) -> dict:
    import psutil

    from labelbot.drivers.zenoh_io import ZenohHands
    from labelbot.service.config.loader import load_config
    from labelbot.wire.bus import Bus, free_port

    frames = photo_frames() if source == "photo" else sim_frames()
    depth_by_shape = frames[0]   # every pinned frame of a source shares the depth layout; photo depth is flat
    latencies: list[float] = []
    stamps: list[int] = []
    seqs: list[int] = []
    lock = threading.Lock()
    measure_from_ns = [2**62]
    with tempfile.TemporaryDirectory() as tmp:
        cfg_path = pathlib.Path(tmp) / "bench.toml"
        cfg_path.write_text(f'[robot]\nname = "b{uuid.uuid4().hex[:8]}"\n[zenoh]\nport = {free_port()}\n'
                            f'[hands]\nsplit = {str(split).lower()}\n')
        cfg = load_config(cfg_path)
        env = {**os.environ, "XDG_RUNTIME_DIR": tmp}
        with Bus(cfg) as bus:
            bus.advertise("benchmark")

            def on_hands(obs: HandsObservation) -> None:
                if obs.stamp_ns < measure_from_ns[0]:
                    return   # the hands process is still loading the model
                frame = frames[obs.frame_seq % len(frames)] if source == "sim" else depth_by_shape
                dialog_event(obs, frame.depth_mm, frame.intrinsics, obs.frame_seq if source == "sim" else None)
                with lock:
                    latencies.append((time.time_ns() - obs.stamp_ns) / 1e6)
                    stamps.append(obs.stamp_ns)
                    seqs.append(obs.frame_seq)

            hands = ZenohHands(bus)
            hands.start(on_hands)
            hands_proc = subprocess.Popen([sys.executable, "-m", "labelbot.service.cli", "driver", "hands",
                                           "--config", str(cfg_path)], env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            cam_proc = subprocess.Popen([sys.executable, __file__, "--role", "camera", "--config", str(cfg_path),
                                         "--seconds", str(seconds + WARMUP_S), "--source", source], env=env,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            procs = {"camera": psutil.Process(cam_proc.pid), "hands": psutil.Process(hands_proc.pid),
                     "receiver": psutil.Process()}
            try:
                if not bus.wait_alive("camera", 60.0):
                    raise SystemExit(f"camera process did not start: {cam_proc.stderr.read()}")
                time.sleep(1.0 + WARMUP_S)   # the camera waits 1 s, then warm-up frames
                measure_from_ns[0] = time.time_ns()
                for p in procs.values():
                    p.cpu_percent(None)
                t0 = time.perf_counter()
                rss = {k: 0.0 for k in procs}
                cpu_last = None
                while cam_proc.poll() is None:
                    time.sleep(0.5)
                    for k, p in procs.items():
                        try:
                            rss[k] = max(rss[k], p.memory_info().rss / 1e6)
                        except psutil.NoSuchProcess:
                            pass
                    if cpu_last is None and time.perf_counter() - t0 >= seconds - 0.5:
                        cpu_last = {}   # mean over the measured window
                        for k, p in procs.items():
                            try:
                                cpu_last[k] = p.cpu_percent(None)
                            except psutil.NoSuchProcess:
                                pass
                out, err = cam_proc.communicate(timeout=30)
                time.sleep(0.5)   # the last observation in flight
            finally:
                for p in (cam_proc, hands_proc):
                    if p.poll() is None:
                        p.terminate()
                hands_proc.wait(timeout=30)
            hands.stop()
    sent = int(out.split()[-1]) if out.startswith("sent") else 0
    if not sent:
        raise SystemExit(f"camera process failed: {out} {err}")
    # the camera numbers its frames: every number between the first and the last one received was
    # sent, so the ones missing were dropped (by latest-frame-wins or on the way)
    if not seqs:
        raise SystemExit("no hands observations were received over zenoh")
    sent = max(seqs) - min(seqs) + 1
    done = len(set(seqs))
    window_s = (max(stamps) - min(stamps)) / 1e9 + 1.0 / CAMERA_FPS
    return {"source": source, "sent": sent, "processed": done, "dropped": sent - done,
            "fps": done / window_s, "p50": pct(latencies, 50), "p99": pct(latencies, 99),
            "max": max(latencies, default=float("nan")), "cpu": cpu_last or {}, "rss_mb": rss}


# ------------------------------------------------------------------ main

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each 30 fps run")
    ap.add_argument("--frames", type=int, default=40, help="timed frames per source in the per-stage run")
    ap.add_argument("--parts", default="stages,feed,zenoh", help="which of stages,feed,zenoh to run")
    ap.add_argument("--role", default="main", choices=("main", "camera"), help=argparse.SUPPRESS)
    ap.add_argument("--config", help=argparse.SUPPRESS)
    ap.add_argument("--source", default="photo", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "camera":
        return camera_process(args.config, args.seconds, args.source)

    import psutil
    print(f"machine: {os.cpu_count()} cores, {psutil.virtual_memory().total / 2**30:.0f} GiB; "
          f"frames {WIDTH}x{HEIGHT}; camera {CAMERA_FPS:.0f} fps = {BUDGET_MS:.1f} ms budget")
    sources = {"photo": photo_frames(), "sim": sim_frames()}

    parts = set(args.parts.split(","))
    if "stages" in parts:
        bench_stage_tables(sources, args.frames)
    if "feed" in parts:
        bench_feed_table(sources, args.seconds)
    if "zenoh" in parts:
        bench_zenoh_table(sources, args.seconds)
    return 0


def bench_stage_tables(sources: dict, n_frames: int) -> None:
    print("\n1. per stage, back to back, in process (median ms per frame)")
    print(f"  {'source':6s} {'hands':>5s} {'model':>7s} {'wrapper':>8s} {'post':>6s} {'ours':>6s} "
          f"{'ours/budget':>11s} {'total':>7s} {'fps':>6s}  gestures")
    for name, frames in sources.items():
        r = bench_stages(name, frames, n_frames)
        print(f"  {name:6s} {r['hands']:5.1f} {r['model_ms']:7.1f} {r['wrap_ms']:8.2f} {r['post_ms']:6.2f} "
              f"{r['ours_ms']:6.2f} {100 * r['ours_ms'] / BUDGET_MS:10.1f}% {r['total_ms']:7.1f} {r['fps']:6.1f}"
              f"  {r['gestures']}")
        print("         our post-model stages, ms/frame: "
              + ", ".join(f"{k} {v:.2f}" for k, v in r["laps_ms"].items()))
    print("\n  tracker call (model + wrapper), same frames, median ms (p90) -> fps with post")
    for name, frames in sources.items():
        rows = {kind: bench_tracker(name, frames, n_frames, kind) for kind in ("two-hand", "split")}
        a, b = rows["two-hand"], rows["split"]
        print(f"  {name:6s} two-hand {a['detect_ms']:5.1f} ({a['p90_ms']:.1f}) -> {a['fps']:5.1f} fps | split "
              f"{b['detect_ms']:5.1f} ({b['p90_ms']:.1f}) -> {b['fps']:5.1f} fps | hands {a['hands']:.1f} / "
              f"{b['hands']:.1f} | split / two-hand time {b['detect_ms'] / a['detect_ms']:.2f}")
    print("  model = MediaPipe detect_for_video; wrapper = our image check + result conversion;"
          " post = fingertip 3D + classify + event;\n  sim frames: MediaPipe finds no hands in the sim's"
          " hand meshes, so post runs on the simulator's own hand observations")



def bench_feed_table(sources: dict, seconds: float) -> None:
    print(f"\n2. camera at {CAMERA_FPS:.0f} fps for {seconds:g} s, in process (latency = capture stamp -> "
          "dialog event, ms)")
    print(f"  {'source':6s} {'tracker':8s} {'queue':18s} {'sent':>5s} {'done':>5s} {'dropped':>8s} {'fps':>5s} {'p50':>7s} "
          f"{'p99':>7s} {'max':>7s} {'p50 1st/2nd half':>17s} {'cpu%':>5s} {'rss MB':>7s}")
    for name, frames in sources.items():
        for tracker_kind, kind in (("two-hand", "latest-frame-wins"), ("two-hand", "naive FIFO"),
                                   ("split", "latest-frame-wins")):
            r = bench_feed(kind, frames, seconds, name == "sim", tracker_kind)
            print(f"  {name:6s} {tracker_kind:8s} {kind:18s} {r['sent']:5d} {r['processed']:5d} {r['dropped']:8d} {r['fps']:5.1f} "
                  f"{r['p50']:7.0f} {r['p99']:7.0f} {r['max']:7.0f} {r['p50_first']:8.0f}/{r['p50_last']:<8.0f} "
                  f"{r['cpu']:5.0f} {r['rss_mb']:7.0f}")
    print("  (naive FIFO 'dropped' = frames still queued when the camera stopped: its backlog)")



def bench_zenoh_table(sources: dict, seconds: float) -> None:
    print(f"\n3. over zenoh, 3 processes (camera publisher -> `labelbot driver hands` -> receiver), "
          f"{seconds:g} s at {CAMERA_FPS:.0f} fps")
    for name in sources:
        for split in (False, True):
            r = bench_zenoh(name, seconds, split)
            cpu = ", ".join(f"{k} {v:.0f}%" for k, v in r["cpu"].items())
            rss = ", ".join(f"{k} {v:.0f}" for k, v in r["rss_mb"].items())
            print(f"  {name:6s} {'split' if split else 'two-hand':8s} sent {r['sent']} received "
                  f"{r['processed']} dropped {r['dropped']} fps {r['fps']:.1f} latency p50 {r['p50']:.0f} "
                  f"p99 {r['p99']:.0f} max {r['max']:.0f} ms")
            print(f"         cpu: {cpu}; peak rss MB: {rss}")


if __name__ == "__main__":
    sys.exit(main())
