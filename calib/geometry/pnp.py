"""Robust PnP: OpenCV RANSAC on undistorted rays, then weighted robust Levenberg-Marquardt.

Pixels are undistorted to normalized coordinates first, so every distortion model (fisheye included) goes
through the same pinhole RANSAC; the threshold is converted from pixels with the focal length. The final
pose is refined on the inliers by minimizing the weighted, Huber-robust reprojection error in pixels
through the full camera model.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from calib.errors import GeometryError
from calib.geometry.camera import project_points, undistort_pixels
from calib.geometry.se3 import make_T, perturb, so3_exp, transform_points
from calib.types import CameraModel

MIN_POINTS = 6  # EPnP/SQPnP need >= 4; RANSAC with a 5-point sample needs a few more to vote
MAX_TRANSLATION_M = 100.0  # no LiDAR-camera rig is this far apart: such a pose is a degenerate solution
MIN_PIXEL_SPREAD_PX = 2.0  # inliers bunched on (nearly) one pixel fit any far-away pose


@dataclass
class PnPResult:
    """Outcome of robust PnP. ``T_cam_lidar`` maps the 3D points' frame into the camera frame."""

    T_cam_lidar: np.ndarray
    inliers: np.ndarray  # (N,) bool
    num_inliers: int
    rmse_px: float
    success: bool
    message: str = ""


