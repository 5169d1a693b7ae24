"""CameraInfo (ROS1 K/D vs ROS2 k/d) and intrinsics files (ost.yaml, OpenCV FileStorage, Apollo dump)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.errors import IntrinsicsError
from calib.io import iter_frames, load_intrinsics_file, open_log, write_log
from calib.io.camera_info import camera_from_info
from calib.types import CameraModel

from .helpers import CAMERA, frames

DATA = Path(__file__).resolve().parents[1] / "data" / "intrinsics"


@pytest.mark.parametrize("fmt,name,k_attr", [("ros1-bag", "c.bag", "K"), ("mcap-ros1", "c.mcap", "K"),
                                             ("ros2-db3", "c_db3", "k"), ("mcap-ros2", "c.mcap", "k")])
def test_camera_info_ros1_K_and_ros2_k(tmp_path, fmt, name, k_attr):
    fisheye = CameraModel(K=[[300, 0, 40], [0, 301, 30], [0, 0, 1]], D=[0.01, -0.002, 0.0003, -0.00004],
                          width=80, height=60, distortion_model="equidistant")
    fr = list(frames(2))
    for f in fr:
        f.camera = fisheye
    write_log(tmp_path / name, fr, fmt)
    with open_log(tmp_path / name) as log:
        (topic, _t, raw), = list(log.raw_messages(["/camera/camera_info"]))[:1]
        msg = log.decode(topic, raw)
        assert hasattr(msg, k_attr) and not hasattr(msg, k_attr.swapcase())  # the field names really differ
        cam = camera_from_info(msg, topic)
    np.testing.assert_array_equal(cam.K, fisheye.K)
    np.testing.assert_array_equal(cam.D, fisheye.D)
    assert cam.distortion_model == "equidistant" and (cam.width, cam.height) == (80, 60)


def test_ost_yaml():
    cam = load_intrinsics_file(DATA / "ost.yaml")
    np.testing.assert_array_equal(cam.K, [[885.153919, 0, 263.151942], [0, 884.0249679999999, 271.933681], [0, 0, 1]])
    np.testing.assert_array_equal(cam.D, [0.178795, -0.5381009999999999, 0.00186, -0.012486, 0])
    assert (cam.width, cam.height, cam.distortion_model) == (640, 480, "plumb_bob")


def test_ost_fisheye_yaml():
    cam = load_intrinsics_file(DATA / "ost_fisheye.yaml")
    assert cam.distortion_model == "equidistant" and cam.D.size == 4 and cam.K[0, 2] == 640.25


def test_opencv_filestorage_yaml():
    cam = load_intrinsics_file(DATA / "opencv.yaml")
    np.testing.assert_allclose(cam.K, [[350.510957, 0, 312.359597], [0, 349.926394, 228.72509], [0, 0, 1]], rtol=1e-12)
    np.testing.assert_allclose(cam.D, [-0.309584, 0.084831, -0.00153, 0.00087, 0.0], rtol=1e-12)
    assert (cam.width, cam.height) == (640, 480)


def test_opencv_file_written_by_cv2(tmp_path):
    path = tmp_path / "cam.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", CAMERA.K)
    fs.write("distortion_coefficients", CAMERA.D.reshape(1, -1))
    fs.write("image_width", 80)
    fs.write("image_height", 60)
    fs.write("distortion_model", "plumb_bob")
    fs.release()
    cam = load_intrinsics_file(path)
    np.testing.assert_array_equal(cam.K, CAMERA.K)
    np.testing.assert_array_equal(cam.D, CAMERA.D)
    assert (cam.width, cam.height) == (80, 60)


def test_apollo_camera_info_dump():
    cam = load_intrinsics_file(DATA / "apollo_intrinsics.yaml")
    assert cam.K[0, 0] == 1983.97376 and cam.D[4] == -3.25939801e-01 and (cam.width, cam.height) == (1920, 1080)


def test_intrinsics_file_replaces_missing_camera_info(tmp_path):
    path = write_log(tmp_path / "noinfo.mcap", frames(3), "mcap-ros2", write_camera_info=False)
    with pytest.raises(IntrinsicsError) as err:
        list(iter_frames(path))
    assert str(err.value) == "no CameraInfo for /camera/image_raw: pass --intrinsics cam.yaml"
    yaml = tmp_path / "cam.yaml"
    yaml.write_text((DATA / "ost.yaml").read_text().replace("640", "80").replace("480", "60"))
    out = list(iter_frames(path, intrinsics=yaml))
    assert len(out) == 3 and out[0].camera.K[0, 0] == 885.153919


@pytest.mark.parametrize("text,match", [
    ("image_width: 10\n", "no camera_matrix"),
    ("camera_matrix: {rows: 3, cols: 3, data: [0, 0, 1, 0, 0, 1, 0, 0, 1]}\n", "uncalibrated"),
    ("camera_matrix: [1, 2]\n", "expected 9"),
    ("a: [1\n", "not valid YAML"),
    ("camera_matrix: {data: [1,0,1,0,1,1,0,0,1]}\ndistortion_model: weird\n", "not supported"),
])
def test_bad_intrinsics_files(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(IntrinsicsError, match=match) as err:
        load_intrinsics_file(path)
    assert "\n" not in str(err.value)


def test_missing_intrinsics_file():
    with pytest.raises(IntrinsicsError, match="does not exist"):
        load_intrinsics_file("/nonexistent/cam.yaml")
