"""kill -9 of the service's writer at random points of a save (several seeds), then the service
starts again on the same dataset root: it repairs the interrupted session at start-up (temp
leftovers removed, complete views adopted), reports it in its status, and every indexed view is
complete. The child runs the service's own writer (labels, session, scan.json progress)."""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest
from fault_fakes import SinkCamera, SinkHands, SinkSlam, SinkSpeech

from labelbot.service.config.sections import DatasetConfig
from labelbot.service.core.labeling_service import LabelingService, ServiceSettings
from labelbot.service.dataset.session import TEMP_PREFIX, load_session

CHILD = """
import sys
sys.path.insert(0, sys.argv[2])
import scene_util as su
from labelbot.service.config.sections import DatasetConfig, GeometryConfig
from labelbot.service.core.inbox import Inbox
from labelbot.service.core.settings import ServiceSettings
from labelbot.service.core.writer_thread import WriterThread, WriteJob
from labelbot.service.dataset.labeling import LabeledObject
from labelbot.wire.types import SlamPose

intr = su.intrinsics(160, 120, 130.0)
obj = su.box_on_floor("Cup", [0.3, 0.2, 0.25], 2.0, 0.1, 0.3)
T = su.camera_pose(0.6, 0.0, 1.0, 0.0, 0.35)
frame = su.render([obj], T, intr)
inbox = Inbox()
settings = ServiceSettings(dataset=DatasetConfig(root=sys.argv[1]), geometry=GeometryConfig(refine=False))
writer = WriterThread(settings, inbox, lambda role, body: None)
sid, folder = writer.open_session(intr, obj)
stops = [[1.0, float(k), 0.0] for k in range(40)]
saved = []
writer.progress({"stops": stops, "saved_stops": saved, "finished": False})
print("ready", folder, flush=True)
stop = 0
while True:
    writer.write(WriteJob(sid, stop, frame, SlamPose(stamp_ns=stop, T_world_camerabase=T), obj))
    result = inbox.get(30.0).message
    saved.append(stop)
    writer.progress({"stops": stops, "saved_stops": saved, "finished": False})
    print(result.view_id, flush=True)
    stop += 1
"""


def _service(root) -> LabelingService:
    return LabelingService(ServiceSettings(dataset=DatasetConfig(root=str(root))), camera=SinkCamera(), speech=SinkSpeech(),
                           slam=SinkSlam(), hands=SinkHands())


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_killed_mid_save_then_the_service_repairs_it_at_start_up(tmp_path, seed):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    tests_dir = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    root = tmp_path / "data"
    rng = random.Random(seed)
    child = subprocess.Popen([sys.executable, str(script), str(root), tests_dir], stdout=subprocess.PIPE, text=True)
    word, folder = child.stdout.readline().split()
    assert word == "ready"
    for _ in range(rng.randint(1, 3)):
        assert child.stdout.readline().strip().isdigit()
    time.sleep(rng.uniform(0.0, 0.08))              # somewhere in the next save
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    child.stdout.close()

    svc = _service(root)
    svc.start()
    try:
        [entry] = svc.interrupted_sessions
        assert entry["session"] == folder and svc.status()["interrupted_sessions"] == [folder]
        session = load_session(folder)
        assert entry["views"] == len(session.views) >= 1
        leftovers = [p.name for p in (root / os.path.basename(folder) / "views").iterdir()
                     if p.name.startswith(TEMP_PREFIX)]
        assert leftovers == []
        for view in session.views:
            assert view.color_path.is_file() and view.depth_path.is_file() and view.labels_path.is_file()
            assert json.loads(view.file("labels.json").read_text())["view_id"] == view.id
        assert len(entry["missing_stops"]) >= 40 - len(session.views)
    finally:
        svc.stop()
    assert not (root / os.path.basename(folder) / ".lock").exists()
    again = _service(root)                          # still listed (not finished), nothing left to repair
    again.start()
    try:
        assert [e["session"] for e in again.interrupted_sessions] == [folder]
        assert again.interrupted_sessions[0]["removed"] == 0
    finally:
        again.stop()
