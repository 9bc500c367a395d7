"""When a halt's frame may be posed: wait for SLAM's pose after the frame, for a bounded time."""
from labelbot.service.core.capture import pose_after_is_due

MS = 1_000_000


def test_a_pose_at_or_after_the_frame_lets_it_be_posed_by_interpolation():
    assert pose_after_is_due(newest_pose_ns=1000 * MS, frame_ns=1000 * MS, now_ns=1000 * MS, wait_ns=300 * MS)
    assert pose_after_is_due(1040 * MS, 1000 * MS, 1001 * MS, 300 * MS)


def test_slam_latency_is_waited_for_but_not_forever():
    # the newest pose is older than the frame: a newer one is on its way (SLAM latency)
    assert not pose_after_is_due(950 * MS, 1000 * MS, 1100 * MS, 300 * MS)
    # after the wait the nearest pose is taken (pose_at then applies max_skew_s)
    assert pose_after_is_due(950 * MS, 1000 * MS, 1300 * MS, 300 * MS)
    # pose_wait_s = 0: never wait
    assert pose_after_is_due(950 * MS, 1000 * MS, 1000 * MS, 0)
