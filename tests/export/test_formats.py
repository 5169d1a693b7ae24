"""Every export format against the stack's real file (tests/data/export) and by round trip."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.errors import InputError
from calib.export import export_calibration, format_names, read_export, write_calibration
from calib.export.kitti import parse_kitti_calib
from calib.export.registry import export_text
from calib.export.stacks import read_autoware_entries
from calib.geometry import se3
from calib.geometry.metrics import rotation_error_deg

from .conftest import make_result

DATA = Path(__file__).resolve().parents[1] / "data" / "export"
ROOT = Path(__file__).resolve().parents[2]
READABLE = ["yaml", "json", "ros-tf", "urdf", "autoware", "apollo", "kitti", "opencv"]


def _random_T(seed: int, pitch: float | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    R = se3.random_rotation(rng)
    if pitch is not None:  # near URDF gimbal lock, where rpy is degenerate
        R = se3.R_from_rpy(rng.uniform(-3, 3), pitch, rng.uniform(-3, 3))
    return se3.make_T(R, rng.uniform(-3, 3, size=3))


def test_registry_lists_every_format():
    assert set(format_names()) == set(READABLE)


@pytest.mark.parametrize("fmt", READABLE)
@pytest.mark.parametrize("seed, pitch", [(1, None), (2, None), (3, np.pi / 2 - 1e-7), (4, -np.pi / 2)])
def test_round_trip_recovers_T_cam_lidar(fmt, seed, pitch):
    T = _random_T(seed, pitch)
    result = make_result(T)
    back = read_export(fmt, export_text(result, fmt))
    tol_t = 2e-6 if fmt == "autoware" else 1e-8  # Autoware: 6 decimals, as tier4 writes
    assert rotation_error_deg(T[:3, :3], back.T_cam_lidar[:3, :3]) < (1e-3 if fmt == "autoware" else 1e-6)
    np.testing.assert_allclose(back.T_cam_lidar[:3, 3], T[:3, 3], atol=tol_t)


@pytest.mark.parametrize("fmt", ["opencv", "yaml"])
def test_formats_with_intrinsics_carry_the_camera(fmt, result):
    cam = read_export(fmt, export_text(result, fmt)).camera
    np.testing.assert_allclose(cam.K, result.camera.K)
    np.testing.assert_allclose(cam.D, result.camera.D)
    assert (cam.width, cam.height, cam.distortion_model) == (1242, 375, "plumb_bob")


def test_export_calibration_writes_file_and_refuses_unknowns(tmp_path, result):
    calib = write_calibration(tmp_path / "calibration.yaml", result)
    out = tmp_path / "out" / "sensor_kit_calibration.yaml"
    text = export_calibration(calib, "autoware", out)
    assert out.read_text() == text
    with pytest.raises(InputError, match="unknown export format 'autowre'"):
        export_calibration(calib, "autowre")
    with pytest.raises(InputError, match="has no option 'frame'"):
        export_calibration(calib, "apollo", frame="x")
    with pytest.raises(InputError, match="schema"):
        export_calibration(calib, "autoware", schema="weird")


def test_export_path_imports_no_torch_open3d_or_rerun(tmp_path, result):
    calib = write_calibration(tmp_path / "calibration.yaml", result)
    code = ("import sys\nfrom calib.export import export_calibration, format_names\n"
            f"[export_calibration({str(calib)!r}, f) for f in format_names()]\n"
            "bad = [m for m in ('torch', 'open3d', 'rerun') if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=60)


# ------------------------------------------------------------------------------ real files, per stack


def test_autoware_regenerates_the_sample_sensor_kit():
    real = read_autoware_entries((DATA / "autoware_sensor_kit_calibration.yaml").read_text())
    T_kit_body = real[("sensor_kit_base_link", "camera0/camera_link")]
    T_kit_lidar = real[("sensor_kit_base_link", "velodyne_top_base_link")]
    # what calib would have estimated: LiDAR -> camera optical
    T_lidar_optical = se3.invert(T_kit_lidar) @ T_kit_body @ se3.invert(se3.T_OPTICAL_FROM_BODY)
    result = make_result(se3.invert(T_lidar_optical))
    result.camera_frame_id, result.lidar_frame_id = "camera0/camera_optical_link", "velodyne_top_base_link"
    text = export_text(result, "autoware", parent_to_lidar="0,0,0,0,0,1.575")
    assert "camera_link" in text and "BODY frame" in text  # the conversion is said in the file
    ours = yaml.safe_load(text)
    want = yaml.safe_load((DATA / "autoware_sensor_kit_calibration.yaml").read_text())
    assert list(ours) == list(want) == ["sensor_kit_base_link"]
    assert list(ours["sensor_kit_base_link"]) == list(want["sensor_kit_base_link"])
    for child, entry in want["sensor_kit_base_link"].items():
        assert list(ours["sensor_kit_base_link"][child]) == ["x", "y", "z", "roll", "pitch", "yaw"]
        for k, v in entry.items():
            assert ours["sensor_kit_base_link"][child][k] == pytest.approx(v, abs=1e-6), (child, k)
    back = read_export("autoware", text, parent_to_lidar="0,0,0,0,0,1.575")
    np.testing.assert_allclose(back.T_cam_lidar, result.T_cam_lidar, atol=1e-5)


def test_autoware_flat_legacy_keys(result):
    data = yaml.safe_load(export_text(result, "autoware", schema="flat", parent_frame="sensor_kit_base_link"))
    assert list(data) == ["sensor_kit_base_link2camera0"] and "yaw" in data["sensor_kit_base_link2camera0"]


def test_apollo_regenerates_front_6mm():
    real_text = (DATA / "apollo_front_6mm_extrinsics.yaml").read_text()
    real = read_export("apollo", real_text)
    assert (real.parent_frame, real.child_frame) == ("velodyne128", "front_6mm")
    T_lidar_cam = se3.invert(real.T_cam_lidar)
    # a front camera: its optical z axis points along the LiDAR's +x (forward)
    assert T_lidar_cam[:3, 2] @ np.array([1.0, 0, 0]) > 0.99
    result = make_result(real.T_cam_lidar)
    ours = yaml.safe_load(export_text(result, "apollo", parent_frame="velodyne128", child_frame="front_6mm"))
    want = yaml.safe_load(real_text)
    del want["transform"]["euler_angles_degree"]
    assert ours["header"] == want["header"] and ours["child_frame_id"] == want["child_frame_id"]
    for part in ("translation", "rotation"):
        assert list(ours["transform"][part]) == list(want["transform"][part])
        q_sign = np.sign(want["transform"]["rotation"]["w"]) if part == "rotation" else 1.0
        for k, v in want["transform"][part].items():
            assert ours["transform"][part][k] * q_sign == pytest.approx(v, abs=2e-6), (part, k)


def test_kitti_regenerates_calib_velo_to_cam():
    real_text = (DATA / "kitti_calib_velo_to_cam.txt").read_text()
    real = read_export("kitti", real_text)
    assert real.T_cam_lidar[2, 0] == pytest.approx(9.998621e-01, abs=1e-6)  # velo x -> cam z (forward)
    result = make_result(real.T_cam_lidar)
    result.created = "2012-03-15T11:37:16Z"
    text = export_text(result, "kitti")
    ours, want = parse_kitti_calib(text), parse_kitti_calib(real_text)
    assert ours["calib_time"] == want["calib_time"] == "15-Mar-2012 11:37:16"  # colons survive parsing
    assert set(want) < set(ours) and "Tr_velo_to_cam" in ours
    for key in ("R", "T", "delta_f", "delta_c"):
        np.testing.assert_allclose([float(v) for v in ours[key].split()], [float(v) for v in want[key].split()],
                                   atol=2e-6, err_msg=key)
    Tr = np.array([float(v) for v in ours["Tr_velo_to_cam"].split()]).reshape(3, 4)
    np.testing.assert_allclose(Tr, result.T_cam_lidar[:3], atol=1e-9)


def test_opencv_reads_autoware_ai_file_and_writes_the_same_layout():
    import cv2

    real_text = (DATA / "opencv_autoware_ai_calibration.yaml").read_text()
    real = read_export("opencv", real_text)
    T_lidar_cam = se3.invert(real.T_cam_lidar)
    assert T_lidar_cam[0, 2] == pytest.approx(0.99724863809130693)  # camera z -> LiDAR +x
    assert (real.camera.width, real.camera.height) == (640, 480)
    result = make_result(real.T_cam_lidar)
    result.camera = real.camera
    text = export_text(result, "opencv")
    assert text.startswith("%YAML:1.0") and "!!opencv-matrix" in text
    ours = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    want = cv2.FileStorage(real_text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    for key in ("CameraExtrinsicMat", "CameraMat", "DistCoeff"):
        np.testing.assert_allclose(ours.getNode(key).mat(), want.getNode(key).mat(), atol=1e-12, err_msg=key)
    assert [ours.getNode("ImageSize").at(i).real() for i in range(2)] == [640.0, 480.0]
    assert ours.getNode("ReprojectionError").isReal()


def test_ros_tf_reads_the_ros_wiki_launch_example():
    args = re.search(r'args="([^"]+)"', (DATA / "ros1_static_tf.launch").read_text()).group(1)
    back = read_export("ros-tf", args)
    assert (back.parent_frame, back.child_frame) == ("link1_parent", "link1")
    np.testing.assert_allclose(se3.invert(back.T_cam_lidar), se3.make_T(np.eye(3), [1, 0, 0]))


def test_ros_tf_argument_orders(result):
    ros2 = export_text(result, "ros-tf", ros="2").split()
    flags = [t for t in ros2 if t.startswith("--")]
    assert ros2[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    assert flags == ["--x", "--y", "--z", "--qx", "--qy", "--qz", "--qw", "--frame-id", "--child-frame-id"]
    assert ros2[ros2.index("--frame-id") + 1] == "velo_link"
    assert ros2[ros2.index("--child-frame-id") + 1] == "camera_color_left"
    ros1 = export_text(result, "ros-tf", ros="1").split()[3:]
    assert ros1[7:] == ["velo_link", "camera_color_left", "100"]
    T_lidar_cam = result.T_lidar_cam
    np.testing.assert_allclose([float(v) for v in ros1[:3]], T_lidar_cam[:3, 3], atol=1e-9)
    np.testing.assert_allclose(se3.R_from_quat_xyzw([float(v) for v in ros1[3:7]]), T_lidar_cam[:3, :3], atol=1e-9)


def test_urdf_optical_joint_matches_the_camera_description(result):
    real = read_export("urdf", (DATA / "urdf_camera_optical_joint.urdf").read_text())
    # reader gives T_child_parent = T_optical_body: exactly calib's T_OPTICAL_FROM_BODY
    np.testing.assert_allclose(real.T_cam_lidar, se3.T_OPTICAL_FROM_BODY, atol=1e-12)
    text = export_text(result, "urdf", camera_link="camera_link")
    assert 'rpy="-1.570796327 0 -1.570796327"' in text
    back = read_export("urdf", text)
    assert (back.parent_frame, back.child_frame) == ("velo_link", "camera_color_left")
    np.testing.assert_allclose(back.T_cam_lidar, result.T_cam_lidar, atol=1e-8)
