"""CPU budget of the labeling stack per dialog phase, real processes over zenoh on loopback.

Run: python benchmarks/cpu_budget.py [--gate on,previous,off,awake30,socket,inproc,inproc-bgra] [--idle-s 20]
       [--stops 3] [--fps 30] [--color jpeg|raw] [--json FILE]

``--gate inproc`` / ``inproc-bgra``: one process, the service as the shipped systemd unit runs it
(``inproc_service``: the camera, the real MediaPipe model and pocketsphinx in the service's process,
composed with ``build_drivers`` and ``ServiceNode`` as ``labelbot run`` composes them). The other
modes run the drivers as processes of their own (each measured: user + system CPU seconds from
/proc per second of phase):

* ``service``: ``labelbot run`` with every input over zenoh (the robot's service, unchanged);
* ``hands``: ``labelbot driver hands``: the real MediaPipe model (split tracker, the default), with
  the ``[hands]`` rate keys of each ``--gate`` mode (``GATE_MODES``);
* ``speech``: ``labelbot driver speech`` with pocketsphinx listening to a pinned 16 kHz noise WAV
  paced like a microphone (the person's words are put on the speech key by this script: there is
  no recorded voice here);
* ``camera``: a camera process of this script: pinned 1280x720 RGB-D frames from memory at 30 fps,
  published as the camera driver does (``publish_driver``: CDR encoding and zenoh). With ``--color jpeg``
  (the default) each frame's color is a JPEG's bytes, as a Kinect's MJPEG, decoded by whoever reads
  it first (in-process: the hand model at its rate; over zenoh the JPEG is sent as it came, as the Kinect
  driver's process sends it, and the hands process and the service decode what they use). It shows the
  frame the person would give for the dialog state it reads on the bus: the right index fingertip
  (photo tests/data/hand_gestures/point_index_03.jpg) on the point asked for and the left fist
  (fist_01.jpg) held, depth a plane at the point's depth; in the other states the hands stay up
  in view (both tracked: the worst case for the model) in front of a box scene, the right pointing and
  the left a fist, which is no command there (idle's is the right thumb up, the others' the open palm).

This script itself is the rest of the world and is not counted: it publishes SLAM poses (30 Hz)
and odometry (30 Hz; a base that drives 3 s to each goal, then stands), says "start" and "mug end",
sends ``scan`` by remote control in ``ready``, and samples the processes' CPU every 0.25 s with
the dialog state the service last published. Latency while pointing: capture stamp -> the hands
message here, and capture -> the service's countdown (the dialog event of that frame), p50 / p99.

One session per ``--gate`` value, same run, same inputs: idle, name, the six points, validate,
ready, the scan with ``--stops`` stops (a save at each halt), done, idle again.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import pathlib
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
import wave

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "hand_gestures"
WIDTH, HEIGHT, FPS = 1280, 720, 30.0
FX = FY = 610.0
CX, CY = (WIDTH - 1) / 2, (HEIGHT - 1) / 2
# the box the person teaches, in the camera's optical frame (x right, y down, z forward), metres
POINTS_M = {"P0": (-0.3, 0.0, 1.0), "P1": (-0.3, -0.2, 1.0), "P2": (0.0, -0.2, 1.0),
            "P3": (0.0, -0.2, 1.25), "Aux1": (-0.2, -0.2, 1.0), "Aux2": (-0.1, -0.2, 1.0)}
PHASE_OF = {"idle": "idle", "name": "name", "clash": "name", "validate": "validate", "rejected": "validate",
            "ready": "ready", "scan": "scan", "save": "save", "done": "done", "paused": "paused",
            **{p: "pointing" for p in POINTS_M}}
PHASES = ("idle", "name", "pointing", "validate", "ready", "scan", "save", "done")
PROCS = ("camera", "hands", "speech", "service")
SAMPLE_S = 0.25
RELEASE_S = 0.5                 # after each state change the left hand is open this long ...
# ... and at each point 0-99 ms longer (pinned, spread evenly): a person's fist does not keep step with
# the model's watch schedule, which starts at the state change
RELEASE_AT = {name: RELEASE_S + 0.1 * ((0.618034 * i) % 1.0) for i, name in enumerate(POINTS_M, 1)}
TICK_S = os.sysconf("SC_CLK_TCK")
HOLD_S = 1.0                    # the dialog's default hold_s
# --gate values: (what the table calls it, [hands] keys, [zenoh] keys)
PREVIOUS_HANDS = ('full_rate_states = ["name", "clash", "P0", "P1", "P2", "P3", "Aux1", "Aux2", "validate", "ready"]\n'
                  'wake_on = "hand"\nwake_s = 2.0\n')
GATE_MODES = {
    "on": ("the default: watch rates, wake on a command, 15 Hz awake", "", ""),
    "previous": ("the previous default: every frame in the commanding states, idle woken by any hand",
                 PREVIOUS_HANDS + "awake_rate_hz = 0.0\n", ""),
    "off": ("gate = false: every frame", "", ""),
    "awake30": ("the default with every frame awake (awake_rate_hz = 0)", "awake_rate_hz = 0.0\n", ""),
    "socket": ("the default, frames through the socket ([zenoh] shared_memory = \"off\")", "",
               'shared_memory = "off"\n'),
    "inproc": ("the default, the drivers in the service's process (the shipped systemd unit's layout), "
               "the camera's JPEG decoded by its first reader", "", ""),
    "inproc-bgra": ("the default in the service's process, every JPEG decoded by the camera thread "
                    "(the Kinect's color_format = \"bgra\")", "", ""),
}
INPROC = ("inproc", "inproc-bgra")    # the modes with one process


# ------------------------------------------------------------------ pinned inputs

def _rgb(name: str) -> np.ndarray:
    import cv2
    return cv2.cvtColor(cv2.imread(str(DATA / name)), cv2.COLOR_BGR2RGB)


def make_frames(out: pathlib.Path) -> None:
    """The camera's frames per dialog state, into ``out`` (an .npz): found by running the real model."""
    import cv2

    from labelbot.drivers.hands_split import hand_tracker
    pointing = cv2.resize(_rgb("point_index_03.jpg")[100:600, 20:300], None, fx=0.8, fy=0.8,
                          interpolation=cv2.INTER_AREA)
    fist = _rgb("fist_01.jpg")[207:521, 490:765]
    palm = _rgb("open_palm_02.jpg")[219:600, 470:760]
    rng = np.random.default_rng(17)
    background = rng.normal(120, 12, (HEIGHT, WIDTH, 3)).clip(0, 255).astype(np.uint8)

    def compose(tip_uv: np.ndarray, tip_offset: np.ndarray, with_fist: bool = True) -> np.ndarray:
        """The right index tip at ``tip_uv``; the left hand a fist, or open."""
        im = background.copy()
        u0, v0 = (np.round(tip_uv - tip_offset)).astype(int)
        h, w = pointing.shape[:2]
        a0, b0, a1, b1 = max(u0, 0), max(v0, 0), min(u0 + w, WIDTH), min(v0 + h, HEIGHT)
        im[b0:b1, a0:a1] = pointing[b0 - v0:b1 - v0, a0 - u0:a1 - u0]
        left = fist if with_fist else palm
        im[300:300 + left.shape[0], 950:950 + left.shape[1]] = left
        return im

    tracker = hand_tracker(None, split=True)
    probe = np.array([300.0, 200.0])
    obs = None
    for k in range(3):
        obs = tracker.detect(compose(probe, np.zeros(2)), 1_000_000_000 + k * 33_333_333, k)
    right = obs.hand("right") if obs else None
    tracker.close()
    if right is None:
        raise SystemExit("the hand model found no right hand in the pinned pointing photo")
    offset = right.landmarks_px[8] - probe                     # the fingertip inside the pasted photo
    frames: dict[str, np.ndarray] = {}
    for name, (x, y, z) in POINTS_M.items():
        tip = np.array([CX + FX * x / z, CY + FY * y / z])
        frames[f"{name}_color"] = compose(tip, offset)
        frames[f"{name}_depth"] = np.full((HEIGHT, WIDTH), int(round(z * 1000)), np.uint16)
        # before each point's hold the person still has the left hand open (a command fires once per hold)
        frames[f"{name}_open_color"] = compose(tip, offset, with_fist=False)
        frames[f"{name}_open_depth"] = frames[f"{name}_depth"]
    # the other states: hands up at P1's place, a box (front face at 1.0 m) before a wall at 1.6 m
    scene = np.full((HEIGHT, WIDTH), 1600, np.uint16)
    u = [CX + FX * x / 1.0 for x in (-0.3, 0.0)]
    v = [CY + FY * y / 1.0 for y in (-0.2, 0.0)]
    scene[int(v[0]):int(v[1]), int(u[0]):int(u[1])] = 1000
    frames["other_color"] = frames["P1_color"]
    frames["other_depth"] = scene
    frames["other_open_color"] = frames["P1_open_color"]
    frames["other_open_depth"] = scene
    np.savez(out, **frames)


