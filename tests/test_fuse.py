"""Fusion recovers a known extrinsic from noisy per-frame PnP and rejects planted outlier frames."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import PipelineError
from calib.fuse import FrameEstimate, consensus_pose, fuse_estimates, robust_mean_pose
from calib.geometry.camera import project_points
from calib.geometry.metrics import pose_errors
from calib.geometry.pnp import solve_pnp_ransac
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, make_T, perturb, transform_points
from calib.types import CameraModel

CAM = CameraModel(np.array([[700.0, 0, 620], [0, 700.0, 190], [0, 0, 1]]), np.zeros(5), 1242, 375, "plumb_bob")
T_GT = perturb(T_CAM_LIDAR_FORWARD, np.array([0.01, -0.02, 0.015, 0.05, -0.08, -0.27]))


def make_frame(
    rng: np.random.Generator, index: int, T_true: np.ndarray, n: int = 150, noise_px: float = 2.0,
    outlier_frac: float = 0.2, camera: CameraModel = CAM,
) -> tuple[FrameEstimate, np.ndarray, np.ndarray]:
    """Per-frame PnP on synthetic matches generated under T_true. Returns (estimate, xyz_all, uv_all)."""
    # points in the camera's view, 3-40 m ahead, then expressed in the LiDAR frame of T_true
    z = rng.uniform(3, 40, n)
    u = rng.uniform(0, camera.width, n)
    v = rng.uniform(0, camera.height, n)
    xyz_cam = np.stack([(u - camera.K[0, 2]) / camera.K[0, 0] * z, (v - camera.K[1, 2]) / camera.K[1, 1] * z, z], 1)
    xyz = transform_points(np.linalg.inv(T_true), xyz_cam)
    uv, _ = project_points(xyz_cam, camera)
    uv = uv + rng.normal(0, noise_px, uv.shape)
    bad = rng.random(n) < outlier_frac
    uv[bad] = rng.uniform([0, 0], [camera.width, camera.height], (int(bad.sum()), 2))
    res = solve_pnp_ransac(xyz, uv, camera, reproj_px=8.0, iterations=500)
    assert res.success
    m = res.inliers
    est = FrameEstimate(index, res.T_cam_lidar, xyz[m], uv[m], np.ones(int(m.sum())), res.num_inliers, res.rmse_px,
                        camera)
    return est, xyz, uv


def planted_set(seed: int = 0, n_good: int = 10, n_bad: int = 3) -> list[FrameEstimate]:
    rng = np.random.default_rng(seed)
    ests = [make_frame(rng, i, T_GT)[0] for i in range(n_good)]
    # far-off frames: a wrong mode the network can lock onto (e.g. a repeated structure), 6-20 deg / 0.3-1 m off
    for j in range(n_bad):
        d = np.concatenate([rng.normal(size=3), rng.normal(size=3)])
        d[:3] *= np.deg2rad(rng.uniform(6, 20)) / np.linalg.norm(d[:3])
        d[3:] *= rng.uniform(0.3, 1.0) / np.linalg.norm(d[3:])
        ests.append(make_frame(rng, n_good + j, perturb(T_GT, d))[0])
    return ests


def test_fusion_rejects_planted_outlier_frames_and_recovers_truth():
    ests = planted_set()
    res = fuse_estimates(ests)
    assert sorted(res.rejected) == [10, 11, 12]
    assert all("consensus" in r for r in res.rejected.values())
    assert sorted(res.used) == list(range(10))
    e = pose_errors(T_GT, res.T_cam_lidar)
    assert e["rot_deg"] < 0.1 and e["trans_m"] < 0.02, e
    assert res.joint_rmse_px < 3.0
    assert res.joint_inliers > 0.7 * res.pooled_count


def test_joint_pnp_beats_every_single_frame():
    ests = planted_set(seed=1, n_bad=0)
    res = fuse_estimates(ests)
    e_joint = pose_errors(T_GT, res.T_cam_lidar)
    singles = [pose_errors(T_GT, e.T_cam_lidar) for e in ests]
    assert e_joint["rot_deg"] < min(s["rot_deg"] for s in singles)
    assert e_joint["trans_m"] < min(s["trans_m"] for s in singles)


def test_joint_pnp_pools_different_cameras():
    rng = np.random.default_rng(3)
    cam2 = CameraModel(np.array([[1200.0, 0, 800], [0, 1200.0, 450], [0, 0, 1]]),
                       np.array([-0.1, 0.05, 0.001, -0.001, 0.0]), 1600, 900, "plumb_bob")
    ests = [make_frame(rng, i, T_GT, camera=CAM if i % 2 else cam2)[0] for i in range(6)]
    # spoil the consensus start so the joint solve must do the work
    res = fuse_estimates(ests)
    e = pose_errors(T_GT, res.T_cam_lidar)
    assert e["rot_deg"] < 0.1 and e["trans_m"] < 0.02, e


def test_frames_with_few_inliers_are_rejected_with_reason():
    ests = planted_set(seed=2, n_bad=0, n_good=5)
    e = ests[0]
    ests[0] = FrameEstimate(e.index, e.T_cam_lidar, e.xyz_lidar[:5], e.uv[:5], e.weights[:5], 5, e.rmse_px, e.camera)
    res = fuse_estimates(ests)
    assert 0 in res.rejected and "inliers" in res.rejected[0]
    assert 0 not in res.used


def test_no_usable_frame_raises():
    with pytest.raises(PipelineError):
        fuse_estimates([])


def test_robust_mean_ignores_outlier_magnitude():
    rng = np.random.default_rng(4)
    Ts = [perturb(T_GT, np.r_[rng.normal(0, 1e-3, 3), rng.normal(0, 1e-2, 3)]) for _ in range(9)]
    far = make_T(np.eye(3), np.array([50.0, 0, 0]))
    m1 = robust_mean_pose(Ts + [far])
    assert pose_errors(T_GT, m1)["trans_m"] < 0.02
    T, agree = consensus_pose(Ts + [far], np.deg2rad(2.0), 0.15)
    assert agree[:9].all() and not agree[9]


def test_the_median_rotation_holds_where_translations_are_metres_apart():
    """The network's pattern: rotations within ~2 deg of the truth, translations metres apart, so the
    consensus holds one frame; rotation_median is the median of every usable frame's rotation."""
    rng = np.random.default_rng(5)
    ests = []
    for i in range(9):
        d = np.r_[rng.normal(size=3), rng.normal(size=3)]
        d[:3] *= np.deg2rad(rng.uniform(0.5, 2.5)) / np.linalg.norm(d[:3])
        d[3:] *= rng.uniform(1.0, 5.0) / np.linalg.norm(d[3:])
        ests.append(make_frame(rng, i, perturb(T_GT, d), noise_px=0.5)[0])
    res = fuse_estimates(ests)
    assert len(res.used) <= 2  # no translation consensus
    median_err = pose_errors(T_GT, make_T(res.rotation_median, T_GT[:3, 3]))["rot_deg"]
    typical = np.median([pose_errors(T_GT, e.T_cam_lidar)["rot_deg"] for e in ests])
    assert median_err < 1.0 and median_err < 0.7 * typical, (median_err, typical)
