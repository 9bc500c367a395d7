"""The Kinect driver against the real Azure Kinect SDK on a real k4arecorder recording (tests/data/
azure_kinect_recording: a mug on a table, one capture, MIT).

Runs in the Kinect's environment (`bash deploy/setup.sh --kinect --test`; pyk4a-bundle brings the SDK and
needs NumPy 1, so it is its own venv): `.venv-kinect/bin/python -m pytest tests/test_k4a_playback.py`, as
.ci/run's Kinect step does with LABELBOT_REQUIRE_K4A=1 (then a missing pyk4a fails instead of skipping).
In the main environment (no pyk4a) the whole module is skipped.
"""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest

if os.environ.get("LABELBOT_REQUIRE_K4A"):
    import pyk4a
else:
    pyk4a = pytest.importorskip("pyk4a", reason="the Kinect environment's tests (bash deploy/setup.sh --kinect --test)",
                                exc_type=ImportError)

import service_util as su_run  # noqa: E402 - after the module's skip

from labelbot.drivers.camera_k4a_playback import KinectPlaybackCamera  # noqa: E402
from labelbot.drivers.interfaces import DriverError  # noqa: E402
from labelbot.wire.bus import free_port  # noqa: E402
from labelbot.wire.types import EncodedColorFrame  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data" / "azure_kinect_recording"
RECORDING = DATA / "recording.mkv"
BIN = pathlib.Path(sys.executable).with_name("labelbot")
CT = pyk4a.CalibrationType


def frames_of(camera: KinectPlaybackCamera, n: int, timeout_s: float = 60.0) -> list:
    got, done = [], threading.Event()

    def sink(frame) -> None:
        got.append(frame)
        if len(got) >= n:
            done.set()

    camera.start(sink)
    try:
        assert done.wait(timeout_s), f"only {len(got)} of {n} frames"
    finally:
        camera.stop()
    return got[:n]


@pytest.fixture(scope="module")
def registered():
    """The recording's one frame, played through the driver (depth registered as ``auto`` chooses)."""
    camera = KinectPlaybackCamera(str(RECORDING), rate="fast", progress=False)
    frame = frames_of(camera, 1)[0]
    return frame, camera


@pytest.fixture(scope="module")
def sdk_capture():
    playback = pyk4a.PyK4APlayback(RECORDING)
    playback.open()
    capture = playback.get_next_capture()
    yield playback, capture
    playback.close()


def test_frames_come_at_their_size_with_the_recordings_stamps_and_colour_as_it_came():
    camera = KinectPlaybackCamera(str(RECORDING), rate="fast", loop=True, progress=False, host_ns=lambda: 7_000_000_000)
    frames = frames_of(camera, 3)
    assert camera.color_format == "COLOR_MJPG" and camera.period_us == 200_000      # recorded at 5 fps
    for f in frames:
        assert isinstance(f, EncodedColorFrame) and not f.decoded                   # JPEG until read
        assert f.depth_mm.shape == (720, 1280) and f.depth_mm.dtype == np.uint16
    assert frames[0].color_rgb.shape == (720, 1280, 3)
    assert [f.seq for f in frames] == [0, 1, 2]
    # the device clock (the capture at 800222 us) mapped to the host clock at the first frame; a pass of this
    # one-capture recording is one frame period, so the looped stamps are 200 ms apart
    assert [f.stamp_ns for f in frames] == [7_000_000_000, 7_200_000_000, 7_400_000_000]
    assert camera.registration_used in ("sdk", "cpu")


def test_without_loop_it_plays_once_and_at_the_recordings_rate():
    camera = KinectPlaybackCamera(str(RECORDING), progress=False)
    camera.start(lambda f: None)
    assert camera.wait(60)
    camera.stop()
    assert camera.frames_sent == 1 and camera.skipped == 0
    looped = KinectPlaybackCamera(str(RECORDING), rate="recording", loop=True, progress=False)
    t0 = time.monotonic()
    frames_of(looped, 4)
    assert time.monotonic() - t0 >= 0.6                 # 3 frame periods of 200 ms between 4 frames, not faster


