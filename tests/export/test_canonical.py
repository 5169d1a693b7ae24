"""calibration.yaml: round trip, layout per design.md, and one clear InputError per kind of damage."""

from __future__ import annotations

import os

import numpy as np
import pytest
import yaml

from calib.errors import GeometryError, InputError, OutputError
from calib.export.atomic import atomic_write_bytes, atomic_write_text
from calib.export.canonical import read_calibration, write_calibration
from calib.geometry import se3

from .conftest import make_result


def _assert_same(a, b):
    np.testing.assert_allclose(a.T_cam_lidar, b.T_cam_lidar, atol=1e-15)
    np.testing.assert_allclose(a.camera.K, b.camera.K)
    np.testing.assert_allclose(a.camera.D, b.camera.D)
    assert (a.camera.width, a.camera.height, a.camera.distortion_model) == (
        b.camera.width, b.camera.height, b.camera.distortion_model)
    np.testing.assert_allclose(a.covariance_6x6, b.covariance_6x6)
    assert (a.camera_topic, a.camera_frame_id, a.lidar_topic, a.lidar_frame_id) == (
        b.camera_topic, b.camera_frame_id, b.lidar_topic, b.lidar_frame_id)
    assert (a.verdict, a.reasons, a.frames_total, a.frames_used) == (b.verdict, b.reasons, b.frames_total,
                                                                     b.frames_used)
    assert a.inlier_ratio == b.inlier_ratio and a.reprojection_rmse_px == b.reprojection_rmse_px
    assert np.isnan(b.heldout_rmse_px) == np.isnan(a.heldout_rmse_px)
    assert (a.log, a.created) == (b.log, b.created)


@pytest.mark.parametrize("name", ["calibration.yaml", "calibration.json"])
def test_round_trip(tmp_path, result, name):
    path = write_calibration(tmp_path / name, result)
    back = read_calibration(path)
    _assert_same(result, back)
    assert back.method["config"]["seed"] == 0 and back.method["stages"] == ["network", "fuse", "refine"]


def test_layout_matches_design(tmp_path, result):
    data = yaml.safe_load(write_calibration(tmp_path / "c.yaml", result).read_text())
    assert list(data) == ["calib_version", "created", "log", "camera", "lidar", "T_cam_lidar", "T_lidar_cam",
                          "uncertainty", "quality", "method"]
    assert data["calib_version"] == 1
    assert list(data["camera"]) == ["topic", "frame_id", "width", "height", "distortion_model", "K", "D"]
    assert set(data["T_cam_lidar"]) == {"matrix", "translation_m", "quat_xyzw"}
    T = np.array(data["T_cam_lidar"]["matrix"])
    Tinv = np.array(data["T_lidar_cam"]["matrix"])
    np.testing.assert_allclose(Tinv @ T, np.eye(4), atol=1e-12)
    # the quaternion is the matrix's rotation, xyzw order
    np.testing.assert_allclose(se3.R_from_quat_xyzw(data["T_cam_lidar"]["quat_xyzw"]), T[:3, :3], atol=1e-12)
    # 1-sigma is sqrt of the covariance diagonal, rotation in degrees
    cov = np.array(data["uncertainty"]["covariance_6x6"])
    np.testing.assert_allclose(data["uncertainty"]["rotation_deg"], np.degrees(np.sqrt(np.diag(cov)[:3])))
    np.testing.assert_allclose(data["uncertainty"]["translation_m"], np.sqrt(np.diag(cov)[3:]))
    assert set(data["quality"]) == {"verdict", "reasons", "frames_total", "frames_used", "inlier_ratio",
                                    "reprojection_rmse_px", "heldout_rmse_px"}
    assert data["method"]["weights"] == "crossi2p-cpu-v1"


def test_atomic_write_leaves_no_temp_and_replaces(tmp_path):
    p = tmp_path / "sub" / "out.txt"
    atomic_write_text(p, "one")
    atomic_write_bytes(p, b"two")
    assert p.read_text() == "two"
    assert sorted(os.listdir(p.parent)) == ["out.txt"]
    assert (p.stat().st_mode & 0o777) == 0o644


def test_atomic_write_to_unwritable_path_raises_output_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError):
        atomic_write_text(blocker / "child.txt", "x")


def test_write_refuses_non_rigid(tmp_path):
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(GeometryError):
        write_calibration(tmp_path / "c.yaml", make_result(T))
    assert not list(tmp_path.iterdir())


def _damage(tmp_path, result, edit):
    p = write_calibration(tmp_path / "c.yaml", result)
    data = yaml.safe_load(p.read_text())
    edit(data)
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(InputError) as err:
        read_calibration(p)
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def _set(path, value):
    def edit(d):
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value
    return edit


@pytest.mark.parametrize("edit, expect", [
    (_set(["calib_version"], 2), "calib_version 2"),
    (lambda d: d.pop("calib_version"), "calib_version"),
    (lambda d: d.pop("T_lidar_cam"), "T_lidar_cam is missing"),
    (_set(["T_cam_lidar", "matrix", 0, 0], 1.5), "T_cam_lidar.matrix is not a rigid"),
    (_set(["T_lidar_cam", "translation_m"], [0, 0, 0]), "T_lidar_cam.translation_m"),
    (_set(["T_cam_lidar", "quat_xyzw"], [0, 0, 0, 1]), "T_cam_lidar.quat_xyzw disagrees"),
    (_set(["camera", "K"], [[1, 0], [0, 1]]), "camera.K must have shape"),
    (_set(["camera", "distortion_model"], "brown"), "camera.distortion_model"),
    (_set(["quality", "verdict"], "OK"), "quality.verdict"),
    (_set(["uncertainty", "covariance_6x6", 0, 1], 5.0), "covariance_6x6"),
])
def test_damaged_file_names_the_problem(tmp_path, result, edit, expect):
    assert expect in _damage(tmp_path, result, edit)


def test_inconsistent_inverse_is_reported(tmp_path, result):
    # a rigid, self-consistent T_lidar_cam that is not the inverse of T_cam_lidar
    other = se3.make_T(se3.so3_exp([0.0, 0.0, 0.1]), [1.0, 2.0, 3.0])
    block = {"matrix": other.tolist(), "translation_m": other[:3, 3].tolist(),
             "quat_xyzw": se3.quat_xyzw_from_R(other[:3, :3]).tolist()}
    assert "is not the inverse of T_cam_lidar" in _damage(tmp_path, result, _set(["T_lidar_cam"], block))


def test_missing_and_garbage_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_calibration(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(InputError, match="not valid YAML"):
        read_calibration(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="not a calibration file"):
        read_calibration(bad)


def test_reads_a_hand_written_design_md_file():
    from pathlib import Path

    from .conftest import kitti_T_cam_lidar

    r = read_calibration(Path(__file__).resolve().parents[1] / "data" / "export" / "calibration_v1.yaml")
    assert r.created == "2026-12-14T12:00:00Z"  # unquoted YAML timestamp comes back as the same text
    assert (r.camera_frame_id, r.lidar_frame_id, r.verdict, r.frames_used) == ("cam_optical", "velo_link", "WARN", 12)
    np.testing.assert_allclose(r.T_cam_lidar, kitti_T_cam_lidar(), atol=1e-15)
    assert r.camera.K[0, 0] == 721.5377 and r.heldout_rmse_px == 3.1
