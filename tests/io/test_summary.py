"""summarize_log / format_summary on a log with two cameras, tf_static and a camera without CameraInfo."""

from __future__ import annotations

import json

import numpy as np

from calib.geometry.se3 import R_from_rpy, make_T
from calib.io import format_summary, summarize_log, write_log

from .helpers import CAMERA, make_frame


def _log(tmp_path):
    def gen():
        for i in range(10):
            yield make_frame(i, camera_topic="/front/image_raw", gap_ns=[2, 4, 6, 8, 10, 1, 3, 5, 7, 9][i] * 1_000_000)
    T_base_lidar = make_T(R_from_rpy(0.0, 0.0, 0.3), np.array([1.0, 0.0, 2.0]))
    T_base_cam = make_T(R_from_rpy(-1.5707963, 0.0, -1.5707963), np.array([1.5, 0.0, 1.5]))
    path = write_log(tmp_path / "s.bag", gen(), "ros1-bag",
                     static_tf={("base_link", "lidar"): T_base_lidar, ("base_link", "cam_optical"): T_base_cam})
    return path


def test_summary_is_json_and_correct(tmp_path):
    path = _log(tmp_path)
    s = summarize_log(path)
    s2 = json.loads(json.dumps(s))  # JSON-able
    assert s2["format"] == "ros1-bag"
    topics = {t["name"]: t for t in s2["topics"]}
    assert topics["/lidar/points"]["count"] == 10 and topics["/lidar/points"]["rate_hz"] == 10.0
    assert topics["/front/camera_info"]["type"] == "sensor_msgs/msg/CameraInfo"
    cam, = s2["cameras"]
    assert cam["camera_info_topic"] == "/front/camera_info"
    np.testing.assert_array_equal(cam["intrinsics"]["K"], CAMERA.K)
    sync, = s2["sync"]
    assert sync["pairs"] == 10 and sync["dropped"] == 0 and sync["tolerance_ms"] == 50.0
    assert sync["gap_ms"] == {"min": 1.0, "median": 5.5, "p90": 9.1, "max": 10.0}
    assert s2["would_use"] == {"camera": "/front/image_raw", "lidar": "/lidar/points", "error": None}
    assert s2["static_transforms"][0]["parent"] == "base_link"
    assert (sync["camera_frame_id"], sync["lidar_frame_id"]) == ("cam_optical", "lidar")
    T_cam_lidar = np.linalg.inv(make_T(R_from_rpy(-1.5707963, 0.0, -1.5707963), np.array([1.5, 0.0, 1.5]))) @ make_T(
        R_from_rpy(0.0, 0.0, 0.3), np.array([1.0, 0.0, 2.0]))
    np.testing.assert_allclose(sync["tf_prior_T_cam_lidar"], T_cam_lidar, atol=1e-6)
    text = format_summary(s)
    for needle in ("/front/image_raw", "/lidar/points", "10/10", "1.0/5.5/9.1/10.0", "base_link", "would use: camera"):
        assert needle in text, needle


def test_summary_reports_missing_camera_info_and_ambiguity(tmp_path):
    def gen():
        for i in range(4):
            yield make_frame(i, camera_topic="/a/image_raw")
            yield make_frame(i, camera_topic="/b/image_raw")
    path = write_log(tmp_path / "n.mcap", gen(), "mcap-ros2", write_camera_info=False)
    s = summarize_log(path)
    assert [c["error"] for c in s["cameras"]] == ["no CameraInfo for /a/image_raw: pass --intrinsics cam.yaml",
                                                  "no CameraInfo for /b/image_raw: pass --intrinsics cam.yaml"]
    assert s["would_use"]["error"].endswith("pass --camera /a/image_raw")
    assert "no CameraInfo" in format_summary(s)


def test_summary_says_where_each_lidars_point_times_come_from(tmp_path):
    """Its time field; else its sweep, where its points are stored in firing order; else neither, and why."""
    from dataclasses import replace

    from calib.types import PointCloud

    def firing_order(frame):  # 16 beams fired together, 1000 firings turning clockwise from behind, 20 m away
        az = np.repeat(np.pi - 2 * np.pi * np.arange(1000) / 1000, 16)
        el = np.tile(np.radians(np.linspace(-15, 15, 16)), 1000)
        xyz = 20 * np.c_[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
        return replace(frame, cloud=PointCloud(xyz.astype(np.float32), None, None, frame.cloud.stamp_ns, "lidar"))

    kinds = {"timed": {}, "untimed": {"with_time": False}}
    got = {}
    for name, kw in kinds.items():
        path = write_log(tmp_path / f"{name}.mcap", (make_frame(i, **kw) for i in range(3)), "mcap-ros2")
        got[name], = summarize_log(path)["lidar_points"]
    path = write_log(tmp_path / "swept.mcap", (firing_order(make_frame(i, with_time=False)) for i in range(3)), "mcap-ros2")
    s = summarize_log(path)
    got["swept"], = s["lidar_points"]
    assert got["timed"] == {"topic": "/lidar/points", "fields": ["x", "y", "z", "intensity", "t"], "points": 64,
                            "point_times": "field", "error": None}
    assert got["untimed"]["fields"] == ["x", "y", "z", "intensity"]
    assert got["untimed"]["point_times"] == "none, nor from its sweep: too few returns (64) to follow its sweep"
    assert got["swept"]["points"] == 16000
    assert got["swept"]["point_times"] == "none: each taken from its sweep (clockwise from 180 deg)"
    assert "each taken from its sweep" in format_summary(s)