def test_the_calibration_is_the_recordings_own(registered):
    """The driver's colour intrinsics and gravity against the recording's calibration.json, read by the test
    (normalised intrinsics of the 4096x3072 sensor, 720p = its 16:9 crop scaled by 1280/4096)."""
    frame, camera = registered
    cal = json.loads((DATA / "calibration.json").read_text())["CalibrationInformation"]
    colour = next(c for c in cal["Cameras"] if c["Purpose"] == "CALIBRATION_CameraPurposePhotoVideo")
    cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, _, _, p2, p1 = colour["Intrinsics"]["ModelParameters"][:14]
    w, h = colour["SensorWidth"], colour["SensorHeight"]
    s, crop = 1280 / w, (h - w * 9 / 16) / 2
    K = np.array([[fx * w * s, 0, cx * w * s - 0.5], [0, fy * h * s, (cy * h - crop) * s - 0.5], [0, 0, 1]])
    intr = frame.intrinsics
    assert (intr.width, intr.height) == (1280, 720)
    np.testing.assert_allclose(intr.K, K, atol=1e-3)
    np.testing.assert_allclose(intr.K[[0, 1, 0, 1], [0, 1, 2, 2]], [611.795, 611.927, 639.304, 365.853], atol=1e-3)
    np.testing.assert_allclose(intr.distortion, [k1, k2, p1, p2, k3, k4, k5, k6], rtol=1e-6)
    # gravity: the recorded accelerometer sample rotated by the calibration's own extrinsics (each sensor's Rt
    # maps depth-camera coordinates into that sensor's)
    accel = next(s for s in cal["InertialSensors"] if s["SensorType"] == "CALIBRATION_InertialSensorType_Accelerometer")
    R_accel = np.reshape(accel["Rt"]["Rotation"], (3, 3))
    R_colour = np.reshape(colour["Rt"]["Rotation"], (3, 3))
    acc = np.array([-2.888193130493164, -0.19380511343479156, -9.43713665008545])    # the one IMU sample
    up = R_colour @ R_accel.T @ acc
    np.testing.assert_allclose(camera.up_camera(), up / np.linalg.norm(up), atol=1e-4)
    pitch = np.degrees(np.arcsin(camera.up_camera()[2]))
    assert 10 < pitch < 20                               # looking down at the mug on the table (15.7 deg)


def test_cpu_registration_puts_each_depth_pixel_where_the_sdk_puts_it(sdk_capture):
    """Every 4th depth pixel moved into colour by the SDK's own per-point calibration (k4a_calibration_2d_to_3d
    and 3d_to_2d, the CPU code of libk4a): the CPU registration holds its depth there within 1 %, or a nearer
    surface's: the wall the mug hides from the colour camera, which sits 32 mm beside the depth camera (at
    0.26 m from the mug and 1.5 m from the wall a band up to ~60 px wide beside its edge). Measured: 98.05 %
    of 16 460 within 1 % at the pixel itself, the other 1.95 % nearer, none farther and none missing."""
    playback, capture = sdk_capture
    camera = KinectPlaybackCamera(str(RECORDING), rate="fast", registration="cpu", progress=False)
    frame = frames_of(camera, 1)[0]
    assert camera.registration_used == "cpu"
    cal, depth = playback.calibration, capture.depth
    vs, us = np.nonzero(depth[::4, ::4])
    checked = at_pixel = nearer = 0
    for v, u in zip(vs * 4, us * 4):
        try:
            p = cal.convert_2d_to_3d((float(u), float(v)), float(depth[v, u]), CT.DEPTH, CT.COLOR)
            uc, vc = cal.convert_3d_to_2d(p, CT.COLOR, CT.COLOR)
        except ValueError:                  # outside the SDK's valid lens radius
            continue
        iu, iv = int(round(uc)), int(round(vc))
        if not (0 <= iu < 1280 and 0 <= iv < 720):
            continue
        got = float(frame.depth_mm[iv, iu])
        checked += 1
        at_pixel += abs(got - p[2]) <= 0.01 * p[2]
        nearer += 0 < got < 0.99 * p[2]
    assert checked > 10_000
    assert at_pixel / checked >= 0.97 and nearer / checked <= 0.03, (checked, at_pixel, nearer)
    assert at_pixel + nearer == checked, (checked, at_pixel, nearer)      # never farther, never missing