def make_noise_wav(path: pathlib.Path, seconds: float) -> None:
    """Pinned low room noise (about -50 dBFS), 16 kHz mono 16-bit, what an idle microphone hears."""
    rng = np.random.default_rng(5)
    samples = (rng.normal(0.0, 100.0, int(seconds * 16000))).clip(-32768, 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(samples.tobytes())


def write_configs(tmp: pathlib.Path, mode: str, stops: int) -> tuple[pathlib.Path, pathlib.Path]:
    from labelbot.wire.bus import free_port
    robot = f"cpu{uuid.uuid4().hex[:6]}"
    port = free_port()
    common = (f'[robot]\nname = "{robot}"\n[zenoh]\nport = {port}\n{GATE_MODES[mode][2]}'
              f'[dataset]\nroot = "{tmp / "data"}"\n'
              f'[geometry]\ncontact = "centre"\n'          # the frames' depth is a plane at the fingertip
              f'[scan]\nplan = "around"\ncount = {stops}\n')
    hands = f'gate = {"false" if mode == "off" else "true"}\n' + GATE_MODES[mode][1]
    service = tmp / "service.toml"
    inputs = ('[hands]\ndriver = "mediapipe"\n' + hands + '[speech]\ndriver = "pocketsphinx"\n' if mode in INPROC
              else '[hands]\ndriver = "zenoh"\n' + hands + '[speech]\ndriver = "zenoh"\n')
    service.write_text(common + '[camera]\ndriver = "zenoh"\n' + inputs    # in-process: the camera is replaced
                       + '[slam]\ndriver = "zenoh"\n[base]\ndriver = "zenoh"\n')
    drivers = tmp / "drivers.toml"
    drivers.write_text(common + '[hands]\ndriver = "mediapipe"\n' + hands + '[speech]\ndriver = "pocketsphinx"\n')
    return service, drivers


# ------------------------------------------------------------------ the camera, the camera process, the in-process service

def load_frames(frames_path: str, color: str) -> dict[str, tuple[np.ndarray | bytes, np.ndarray]]:
    """The frames per state; with ``color`` "jpeg" the color as a JPEG's bytes (what a Kinect's MJPEG gives)."""
    import cv2
    data = np.load(frames_path)
    out: dict[str, tuple[np.ndarray | bytes, np.ndarray]] = {}
    for name in (*POINTS_M, "other"):
        for key in (name, f"{name}_open"):
            rgb = data[f"{key}_color"]
            if color == "jpeg":
                ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
                out[key] = (buf.tobytes(), data[f"{key}_depth"])
            else:
                out[key] = (rgb, data[f"{key}_depth"])
    return out


class CountingDecode:
    """The Kinect driver's JPEG decode, counted."""

    def __init__(self) -> None:
        from labelbot.wire.messages import jpeg_to_rgb
        self.decode, self.calls = jpeg_to_rgb, 0

    def __call__(self, data: bytes) -> np.ndarray:
        self.calls += 1
        return self.decode(data)


class DialogFollower:
    """The dialog state last heard on the bus, and when it changed (what the person reacts to)."""

    def __init__(self, bus) -> None:
        from labelbot.wire import messages as msg
        self.state, self.changed = "idle", 0.0
        bus.subscribe("dialog_state", self._on_state, lambda r: msg.decode_json(r.payload, "dialog_state"))

    def _on_state(self, s: dict) -> None:
        if s["state"] != self.state:
            self.state, self.changed = s["state"], time.monotonic()

    def frame_name(self) -> str:
        name = self.state if self.state in POINTS_M else "other"
        return name + "_open" if time.monotonic() - self.changed < RELEASE_AT.get(name, RELEASE_S) else name


def state_camera(frames: dict, follower: DialogFollower, fps: float, decode: CountingDecode | None = None,
                 eager: bool = False):
    """A Camera (the driver interface) sending the frame the person shows for the dialog's state, ``fps``
    a second, stamped when sent. The frames are in memory; where they are JPEG bytes they go out as the
    Kinect driver's ``EncodedColorFrame`` (decoded by the first reader), or decoded here (``eager``)."""
    from labelbot.drivers.interfaces import Camera
    from labelbot.wire.types import CameraIntrinsics, EncodedColorFrame, RGBDFrame

    intr = CameraIntrinsics.from_pinhole(WIDTH, HEIGHT, FX, FY, CX, CY)

    class StateCamera(Camera):
        def __init__(self) -> None:
            self._stop = threading.Event()
            self._thread: threading.Thread | None = None

        @property
        def intrinsics(self) -> CameraIntrinsics:
            return intr

        def start(self, sink) -> None:
            def run() -> None:
                seq, t_next = 0, time.monotonic()
                while not self._stop.is_set():
                    color, depth = frames[follower.frame_name()]
                    stamp, frame_id = time.time_ns(), "camera_color_optical_frame"
                    if isinstance(color, bytes) and decode is not None and not eager:
                        sink(EncodedColorFrame(stamp_ns=stamp, encoded=color, decode=decode, depth_mm=depth,
                                               intrinsics=intr, frame_id=frame_id, seq=seq))
                    else:
                        rgb = decode(color) if isinstance(color, bytes) and decode is not None else color
                        sink(RGBDFrame(stamp_ns=stamp, color_rgb=rgb, depth_mm=depth, intrinsics=intr,
                                       frame_id=frame_id, seq=seq))
                    seq += 1
                    t_next += 1.0 / fps
                    self._stop.wait(max(0.0, t_next - time.monotonic()))
            self._thread = threading.Thread(target=run, name="state-camera", daemon=True)
            self._thread.start()

        def stop(self) -> None:
            self._stop.set()
            if self._thread is not None:
                self._thread.join(5.0)

    return StateCamera()


def camera_process(config: str, frames_path: str, fps: float = FPS, color: str = "jpeg") -> int:
    """The camera driver's process: publishes the state camera's frames as ``labelbot driver camera`` does."""
    from labelbot.drivers.zenoh_io import publish_driver
    from labelbot.service.config.loader import load_config
    from labelbot.wire.bus import Bus, service_endpoints

    cfg = load_config(config)
    frames = load_frames(frames_path, color)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_endpoints(cfg)[0], connect_timeout_s=0.5) as bus:
        # a JPEG frame goes out as it came (camera_color_jpeg), a raw one as camera_color
        with publish_driver(bus, state_camera(frames, DialogFollower(bus), fps, CountingDecode())):
            stop.wait()
    return 0