def reprojection_errors(T: np.ndarray, xyz: np.ndarray, uv: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Pixel distance (N,) between uv and the projection of xyz under T (inf behind the camera)."""
    proj, depth = project_points(transform_points(T, xyz), camera)
    err = np.linalg.norm(proj - uv, axis=1)
    return np.where((depth > 0) & np.isfinite(err), err, np.inf)


def _check_inputs(xyz: np.ndarray, uv: np.ndarray, weights: np.ndarray | None):
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if xyz.shape[0] != uv.shape[0]:
        raise GeometryError(f"PnP needs as many 3D points as pixels, got {xyz.shape[0]} and {uv.shape[0]}")
    w = np.ones(xyz.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape[0] != xyz.shape[0]:
        raise GeometryError(f"PnP weights have length {w.shape[0]}, expected {xyz.shape[0]}")
    ok = np.all(np.isfinite(xyz), axis=1) & np.all(np.isfinite(uv), axis=1) & (w > 0)
    return xyz[ok], uv[ok], w[ok], ok


def solve_pnp_ransac(
    xyz: np.ndarray,
    uv: np.ndarray,
    camera: CameraModel,
    weights: np.ndarray | None = None,
    reproj_px: float = 8.0,
    iterations: int = 10000,
    confidence: float = 0.999,
    refine: bool = True,
) -> PnPResult:
    """Robust pose from 2D-3D correspondences.

    xyz: (N, 3) points in their own frame; uv: (N, 2) pixels in the distorted image; weights: (N,) >= 0
    (zero-weight rows are ignored; weights steer the final refinement). Fails (success False, never
    raises) when there are fewer than MIN_POINTS usable correspondences or RANSAC finds no consensus; the
    points must not all be collinear.
    """
    xyz_ok, uv_ok, w_ok, ok = _check_inputs(xyz, uv, weights)
    n_all = ok.shape[0]
    fail = PnPResult(np.eye(4), np.zeros(n_all, bool), 0, float("inf"), False)
    if xyz_ok.shape[0] < MIN_POINTS:
        fail.message = f"only {xyz_ok.shape[0]} usable correspondences (need {MIN_POINTS})"
        return fail
    xy = undistort_pixels(uv_ok, camera)
    f = float(np.sqrt(camera.K[0, 0] * camera.K[1, 1]))
    # OpenCV's USAC. With weights, PROSAC: samples drawn first from the most confident matches, growing
    # towards all of them (a network's matches are mostly wrong, so uniform 5-point samples are rarely all
    # right: on the 77-frame drive's matches PROSAC gave 2.4 deg / 3.3 m median per frame against 2.9 deg /
    # 4.2 m, in 0.02 s against 0.05). Fixed generator state: the same matches give the same pose.
    order = np.argsort(-w_ok, kind="stable") if weights is not None else np.arange(xyz_ok.shape[0])
    params = cv2.UsacParams()
    params.sampler = cv2.SAMPLING_PROSAC if weights is not None else cv2.SAMPLING_UNIFORM
    params.maxIterations, params.confidence = int(iterations), float(confidence)
    params.threshold, params.randomGeneratorState = float(reproj_px) / f, 0
    try:
        found, _, rvec, tvec, idx = cv2.solvePnPRansac(xyz_ok[order].reshape(-1, 1, 3), xy[order].reshape(-1, 1, 2),
                                                       np.eye(3), np.zeros(0), params=params)
    except cv2.error:  # e.g. all points on one line
        found, idx = False, None
    if not found or idx is None or len(idx) < MIN_POINTS:
        fail.message = "RANSAC found no consensus"
        return fail
    idx = order[np.asarray(idx).reshape(-1)]
    T = make_T(so3_exp(rvec.reshape(3)), tvec.reshape(3))
    inl = np.zeros(xyz_ok.shape[0], bool)
    inl[idx] = True
    # SQPnP on the consensus set is globally optimal for the algebraic cost: a better start for LM.
    try:
        ok_sq, rv, tv = cv2.solvePnP(
            xyz_ok[inl].reshape(-1, 1, 3), xy[inl].reshape(-1, 1, 2), np.eye(3), None, flags=cv2.SOLVEPNP_SQPNP
        )
        if ok_sq:
            T_sq = make_T(so3_exp(rv.reshape(3)), tv.reshape(3))
            if np.median(reprojection_errors(T_sq, xyz_ok[inl], uv_ok[inl], camera)) <= np.median(
                reprojection_errors(T, xyz_ok[inl], uv_ok[inl], camera)
            ):
                T = T_sq
    except cv2.error:
        pass
    if refine:
        T = refine_pnp(xyz_ok[inl], uv_ok[inl], camera, T, w_ok[inl], robust_px=reproj_px / 2)
    err = reprojection_errors(T, xyz_ok, uv_ok, camera)
    inl = err < reproj_px
    if inl.sum() < MIN_POINTS:
        fail.message = "too few inliers after refinement"
        return fail
    degenerate = _degenerate(T, uv_ok[inl])
    if degenerate:
        fail.message = degenerate
        return fail
    inliers = np.zeros(n_all, bool)
    inliers[np.flatnonzero(ok)[inl]] = True
    rmse = float(np.sqrt(np.mean(err[inl] ** 2)))
    return PnPResult(T, inliers, int(inl.sum()), rmse, True, "ok")


def _degenerate(T: np.ndarray, uv_inliers: np.ndarray) -> str:
    """Why a pose fitting these inliers is not a solution ('' when it is one)."""
    if not np.all(np.isfinite(T)) or np.linalg.norm(T[:3, 3]) > MAX_TRANSLATION_M:
        return f"degenerate pose (translation {np.linalg.norm(T[:3, 3]):.3g} m)"
    spread = np.sqrt(np.clip(np.linalg.eigvalsh(np.cov(uv_inliers.T)), 0.0, None))
    if spread.min() < MIN_PIXEL_SPREAD_PX:
        return f"degenerate inliers (pixel spread {spread.min():.2g} px along one axis)"
    return ""


def refine_pnp(
    xyz: np.ndarray,
    uv: np.ndarray,
    camera: CameraModel,
    T_init: np.ndarray,
    weights: np.ndarray | None = None,
    robust_px: float = 4.0,
    max_iterations: int = 50,
) -> np.ndarray:
    """Weighted Huber-robust LM on the pixel reprojection error, starting at T_init. Returns T (4, 4)."""
    xyz, uv, w, _ = _check_inputs(xyz, uv, weights)
    if xyz.shape[0] < 4:
        return np.asarray(T_init, dtype=np.float64)
    sqrt_w = np.sqrt(w)[:, None]
    # Express points relative to the camera at T_init so the decoupled delta is well conditioned.
    xyz_c = transform_points(T_init, xyz)

    def residuals(delta: np.ndarray) -> np.ndarray:
        p = xyz_c @ so3_exp(delta[:3]).T + delta[3:]
        proj, depth = project_points(p, camera)
        r = proj - uv
        r = np.where(np.isfinite(r), r, 1e3)  # behind the camera: a large, bounded penalty
        return (r * sqrt_w).ravel()

    sol = least_squares(
        residuals, np.zeros(6), method="trf", loss="huber", f_scale=robust_px, max_nfev=max_iterations * 7,
        x_scale=np.array([1e-2] * 3 + [1e-1] * 3),
    )
    return perturb(np.eye(4), sol.x) @ T_init
