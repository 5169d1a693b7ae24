"""Write real logs in every format with the real writers, read them back through open_log/iter_frames."""

from __future__ import annotations

import numpy as np
import pytest

from calib.geometry.se3 import R_from_rpy, make_T
from calib.io import FORMATS, iter_frames, open_log, plan_sync, read_static_transforms, write_log

from .helpers import CAMERA, EXT, frames, make_frame


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_every_format(tmp_path, fmt):
    path = write_log(tmp_path / EXT[fmt], frames(6), fmt)
    with open_log(path) as log:
        assert log.fmt == fmt
        plan = plan_sync(log)
        assert (plan.camera_frame_id, plan.lidar_frame_id) == ("cam_optical", "lidar")  # read from raw bytes
        out = list(iter_frames(log, plan=plan))
    assert [f.index for f in out] == list(range(6))
    for got, i in zip(out, range(6)):
        want = make_frame(i)
        np.testing.assert_array_equal(got.cloud.xyz, want.cloud.xyz)
        np.testing.assert_array_equal(got.cloud.intensity, want.cloud.intensity)
        np.testing.assert_array_equal(got.cloud.time_s, want.cloud.time_s)
        np.testing.assert_array_equal(got.image.pixels, want.image.pixels)
        assert got.cloud.stamp_ns == want.cloud.stamp_ns and got.image.stamp_ns == want.image.stamp_ns
        assert got.gap_ns == 3_000_000
        assert got.cloud.frame_id == "lidar" and got.image.frame_id == "cam_optical"
        np.testing.assert_array_equal(got.camera.K, CAMERA.K)
        np.testing.assert_array_equal(got.camera.D, CAMERA.D)
        assert (got.camera.width, got.camera.height, got.camera.distortion_model) == (80, 60, "plumb_bob")


@pytest.mark.parametrize("fmt", ["mcap-ros2", "ros1-bag"])
@pytest.mark.parametrize("encoding,tol", [("jpeg", 12), ("png", 0), ("bgr8", 0), ("rgba8", 0), ("bgra8", 0)])
def test_image_encodings_through_logs(tmp_path, fmt, encoding, tol):
    path = write_log(tmp_path / EXT[fmt], frames(2), fmt, image_encoding=encoding)
    out = list(iter_frames(path))
    want = make_frame(1).image.pixels
    diff = np.abs(out[1].image.pixels.astype(int) - want.astype(int))
    assert out[1].image.pixels.shape == (60, 80, 3) and out[1].image.pixels.dtype == np.uint8
    assert np.mean(diff) <= max(tol / 3, 0) and diff.max() <= max(tol * 4, 0)


def test_mono_and_row_padding_through_log(tmp_path):
    path = write_log(tmp_path / "m.bag", frames(2), "ros1-bag", image_encoding="mono8", row_padding=7)
    out = list(iter_frames(path))
    rgb = make_frame(1).image.pixels.astype(np.float64)
    gray = 0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]
    got = out[1].image.pixels
    assert np.array_equal(got[..., 0], got[..., 2])
    assert np.abs(got[..., 0] - gray).max() <= 1.0


def test_several_cameras_in_one_log(tmp_path):
    def two_cams():
        for i in range(5):
            yield make_frame(i, camera_topic="/front/image_raw")
            yield make_frame(i, camera_topic="/left/image_raw", gap_ns=-4_000_000, seed=1)

    path = write_log(tmp_path / "two.mcap", two_cams(), "mcap-ros2")
    with open_log(path) as log:
        assert log.topics["/lidar/points"].count == 5  # the shared scan is written once
        with pytest.raises(Exception, match="pass --camera"):
            plan_sync(log)
        left = list(iter_frames(log, camera_topic="/left/image_raw"))
    assert len(left) == 5 and all(f.gap_ns == -4_000_000 for f in left)
    np.testing.assert_array_equal(left[2].image.pixels, make_frame(2, seed=1).image.pixels)
    np.testing.assert_array_equal(left[2].cloud.xyz, make_frame(2).cloud.xyz)


@pytest.mark.parametrize("fmt", ["ros1-bag", "mcap-ros1", "ros2-mcap"])
def test_static_tf_chained(tmp_path, fmt):
    T_base_lidar = make_T(R_from_rpy(0.01, -0.02, 1.5), np.array([1.2, 0.0, 1.8]))
    T_base_cam = make_T(R_from_rpy(-1.57, 0.0, -1.57), np.array([1.5, 0.1, 1.4]))
    path = write_log(tmp_path / EXT[fmt], frames(2), fmt,
                     static_tf={("base_link", "lidar"): T_base_lidar, ("base_link", "cam_optical"): T_base_cam})
    with open_log(path) as log:
        tfs = read_static_transforms(log)
    np.testing.assert_allclose(tfs[("base_link", "lidar")], T_base_lidar, atol=1e-9)
    T_cam_lidar = np.linalg.inv(T_base_cam) @ T_base_lidar
    np.testing.assert_allclose(tfs[("cam_optical", "lidar")], T_cam_lidar, atol=1e-9)
    np.testing.assert_allclose(tfs[("lidar", "cam_optical")], np.linalg.inv(T_cam_lidar), atol=1e-9)


def test_frame_indices_decode_only_those(tmp_path):
    path = write_log(tmp_path / "s.mcap", frames(8), "mcap-ros2")
    with open_log(path) as log:
        plan = plan_sync(log)
        got = list(iter_frames(log, plan=plan, frame_indices=[1, 6]))
    assert [f.index for f in got] == [1, 6]
    np.testing.assert_array_equal(got[1].image.pixels, make_frame(6).image.pixels)


def test_mcap_decoder_fallback_reads_ros2_mcap_like_rosbags(tmp_path):
    # the mcap-ros2-support decoder path (used where rosbags refuses a file) gives the same frames
    from calib.io.log import _McapLog

    path = write_log(tmp_path / "f.mcap", frames(3), "mcap-ros2", image_encoding="png")
    log = _McapLog(path)
    try:
        assert log.fmt == "mcap-ros2"
        out = list(iter_frames(log))
    finally:
        log.close()
    assert len(out) == 3
    np.testing.assert_array_equal(out[2].cloud.xyz, make_frame(2).cloud.xyz)
    np.testing.assert_array_equal(out[2].image.pixels, make_frame(2).image.pixels)
    np.testing.assert_array_equal(out[2].camera.K, CAMERA.K)


@pytest.mark.parametrize("fmt,ext,expect", [("ros2-db3", "db3", "ros2-db3"), ("ros2-mcap", "mcap", "mcap-ros2")])
def test_storage_file_inside_a_bag_folder_opens_alone(tmp_path, fmt, ext, expect):
    folder = write_log(tmp_path / "bag", frames(3), fmt)
    storage = next(folder.glob(f"*.{ext}"))
    with open_log(storage) as log:
        assert log.fmt == expect
        out = list(iter_frames(log))
    assert len(out) == 3
    np.testing.assert_array_equal(out[1].cloud.xyz, make_frame(1).cloud.xyz)