def inproc_service(config: str, frames_path: str, wav: str, fps: float, latency_out: str, color: str = "jpeg",
                   eager: bool = False) -> int:
    """The robot's layout: ``labelbot run`` with its drivers in its own process (the shipped systemd unit's).

    The service is composed as ``labelbot run`` composes it (``build_drivers`` and ``ServiceNode``), with
    the real MediaPipe model and pocketsphinx in this process; only the camera is this script's state
    camera, in place of the Kinect. The tracker is wrapped to record capture -> hands latency, written
    to ``latency_out`` (JSON) at the end.
    """
    from labelbot.drivers.interfaces import HandTracker, Speech
    from labelbot.drivers.zenoh_io import ZenohSpeech
    from labelbot.service.adapters.driver_factory import build_driver, build_drivers
    from labelbot.service.adapters.logs import setup_logging
    from labelbot.service.adapters.node import ServiceNode
    from labelbot.service.config.loader import load_config
    from labelbot.wire.bus import Bus

    setup_logging("info")
    cfg = load_config(config)
    frames = load_frames(frames_path, color)
    decode = CountingDecode()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    latency: list[tuple[str, float]] = []

    class TimedTracker(HandTracker):
        def __init__(self, inner: HandTracker, follower: DialogFollower) -> None:
            self.inner, self.follower = inner, follower

        def detect(self, color_rgb, stamp_ns: int, frame_seq: int = 0):
            obs = self.inner.detect(color_rgb, stamp_ns, frame_seq)
            latency.append((self.follower.state, (time.time_ns() - stamp_ns) / 1e6))
            return obs

        def close(self) -> None:
            self.inner.close()

    class BothSpeech(Speech):
        """pocketsphinx on the microphone's noise (its CPU is the stack's), and the person's words, which
        this script says on the bus (there is no recorded voice here)."""

        def __init__(self, *parts: Speech) -> None:
            self.parts = parts

        def start(self, sink) -> None:
            for part in self.parts:
                part.start(sink)

        def stop(self) -> None:
            for part in self.parts:
                part.stop()

    with Bus(cfg) as bus:
        bus.advertise("benchmark")
        follower = DialogFollower(bus)
        drivers = build_drivers(cfg, bus)
        drivers["camera"] = state_camera(frames, follower, fps, decode, eager)
        drivers["speech"] = BothSpeech(build_driver("speech", cfg, wav), ZenohSpeech(bus))
        drivers["tracker"] = TimedTracker(drivers["tracker"], follower)
        node = ServiceNode(cfg, bus, drivers)
        node.start()
        stop.wait()
        threads = thread_cpu()
        node.stop()
    pathlib.Path(latency_out).write_text(json.dumps({"latency": latency, "threads": threads, "decodes": decode.calls}))
    return 0


