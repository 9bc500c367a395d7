"""A camera's compressed color that does not decode: the halt's view is taken from the next frame, and a
moving frame is passed over with its reason counted; nothing reaches the writer undecodable."""
from __future__ import annotations

import pathlib

import cv2
import numpy as np

from labelbot.dialogs import events as ev
from labelbot.drivers.interfaces import Camera
from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.capture import undecodable
from labelbot.service.core.inbox import FrameBuffer
from labelbot.service.core.pacer import NoPacer
from labelbot.service.core.scan import ScanSchedule, ScanStart
from labelbot.service.core.settings import ServiceSettings
from labelbot.service.core.status import StatusBoard
from labelbot.service.dataset.labeling import LabeledObject
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.wire.messages import jpeg_to_rgb
from labelbot.wire.types import CameraIntrinsics, EncodedColorFrame, SlamPose

PHOTO = pathlib.Path(__file__).parent / "data" / "hand_gestures" / "fist_02.jpg"
S = 1_000_000_000


def _jpeg() -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.imread(str(PHOTO)), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


JPEG = _jpeg()
H, W = cv2.imdecode(np.frombuffer(JPEG, np.uint8), cv2.IMREAD_COLOR).shape[:2]
INTR = CameraIntrinsics.from_pinhole(W, H, 600.0, 600.0, W / 2, H / 2)


def _frame(stamp_ns: int, seq: int, data: bytes = JPEG) -> EncodedColorFrame:
    return EncodedColorFrame(stamp_ns=stamp_ns, encoded=data, decode=jpeg_to_rgb,
                             depth_mm=np.full((H, W), 1500, np.uint16), intrinsics=INTR, seq=seq)


class _Camera(Camera):
    intrinsics = INTR

    def start(self, sink) -> None:
        pass

    def stop(self) -> None:
        pass


class _Writer:
    """Stands in for the view writer (the scan's seam to it): records what the scan hands it."""

    def __init__(self) -> None:
        self.jobs: list = []

    def open_session(self, intrinsics, obj, known=(), session_id=None):
        return 1, "session-1"

    def write(self, job) -> None:
        self.jobs.append(job)

    def progress(self, summary: dict) -> None:
        pass


def _object() -> LabeledObject:
    T = np.eye(4)
    T[:3, 3] = [1.5, 0.0, 0.2]
    return LabeledObject(id="mug", name="mug", owner="", place="", cuboid_world=Cuboid(np.array([0.1, 0.1, 0.1]), T, "default"),
                         method="default", feature_points_camera={}, T_world_camera_at_label=np.eye(4))


def test_a_halt_frame_whose_color_does_not_decode_is_passed_over_for_the_next(caplog):
    frames, slam, writer, posted = FrameBuffer(), SlamTracker(stale_after_s=5.0), _Writer(), []
    now = [10 * S]
    scan = ScanSchedule(ServiceSettings(), base=None, camera=_Camera(), frames=frames, slam=slam,
                        writer=writer, board=StatusBoard(), post=posted.append, clock=lambda: now[0], pacer=NoPacer())
    scan.begin(ScanStart(_object(), (), ()))
    assert any(isinstance(e, ev.Halted) and e.stop_index == 0 for e in posted)
    scan.save_view(ev.SaveView(stop_index=0))                 # at 10 s: a frame after it is taken
    assert writer.jobs == []
    cut = _frame(10 * S + 10_000_000, 0, JPEG[:300])        # a torn JPEG
    good = _frame(10 * S + 43_333_333, 1)
    for f in (cut, good):
        frames.push(f)
    for t in (10 * S, 10 * S + 100_000_000):
        slam.push(SlamPose(stamp_ns=t, T_world_camerabase=np.eye(4)))
    now[0] = 10 * S + 150_000_000
    scan.poll()                                             # the worker's next loop
    assert [job.frame.seq for job in writer.jobs] == [1]        # the next frame, decoded once, is the view
    assert good.decoded and "frame seq=0: its 300 bytes of color" in caplog.text
    assert undecodable(good) is None and undecodable(cut).startswith("frame seq=0")
