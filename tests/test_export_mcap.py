"""MCAP export read back with the `mcap` package; messages decoded with protobuf from the
FileDescriptorSets the file carries (Foxglove's well-known schemas) and checked against our labels."""
from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from test_export import INTR, _make_session, _tilted_poses

from labelbot.service.cli import main as cli_main
from labelbot.service.dataset.export.mcap import MCAP_NAME, foxglove_layout
from labelbot.service.dataset.session import load_session
from labelbot.wire.spatial import matrix_from_quat

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs"
WANT = {"/camera/image": "foxglove.CompressedImage", "/camera/calibration": "foxglove.CameraCalibration",
        "/tf": "foxglove.FrameTransform", "/boxes": "foxglove.SceneUpdate",
        "/camera/annotations": "foxglove.ImageAnnotations"}


def _message_class(schema):
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:                      # add dependencies first, whatever order the set has
        progress = False
        for fd in list(pending):
            try:
                pool.Add(fd)
            except TypeError:
                continue
            pending.remove(fd)
            progress = True
        assert progress, "unresolvable FileDescriptorSet"
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


@pytest.fixture(scope="module")
def tilted(tmp_path_factory):
    return _make_session(tmp_path_factory.mktemp("mtilted"), INTR, _tilted_poses(), "tilted")


def _read(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        classes = {sid: _message_class(s) for sid, s in summary.schemas.items()}
        messages = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            messages.setdefault(channel.topic, []).append((message.log_time, classes[schema.id].FromString(message.data)))
        return summary, messages


def test_mcap_end_to_end_from_the_cli(tilted, tmp_path, capsys):
    out = tmp_path / "m"
    assert cli_main(["export", str(tilted), "--format", "mcap", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "exported 4 views" in err and " object labels as MCAP to " in err
    summary, messages = _read(out / MCAP_NAME)
    session = load_session(tilted)
    n_views = len(session.views)

    assert {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()} == WANT
    assert {summary.schemas[c.schema_id].encoding for c in summary.channels.values()} == {"protobuf"}
    assert {c.message_encoding for c in summary.channels.values()} == {"protobuf"}
    counts = {c.topic: summary.statistics.channel_message_counts[cid] for cid, c in summary.channels.items()}
    assert counts == dict.fromkeys(WANT, n_views)

    n_boxes = 0
    for k, view in enumerate(session.views):
        labels = view.labels()
        kept = [e for e in labels["objects"] if e["box_2d_px"] is not None and e["visibility"] >= 0.1]
        assert len(kept) >= 2
        for topic in WANT:
            assert messages[topic][k][0] == view.stamp_ns            # log_time = the view's stamp
        image = messages["/camera/image"][k][1]
        assert image.format == "png" and image.frame_id == "camera"
        assert image.data == view.color_path.read_bytes()
        calib = messages["/camera/calibration"][k][1]
        assert (calib.width, calib.height, calib.frame_id) == (INTR.width, INTR.height, "camera")
        np.testing.assert_allclose(np.array(calib.K).reshape(3, 3), INTR.K)
        np.testing.assert_allclose(np.array(calib.P).reshape(3, 4)[:, :3], INTR.K)
        assert calib.distortion_model == "rational_polynomial" and len(calib.D) == 8
        tf = messages["/tf"][k][1]
        assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "camera")
        q = [tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w]
        np.testing.assert_allclose(matrix_from_quat(q), view.T_world_camera[:3, :3], atol=1e-9)
        np.testing.assert_allclose([tf.translation.x, tf.translation.y, tf.translation.z],
                                   view.T_world_camera[:3, 3], atol=1e-9)

        scene = messages["/boxes"][k][1]
        assert [e.id for e in scene.entities] == [e["id"] for e in kept]
        for entity, entry in zip(scene.entities, kept):
            assert entity.frame_id == "world" and len(entity.cubes) == 1
            cube = entity.cubes[0]
            T_wo = np.asarray(entry["T_world_object"])
            np.testing.assert_allclose([cube.size.x, cube.size.y, cube.size.z], entry["dimensions_m"])
            np.testing.assert_allclose([cube.pose.position.x, cube.pose.position.y, cube.pose.position.z],
                                       T_wo[:3, 3], atol=1e-9)
            o = cube.pose.orientation
            R = matrix_from_quat([o.x, o.y, o.z, o.w])
            np.testing.assert_allclose(R, T_wo[:3, :3], atol=1e-9)
            # the decoded box's corners are our corners
            signs = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                              [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
            corners = (signs * [cube.size.x / 2, cube.size.y / 2, cube.size.z / 2]) @ R.T + T_wo[:3, 3]
            np.testing.assert_allclose(corners, entry["corners_world_m"], atol=1e-6)
            assert entity.texts[0].text == entry["name"]
            meta = {kv.key: kv.value for kv in entity.metadata}
            assert meta["name"] == entry["name"] and meta["owner"] == entry["owner"]
            n_boxes += 1

        ann = messages["/camera/annotations"][k][1]
        loops = [p for p in ann.points if p.type == 2]                 # LINE_LOOP
        lists = [p for p in ann.points if p.type == 4]                 # LINE_LIST
        assert len(loops) == len(kept) == len(ann.texts) and len(lists) == len(kept)
        for loop, entry in zip(loops, kept):
            x0, y0, x1, y1 = (v + 0.5 for v in entry["box_2d_px"])
            np.testing.assert_allclose([[p.x, p.y] for p in loop.points], [[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        for lst in lists:
            assert len(lst.points) == 24                                   # 12 edges, all in front
    assert n_boxes >= 8

    size = (out / MCAP_NAME).stat().st_size
    pngs = sum(v.color_path.stat().st_size for v in session.views)
    assert size < pngs + 40_000 * n_views                               # images as they are, little else


def test_foxglove_layout_in_docs_is_the_generated_one():
    assert json.loads((DOCS / "foxglove-layout.json").read_text()) == foxglove_layout()