def thread_cpu() -> dict[str, float]:
    """CPU seconds of this process's threads so far, by name: the Python name where the thread is a
    Python thread (numbered suffixes merged), else the kernel's (native threads: the model's, zenoh's)."""
    import re
    names = {t.native_id: t.name for t in threading.enumerate()}
    out: dict[str, float] = collections.defaultdict(float)
    for task in pathlib.Path("/proc/self/task").iterdir():
        try:
            stat = (task / "stat").read_text()
            comm = (task / "comm").read_text().strip()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        name = names.get(int(task.name), comm)
        name = re.sub(r"^Thread-\d+ \((.*)\)$", r"\1", name)       # threading's default names
        name = re.sub(r"[-_ ]?\d+$", "", name) or comm
        out[name] += (int(fields[11]) + int(fields[12])) / TICK_S
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


# ------------------------------------------------------------------ measuring

def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc/<pid>/stat)."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / TICK_S


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


class World:
    """SLAM, the base and the person, as this script plays them; records state, CPU and latency."""

    def __init__(self, bus) -> None:
        from labelbot.wire import messages as msg
        self.bus, self.msg = bus, msg
        self.lock = threading.Condition()
        self.state: str | None = None
        self.states: list[tuple[float, str]] = []
        self.goal: tuple[int, float] | None = None       # goal id, time it was received
        self.stop = threading.Event()
        self.hands_latency_ms: list[tuple[str, float]] = []
        self.countdown_latency_ms: list[float] = []
        self.last_hands_stamp: int | None = None
        self.heard: list[str] = []
        self.seen: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
        bus.subscribe("dialog_state", self._on_state, lambda r: msg.decode_json(r.payload, "dialog_state"))
        bus.subscribe("hands", self._on_hands, lambda r: msg.hands_from_json(r.payload))
        bus.subscribe("countdown", self._on_countdown, lambda r: msg.decode_json(r.payload, "countdown"))
        bus.subscribe("base_goal", self._on_goal)
        bus.subscribe("speech", self._on_speech, lambda r: msg.utterance_from_json(r.payload))
        self.tokens = [bus.declare_alive("slam"), bus.declare_alive("base")]
        self.threads = [threading.Thread(target=self._publish_loop, daemon=True)]
        for t in self.threads:
            t.start()

    def _on_state(self, s: dict) -> None:
        with self.lock:
            if s["state"] != self.state:
                self.states.append((time.monotonic(), s["state"]))
            self.state = s["state"]
            self.lock.notify_all()

    def _on_hands(self, obs) -> None:
        now = time.time_ns()
        with self.lock:
            self.last_hands_stamp = obs.stamp_ns
            self.hands_latency_ms.append((self.state or "", (now - obs.stamp_ns) / 1e6))
            self.seen[self.state or ""][tuple(sorted(h.handedness for h in obs.hands))] += 1

    def _on_countdown(self, c: dict) -> None:
        with self.lock:
            if self.last_hands_stamp is not None and PHASE_OF.get(self.state or "") == "pointing":
                self.countdown_latency_ms.append((c["stamp_ns"] - self.last_hands_stamp) / 1e6)

    def _on_goal(self, rec) -> None:
        with self.lock:
            if rec.deleted:
                self.goal = None
            else:
                self.goal = (self.msg.base_goal_from_cdr(rec.payload, rec.attachment).goal_id, time.monotonic())

    def _on_speech(self, u) -> None:
        if u.source != "cpu_budget":
            self.heard.append(u.text)

    def _publish_loop(self) -> None:
        from labelbot.wire.types import OdometrySample, SlamPose
        msg = self.msg
        pose = np.eye(4)
        t_next = time.monotonic()
        while not self.stop.is_set():
            now_ns = time.time_ns()
            self.bus.publish("slam_pose", msg.slam_pose_to_cdr(SlamPose(stamp_ns=now_ns, T_world_camerabase=pose)))
            with self.lock:
                goal = self.goal
            moving = goal is not None and time.monotonic() - goal[1] < 3.0
            payload, att = msg.odometry_to_cdr(OdometrySample(now_ns, 0.3 if moving else 0.0, 0.0,
                                                              goal_id=goal[0] if goal else None))
            self.bus.publish("base_odom", payload, attachment=att)
            t_next += 1.0 / FPS
            self.stop.wait(max(0.0, t_next - time.monotonic()))

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(5.0)

    def say(self, text: str) -> None:
        from labelbot.wire.types import Utterance
        self.bus.publish("speech", self.msg.utterance_to_json(Utterance(time.time_ns(), text, True, "cpu_budget")),
                         self.msg.JSON)

    def wait_state(self, states: tuple[str, ...], timeout_s: float) -> str:
        with self.lock:
            if not self.lock.wait_for(lambda: self.state in states, timeout=timeout_s):
                print({k: dict(v) for k, v in self.seen.items()}, file=sys.stderr)
                raise SystemExit(f"the dialog did not reach {' / '.join(states)} within {timeout_s:g} s "
                                 f"(it is in {self.state}; states so far: {[s for _, s in self.states]})")
            return self.state or ""


