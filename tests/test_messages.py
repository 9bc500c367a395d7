"""Wire formats: every message type round-trips; garbage raises MessageError with a reason."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labelbot.wire import messages as m
from labelbot.wire.spatial import matrix_from_quat, quat_from_matrix
from labelbot.wire.types import (
    BaseGoal,
    CameraIntrinsics,
    Hand,
    HandsObservation,
    OdometrySample,
    RGBDFrame,
    SlamPose,
    Utterance,
)

RNG = np.random.default_rng(7)


def make_frame(w=64, h=48, stamp_ns=1_700_000_000_123_456_789) -> RGBDFrame:
    intr = CameraIntrinsics.from_pinhole(w, h, 600.5, 601.5, 31.5, 23.5,
                                         [0.1, -0.05, 0.001, -0.002, 0.01, 0.2, -0.03, 0.004])
    return RGBDFrame(stamp_ns=stamp_ns, color_rgb=RNG.integers(0, 256, (h, w, 3), dtype=np.uint8),
                     depth_mm=RNG.integers(0, 65536, (h, w), dtype=np.uint16), intrinsics=intr, seq=3)


def make_hands() -> HandsObservation:
    hands = (Hand("right", 0.97, RNG.uniform(0, 640, (21, 2)), RNG.normal(0, 0.05, 21), RNG.normal(0, 0.05, (21, 3))),
             Hand("left", 0.61, RNG.uniform(0, 640, (21, 2)), RNG.normal(0, 0.05, 21), None))
    return HandsObservation(stamp_ns=42, hands=hands, image_width=640, image_height=480, frame_seq=9)


def random_pose() -> np.ndarray:
    q = RNG.normal(size=4)
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat(q)
    T[:3, 3] = RNG.uniform(-20, 20, 3)
    return T


def test_rgbd_round_trip_is_exact():
    f = make_frame()
    color, depth, info = m.rgbd_to_cdr(f)
    c, d = m.color_from_cdr(color), m.depth_from_cdr(depth)
    stamp, frame_id, intr = m.camera_info_from_cdr(info)
    g = m.rgbd_from_parts(c, d, intr, seq=3)
    assert g.stamp_ns == stamp == f.stamp_ns and frame_id == f.frame_id == g.frame_id
    assert np.array_equal(g.color_rgb, f.color_rgb) and g.color_rgb.dtype == np.uint8
    assert np.array_equal(g.depth_mm, f.depth_mm) and g.depth_mm.dtype == np.uint16
    assert np.allclose(g.intrinsics.K, f.intrinsics.K) and np.allclose(g.intrinsics.distortion, f.intrinsics.distortion)


def test_camera_info_is_standard_ros():
    f = make_frame()
    msg = m.typestore().deserialize_cdr(m.camera_info_to_cdr(f.stamp_ns, f.intrinsics), m.CAMERA_INFO)
    assert msg.distortion_model == "rational_polynomial" and len(msg.d) == 8
    assert msg.width == 64 and msg.height == 48
    assert np.allclose(np.asarray(msg.p).reshape(3, 4)[:, :3], f.intrinsics.K)
    img = m.typestore().deserialize_cdr(m.depth_to_cdr(1, f.depth_mm), m.IMAGE)
    assert img.encoding == "16UC1" and img.step == 128 and img.is_bigendian == 0


def test_bgr8_and_32fc1_from_other_publishers():
    ts = m.typestore()
    T = ts.types
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id="cam")
    rgb = RNG.integers(0, 256, (4, 5, 3), dtype=np.uint8)
    padded = np.zeros((4, 16), np.uint8)  # step larger than width*3
    padded[:, :15] = rgb[:, :, ::-1].reshape(4, 15)
    bgr = T[m.IMAGE](header=hdr, height=4, width=5, encoding="bgr8", is_bigendian=0, step=16, data=padded.ravel())
    stamp, _, out = m.color_from_cdr(bytes(ts.serialize_cdr(bgr, m.IMAGE)))
    assert stamp == 5_000_000_007 and np.array_equal(out, rgb)
    metres = np.array([[0.5, np.nan], [1.2345, 0.0]], np.float32)
    dmsg = T[m.IMAGE](header=hdr, height=2, width=2, encoding="32FC1", is_bigendian=0, step=8,
                      data=metres.view(np.uint8).ravel())
    _, _, depth = m.depth_from_cdr(bytes(ts.serialize_cdr(dmsg, m.IMAGE)))
    assert depth.tolist() == [[500, 0], [1234, 0]] or depth.tolist() == [[500, 0], [1235, 0]]


def test_slam_pose_round_trip_and_lost_tracking():
    for _ in range(20):
        T = random_pose()
        p = m.slam_pose_from_cdr(m.slam_pose_to_cdr(SlamPose(123, T)))
        assert p.tracking and p.stamp_ns == 123 and p.frame_id == "map"
        assert np.allclose(p.T_world_camerabase, T, atol=1e-9)
    lost = m.slam_pose_from_cdr(m.slam_pose_to_cdr(SlamPose(5, np.eye(4), tracking=False)))
    assert not lost.tracking and lost.quality == 0.0


def test_pose_with_covariance_from_rtabmap():
    ts = m.typestore()
    T = ts.types
    pose = m._pose_msg(random_pose())
    msg = T[m.POSE_COV_STAMPED](header=m._header(10, "map"),
                                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)))
    p = m.slam_pose_from_cdr(bytes(ts.serialize_cdr(msg, m.POSE_COV_STAMPED)), m.POSE_COV_STAMPED)
    assert p.tracking and p.stamp_ns == 10


def test_odometry_and_goal_round_trip():
    s = OdometrySample(stamp_ns=99, linear_mps=-0.25, angular_radps=0.3, x_m=1.5, y_m=-2.0, yaw_rad=2.5, goal_id=7)
    got_s = m.odometry_from_cdr(*m.odometry_to_cdr(s))
    assert got_s.goal_id == 7 and got_s.stamp_ns == 99
    assert (got_s.linear_mps, got_s.angular_radps, got_s.x_m, got_s.y_m, got_s.yaw_rad) == pytest.approx(
        (-0.25, 0.3, 1.5, -2.0, 2.5))
    back = m.odometry_from_cdr(m.odometry_to_cdr(s)[0])  # from a ROS publisher: no attachment
    assert back.goal_id is None and back.linear_mps == pytest.approx(-0.25) and back.yaw_rad == pytest.approx(2.5)
    g = BaseGoal(goal_id=12, x_m=3.0, y_m=-1.0, yaw_rad=-3.0)
    payload, att = m.base_goal_to_cdr(g, stamp_ns=5_000_000)
    got = m.base_goal_from_cdr(payload, att)
    assert got.goal_id == 12 and got.x_m == pytest.approx(3.0) and got.yaw_rad == pytest.approx(-3.0)
    assert m.base_goal_from_cdr(payload).goal_id == 5  # no attachment: stamp in ms


def test_hands_utterance_json_round_trip():
    obs = make_hands()
    back = m.hands_from_json(m.hands_to_json(obs))
    assert back.stamp_ns == 42 and back.frame_seq == 9 and len(back.hands) == 2
    for a, b in zip(obs.hands, back.hands):
        assert a.handedness == b.handedness and a.score == b.score
        assert np.allclose(a.landmarks_px, b.landmarks_px) and np.allclose(a.landmarks_z, b.landmarks_z)
        assert (a.world_m is None) == (b.world_m is None)
    assert json.loads(m.hands_to_json(obs))["schema"] == "labelbot/hands/v1"
    u = Utterance(stamp_ns=5, text="start toolbox space park end", is_final=False, source="azure", confidence=0.8)
    assert m.utterance_from_json(m.utterance_to_json(u)) == u
    plain = m.utterance_from_json(b"start tea pack end\n", now_ns=77)
    assert plain.text == "start tea pack end" and plain.stamp_ns == 77 and plain.is_final


def test_preview_jpeg():
    img = np.zeros((32, 48, 3), np.uint8)
    img[:, :24] = (250, 10, 10)
    stamp, out = m.preview_from_cdr(m.preview_to_cdr(8, img))
    assert stamp == 8 and out.shape == img.shape
    assert out[16, 5, 0] > 200 and out[16, 40, 0] < 40  # RGB order kept


def test_status_and_dialog_json_schemas():
    body = {"state": "collecting", "object": "toolbox", "points": 3, "views_saved": 0,
            "drivers": {"camera": "ok"}, "last_error": None}
    assert m.decode_json(m.encode_json("status", body), "status")["points"] == 3
    with pytest.raises(m.MessageError, match="missing field 'views_saved'"):
        m.encode_json("status", {k: v for k, v in body.items() if k != "views_saved"})
    with pytest.raises(m.MessageError, match="expected schema 'labelbot/prompt/v1'"):
        m.decode_json(m.encode_json("countdown", {"stamp_ns": 1, "what": "hold", "remaining_s": 1,
                                                  "total_s": 2}), "prompt")


GARBAGE = [b"", b"\x00", b"\x00\x01\x00\x00garbage", b"{}", b"\xff" * 64, bytes(range(256))]


@pytest.mark.parametrize("payload", GARBAGE)
def test_garbage_raises_message_error(payload):
    for decode in (m.color_from_cdr, m.depth_from_cdr, m.camera_info_from_cdr, m.slam_pose_from_cdr,
                   m.odometry_from_cdr, m.base_goal_from_cdr, m.preview_from_cdr, m.hands_from_json):
        with pytest.raises(m.MessageError):
            decode(payload)


def test_wrong_type_and_bad_values_are_named():
    color, depth, info = m.rgbd_to_cdr(make_frame())
    with pytest.raises(m.MessageError, match="depth Image encoding 'rgb8'"):
        m.depth_from_cdr(color)
    with pytest.raises(m.MessageError, match="not a CDR-encoded sensor_msgs/msg/CameraInfo"):
        m.camera_info_from_cdr(color[:40])
    obs = json.loads(m.hands_to_json(make_hands()))
    obs["hands"][0]["landmarks_px"] = [[1, 2]] * 20
    with pytest.raises(m.MessageError, match=r"hands\[0\].landmarks_px must be a finite array of shape \(21, 2\)"):
        m.hands_from_json(json.dumps(obs).encode())
    obs["hands"][0]["landmarks_px"] = [[1, 2]] * 21
    obs["hands"][0]["handedness"] = "Left"
    with pytest.raises(m.MessageError, match="handedness must be 'left' or 'right'"):
        m.hands_from_json(json.dumps(obs).encode())
    ts = m.typestore()
    zero_q = m.typestore().deserialize_cdr(m.base_goal_to_cdr(BaseGoal(1, 0, 0, 0), 1)[0], m.POSE_STAMPED)
    zero_q.pose.orientation.w = 0.0
    with pytest.raises(m.MessageError, match="orientation"):
        m.base_goal_from_cdr(bytes(ts.serialize_cdr(zero_q, m.POSE_STAMPED)))
    with pytest.raises(m.MessageError, match="color stamp 1 and depth stamp 2 differ"):
        f = make_frame()
        m.rgbd_from_parts((1, "c", f.color_rgb), (2, "c", f.depth_mm), f.intrinsics)


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=300))
def test_fuzzed_payloads_never_crash_differently(payload):
    for decode in (m.color_from_cdr, m.camera_info_from_cdr, m.slam_pose_from_cdr, m.odometry_from_cdr,
                   m.hands_from_json, m.utterance_from_json):
        try:
            decode(payload)
        except m.MessageError:
            pass


def test_quaternion_helpers_agree():
    for _ in range(50):
        T = random_pose()
        assert np.allclose(matrix_from_quat(quat_from_matrix(T[:3, :3])), T[:3, :3], atol=1e-12)


def test_compressed_depth_is_ros_compressed_depth_png_and_lossless():
    """Depth as ROS's compressedDepth transport writes a 16UC1 image: format "16UC1; compressedDepth png", a
    12-byte ConfigHeader, then the PNG; read back here with rosbags and OpenCV alone, bit for bit."""
    import struct

    import cv2
    from rosbags.typesys import Stores, get_typestore

    depth = np.random.default_rng(3).integers(0, 8000, (48, 64)).astype(np.uint16)
    depth[:5] = 0
    payload = m.compressed_depth_to_cdr(1_500_000_123, depth, "cam")
    raw = get_typestore(Stores.ROS2_HUMBLE).deserialize_cdr(payload, m.COMPRESSED_IMAGE)
    assert raw.format == "16UC1; compressedDepth png" and raw.header.frame_id == "cam"
    data = bytes(raw.data)
    assert struct.unpack("<iff", data[:12]) == (0, 0.0, 0.0)
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(data[12:], np.uint8), cv2.IMREAD_UNCHANGED), depth)
    stamp, frame_id, back = m.compressed_depth_from_cdr(payload)
    assert (stamp, frame_id) == (1_500_000_123, "cam") and back.dtype == np.uint16
    np.testing.assert_array_equal(back, depth)
    jpeg = m.compressed_to_cdr(1, np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(m.MessageError, match="is not a 16UC1 compressedDepth png"):
        m.compressed_depth_from_cdr(jpeg)
    with pytest.raises(m.MessageError, match="uint16"):
        m.compressed_depth_to_cdr(1, depth.astype(np.float32))
