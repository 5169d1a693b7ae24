"""Multi-frame fusion: robust consensus over per-frame extrinsics, then one joint PnP.

Every frame of a drive sees the same rigid LiDAR-camera mount, so each per-frame PnP answer
``T_cam_lidar_i`` is a noisy sample of one transform. Fusion works in two steps:

1. Consensus on SO(3) x R^3. Each frame's estimate is a hypothesis (RANSAC with the frames themselves as
   the minimal samples); the one agreed with by the most frames wins, and its agreeing set is then
   summarised by a geodesic L1 median (Weiszfeld) of rotations and of translations, which ignores the
   magnitude of outliers. Frames farther than the thresholds from the median are rejected with a reason.
2. Joint PnP. The inlier 2D-3D correspondences of all agreeing frames are pooled (exact, since the
   extrinsic is shared) and one robust least-squares problem over reprojection error is solved from the
   consensus, each correspondence projected with its own frame's camera model.

numpy/scipy only: this module must never import torch (design.md, dependency direction).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from calib.errors import GeometryError, PipelineError
from calib.geometry.camera import project_points
from calib.geometry.se3 import check_rigid, perturb, so3_exp, so3_log
from calib.types import CameraModel

# Defaults, each with why.
ROT_THRESH_DEG = 2.0  # per-frame PnP from ~1000 network matches is good to ~0.5 deg; 2 deg flags real failures
TRANS_THRESH_M = 0.15  # per-frame translation is the weak direction (depth); 15 cm separates noise from failures
MIN_FRAME_INLIERS = 12  # fewer PnP inliers than this and the frame's pose is not determined to a useful degree
ROBUST_PX = 2.0  # Huber scale of the joint solve: network matches are ~1-2 px when right
JOINT_INLIER_PX = 5.0  # residual under which a pooled correspondence counts as a joint inlier
MAX_POOLED = 40000  # cap on pooled correspondences (random subset) so the joint solve stays ~1 s on 2 cores


@dataclass
class FrameEstimate:
    """One frame's PnP answer and the correspondences that support it.

    T_cam_lidar: (4, 4). xyz_lidar: (M, 3) inlier points in the LiDAR frame (m). uv: (M, 2) their pixels in
    the original image. weights: (M,) confidences in [0, 1]. rmse_px: the frame's inlier reprojection RMSE.
    """

    index: int
    T_cam_lidar: np.ndarray
    xyz_lidar: np.ndarray
    uv: np.ndarray
    weights: np.ndarray
    num_inliers: int
    rmse_px: float
    camera: CameraModel


@dataclass
class FusionResult:
    """The fused extrinsic and the bookkeeping of which frames made it.

    T_cam_lidar: (4, 4) joint PnP answer. consensus_T: (4, 4) robust median before the joint solve.
    used: frame indices (FrameEstimate.index) in the joint solve; rejected: index -> one-line reason.
    joint_rmse_px: RMSE of the joint inliers; joint_inliers / pooled_count: how many pooled matches agree.
    information: (6, 6) Gauss-Newton information J^T W J / sigma^2 of the joint solve in the perturb()
    tangent space (rotation rad, translation m); its inverse is the Hessian covariance. rotation_median:
    the rotation most frames support whatever their translations (the network's are metres apart, so the
    consensus often holds one frame: refine_starts starts from this one too).
    """

    T_cam_lidar: np.ndarray
    used: list[int]
    rejected: dict[int, str]
    consensus_T: np.ndarray
    joint_rmse_px: float
    joint_inliers: int
    pooled_count: int = 0
    information: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    rotation_median: np.ndarray | None = None  # (3, 3) geodesic L1 median of every usable frame's rotation


def pose_distance(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Geodesic rotation angle (rad) and translation distance (m) between two (4, 4) transforms."""
    w = so3_log(T_a[:3, :3] @ T_b[:3, :3].T)
    return float(np.linalg.norm(w)), float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))