def test_the_sdks_transformation_and_the_cpus_agree_where_the_sdk_has_one(sdk_capture):
    """Where the SDK's own transformation runs (an OpenGL GPU), both images agree within 1 px and 1 % depth."""
    _, capture = sdk_capture
    sdk = capture.transformed_depth
    if sdk is None:
        pytest.skip("the SDK's depth-to-colour transformation needs an OpenGL GPU (none here); the CPU's is checked "
                    "against the SDK's per-point calibration instead")
    camera = KinectPlaybackCamera(str(RECORDING), rate="fast", registration="cpu", progress=False)
    ours = frames_of(camera, 1)[0].depth_mm.astype(float)
    sdk = sdk.astype(float)
    both = (ours > 0) & (sdk > 0)
    assert np.mean(np.abs(ours[both] - sdk[both]) <= 0.01 * sdk[both]) >= 0.99
    grow = np.ones((3, 3), np.uint8)
    assert np.mean(cv2.dilate((ours > 0).astype(np.uint8), grow)[sdk > 0]) >= 0.99   # 1 px
    assert np.mean(cv2.dilate((sdk > 0).astype(np.uint8), grow)[ours > 0]) >= 0.99


def _crossing(profile: np.ndarray, lo: float, hi: float) -> float:
    """Sub-pixel position where ``profile`` first crosses half-way from ``lo`` to ``hi``."""
    mid = 0.5 * (lo + hi)
    i = int(np.argmax(profile > mid if hi > lo else profile < mid))
    return i - 1 + (mid - profile[i - 1]) / (profile[i] - profile[i - 1])


def test_the_registered_depth_lies_on_the_mug(registered):
    """The mug (0.25-0.31 m away) in depth against its outline in colour: its rim (top edge, 35 columns) and
    its left side (43 rows) where the colour changes half-way from the background to the mug, against the
    first pixel of the mug's depth. Measured: the rim in depth 4.0 px above the colour's, the left side 1.6 px
    left of it (median; the ToF camera's edge pixels at 0.26 m, half its rated minimum range of 0.5 m, reach
    a little past the edge). A registration without the colour lens' distortion is ~4 px off here as well,
    without the extrinsics ~75 px; the exact check is the per-point one against the SDK above."""
    frame, _ = registered
    grey = cv2.GaussianBlur(cv2.cvtColor(frame.color_rgb, cv2.COLOR_RGB2GRAY).astype(float), (3, 3), 0)
    mug = (frame.depth_mm > 0) & (frame.depth_mm < 500)
    assert 250 <= np.median(frame.depth_mm[mug]) <= 310
    cols = np.arange(330, 470, 4)
    rim_colour = [340 + _crossing(grey[340:430, c], np.median(grey[340:352, c]), np.median(grey[400:412, c])) for c in cols]
    rim_depth = [340 + np.argmax(mug[340:430, c]) - 0.5 for c in cols]
    rows = np.arange(430, 600, 4)
    left_colour = [262 + _crossing(grey[r, 262:360], np.median(grey[r, 262:272]), np.median(grey[r, 330:345])) for r in rows]
    left_depth = [262 + np.argmax(mug[r, 262:360]) - 0.5 for r in rows]
    rim, left = np.median(np.subtract(rim_depth, rim_colour)), np.median(np.subtract(left_depth, left_colour))
    assert abs(rim) <= 5.0 and abs(left) <= 3.0, (rim, left)
    # and on the mug's body (its mid-height, between its sides) the depth is the mug's wherever there is depth
    body = frame.depth_mm[480:560, 320:460]
    assert np.mean((body[body > 0] > 240) & (body[body > 0] < 320)) > 0.97


@pytest.mark.parametrize("name, line", [
    ("colour_only.mkv", "the recording has no depth track (depth mode OFF); labelbot needs colour and depth"),
    ("no_calibration.mkv", "the recording holds no calibration the SDK can read (The device calibration is missing"),
    ("not_a_recording.mkv", "not an Azure Kinect recording the SDK can open (Failed to read recording"),
])
def test_a_recording_without_depth_or_calibration_is_one_line(tmp_path, name, line):
    path = DATA / name
    if name == "not_a_recording.mkv":
        path = tmp_path / name
        path.write_text("a text file, not Matroska\n")
    with pytest.raises(DriverError, match=r"^" + r"\S*" + name.replace(".", r"\.") + ": "):
        KinectPlaybackCamera(str(path)).open()
    cfg = tmp_path / "labelbot.toml"
    cfg.write_text(f'[camera]\ndriver = "k4a_playback"\n[camera.options]\npath = "{path.as_posix()}"\n'
                   '[speech]\ndriver = "typed"\n[base]\ndriver = "none"\n'
                   f'[zenoh]\nlisten = ["tcp/127.0.0.1:{free_port()}"]\n[dataset]\nroot = "{tmp_path.as_posix()}/data"\n')
    out = subprocess.run([str(BIN), "run", "--config", str(cfg)], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path)), stdin=subprocess.DEVNULL)
    assert out.returncode == 1, out.stderr
    assert out.stderr.strip().count("\n") == 0 and "Traceback" not in out.stderr, out.stderr
    assert out.stderr.startswith("labelbot run: a driver could not start: ") and line in out.stderr, out.stderr
    assert "[error]" not in out.stdout                  # the SDK's own log lines stay off the service's stdout


