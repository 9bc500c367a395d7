"""`labelbot run --foxglove` serves a live Foxglove WebSocket: a foxglove.websocket.v1 client (aiohttp)
(subprotocol foxglove.sdk.v1, the framing of foxglove.websocket.v1)
sees the channels, subscribes to the dialog state and decodes a message."""
from __future__ import annotations

import asyncio
import json
import os
import pathlib
import struct
import subprocess
import sys
import time

import pytest
import service_util as su_run

from labelbot.wire.bus import free_port

BIN = pathlib.Path(sys.executable).with_name("labelbot")
LIVE = ("/camera/image", "/camera/annotations", "/camera/calibration", "/camera/points", "/labelbot/state",
        "/labelbot/pose", "/tf", "/labelbot/boxes")
SCHEMAS = {"/camera/image": "foxglove.CompressedImage", "/camera/annotations": "foxglove.ImageAnnotations",
           "/camera/calibration": "foxglove.CameraCalibration", "/camera/points": "foxglove.PointCloud",
           "/labelbot/pose": "foxglove.PoseInFrame", "/tf": "foxglove.FrameTransform",
           "/labelbot/boxes": "foxglove.SceneUpdate", "/labelbot/preview": "foxglove.CompressedImage"}


@pytest.mark.slow
def test_run_serves_foxglove_live(tmp_path, data_dir):
    import aiohttp
    port, ws_port = free_port(), free_port()
    cfg = su_run.replay_config(tmp_path, data_dir, f"f{os.getpid()}", port, rate_hz=5.0,
                               extra=f"[foxglove]\nport = {ws_port}\n")
    proc, env = su_run.start(cfg, tmp_path, "--foxglove")

    async def client():
        deadline = time.monotonic() + 90
        async with aiohttp.ClientSession() as http:
            while True:
                try:
                    ws = await http.ws_connect(f"ws://127.0.0.1:{ws_port}", protocols=("foxglove.sdk.v1", "foxglove.websocket.v1"))
                    break
                except aiohttp.ClientError:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise
                    await asyncio.sleep(0.5)
            assert ws.protocol == "foxglove.sdk.v1"     # this server version names foxglove.websocket.v1 so
            channels: dict[str, dict] = {}
            info = None
            while not set(SCHEMAS) | {"/labelbot/state"} <= set(channels):
                m = await asyncio.wait_for(ws.receive(), 20)
                body = json.loads(m.data)
                if body["op"] == "serverInfo":
                    info = body
                elif body["op"] == "advertise":
                    channels.update({c["topic"]: c for c in body["channels"]})
            assert info is not None
            assert {t: channels[t]["schemaName"] for t in SCHEMAS} == SCHEMAS
            assert channels["/labelbot/state"]["encoding"] == "json"
            # the replay camera runs inside the service: its frames reach the server through the tap
            import foxglove_client as fc
            wanted = {7: "/labelbot/state", 8: "/camera/image", 9: "/camera/points"}
            await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": channels[t]["id"]} for i, t in wanted.items()]}))
            got: dict[str, object] = {}
            while len(got) < len(wanted):
                m = await asyncio.wait_for(ws.receive(), 30)
                if m.type == aiohttp.WSMsgType.BINARY and m.data[0] == 1:
                    sub_id, _log_time = struct.unpack_from("<IQ", m.data, 1)
                    topic = wanted[sub_id]
                    got.setdefault(topic, fc.decoder(channels[topic])(m.data[13:]))
            await ws.close()
            return got

    try:
        got = asyncio.run(asyncio.wait_for(client(), 150))
        state, image, cloud = got["/labelbot/state"], got["/camera/image"], got["/camera/points"]
        assert state["schema"] == "labelbot/dialog_state/v1" and state["state"] == "idle"
        import cv2
        import numpy as np
        cam = json.loads((data_dir / "rgbd_slambook2" / "camera.json").read_text())
        bgr = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
        pts = np.frombuffer(cloud.data, dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
        print("image", bgr.shape, "cloud", len(pts), "points")
        assert bgr.shape == (cam["height"], cam["width"], 3)
        assert cloud.frame_id == "camera" and len(pts) > 100 and (pts["xyz"][:, 2] >= 0.1).all()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)



def _meta(annotation) -> dict:
    return {kv.key: kv.value for kv in annotation.metadata}


