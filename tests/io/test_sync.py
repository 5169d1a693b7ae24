"""Sync plans on logs with planted gaps and drops; every error is one line with the fix."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import LogError, SyncError
from calib.io import iter_frames, open_log, plan_sync, write_log
from calib.io.sync import match_nearest

from .helpers import LIDAR_PERIOD, frames, make_frame

# gaps (ms) per frame: frames 4 and 7 are beyond half the 100 ms LiDAR period and must be dropped
GAPS_MS = [3, -5, 8, 12, 70, 1, -20, -65, 4, 30]


def _gappy():
    for i, g in enumerate(GAPS_MS):
        yield make_frame(i, gap_ns=g * 1_000_000)


def test_planted_gaps_stats_and_drops(tmp_path):
    path = write_log(tmp_path / "g.mcap", _gappy(), "mcap-ros2")
    with open_log(path) as log:
        plan = plan_sync(log)
        got = list(iter_frames(log, plan=plan))
    kept = [g for g in GAPS_MS if abs(g) <= 50]
    assert plan.lidar_period_ns == LIDAR_PERIOD and plan.tolerance_ns == LIDAR_PERIOD // 2
    assert plan.num_scans == 10 and plan.dropped == 2 and len(plan.pairs) == 8
    assert [p.gap_ns // 1_000_000 for p in plan.pairs] == kept
    a = np.abs(kept)
    assert plan.gap_stats_ms == pytest.approx({"min": 1.0, "median": float(np.median(a)),
                                               "p90": float(np.percentile(a, 90)), "max": 30.0})
    assert [f.gap_ns // 1_000_000 for f in got] == kept
    assert [f.cloud.stamp_ns for f in got] == [p.scan_stamp_ns for p in plan.pairs]
    assert "2 scans dropped" in plan.describe()


def test_explicit_tolerance(tmp_path):
    path = write_log(tmp_path / "g.bag", _gappy(), "ros1-bag")
    assert len(plan_sync(path, tolerance_ns=10_000_000).pairs) == 5  # |3|,|-5|,|8|,|1|,|4| (a path works too)
    with open_log(path) as log:
        assert len(plan_sync(log, tolerance_ns=80_000_000).pairs) == 10


def test_receive_time_option(tmp_path):
    # header stamps 40 ms apart, but the camera driver stamps late: receive times line up within 1 ms
    path = write_log(tmp_path / "r_db3", frames(6, gap_ns=40_000_000), "ros2-db3",
                     camera_delay_ns=-39_000_000)
    with open_log(path) as log:
        header = plan_sync(log, tolerance_ns=20_000_000)
        receive = plan_sync(log, tolerance_ns=20_000_000, use_receive_time=True)
    assert len(header.pairs) == 0 and len(receive.pairs) == 6
    assert receive.gap_stats_ms["max"] == pytest.approx(1.0)


def test_one_image_is_not_given_to_two_scans():
    scans = np.array([0, 100, 200, 300]) * 1_000_000
    images = np.array([140, 310]) * 1_000_000  # 140 is nearest to scans 100 and 200
    match, gaps = match_nearest(scans, images, 60_000_000)
    assert match.tolist() == [-1, 0, -1, 1]


def test_nothing_pairs_is_a_sync_error(tmp_path):
    path = write_log(tmp_path / "far.mcap", frames(4, gap_ns=40_000_000), "mcap-ros1")
    with pytest.raises(SyncError) as err:
        list(iter_frames(path, tolerance_ns=10_000_000))
    msg = str(err.value)
    assert "within 10.0 ms" in msg and "--receive-time" in msg and "\n" not in msg


def test_ambiguous_lidar_names_the_flag(tmp_path):
    def two_lidars():
        for i in range(3):
            f = make_frame(i)
            f.lidar_topic = "/velo/points"
            yield f
            g = make_frame(i)
            g.lidar_topic = "/ouster/points"
            yield g

    path = write_log(tmp_path / "two.mcap", two_lidars(), "mcap-ros2")
    with open_log(path) as log:
        with pytest.raises(LogError) as err:
            plan_sync(log)
        assert str(err.value) == "several PointCloud2 topics (/ouster/points, /velo/points): pass --lidar /ouster/points"
        assert len(plan_sync(log, lidar_topic="/velo/points").pairs) == 3
        with pytest.raises(LogError, match="not a PointCloud2 topic"):
            plan_sync(log, lidar_topic="/camera/image_raw")


def test_no_pointcloud_and_no_image(tmp_path):
    from calib.io import LogWriter

    with LogWriter(tmp_path / "cam_only.mcap", "mcap-ros2") as w:
        f = make_frame(0)
        mt, msg = w.image(f.image.pixels, 1, "c", "rgb8")
        w.write("/cam/image_raw", mt, 1, msg)
    with LogWriter(tmp_path / "lidar_only.bag", "ros1-bag") as w:
        w.write("/points", "sensor_msgs/msg/PointCloud2", 1, w.pointcloud2(make_frame(0).cloud))
    with open_log(tmp_path / "cam_only.mcap") as log, pytest.raises(LogError, match="no sensor_msgs/PointCloud2 topic"):
        plan_sync(log)
    with open_log(tmp_path / "lidar_only.bag") as log, pytest.raises(LogError, match="no sensor_msgs/Image or CompressedImage"):
        plan_sync(log)


@pytest.mark.parametrize("name,content,match", [
    ("junk.bag", b"hello world, not a log", "not a ROS1 bag, ROS2 bag or MCAP"),
    ("trunc.mcap", b"\x89MCAP0\r\n\x01\x02", "corrupt MCAP"),
    ("nothing.mcap", None, "does not exist"),
])
def test_unknown_or_corrupt_file(tmp_path, name, content, match):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(LogError, match=match) as err:
        open_log(path)
    assert "\n" not in str(err.value) and ":" in str(err.value)


def test_truncated_bag_is_a_log_error(tmp_path):
    path = write_log(tmp_path / "t.bag", frames(5), "ros1-bag")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError):
        with open_log(path) as log:
            list(iter_frames(log))


def test_raw_and_compressed_of_one_camera_are_not_ambiguous(tmp_path):
    from calib.io import LogWriter

    with LogWriter(tmp_path / "rc.mcap", "mcap-ros2") as w:
        for i in range(3):
            f = make_frame(i)
            w.write("/lidar/points", "sensor_msgs/msg/PointCloud2", f.cloud.stamp_ns, w.pointcloud2(f.cloud))
            for topic, enc in (("/cam/image_raw", "rgb8"), ("/cam/image_raw/compressed", "jpeg")):
                mt, msg = w.image(f.image.pixels, f.image.stamp_ns, "c", enc)
                w.write(topic, mt, f.image.stamp_ns, msg)
    with open_log(tmp_path / "rc.mcap") as log:
        assert plan_sync(log).camera_topic == "/cam/image_raw"
        plan = plan_sync(log, camera_topic="/cam/image_raw/compressed", intrinsics=make_frame(0).camera)
        got = list(iter_frames(log, plan=plan))
    assert len(got) == 3 and np.abs(got[1].image.pixels.astype(int) - make_frame(1).image.pixels).mean() < 4


def test_neighbour_scans_are_the_previous_scan_and_the_next_for_the_first(tmp_path):
    path = write_log(tmp_path / "n.mcap", _gappy(), "mcap-ros2")
    with open_log(path) as log:
        plan = plan_sync(log)
        wanted = [plan.pairs[0].index, plan.pairs[3].index, plan.pairs[-1].index]
        got = list(iter_frames(log, plan=plan, frame_indices=wanted, neighbour_scans=True))
        plain = list(iter_frames(log, plan=plan, frame_indices=wanted))
    assert [f.index for f in got] == [f.index for f in plain] == wanted
    for f, p in zip(got, plain):
        nb = f.meta["neighbour_cloud"]
        expect = f.cloud.stamp_ns + (LIDAR_PERIOD if f.meta["scan_seq"] == 0 else -LIDAR_PERIOD)
        assert nb.stamp_ns == expect  # scans 4 and 7 have no image but are still neighbours
        np.testing.assert_array_equal(f.cloud.xyz, p.cloud.xyz)
        assert "neighbour_cloud" not in p.meta
