"""Shared fixtures: a calibration with a known, KITTI-like T_cam_lidar (from the KITTI raw
calib_velo_to_cam.txt of 2011_09_26, quoted in docs/formats.md §5) and a realistic covariance."""

from __future__ import annotations

import numpy as np
import pytest

from calib.export.canonical import CalibrationResult
from calib.geometry import se3
from calib.types import CameraModel

KITTI_R = np.array([7.533745e-03, -9.999714e-01, -6.166020e-04, 1.480249e-02, 7.280733e-04, -9.998902e-01,
                    9.998621e-01, 7.523790e-03, 1.480755e-02]).reshape(3, 3)
KITTI_T = np.array([-4.069766e-03, -7.631618e-02, -2.717806e-01])


def kitti_T_cam_lidar() -> np.ndarray:
    # The published R has 7 digits: project it onto SO(3) so that the transform is exactly rigid.
    return se3.make_T(se3.nearest_rotation(KITTI_R), KITTI_T)


def make_result(T_cam_lidar: np.ndarray | None = None) -> CalibrationResult:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 6)) * np.array([0.002, 0.002, 0.002, 0.01, 0.01, 0.01])
    cov = A @ A.T
    camera = CameraModel(K=[[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]],
                         D=[-0.36, 0.16, 0.001, -0.0005, 0.0], width=1242, height=375,
                         distortion_model="plumb_bob")
    return CalibrationResult(
        T_cam_lidar=kitti_T_cam_lidar() if T_cam_lidar is None else T_cam_lidar,
        camera=camera, camera_topic="/kitti/camera_color_left/image_raw", camera_frame_id="camera_color_left",
        lidar_topic="/kitti/velo/pointcloud", lidar_frame_id="velo_link", covariance_6x6=cov,
        verdict="PASS", reasons=["42 of 50 frames agree within 0.5 deg"], frames_total=50, frames_used=42,
        inlier_ratio=0.61, reprojection_rmse_px=1.9, heldout_rmse_px=float("nan"),
        method={"weights": "crossi2p-cpu-v1", "sha256": "ab" * 32, "stages": ["network", "fuse", "refine"],
                "config": {"fuse": {"max_rot_deg": 2.0}, "seed": np.int64(0)}},
        log="drive.mcap", created="2026-12-14T12:00:00Z")


@pytest.fixture
def result() -> CalibrationResult:
    return make_result()