@pytest.mark.slow
def test_demo_foxglove_serves_image_annotations_and_cloud(tmp_path):
    """`labelbot demo --foxglove PORT`: a WebSocket client subscribes to every channel while the simulated
    session runs and decodes each kind of message; a zenoh peer on the demo's session keeps what the service
    saw (hands, depth, camera info, status) to check the image annotations and the cloud against."""
    import cv2
    import demo_util
    import foxglove_client as fc
    import numpy as np
    import zenoh

    from labelbot.service.geometry.lens import project_points
    from labelbot.wire import messages as msg
    from labelbot.wire.types import POINT_NAMES

    robot, ws_port = f"fx{os.getpid()}", free_port()
    proc, port = demo_util.start_demo(tmp_path, robot, "--foxglove", str(ws_port), "--teach", "corners")
    seen: dict[str, dict] = {"hands": {}, "depth": {}, "info": {}, "status": {}}

    def keep(kind, decode, key_of):
        def on_sample(sample):
            try:
                value = decode(sample.payload.to_bytes())
            except Exception:  # noqa: BLE001 - not this test's business
                return
            store = seen[kind]
            store[key_of(value)] = value
            while len(store) > 400:
                store.pop(next(iter(store)))
        return on_sample

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    peer = zenoh.open(conf)
    prefix = f"labelbot/{robot}"
    subs = [peer.declare_subscriber(f"{prefix}/hands", keep("hands", msg.hands_from_json, lambda o: o.stamp_ns)),
            peer.declare_subscriber(f"{prefix}/camera/depth/image_raw",
                                    keep("depth", msg.depth_from_cdr, lambda d: d[0])),
            peer.declare_subscriber(f"{prefix}/camera/color/camera_info",
                                    keep("info", msg.camera_info_from_cdr, lambda i: 0)),
            peer.declare_subscriber(f"{prefix}/status", keep("status", lambda p: msg.decode_json(p, "status"),
                                                              lambda s: json.dumps(s.get("points_m"), sort_keys=True)))]
    got: dict[str, list] = {t: [] for t in LIVE}

    async def client():
        http, ws = await fc.connect(ws_port, 120, alive=lambda: proc.poll() is None)
        try:
            channels = await fc.channels_of(ws, set(LIVE))
            decode = {t: fc.decoder(channels[t]) for t in LIVE}
            subs_by_id = await fc.subscribe(ws, channels, LIVE)
            while proc.poll() is None:
                try:
                    m = await asyncio.wait_for(ws.receive(), 2)
                except TimeoutError:
                    continue
                if m.type != aiohttp.WSMsgType.BINARY:
                    if m.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                        break
                    continue
                parsed = fc.parse_message(m.data)
                if parsed:
                    topic = subs_by_id[parsed[0]]
                    if len(got[topic]) < 400 or topic == "/camera/annotations":
                        got[topic].append((parsed[1], decode[topic](parsed[2])))
        finally:
            await ws.close()
            await http.close()

    import aiohttp
    try:
        asyncio.run(asyncio.wait_for(client(), 400))
        demo_util.finish_demo(proc)
    finally:
        demo_util.kill(proc)
        for s in subs:
            s.undeclare()
        peer.close()
    counts = {t: len(v) for t, v in got.items()}
    print("messages per channel:", counts)
    assert all(counts.values()), counts

    intr = seen["info"][0][2]
    # the image: a JPEG of the camera's size
    _t, image = got["/camera/image"][-1]
    rgb = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
    assert image.format == "jpeg" and image.frame_id == "camera" and rgb.shape == (intr.height, intr.width, 3)
    assert got["/camera/calibration"][-1][1].width == intr.width

    kinds: dict[str, list] = {}
    for _t, ann in got["/camera/annotations"]:
        for p in ann.points:
            kinds.setdefault(_meta(p).get("kind", ""), []).append((ann, p))
    print("annotation kinds:", {k: len(v) for k, v in kinds.items()})
    # hand skeletons: the 21 landmarks are the hands message of the image's stamp (+0.5: Foxglove's pixel edge)
    assert kinds.get("hand"), "no hand skeleton on any image"
    matched = 0
    for ann, p in kinds["hand"]:
        stamp = int(_meta(ann)["stamp_ns"])
        assert ann.timestamp.seconds * 10**9 + ann.timestamp.nanos == stamp
        obs = seen["hands"].get(stamp)
        if obs is None:
            continue          # that hands message was evicted from the test's ring
        hand = next(h for h in obs.hands if h.handedness == _meta(p)["handedness"])
        xy = np.array([[q.x, q.y] for q in p.points])
        np.testing.assert_allclose(xy, np.asarray(hand.landmarks_px) + 0.5, atol=1e-3)
        matched += 1
    assert matched, "no skeleton's hands message was kept by the peer"
    # the feature points: the status' points (camera frame) projected with the camera's intrinsics
    assert kinds.get("feature_points"), "no feature points on any image"
    statuses = [s for s in seen["status"].values() if s.get("points_m")]
    checked = 0
    for _ann, p in kinds["feature_points"]:
        names = _meta(p)["names"].split(",")
        assert set(names) <= set(POINT_NAMES)
        xy = np.array([[q.x, q.y] for q in p.points])
        for s in statuses:
            if list(s["points_m"]) == names:
                want = project_points(np.array([s["points_m"][n] for n in names]), intr) + 0.5
                np.testing.assert_allclose(xy, want, atol=1e-3)
                checked += 1
                break
    assert checked, "no feature point annotation matched a status"
    # the 2D box of the object being labeled, inside the image
    boxes = [(ann, p) for ann, p in kinds.get("box_2d", []) if _meta(p)["name"] == "box"]
    assert boxes, f"no 2D box: {sorted(kinds)}"
    xy = np.array([[q.x, q.y] for q in boxes[-1][1].points])
    assert xy.shape == (4, 2) and (xy >= 0).all() and (xy[:, 0] <= intr.width).all() and (xy[:, 1] <= intr.height).all()
    # the cloud: every 8th pixel with a depth, z = that depth
    checked = 0
    for _t, cloud in got["/camera/points"]:
        stamp = cloud.timestamp.seconds * 10**9 + cloud.timestamp.nanos
        if stamp not in seen["depth"]:
            continue
        assert cloud.point_stride == 16 and [f.name for f in cloud.fields][:3] == ["x", "y", "z"]
        pts = np.frombuffer(cloud.data, dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
        depth_m = seen["depth"][stamp][2][::8, ::8].astype(float) / 1000.0
        valid = depth_m[(depth_m >= 0.1) & (depth_m <= 10.0)]
        assert len(pts) == valid.size > 100
        np.testing.assert_allclose(pts["xyz"][:, 2], valid, rtol=1e-5)
        checked += 1
    assert checked, "no cloud matched a depth image the peer saw"
    assert "scan" in {s["state"] for _t, s in got["/labelbot/state"]}
    tf = {(m.parent_frame_id, m.child_frame_id) for _t, m in got["/tf"]}
    assert tf == {("world", "camera_base"), ("camera_base", "camera")}


def test_an_in_process_tracker_shows_its_hands_on_the_image(data_dir):
    """The tap around the service's own hand tracker (real MediaPipe on a photo of two hands): the live
    inputs get the very observation the service gets, and the annotations carry its landmarks."""
    import cv2
    import numpy as np

    from labelbot.drivers.hands import MediaPipeHandTracker
    from labelbot.service.adapters.foxglove_live import LiveInputs, image_annotations, tap_in_process
    from labelbot.service.adapters.taps import TappedTracker
    from labelbot.wire.types import CameraIntrinsics, RGBDFrame

    rgb = cv2.imread(str(data_dir / "hand_gestures" / "two_hands_palm_and_fist.jpg"))[:, :, ::-1].copy()
    h, w = rgb.shape[:2]
    intr = CameraIntrinsics.from_pinhole(w, h, 0.9 * w, 0.9 * w, (w - 1) / 2, (h - 1) / 2)
    inputs = LiveInputs()
    tracker = MediaPipeHandTracker(mode="image")
    drivers = tap_in_process({"tracker": tracker, "camera": None}, inputs)
    assert isinstance(drivers["tracker"], TappedTracker)
    try:
        inputs.add_frame(RGBDFrame(1000, rgb, np.full((h, w), 900, np.uint16), intr))
        obs = drivers["tracker"].detect(rgb, 1000, 0)
    finally:
        drivers["tracker"].close()
    assert len(obs.hands) == 2
    color, hands = inputs.pick_color()
    assert color.stamp_ns == 1000 and hands is obs
    import base64

    import foxglove_client as fc
    from foxglove.messages import ImageAnnotations, Timestamp
    schema = ImageAnnotations.get_schema()
    decode = fc.decoder({"encoding": "protobuf", "schemaName": schema.name,
                         "schema": base64.b64encode(schema.data).decode()})
    ann = decode(image_annotations(1000, hands, intr, {}, [], Timestamp(0, 1000)).encode())
    drawn = {}
    for p in ann.points:
        meta = {kv.key: kv.value for kv in p.metadata}
        if meta["kind"] == "hand":
            drawn[meta["handedness"]] = np.array([[q.x, q.y] for q in p.points])
    assert set(drawn) == {x.handedness for x in obs.hands}
    for hand in obs.hands:
        np.testing.assert_allclose(drawn[hand.handedness], np.asarray(hand.landmarks_px) + 0.5, atol=1e-4)


def test_live_inputs_pair_an_image_with_its_hands_and_never_stall():
    import numpy as np

    from labelbot.service.adapters.foxglove_live import HAND_WAIT_S, LiveInputs
    from labelbot.wire.types import CameraIntrinsics, HandsObservation, RGBDFrame

    intr = CameraIntrinsics.from_pinhole(4, 4, 3.0, 3.0, 1.5, 1.5)

    def frame(stamp):
        return RGBDFrame(stamp, np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint16), intr)

    def hands(stamp):
        return HandsObservation(stamp, (), 4, 4)

    live = LiveInputs()
    assert live.pick_color(0.0) is None                       # nothing yet
    live.add_frame(frame(100))
    color, obs = live.pick_color(0.0)                          # no hands stream at all: the image alone
    assert color.stamp_ns == 100 and obs is None
    live.add_hands(hands(100))
    live.add_frame(frame(200))
    live.add_frame(frame(300))
    assert live.pick_color(1.0) is None                        # the hands of 200, 300 may still come
    live.add_hands(hands(200))
    color, obs = live.pick_color(1.1)
    assert color.stamp_ns == 200 and obs.stamp_ns == 200        # paired with its own hands
    assert live.pick_color(1.2) is None                        # 300 waits for its hands ...
    color, obs = live.pick_color(1.2 + HAND_WAIT_S)            # ... at most HAND_WAIT_S
    assert color.stamp_ns == 300 and obs is None
    live.add_frame(frame(50))                                  # a replay looped: stamps went back
    color, obs = live.pick_color(5.0)                          # older than the newest hands: at once
    assert color.stamp_ns == 50 and obs is None


