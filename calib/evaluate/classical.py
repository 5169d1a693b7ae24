"""Classical baseline (the paper's SIFT+PnP row): no learning at all.

The cloud, already in the prior camera frame, is rendered at the camera's intrinsics into a sparse
intensity image (nearest point per pixel after a z-buffer), densified by masked dilation, and SIFT
keypoints on it are matched to SIFT keypoints of the camera image (Lowe ratio test). A LiDAR keypoint is
lifted to 3D from the nearest projected point. The harness then runs the shared robust PnP on the matches.

It can only work when the prior view is close enough for the two images to look alike (calib-prior, small
angles); under i2p / calib-global the render shows another part of the scene and the row fails, as the
paper's SIFT+PnP row does.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from calib.evaluate.methods import Matches
from calib.geometry.camera import project_points
from calib.geometry.visibility import zbuffer_visible
from calib.types import CameraModel

MIN_DEPTH_M = 0.5  # points nearer than this are the car itself or noise
DILATE_STEPS = 4  # a 64-beam scan leaves ~3-8 px gaps between rings at KITTI resolution; 4 steps of 3x3 close them
RATIO = 0.8  # Lowe's ratio test threshold
LIFT_RADIUS_PX = 3.0  # a keypoint farther than this from every projected point lies in a filled hole: dropped
MAX_FEATURES = 4000  # SIFT keypoints per image: enough for PnP, bounded time on 1920x1200


def render_intensity(xyz_prior: np.ndarray, intensity: np.ndarray | None, camera: CameraModel
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dense 8-bit render of the cloud at the camera's intrinsics.

    Returns (image (H, W) uint8, valid mask (H, W) uint8, uv (V, 2) of the visible points, index (V,) of
    those points in xyz_prior). Intensity is stretched between its 1st and 99th percentile; without
    intensity, inverse depth is rendered instead.
    """
    W, H = camera.width, camera.height
    uv, depth = project_points(np.asarray(xyz_prior, np.float64), camera)
    ok = zbuffer_visible(uv, depth, W, H) & (depth > MIN_DEPTH_M)
    idx = np.flatnonzero(ok)
    img = np.zeros((H, W), np.float32)
    mask = np.zeros((H, W), np.uint8)
    if idx.size == 0:
        return img.astype(np.uint8), mask, np.zeros((0, 2)), idx
    val = (1.0 / depth[idx]) if intensity is None else np.asarray(intensity, np.float64)[idx]
    lo, hi = np.percentile(val, [1, 99])
    val = np.clip((val - lo) / max(hi - lo, 1e-9), 0, 1) * 254 + 1  # 0 is reserved for "no point"
    # OpenCV puts pixel (u, v)'s centre at integer coordinates, so a projection belongs to the nearest one
    u = np.clip(np.rint(uv[idx, 0]).astype(int), 0, W - 1)
    v = np.clip(np.rint(uv[idx, 1]).astype(int), 0, H - 1)
    img[v, u] = val
    mask[v, u] = 1
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(DILATE_STEPS):  # fill only the holes; measured pixels keep their value
        grown = cv2.dilate(img, kernel)
        img = np.where(mask > 0, img, grown)
        mask = cv2.dilate(mask, kernel)
    img = cv2.GaussianBlur(img, (3, 3), 0)  # soften the blocky fill so SIFT sees gradients, not pixel steps
    return np.clip(img, 0, 255).astype(np.uint8), mask, uv[idx], idx


class SiftPnP:
    """SIFT on the camera image vs SIFT on the LiDAR intensity render; matches for the shared PnP."""

    name = "SIFT+PnP (classical)"

    def __init__(self, ratio: float = RATIO, max_features: int = MAX_FEATURES) -> None:
        self.ratio = ratio
        self.max_features = max_features

    def estimate(self, image: np.ndarray, camera: CameraModel, xyz_prior: np.ndarray,
                 intensity: np.ndarray | None) -> Matches:
        empty = Matches(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0))
        render, mask, uv_vis, idx = render_intensity(xyz_prior, intensity, camera)
        if idx.size < 10:
            return empty
        sift = cv2.SIFT_create(nfeatures=self.max_features)
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        # keep LiDAR keypoints off the border between data and no data (a step edge, not scene texture)
        inner = cv2.erode(mask * 255, np.ones((7, 7), np.uint8))
        kp_l, des_l = sift.detectAndCompute(render, inner)
        kp_c, des_c = sift.detectAndCompute(gray, None)
        if des_l is None or des_c is None or len(kp_l) < 2 or len(kp_c) < 2:
            return empty
        pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(des_l, des_c, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < self.ratio * p[1].distance]
        # one-to-one: many LiDAR keypoints matched to one photo keypoint let RANSAC "explain" them all with a
        # degenerate pose ~1e15 m away that projects every point onto that pixel
        best: dict[int, cv2.DMatch] = {}
        for m in good:
            if m.trainIdx not in best or m.distance < best[m.trainIdx].distance:
                best[m.trainIdx] = m
        good = sorted(best.values(), key=lambda m: m.queryIdx)
        if not good:
            return empty
        uv_l = np.array([kp_l[m.queryIdx].pt for m in good], np.float64)
        uv_c = np.array([kp_c[m.trainIdx].pt for m in good], np.float64)
        # lift: the nearest visible projected point carries the keypoint's 3D position
        dist, nn = cKDTree(uv_vis).query(uv_l, k=1)
        keep = dist < LIFT_RADIUS_PX
        if not np.any(keep):
            return empty
        xyz = np.asarray(xyz_prior, np.float64)[idx[nn[keep]]]
        return Matches(xyz, uv_c[keep], np.ones(int(keep.sum())))