def run_session(mode: str, idle_s: float, stops: int, frames_path: pathlib.Path, wav: pathlib.Path,
                tmp: pathlib.Path, fps: float = FPS, color: str = "jpeg") -> dict:
    from labelbot.service.adapters.remote import ControlClient
    from labelbot.service.config.loader import load_config
    from labelbot.wire.bus import Bus

    run_dir = tmp / f"gate_{mode}"
    run_dir.mkdir()
    service_cfg, drivers_cfg = write_configs(run_dir, mode, stops)
    env = {**os.environ, "XDG_RUNTIME_DIR": str(run_dir)}
    cli = [sys.executable, "-m", "labelbot.service.cli"]
    logs = {k: open(run_dir / f"{k}.log", "w") for k in (PROCS if mode not in INPROC else ("service",))}
    latency_out = run_dir / "latency.json"
    procs: dict[str, subprocess.Popen] = {}
    samples: list[tuple[float, str | None, dict[str, float]]] = []
    cfg = load_config(service_cfg)
    try:
        # the drivers first (zenoh retries their connection), so the service finds the camera at start
        if mode in INPROC:           # one process: the service with its drivers
            procs["service"] = subprocess.Popen([sys.executable, __file__, "--role", "service", "--config",
                                                 str(service_cfg), "--frames", str(frames_path), "--fps", str(fps),
                                                 "--wav", str(wav), "--latency-out", str(latency_out),
                                                 "--color", color, *(["--eager"] if mode == "inproc-bgra" else [])],
                                                env=env, stdout=logs["service"], stderr=subprocess.STDOUT)
        else:
            procs["camera"] = subprocess.Popen([sys.executable, __file__, "--role", "camera", "--config",
                                                str(drivers_cfg), "--frames", str(frames_path), "--fps", str(fps),
                                                "--color", color],
                                               env=env, stdout=logs["camera"], stderr=subprocess.STDOUT)
        if mode not in INPROC:
            procs["hands"] = subprocess.Popen([*cli, "driver", "hands", "--config", str(drivers_cfg)], env=env,
                                              stdout=logs["hands"], stderr=subprocess.STDOUT)
            procs["speech"] = subprocess.Popen([*cli, "driver", "speech", "--config", str(drivers_cfg),
                                                "--input", str(wav)], env=env,
                                               stdout=logs["speech"], stderr=subprocess.STDOUT)
            time.sleep(2.0)
            procs["service"] = subprocess.Popen([*cli, "run", "--config", str(service_cfg)], env=env,
                                                stdout=logs["service"], stderr=subprocess.STDOUT)
        with Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{cfg.zenoh.port}",)) as bus:
            world = World(bus)
            try:
                for kind in procs:
                    if not bus.wait_alive(kind, 90.0):
                        raise SystemExit(f"the {kind} process did not start: "
                                         f"{(run_dir / f'{kind}.log').read_text()[-2000:]}")
                world.wait_state(("idle",), 30.0)
                time.sleep(3.0)            # the model loads on the first frames: not part of any phase

                sampling = threading.Event()

                def sample_loop() -> None:
                    while not sampling.is_set():
                        with world.lock:
                            state = world.state
                        samples.append((time.monotonic(), state,
                                        {k: cpu_seconds(procs[k].pid) if k in procs else 0.0 for k in PROCS}))
                        sampling.wait(SAMPLE_S)
                sampler = threading.Thread(target=sample_loop, daemon=True)
                sampler.start()
                t_start = time.monotonic()
                time.sleep(idle_s)
                world.say("start")
                world.wait_state(("name",), 10.0)
                time.sleep(5.0)
                world.say("mug end")
                world.wait_state(("P0",), 10.0)
                if world.wait_state(("ready", "rejected"), 90.0) == "rejected":
                    raise SystemExit("the box was rejected: the pinned points do not make a box")
                time.sleep(2.0)
                ControlClient(bus).request("scan", None, 10.0)
                world.wait_state(("done",), 60.0 + 10.0 * stops)
                world.wait_state(("idle",), 30.0)
                time.sleep(5.0)
                sampling.set()
                sampler.join()
                session_s = time.monotonic() - t_start
            finally:
                world.close()
            stamps_views = len(list((run_dir / "data").rglob("color.png")))
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs.values():
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        for f in logs.values():
            f.close()
    threads: dict[str, float] = {}
    if mode in INPROC:                   # no hands messages cross a process: the service's own record
        record = json.loads(latency_out.read_text()) if latency_out.exists() else {"latency": [], "threads": {}}
        world.hands_latency_ms = [tuple(x) for x in record["latency"]]
        threads = record["threads"]
    r = summarize(mode, samples, world, session_s, stamps_views)
    r["threads_cpu_s"] = threads
    if mode in INPROC:
        r["jpeg_decodes"] = record.get("decodes")
    return r