def robust_mean_pose(Ts: list[np.ndarray], iterations: int = 50, tol: float = 1e-10) -> np.ndarray:
    """Geodesic L1 median (Weiszfeld) of rotations and L1 median of translations. Ts: list of (4, 4).

    Rotation: iterate R <- exp(sum_i w_i log(R_i R^T) / sum_i w_i) R with w_i = 1 / |log(R_i R^T)|
    (Hartley et al., "Rotation averaging", IJCV 2013, Alg. 3). Translation: Weiszfeld's geometric median.
    """
    if not Ts:
        raise GeometryError("robust_mean_pose got no poses: pass at least one (4, 4) transform")
    Rs = np.stack([T[:3, :3] for T in Ts])
    ts = np.stack([T[:3, 3] for T in Ts])
    R = Rs[0].copy()
    for _ in range(iterations):
        logs = np.stack([so3_log(Ri @ R.T) for Ri in Rs])
        d = np.linalg.norm(logs, axis=1)
        w = 1.0 / np.maximum(d, 1e-9)
        step = (w[:, None] * logs).sum(0) / w.sum()
        R = so3_exp(step) @ R
        if np.linalg.norm(step) < tol:
            break
    t = np.median(ts, axis=0)
    for _ in range(iterations):
        d = np.linalg.norm(ts - t, axis=1)
        w = 1.0 / np.maximum(d, 1e-9)
        t_new = (w[:, None] * ts).sum(0) / w.sum()
        if np.linalg.norm(t_new - t) < tol:
            t = t_new
            break
        t = t_new
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def consensus_pose(
    Ts: list[np.ndarray], rot_thresh_rad: float, trans_thresh_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Hypothesis-and-verify consensus over poses. Returns (T_consensus (4, 4), agree bool (N,)).

    Every pose is tried as the hypothesis; the one with the most poses inside both thresholds wins (ties:
    smaller summed normalised distance). Its agreeing set is replaced by its robust median and the agreeing
    set recomputed against that median, twice, so the answer does not depend on which frame won.
    """
    n = len(Ts)
    rot = np.zeros((n, n))
    trans = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            rot[i, j], trans[i, j] = pose_distance(Ts[i], Ts[j])
    rot += rot.T
    trans += trans.T
    agree = (rot <= rot_thresh_rad) & (trans <= trans_thresh_m)
    cost = (np.minimum(rot / rot_thresh_rad, 1.0) + np.minimum(trans / trans_thresh_m, 1.0)).sum(1)
    support = agree.sum(1)
    best = int(np.lexsort((cost, -support))[0])
    members = agree[best]
    T = Ts[best]
    for _ in range(3):
        T = robust_mean_pose([Ts[i] for i in np.flatnonzero(members)])
        d = np.array([pose_distance(T, Ti) for Ti in Ts])
        new_members = (d[:, 0] <= rot_thresh_rad) & (d[:, 1] <= trans_thresh_m)
        if not new_members.any() or np.array_equal(new_members, members):
            break
        members = new_members
    return T, members


def pool_correspondences(
    estimates: list[FrameEstimate],
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], list[CameraModel]]:
    """Per-frame lists (xyz (M_k, 3), uv (M_k, 2), weights (M_k,), camera) as float64 arrays."""
    xyz, uv, w, cams = [], [], [], []
    for e in estimates:
        xyz.append(np.asarray(e.xyz_lidar, dtype=np.float64).reshape(-1, 3))
        uv.append(np.asarray(e.uv, dtype=np.float64).reshape(-1, 2))
        w.append(np.asarray(e.weights, dtype=np.float64).reshape(-1))
        cams.append(e.camera)
    return xyz, uv, w, cams


def reprojection_residuals(
    T: np.ndarray, xyz: list[np.ndarray], uv: list[np.ndarray], sw: list[np.ndarray], cams: list[CameraModel]
) -> np.ndarray:
    """Stacked weighted reprojection residuals (2M,) in px; points behind the camera get a large residual."""
    out = []
    for x, u, s, cam in zip(xyz, uv, sw, cams):
        xc = x @ T[:3, :3].T + T[:3, 3]
        proj, _ = project_points(xc, cam)
        r = proj - u
        r = np.where(np.isfinite(r), r, 1e3)  # behind the camera: a constant, so the step cannot exploit it
        out.append((r * s[:, None]).reshape(-1))
    return np.concatenate(out) if out else np.zeros(0)


def joint_pnp(
    xyz: list[np.ndarray],
    uv: list[np.ndarray],
    weights: list[np.ndarray],
    cameras: list[CameraModel],
    T_init: np.ndarray,
    robust_px: float = ROBUST_PX,
    loss: str = "huber",
    max_nfev: int = 60,
) -> tuple[np.ndarray, np.ndarray]:
    """Robust Gauss-Newton over pooled correspondences of several frames (one shared extrinsic).

    xyz[k]: (M_k, 3) LiDAR-frame points, uv[k]: (M_k, 2) pixels, weights[k]: (M_k,) >= 0, cameras[k]: the
    camera model of group k. Minimises sum_i rho(w_i |pi_k(T x_i) - u_i|^2) with rho = Huber/Cauchy of scale
    robust_px, over T = perturb(T_init, delta). Returns (T (4, 4), information (6, 6) = J^T J / sigma^2 at the
    solution, sigma^2 from the inlier residuals).
    """
    check_rigid(T_init)
    if sum(len(x) for x in xyz) < 6:
        raise GeometryError("joint PnP needs at least 6 pooled correspondences: use more frames or more matches")
    sw = [np.sqrt(np.clip(w, 0.0, None)) for w in weights]

    def fun(delta: np.ndarray) -> np.ndarray:
        return reprojection_residuals(perturb(T_init, delta), xyz, uv, sw, cameras)

    # Scale the unknowns: 1 mrad and 1 cm move a pixel by similar amounts at typical ranges (~10 m, f ~ 1000).
    sol = least_squares(
        fun, np.zeros(6), loss=loss, f_scale=robust_px, method="trf", x_scale=np.array([1e-3] * 3 + [1e-2] * 3),
        max_nfev=max_nfev, diff_step=1e-6,
    )
    T = perturb(T_init, sol.x)
    r = sol.fun.reshape(-1, 2)
    rn = np.linalg.norm(r, axis=1)
    inl = rn < JOINT_INLIER_PX
    J = sol.jac.reshape(-1, 2, 6)[inl].reshape(-1, 6)
    dof = max(2 * int(inl.sum()) - 6, 1)
    sigma2 = float((r[inl] ** 2).sum() / dof) if inl.any() else 1.0
    info = J.T @ J / max(sigma2, 1e-12)
    return T, info


def fuse_estimates(
    estimates: list[FrameEstimate],
    rot_thresh_deg: float = ROT_THRESH_DEG,
    trans_thresh_m: float = TRANS_THRESH_M,
    min_frame_inliers: int = MIN_FRAME_INLIERS,
    robust_px: float = ROBUST_PX,
    max_pooled: int = MAX_POOLED,
    seed: int = 0,
) -> FusionResult:
    """Fuse per-frame PnP estimates into one T_cam_lidar (see the module docstring).

    Raises PipelineError when no frame survives (no estimates, or all with too few inliers).
    """
    if not estimates:
        raise PipelineError("no per-frame estimates to fuse: every frame failed PnP; check the log and intrinsics")
    rejected: dict[int, str] = {}
    good: list[FrameEstimate] = []
    for e in estimates:
        T = np.asarray(e.T_cam_lidar, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            rejected[e.index] = "PnP returned no finite pose"
        elif e.num_inliers < min_frame_inliers or len(e.xyz_lidar) < min_frame_inliers:
            rejected[e.index] = f"only {e.num_inliers} PnP inliers (need {min_frame_inliers})"
        else:
            good.append(e)
    if not good:
        raise PipelineError(
            ("the one frame has" if len(estimates) == 1 else f"all {len(estimates)} frames have")
            + f" fewer than {min_frame_inliers} PnP inliers: "
            "the network found no usable matches; check the camera topic, intrinsics and prior"
        )

    rot_thr = np.deg2rad(rot_thresh_deg)
    Ts = [np.asarray(e.T_cam_lidar, dtype=np.float64) for e in good]
    T_cons, members = consensus_pose(Ts, rot_thr, trans_thresh_m)
    for e, m, T in zip(good, members, Ts):
        if not m:
            dr, dt = pose_distance(T_cons, T)
            rejected[e.index] = (
                f"disagrees with the consensus of {int(members.sum())} frames: "
                f"{np.rad2deg(dr):.2f} deg (limit {rot_thresh_deg:g}), {dt:.3f} m (limit {trans_thresh_m:g})"
            )
    agreeing = [e for e, m in zip(good, members) if m]

    xyz, uv, w, cams = pool_correspondences(agreeing)
    total = sum(len(x) for x in xyz)
    if total > max_pooled:  # keep every frame represented in proportion
        rng = np.random.default_rng(seed)
        keep = [rng.random(len(x)) < max_pooled / total for x in xyz]
        xyz, uv, w = ([a[k] for a, k in zip(arr, keep)] for arr in (xyz, uv, w))
    T_joint, info = joint_pnp(xyz, uv, w, cams, T_cons, robust_px=robust_px)

    # Reproject ALL pooled matches (not the subsample) to score the answer.
    xyz, uv, w, cams = pool_correspondences(agreeing)
    ones = [np.ones(len(x)) for x in xyz]
    rn = np.linalg.norm(reprojection_residuals(T_joint, xyz, uv, ones, cams).reshape(-1, 2), axis=1)
    inl = rn < JOINT_INLIER_PX
    rmse = float(np.sqrt(np.mean(rn[inl] ** 2))) if inl.any() else float("inf")
    return FusionResult(
        T_cam_lidar=T_joint,
        used=[e.index for e in agreeing],
        rejected=rejected,
        consensus_T=T_cons,
        joint_rmse_px=rmse,
        joint_inliers=int(inl.sum()),
        pooled_count=int(len(rn)),
        information=info,
        rotation_median=robust_mean_pose(Ts)[:3, :3],
    )