def test_labelbot_run_plays_the_example_with_the_camera_alive(tmp_path):
    """deploy/examples/kinect-playback.toml as shipped (only the port changed), run from a folder holding
    tests/data: the service reaches the dialog with the playback camera alive in `ctl status`."""
    port = free_port()
    text = (REPO / "deploy" / "examples" / "kinect-playback.toml").read_text()
    assert "port = 7447" in text
    cfg = tmp_path / "kinect-playback.toml"
    cfg.write_text(text.replace("port = 7447", f"port = {port}"))
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "data").symlink_to(REPO / "tests" / "data")
    robot = f"k4a{os.getpid()}"
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path / "run"))
    (tmp_path / "run").mkdir()
    check = subprocess.run([str(BIN), "run", "--config", str(cfg), "--check-config"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=60)
    assert check.returncode == 0 and "camera k4a_playback" in check.stdout, check.stderr
    proc = subprocess.Popen([str(BIN), "run", "--config", str(cfg), "--robot", robot], cwd=tmp_path, env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        st = su_run.wait_status(env, robot, lambda s: s["drivers"].get("camera") == "in-process"
                                and "camera" not in s["stale_inputs"] and s["state"] == "idle", timeout_s=120)
        assert st["drivers"]["slam"] == "missing"
        time.sleep(1.0)
        st = su_run.wait_status(env, robot, lambda s: "camera" not in s["stale_inputs"])   # still alive a second on
        rc, _, err = su_run.ctl(env, robot, "shutdown")
        assert rc == 0, err
        log, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, log
    assert "recording.mkv: COLOR_MJPG colour 1280x720, depth NFOV_UNBINNED" in log
    assert "registered to colour on the CPU" in log or "by the SDK's transformation" in log
    assert "Traceback" not in log and "Azure-Kinect-Sensor-SDK" not in log, log


def test_propose_on_the_registered_frame_gives_a_mug_sized_box(tmp_path, registered):
    """`labelbot propose` (issue 25's one-touch proposal) on the recording's registered frame, touched on the
    mug's body: a box of a mug's size. The mug, measured by the test in this frame's own depth: its body
    spans 0.08-0.09 m across at mid-height and about 0.10 m from the table to the rim."""
    frame, camera = registered
    color, depth, intr = tmp_path / "color.jpg", tmp_path / "depth.png", tmp_path / "intrinsics.json"
    color.write_bytes(frame.encoded)
    cv2.imwrite(str(depth), frame.depth_mm)
    intr.write_text(json.dumps({**frame.intrinsics.to_dict(), "depth_scale": 1000}))
    vs, us = np.nonzero((frame.depth_mm[470:530, 360:420] > 240) & (frame.depth_mm[470:530, 360:420] < 320))
    touch = (str(360 + int(np.median(us))), str(470 + int(np.median(vs))))
    up = [f"{x:.6f}" for x in camera.up_camera()]
    out = subprocess.run([str(BIN), "propose", "--color", str(color), "--depth", str(depth), "--intrinsics", str(intr),
                          "--touch", *touch, "--up", *up, "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    dims = sorted(json.loads(out.stdout)["box"]["dimensions_m"])
    assert 0.06 <= dims[0] and dims[2] <= 0.16, dims            # no dimension past a mug's (handle included)
    assert 0.07 <= dims[1], dims


def test_the_shared_recording_is_the_copy_in_tests_data():
    """tests/data holds the recording byte for byte, with its source and licence."""
    assert {p.name for p in DATA.iterdir()} >= {"recording.mkv", "calibration.json", "LICENSE.pyk4a", "SOURCE.md"}
    assert "MIT" in (DATA / "SOURCE.md").read_text() and "MIT License" in (DATA / "LICENSE.pyk4a").read_text()
    assert RECORDING.stat().st_size == 1_699_264