def summarize(mode: str, samples, world: World, session_s: float, views: int) -> dict:
    per_phase: dict[str, dict[str, float]] = {p: {k: 0.0 for k in PROCS} for p in PHASES}
    time_in: dict[str, float] = {p: 0.0 for p in PHASES}
    windows: list[tuple[str, float]] = []            # (phase, total cores over one sample interval)
    for (t0, state, c0), (t1, _, c1) in zip(samples, samples[1:]):
        phase = PHASE_OF.get(state or "", "idle")
        if phase not in per_phase:
            continue
        dt = t1 - t0
        time_in[phase] += dt
        total = 0.0
        for k in PROCS:
            d = c1[k] - c0[k]
            per_phase[phase][k] += d
            total += d
        windows.append((phase, total / dt))
    cores = {p: {k: (per_phase[p][k] / time_in[p] if time_in[p] else float("nan")) for k in PROCS}
             for p in PHASES}
    all_time = sum(time_in.values())
    session = {k: sum(per_phase[p][k] for p in PHASES) / all_time for k in PROCS}
    # peak while pointing: the highest 1 s mean (4 consecutive samples) of all processes together
    point = [c for p, c in windows if p == "pointing"]
    per_s = int(round(1.0 / SAMPLE_S))
    peak = max((statistics.fmean(point[i:i + per_s]) for i in range(max(1, len(point) - per_s + 1))),
               default=float("nan"))
    pointing_lat = [ms for s, ms in world.hands_latency_ms if PHASE_OF.get(s) == "pointing"]
    # each point: the camera shows the left fist RELEASE_AT[point] after the state changed; the dialog holds
    # HOLD_S; what is left until the next state is the time to see the fist and to fire
    confirm_ms = [1000.0 * (t1 - t0 - RELEASE_AT[s0] - HOLD_S) for (t0, s0), (t1, _) in zip(world.states, world.states[1:])
                  if s0 in POINTS_M]
    return {"gate": mode, "seconds": time_in, "cores": cores, "session": session,
            "session_total": sum(session.values()), "pointing_peak_1s": peak, "session_s": session_s,
            "views": views, "states": [s for _, s in world.states],
            "hands_latency_pointing_ms": {"n": len(pointing_lat), "p50": pct(pointing_lat, 50),
                                          "p99": pct(pointing_lat, 99)},
            "countdown_latency_ms": {"n": len(world.countdown_latency_ms),
                                     "p50": pct(world.countdown_latency_ms, 50),
                                     "p99": pct(world.countdown_latency_ms, 99)},
            "confirm_overhead_ms": {"n": len(confirm_ms), "p50": pct(confirm_ms, 50), "p99": pct(confirm_ms, 99),
                                    "max": max(confirm_ms, default=float("nan"))},
            "hands_messages": {p: sum(1 for s, _ in world.hands_latency_ms if PHASE_OF.get(s) == p) for p in PHASES},
            "speech_heard_from_noise": list(world.heard)}


