"""Error metrics of design.md and the paper (Sec. 4.2).

Rotation error is geodesic; the paper's RRE (sum of absolute Euler angles of R_gt^-1 R) sits beside it as
``rre_euler_sum_deg`` for comparison with published tables (it is ~1.5x the geodesic angle).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calib.geometry.se3 import so3_log


def rotation_error_deg(R_gt: np.ndarray, R: np.ndarray) -> float:
    """Geodesic angle acos((trace(R_gt^T R) - 1) / 2) in degrees."""
    c = np.clip((np.trace(R_gt.T @ R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def rre_euler_sum_deg(R_gt: np.ndarray, R: np.ndarray) -> float:
    """Paper Eq. RRE: sum of |Euler angles| of R_gt^-1 R (xyz convention as CorrI2P/CoFiI2P), degrees."""
    r = Rotation.from_matrix(R_gt.T @ R).as_euler("xyz", degrees=True)
    return float(np.abs(r).sum())


def rotation_axis_errors_deg(R_gt: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Per-axis error: the rotation vector of R R_gt^T (camera axes x, y, z), degrees."""
    return np.degrees(so3_log(R @ R_gt.T))


def translation_error_m(t_gt: np.ndarray, t: np.ndarray) -> float:
    """||t_gt - t|| in metres (paper RTE)."""
    return float(np.linalg.norm(np.asarray(t_gt) - np.asarray(t)))


def pose_errors(T_gt: np.ndarray, T: np.ndarray) -> dict:
    """All pose errors of T against T_gt (both T_cam_lidar)."""
    R_gt, R = T_gt[:3, :3], T[:3, :3]
    return {
        "rot_deg": rotation_error_deg(R_gt, R),
        "rre_euler_sum_deg": rre_euler_sum_deg(R_gt, R),
        "trans_m": translation_error_m(T_gt[:3, 3], T[:3, 3]),
        "rot_axis_deg": rotation_axis_errors_deg(R_gt, R).tolist(),
        "trans_axis_m": (T[:3, 3] - T_gt[:3, 3]).tolist(),
    }


def correspondence_errors_px(uv_est: np.ndarray, uv_true: np.ndarray) -> np.ndarray:
    """(N,) pixel distance between matched pixels and the true projections of their points."""
    return np.linalg.norm(np.asarray(uv_est) - np.asarray(uv_true), axis=1)


def inlier_ratio(uv_est: np.ndarray, uv_true: np.ndarray, tau: float) -> float:
    """Paper IR: fraction of correspondences within tau pixels of the true projection (0 if none)."""
    e = correspondence_errors_px(uv_est, uv_true)
    return float(np.mean(e < tau)) if e.size else 0.0


def correspondence_rmse_px(uv_est: np.ndarray, uv_true: np.ndarray) -> float:
    """Root mean square pixel error of the correspondences (inf if none).

    The paper's formula takes the root of the mean *unsquared* error, a typo for the usual RMSE; we use
    the standard definition and say so in docs.
    """
    e = correspondence_errors_px(uv_est, uv_true)
    return float(np.sqrt(np.mean(e**2))) if e.size else float("inf")


def registration_recall(rmse_px: np.ndarray, tau: float) -> float:
    """Paper RR: fraction of samples whose correspondence RMSE is below tau."""
    r = np.asarray(rmse_px, dtype=np.float64)
    return float(np.mean(r < tau)) if r.size else 0.0
