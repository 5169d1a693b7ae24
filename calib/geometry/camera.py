"""Camera projection and undistortion matching OpenCV exactly.

Distortion models: ``plumb_bob`` (k1 k2 p1 p2 [k3]), ``rational_polynomial`` (k1 k2 p1 p2 k3 k4 k5 k6),
``equidistant`` (Kannala-Brandt k1..k4, as cv2.fisheye) and ``none``. Projection is vectorized numpy
(tested against cv2.projectPoints / cv2.fisheye.projectPoints); undistortion uses OpenCV's iterative
solvers with tight termination criteria.
"""

from __future__ import annotations

import cv2
import numpy as np

from calib.geometry.se3 import transform_points
from calib.types import CameraModel


def _coeffs(camera: CameraModel, n: int) -> np.ndarray:
    d = np.zeros(n)
    m = min(n, camera.D.size)
    d[:m] = camera.D[:m]
    return d


def distort_normalized(xy: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Apply the camera's distortion to normalized coordinates (N, 2) = (x/z, y/z)."""
    x, y = xy[:, 0], xy[:, 1]
    model = camera.distortion_model
    if model == "none" or not camera.D.size:
        return xy.copy()
    if model == "equidistant":
        k1, k2, k3, k4 = _coeffs(camera, 4)
        r = np.sqrt(x * x + y * y)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-12), 1.0)
        return np.stack([x * scale, y * scale], axis=1)
    k1, k2, p1, p2, k3, k4, k5, k6 = _coeffs(camera, 8)
    if model == "plumb_bob":
        k4 = k5 = k6 = 0.0
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def project_points(xyz_cam: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, 3) points in the optical frame to pixels.

    Returns uv (N, 2) float64 (NaN where z <= 0) and depth (N,) = z.
    """
    xyz = np.asarray(xyz_cam, dtype=np.float64).reshape(-1, 3)
    z = xyz[:, 2]
    # NaN depth behind the camera propagates through the distortion to NaN pixels (no masked copies: this
    # runs thousands of times per refinement)
    xy = xyz[:, :2] / np.where(z > 1e-9, z, np.nan)[:, None]
    xyd = distort_normalized(xy, camera) if camera.is_distorted else xy
    K = camera.K
    uv = np.empty((xyz.shape[0], 2))
    uv[:, 0] = K[0, 0] * xyd[:, 0] + K[0, 1] * xyd[:, 1] + K[0, 2]
    uv[:, 1] = K[1, 1] * xyd[:, 1] + K[1, 2]
    return uv, z


def in_image(uv: np.ndarray, camera: CameraModel, margin: float = 0.0) -> np.ndarray:
    """Bool (N,): finite and inside [margin, size - margin) (pixel centres at integer + 0.5 convention-free)."""
    u, v = uv[:, 0], uv[:, 1]
    with np.errstate(invalid="ignore"):
        return (
            np.isfinite(u)
            & np.isfinite(v)
            & (u >= margin)
            & (v >= margin)
            & (u < camera.width - margin)
            & (v < camera.height - margin)
        )


def fold_radius(camera: CameraModel, r_max: float, samples: int = 200) -> float:
    """The normalized radius where the distortion first stops mapping radius monotonically, ``r_max`` where it does
    not up to there (sampled at ``samples`` radii)."""
    r = np.linspace(1e-3, r_max, samples)
    rd = np.linalg.norm(distort_normalized(np.stack([r, np.zeros_like(r)], 1), camera), axis=1)
    falls = np.flatnonzero(~(np.diff(rd) > 0))
    return float(r[falls[0]]) if falls.size else float(r_max)


def monotonic_to(camera: CameraModel, r_max: float) -> bool:
    """Whether the distortion maps the normalized radius monotonically up to ``r_max`` (undistortion is then
    unique and nothing folds back into the image from within it)."""
    return fold_radius(camera, r_max) == float(r_max)


def folds_back(camera: CameraModel) -> bool:
    """Whether the lens can fold points from outside the field of view back into the image (a radial
    polynomial model): project_lidar then guards against it."""
    return camera.is_distorted and camera.distortion_model != "equidistant"


def project_lidar(
    T_cam_lidar: np.ndarray, xyz_lidar: np.ndarray, camera: CameraModel, min_depth: float = 0.5
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project LiDAR points into the image: (uv (N, 2), depth (N,), in_image bool (N,)).

    Strongly distorted lenses fold points from far outside the field of view back into the image;
    points whose normalized radius exceeds the lens' monotonic range are marked outside.
    """
    xyz_cam = transform_points(T_cam_lidar, xyz_lidar)
    uv, depth = project_points(xyz_cam, camera)
    mask = in_image(uv, camera) & (depth > min_depth)
    if folds_back(camera):
        # Reject points beyond the field of view of the undistorted image corners (fold-back guard).
        r_max = corner_radius(camera) * 1.2
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.linalg.norm(xyz_cam[:, :2] / xyz_cam[:, 2:3], axis=1)
        mask &= r < r_max
    return uv, depth, mask


def corner_radius(camera: CameraModel) -> float:
    """The largest normalized undistorted radius of the image's four corners."""
    corners = np.array([[0, 0], [camera.width, 0], [0, camera.height], [camera.width, camera.height]], float)
    return float(np.nanmax(np.linalg.norm(undistort_pixels(corners, camera), axis=1)))


def undistort_pixels(uv: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Pixels (N, 2) -> normalized undistorted coordinates (N, 2) = (x/z, y/z)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
    if not camera.is_distorted:
        K = camera.K
        x = (uv[:, 0, 0] - K[0, 2] - K[0, 1] * (uv[:, 0, 1] - K[1, 2]) / K[1, 1]) / K[0, 0]
        y = (uv[:, 0, 1] - K[1, 2]) / K[1, 1]
        return np.stack([x, y], axis=1)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    if camera.distortion_model == "equidistant":
        out = cv2.fisheye.undistortPoints(uv, camera.K, _coeffs(camera, 4), criteria=criteria)
    else:
        n = 8 if camera.distortion_model == "rational_polynomial" else 5
        out = cv2.undistortPoints(uv, camera.K, _coeffs(camera, n), None, None, None, criteria)
    return out.reshape(-1, 2)


def pixel_rays(uv: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Unit viewing rays (N, 3) in the optical frame for pixel coordinates (N, 2)."""
    xy = undistort_pixels(uv, camera)
    rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def horizontal_view_deg(camera: CameraModel) -> float:
    """The angle between the rays of the middle row's first and last pixels (through the camera's own lens model)."""
    y = (camera.height - 1) / 2.0
    a, b = pixel_rays(np.array([[0.0, y], [camera.width - 1.0, y]]), camera)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def resize_camera(camera: CameraModel, sx: float, sy: float) -> CameraModel:
    """Intrinsics of the image resized by (sx, sy); pixel-corner convention (OpenCV resize)."""
    K = camera.K.copy()
    K[0, :] *= sx
    K[1, :] *= sy
    # keep the pixel grid aligned: a pixel centre at u maps to (u + 0.5) * s - 0.5
    K[0, 2] = (camera.K[0, 2] + 0.5) * sx - 0.5
    K[1, 2] = (camera.K[1, 2] + 0.5) * sy - 0.5
    return CameraModel(K, camera.D, round(camera.width * sx), round(camera.height * sy), camera.distortion_model)


def crop_camera(camera: CameraModel, x0: int, y0: int, w: int, h: int) -> CameraModel:
    """Intrinsics of the crop [x0, x0 + w) x [y0, y0 + h)."""
    K = camera.K.copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    return CameraModel(K, camera.D, int(w), int(h), camera.distortion_model)