def print_result(r: dict) -> None:
    label = GATE_MODES[r["gate"]][0]
    print(f"\n[hands] {label}: session {r['session_s']:.0f} s, "
          f"{r['views']} views saved; states: {' '.join(r['states'])}")
    print("| phase | seconds | camera | hands | speech | service | total | hands msgs / s |")
    print("|---|---|---|---|---|---|---|---|")
    for p in PHASES:
        secs = r["seconds"][p]
        if not secs:
            continue
        c = r["cores"][p]
        print(f"| {p} | {secs:.1f} | " + " | ".join(f"{c[k]:.2f}" for k in PROCS)
              + f" | **{sum(c.values()):.2f}** | {r['hands_messages'][p] / secs:.1f} |")
    s = r["session"]
    print(f"| session | {sum(r['seconds'].values()):.1f} | " + " | ".join(f"{s[k]:.2f}" for k in PROCS)
          + f" | **{r['session_total']:.2f}** | |")
    h, c = r["hands_latency_pointing_ms"], r["countdown_latency_ms"]
    print(f"pointing: peak 1 s {r['pointing_peak_1s']:.2f} cores; capture -> hands message p50 {h['p50']:.0f} / "
          f"p99 {h['p99']:.0f} ms (n={h['n']}); hands -> countdown p50 {c['p50']:.1f} / p99 {c['p99']:.1f} ms "
          f"(n={c['n']}); pocketsphinx heard in the noise: {r['speech_heard_from_noise'] or 'nothing'}")
    f = r["confirm_overhead_ms"]
    print(f"confirming a point: left fist shown -> next point, minus the {HOLD_S:g} s hold: p50 {f['p50']:.0f} / "
          f"max {f['max']:.0f} ms (n={f['n']})")
    if r.get("jpeg_decodes") is not None:
        print(f"JPEG frames decoded in the service's process over the whole run: {r['jpeg_decodes']}")
    if r.get("threads_cpu_s"):
        print("the service's threads over the whole run (start included), CPU s: "
              + ", ".join(f"{k} {v:.1f}" for k, v in list(r["threads_cpu_s"].items())[:12]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gate", default="on,previous,off",
                    help="sessions to run, comma-separated: " + "; ".join(f"{k}: {v[0]}" for k, v in GATE_MODES.items()))
    ap.add_argument("--idle-s", type=float, default=20.0, help="idle time before 'start'")
    ap.add_argument("--stops", type=int, default=3, help="scan stops after the labeling spot")
    ap.add_argument("--fps", type=float, default=FPS, help="the camera's frame rate (the issue's target is at 30)")
    ap.add_argument("--color", default="jpeg", choices=("jpeg", "raw"),
                    help="the camera's color: JPEG bytes as a Kinect's MJPEG (decoding them is in the cost; the "
                    "default) or raw RGB from memory (no decoding anywhere: the figures before the lazy decode)")
    ap.add_argument("--eager", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", help="write the results here too")
    ap.add_argument("--workdir", help="keep the sessions, configs and process logs here (default: a temporary folder)")
    ap.add_argument("--role", default="main", choices=("main", "camera", "service"), help=argparse.SUPPRESS)
    ap.add_argument("--config", help=argparse.SUPPRESS)
    ap.add_argument("--frames", help=argparse.SUPPRESS)
    ap.add_argument("--wav", help=argparse.SUPPRESS)
    ap.add_argument("--latency-out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "camera":
        return camera_process(args.config, args.frames, args.fps, args.color)
    if args.role == "service":
        return inproc_service(args.config, args.frames, args.wav, args.fps, args.latency_out, args.color, args.eager)
    gates = [g.strip() for g in args.gate.split(",")]
    if not gates or any(g not in GATE_MODES for g in gates):
        print(f"cpu_budget: --gate takes {', '.join(GATE_MODES)}, comma-separated", file=sys.stderr)
        return 2
    load0 = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores; load average {load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f}; "
          f"camera {WIDTH}x{HEIGHT} at {args.fps:g} fps, color {args.color}")
    results = []
    with tempfile.TemporaryDirectory(prefix="cpu_budget_") as tmp_name:
        tmp = pathlib.Path(args.workdir or tmp_name)
        tmp.mkdir(parents=True, exist_ok=True)
        frames_path = tmp / "frames.npz"
        make_frames(frames_path)
        wav = tmp / "noise.wav"
        make_noise_wav(wav, 600.0)
        for g in gates:
            r = run_session(g, args.idle_s, args.stops, frames_path, wav, tmp, args.fps, args.color)
            r["fps"], r["color"] = args.fps, args.color
            print_result(r)
            results.append(r)
    load1 = os.getloadavg()
    print(f"\nload average at the end {load1[0]:.2f} / {load1[1]:.2f} / {load1[2]:.2f}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"load": [load0, load1], "runs": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
