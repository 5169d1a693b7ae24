"""Small synthetic test sets made here (tests never read /work/shared) and the test-only methods."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from calib.evaluate.classical import render_intensity
from calib.evaluate.data import Sample, calibration_group
from calib.evaluate.methods import Matches
from calib.geometry.camera import project_points
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, make_T, transform_points
from calib.types import CameraModel

W, H = 320, 240


def camera() -> CameraModel:
    return CameraModel(np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]]), np.zeros(5), W, H, "none")


def textured_scene(seed: int, T_cam_lidar: np.ndarray) -> Sample:
    """A textured wall 8-12 m ahead plus ground, dense enough (~1 point/px) for an intensity render; the
    image is that render (so SIFT on both sides sees the same texture: the baseline can succeed)."""
    rng = np.random.default_rng(seed)
    tex = gaussian_filter(rng.random((200, 200)), 3.0)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    # wall: LiDAR x forward; y in [-7, 7], z in [-1.5, 4]; depth varies a little (not a single plane)
    ys, zs = np.meshgrid(np.linspace(-7, 7, 420), np.linspace(-1.5, 4, 170))
    xs = 10 + 2 * np.sin(ys / 3.0)
    wall = np.stack([xs.ravel(), ys.ravel(), zs.ravel()], axis=1)
    inten = tex[(np.linspace(0, 199, 170)).astype(int)][:, (np.linspace(0, 199, 420)).astype(int)].ravel()
    xyz = wall + rng.normal(0, 0.002, wall.shape)
    cam = camera()
    render, _, _, _ = render_intensity(transform_points(T_cam_lidar, xyz), inten * 100, cam)
    image = np.repeat(render[:, :, None], 3, axis=2)
    return Sample(f"scene/{seed}", image, cam, xyz.astype(np.float32), (inten * 100).astype(np.float32),
                  T_cam_lidar, calibration_group("scene", T_cam_lidar))


def T_gt() -> np.ndarray:
    return T_CAM_LIDAR_FORWARD @ make_T(np.eye(3), np.array([0.1, -0.05, 0.2]))


@pytest.fixture(scope="session")
def scenes() -> list[Sample]:
    """Four frames sharing one calibration (a fusion group)."""
    return [textured_scene(s, T_gt()) for s in range(4)]


class Oracle:
    """Ground-truth matches with Gaussian pixel noise (test only: it is told the truth by the harness)."""

    name = "oracle"

    def __init__(self, noise_px: float = 0.5, count: int = 400, seed: int = 0) -> None:
        self.noise_px, self.count, self.seed = noise_px, count, seed
        self._T = None

    def set_truth(self, T_cam_prior_gt: np.ndarray) -> None:
        self._T = T_cam_prior_gt

    def estimate(self, image, camera, xyz_prior, intensity) -> Matches:
        rng = np.random.default_rng(self.seed)
        uv, depth = project_points(transform_points(self._T, xyz_prior), camera)
        ok = np.flatnonzero((depth > 0.5) & (uv[:, 0] >= 0) & (uv[:, 0] < camera.width)
                            & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height))
        pick = rng.choice(ok, size=min(self.count, ok.size), replace=False)
        uv_n = uv[pick] + rng.normal(0, self.noise_px, (pick.size, 2))
        return Matches(np.asarray(xyz_prior)[pick], uv_n, np.ones(pick.size))


class RandomMatcher:
    """Random points against random pixels: must score ~0."""

    name = "random"

    def estimate(self, image, camera, xyz_prior, intensity) -> Matches:
        rng = np.random.default_rng(1)
        pick = rng.choice(len(xyz_prior), size=300, replace=False)
        uv = rng.uniform([0, 0], [camera.width, camera.height], (300, 2))
        return Matches(np.asarray(xyz_prior)[pick], uv, np.ones(300))
