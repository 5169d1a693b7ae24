import cv2
import numpy as np
import pytest

from calib.geometry.camera import (
    crop_camera,
    pixel_rays,
    project_lidar,
    project_points,
    resize_camera,
    undistort_pixels,
)
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD
from calib.types import CameraModel

K = np.array([[700.0, 0.0, 620.0], [0.0, 690.0, 190.0], [0, 0, 1]])
CAMERAS = [
    CameraModel(K, [], 1240, 380, "none"),
    CameraModel(K, [-0.3, 0.1, 0.001, -0.002, -0.02], 1240, 380, "plumb_bob"),
    CameraModel(K, [0.5, -0.2, 0.001, 0.002, 0.05, 0.8, -0.1, 0.1], 1240, 380, "rational_polynomial"),
    CameraModel(K, [0.05, -0.01, 0.002, -0.001], 1240, 380, "equidistant"),
]


def _points(rng, n=500):
    return np.stack([rng.uniform(-4, 4, n), rng.uniform(-1, 1, n), rng.uniform(3, 30, n)], 1)


@pytest.mark.parametrize("camera", CAMERAS, ids=lambda c: c.distortion_model)
def test_projection_matches_opencv(camera):
    xyz = _points(np.random.default_rng(0))
    uv, depth = project_points(xyz, camera)
    if camera.distortion_model == "equidistant":
        ref, _ = cv2.fisheye.projectPoints(xyz.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.D)
    else:
        ref, _ = cv2.projectPoints(xyz, np.zeros(3), np.zeros(3), camera.K, camera.D if camera.D.size else None)
    assert np.allclose(uv, ref.reshape(-1, 2), atol=1e-6)
    assert np.allclose(depth, xyz[:, 2])


@pytest.mark.parametrize("camera", CAMERAS, ids=lambda c: c.distortion_model)
def test_undistort_inverts_projection(camera):
    xyz = _points(np.random.default_rng(1))
    uv, _ = project_points(xyz, camera)
    xy = undistort_pixels(uv, camera)
    assert np.allclose(xy, xyz[:, :2] / xyz[:, 2:], atol=1e-7)
    rays = pixel_rays(uv, camera)
    assert np.allclose(rays, xyz / np.linalg.norm(xyz, axis=1, keepdims=True), atol=1e-7)


def test_behind_camera_is_nan_and_out_of_image():
    cam = CAMERAS[0]
    uv, depth = project_points(np.array([[0, 0, -5.0], [0, 0, 5.0]]), cam)
    assert np.isnan(uv[0]).all() and np.allclose(uv[1], K[:2, 2])
    _, _, mask = project_lidar(np.eye(4), np.array([[0, 0, -5.0], [0, 0, 5.0], [100, 0, 5.0]]), cam)
    assert mask.tolist() == [False, True, False]


def test_project_lidar_forward_convention():
    # A point 10 m ahead of an x-forward LiDAR lands at the principal point.
    uv, depth, mask = project_lidar(T_CAM_LIDAR_FORWARD, np.array([[10.0, 0, 0]]), CAMERAS[0])
    assert mask[0] and np.allclose(uv[0], K[:2, 2]) and np.isclose(depth[0], 10)
    # A point to the LiDAR's left (+y) appears left in the image (smaller u).
    uv, _, _ = project_lidar(T_CAM_LIDAR_FORWARD, np.array([[10.0, 1.0, 0]]), CAMERAS[0])
    assert uv[0, 0] < K[0, 2]


def test_resize_and_crop_keep_projection_consistent():
    cam = CAMERAS[0]
    xyz = _points(np.random.default_rng(2))
    uv, _ = project_points(xyz, cam)
    small = resize_camera(cam, 0.5, 0.5)
    uv_s, _ = project_points(xyz, small)
    assert np.allclose(uv_s, (uv + 0.5) * 0.5 - 0.5)
    crop = crop_camera(cam, 100, 20, 512, 160)
    uv_c, _ = project_points(xyz, crop)
    assert np.allclose(uv_c, uv - [100, 20]) and crop.width == 512


def test_horizontal_view_through_the_lens():
    from calib.geometry.camera import horizontal_view_deg

    K = np.array([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])
    pinhole = CameraModel(K, np.zeros(5), 1242, 375, "plumb_bob")
    want = np.degrees(np.arctan(609.6 / 721.5) + np.arctan((1241 - 609.6) / 721.5))
    assert horizontal_view_deg(pinhole) == pytest.approx(want, abs=0.05)  # (undistort_pixels iterates)
    barrel = CameraModel(K, np.array([-0.3, 0.1, 0.0, 0.0, 0.0]), 1242, 375, "plumb_bob")
    assert horizontal_view_deg(barrel) > want + 5.0  # the same pixels see wider through a barrel-distorted lens