def test_an_in_process_cameras_jpeg_is_decoded_only_for_the_image_sent():
    import cv2
    import numpy as np

    from labelbot.service.adapters.foxglove_live import LiveInputs
    from labelbot.wire.messages import jpeg_to_rgb
    from labelbot.wire.types import CameraIntrinsics, EncodedColorFrame

    ok, jpeg = cv2.imencode(".jpg", np.full((8, 8, 3), 90, np.uint8))
    intr = CameraIntrinsics.from_pinhole(8, 8, 6.0, 6.0, 3.5, 3.5)
    frames = [EncodedColorFrame(stamp_ns=100 * (k + 1), encoded=jpeg.tobytes(), decode=jpeg_to_rgb,
                                depth_mm=np.zeros((8, 8), np.uint16), intrinsics=intr) for k in range(3)]
    live = LiveInputs()
    for f in frames:
        live.add_frame(f)
    color, _ = live.pick_color(0.0)
    assert not any(f.decoded for f in frames)                  # held, not decoded
    assert color.image().shape == (8, 8, 3)
    assert [f.decoded for f in frames] == [False, False, True]  # only the one sent


def test_clients_of_either_subprotocol_are_served_and_others_told_in_one_line():
    """foxglove-sdk answers a foxglove.websocket.v1 client (older Foxglove apps, Lichtblick) with HTTP
    400 and no reason; the gate in front takes it, relays the same framing, and tells a client of
    neither subprotocol what the port speaks."""
    import aiohttp

    from labelbot.service.adapters.foxglove_gate import NOT_FOXGLOVE
    from labelbot.service.adapters.foxglove_live import FoxgloveLive
    from labelbot.service.config.loader import parse_config
    from labelbot.wire.bus import Bus

    cfg = parse_config({"robot": {"name": f"fg{os.getpid()}"}, "zenoh": {"port": free_port()},
                        "foxglove": {"port": free_port()}})
    with Bus(cfg) as bus:
        live = FoxgloveLive(cfg, bus).start()
        url = f"ws://127.0.0.1:{live.port}"

        async def clients():
            answers = {}
            async with aiohttp.ClientSession() as http:
                for offered in (("foxglove.websocket.v1",), ("foxglove.sdk.v1",),
                                ("foxglove.websocket.v1", "foxglove.sdk.v1")):
                    async with http.ws_connect(url, protocols=offered) as ws:
                        body = json.loads((await asyncio.wait_for(ws.receive(), 10)).data)
                        answers[offered] = (ws.protocol, body["op"], body["name"])
                        # a request goes through to the SDK's server and its answer back
                        await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 999}]}))
                        reply = {"op": None}
                        while reply["op"] != "status":           # after the channels' advertisement
                            reply = json.loads((await asyncio.wait_for(ws.receive(), 10)).data)
                        assert "999" in reply["message"], reply
                for offered in ((), ("ros1",)):
                    with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                        await http.ws_connect(url, protocols=offered)
                    assert refused.value.status == 400
                async with http.get(url.replace("ws://", "http://")) as r:
                    answers["plain"] = (r.status, await r.text())
            return answers

        try:
            answers = asyncio.run(asyncio.wait_for(clients(), 60))
        finally:
            live.stop()
    name = f"labelbot {cfg.robot.name}"
    assert answers[("foxglove.websocket.v1",)] == ("foxglove.websocket.v1", "serverInfo", name)
    assert answers[("foxglove.sdk.v1",)] == ("foxglove.sdk.v1", "serverInfo", name)
    assert answers[("foxglove.websocket.v1", "foxglove.sdk.v1")][0] == "foxglove.sdk.v1"
    assert answers["plain"] == (400, NOT_FOXGLOVE) and NOT_FOXGLOVE.count("\n") == 1
