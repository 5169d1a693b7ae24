"""The direction of travel, seen by both sensors: a check on the extrinsic's rotation that needs no network.

Between two consecutive frames of a drive the rig moves; the LiDAR sees that move by registering its two
scans (a translation in its own frame), the camera by the essential matrix of its two images (a direction
in its own frame: an image pair fixes direction, not scale). A rigid mount maps one onto the other:
``R_cam_lidar @ d_lidar`` must point where the images say the camera went. That pins two of the rotation's
three degrees of freedom (not the turn about the direction of travel) and, unlike image edges or the
network's matches, it cannot confuse a street seen ahead with the same street seen behind.

Stage 2 uses it to pick the network's start when there is no prior (a camera facing back makes the
travel direction appear 180 deg off), and stage 5 checks the final answer with it. Pairs where the rig did
not move far enough, the scans did not register or the images give no clear epipolar geometry are left
out, each with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calib.geometry.camera import undistort_pixels
from calib.geometry.ego_motion import register
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, make_T, se3_exp, se3_log, so3_exp, so3_log
from calib.types import CameraModel

MIN_BASELINE_M = 0.3  # the LiDAR moved at least this between the pair: shorter baselines give no direction
MAX_PAIR_GAP_S = 0.5  # consecutive frames only: further apart a turn bends the path
MAX_PAIR_TURN_DEG = 10.0  # ... and the rig turned less than this between them
TRACKS = 1500  # corners tracked from the first image into the second (pyramidal Lucas-Kanade)
MIN_INLIERS = 60  # essential-matrix inliers; fewer and the direction is noise
MIN_INLIER_RATIO = 0.3
RANSAC_PX = 1.0  # essential-matrix RANSAC threshold in pixels (tracked corners are sub-pixel when right)
MIN_FITNESS = 0.5  # scan registration overlap (as calib.geometry.ego_motion)
MOVE_DECIMALS = 7  # the registered move is rounded to this (rad, m): see heading_pair


@dataclass
class HeadingPair:
    """One consecutive pair: the LiDAR's move (in the first scan's frame) and the camera's direction of
    travel (unit, in the first image's optical frame)."""

    index: int  # frame index of the first of the two
    T_lidar: np.ndarray  # (4, 4) the second scan's pose in the first scan's frame (maps its points there)
    camera_dir: np.ndarray  # (3,) unit: where the camera centre went, in the first optical frame
    inliers: int  # essential-matrix inliers
    camera_turn: np.ndarray | None = None  # (3,) rad: the second optical frame's rotation in the first, as a
    # rotation vector (the essential matrix's; calib.geometry.hand_eye holds it to the LiDAR's turn)

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.T_lidar[:3, 3]))


def camera_direction(image_a: np.ndarray, image_b: np.ndarray, camera: CameraModel
                     ) -> tuple[np.ndarray | None, int, str, np.ndarray | None]:
    """(unit direction of camera b's centre in camera a's optical frame, inliers, "" or why not, camera b's
    rotation in camera a's frame as a rotation vector (rad) or None)."""
    grey = [cv2.cvtColor(np.asarray(im, np.uint8), cv2.COLOR_RGB2GRAY) for im in (image_a, image_b)]
    p = cv2.goodFeaturesToTrack(grey[0], TRACKS, 0.01, 7)
    if p is None or len(p) < MIN_INLIERS:
        return None, 0, "too little texture to track", None
    q, status, _ = cv2.calcOpticalFlowPyrLK(grey[0], grey[1], p, None, winSize=(21, 21), maxLevel=4)
    ok = status.ravel() == 1
    if ok.sum() < MIN_INLIERS:
        return None, int(ok.sum()), f"only {int(ok.sum())} corners tracked into the next image", None
    xa, xb = (undistort_pixels(x[ok].reshape(-1, 2), camera) for x in (p, q))
    f = float(camera.K[0, 0])
    E, mask = cv2.findEssentialMat(xa, xb, np.eye(3), cv2.RANSAC, 0.999, RANSAC_PX / f)
    if E is None or E.shape != (3, 3):
        return None, 0, "no essential matrix between the two images", None
    n, R, t, _ = cv2.recoverPose(E, xa, xb, np.eye(3), mask=mask)
    if n < MIN_INLIERS or n < MIN_INLIER_RATIO * ok.sum():
        return None, int(n), f"only {int(n)} of {int(ok.sum())} tracks fit one epipolar geometry", None
    c = -R.T @ t.ravel()  # x_b = R x_a + t: camera b's centre in a's frame, R.T its rotation there
    return c / np.linalg.norm(c), int(n), "", so3_log(R.T)


def heading_pair(frame_a, frame_b) -> tuple[HeadingPair | None, str]:
    """The pair's HeadingPair from two consecutive calib.types.Frame (raw scans), or (None, why not)."""
    gap = (frame_b.cloud.stamp_ns - frame_a.cloud.stamp_ns) * 1e-9
    if not 1e-3 < gap <= MAX_PAIR_GAP_S:
        return None, f"frames {gap * 1e3:.0f} ms apart (needs consecutive frames, at most {MAX_PAIR_GAP_S * 1e3:.0f} ms)"
    T, fitness, _ = register(frame_b.cloud.xyz, frame_a.cloud.xyz)
    # open3d's ICP is not bit-reproducible (calib.geometry.ego_motion.estimate_ego_motion): rounded (1e-7 rad
    # and m), the same scans give the same move, so a refinement started from it the same answer
    T = se3_exp(np.round(se3_log(T), MOVE_DECIMALS))
    if fitness < MIN_FITNESS:
        return None, f"consecutive scans did not register (overlap {fitness:.0%})"
    if np.linalg.norm(T[:3, 3]) < MIN_BASELINE_M:
        return None, f"the rig moved {np.linalg.norm(T[:3, 3]):.2f} m (needs {MIN_BASELINE_M} m)"
    if np.degrees(np.linalg.norm(so3_log(T[:3, :3]))) > MAX_PAIR_TURN_DEG:
        return None, "the rig turned too much between the frames"
    direction, inliers, why, turn = camera_direction(frame_a.image.pixels, frame_b.image.pixels, frame_a.camera)
    if direction is None:
        return None, why
    return HeadingPair(frame_a.index, T, direction, inliers, turn), ""


def usable_pairs(results: list[tuple[HeadingPair | None, str]]) -> tuple[list[HeadingPair], list[str]]:
    """heading_pair's answers -> (the pairs that gave a direction, a note on how many and why not)."""
    if not results:
        return [], []
    pairs = [p for p, _ in results if p is not None]
    groups: dict[str, list[str]] = {}  # one entry per kind of reason ("... (overlap 14%)" and "(6%)" alike)
    for p, w in results:
        if p is None:
            groups.setdefault(w.split(" (")[0], []).append(w)
    why = [ws[0] + (f" and {len(ws) - 1} more like it" if len(ws) > 1 else "") for ws in groups.values()]
    if not pairs:
        return [], [f"direction of travel not measured on any of {len(results)} consecutive frame pairs "
                    f"({'; '.join(why)}): the start and the answer go unchecked by it"]
    return pairs, [f"direction of travel measured on {len(pairs)} of {len(results)} consecutive frame pairs "
                   f"(median baseline {np.median([p.baseline_m for p in pairs]):.2f} m)"
                   + (f"; not on the others: {'; '.join(why)}" if why else "")]


def _predicted_moves(Ts: np.ndarray, pairs: list[HeadingPair]) -> list[np.ndarray]:
    """Per pair, (N, 3): where each of (N, 4, 4) extrinsics ``Ts`` says the camera went, in its optical frame
    (the camera centre c, LiDAR frame, moves to T_lidar @ c; that move rotated by R; not normalised)."""
    R, t = Ts[:, :3, :3], Ts[:, :3, 3]
    c = -np.einsum("nji,nj->ni", R, t)  # each camera centre in the LiDAR frame
    return [np.einsum("nij,nj->ni", R, c @ p.T_lidar[:3, :3].T + p.T_lidar[:3, 3] - c) for p in pairs]


def _heading_errors_deg(Ts: np.ndarray, pairs: list[HeadingPair]) -> np.ndarray:
    """heading_error_deg of each of (N, 4, 4) extrinsics ``Ts`` at once: (N,) median angles in degrees."""
    angles = []
    for move, p in zip(_predicted_moves(Ts, pairs), pairs):
        cos = move @ p.camera_dir / np.maximum(np.linalg.norm(move, axis=1), 1e-12)
        angles.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return np.median(np.stack(angles, axis=1), axis=1)


def heading_error_deg(T_cam_lidar: np.ndarray, pairs: list[HeadingPair]) -> float:
    """Median angle (deg) between where ``T_cam_lidar`` says the camera went and where its images say.

    The camera centre c (LiDAR frame) moves to T_lidar @ c; that move, rotated into the optical frame,
    is compared with the pair's camera direction. nan without pairs.
    """
    if not pairs:
        return float("nan")
    return float(_heading_errors_deg(np.asarray(T_cam_lidar, np.float64)[None], pairs)[0])


def heading_correction(T_cam_lidar: np.ndarray, pairs: list[HeadingPair]) -> tuple[np.ndarray, float]:
    """(w, se): the mean over the pairs of the rotation (optical frame, rad; a perturb() rotation) that turns
    where ``T_cam_lidar`` says the camera went onto where its images say, and the standard error of that mean
    from the pairs' own scatter (rad; nan with fewer than 2 pairs). Each pair's rotation lies across its
    direction of travel: the turn about it is not seen (two of the rotation's three degrees of freedom).

    heading_error_deg is a median of angles, never zero where the pairs are noisy; the mean rotation is
    zero at the truth but for that noise, and its standard error says how large it may come out by chance."""
    if not pairs:
        return np.zeros(3), float("nan")
    moves = np.concatenate(_predicted_moves(np.asarray(T_cam_lidar, np.float64)[None], pairs))
    moves /= np.maximum(np.linalg.norm(moves, axis=1), 1e-12)[:, None]
    seen = np.stack([p.camera_dir for p in pairs])
    axes = np.cross(moves, seen)  # sin(angle) long
    sin = np.linalg.norm(axes, axis=1)
    angle = np.arctan2(sin, np.einsum("pk,pk->p", moves, seen))
    turns = np.where(sin[:, None] > 1e-12, axes / np.maximum(sin, 1e-12)[:, None] * angle[:, None], 0.0)
    w = turns.mean(axis=0)
    n = len(turns)
    se = float(np.sqrt(((turns - w) ** 2).sum() / ((n - 1) * n))) if n > 1 else float("nan")
    return w, se


def heading_yaw_start(pairs: list[HeadingPair], step_deg: float = 0.25) -> tuple[np.ndarray, float]:
    """(T, its heading error in deg): the forward camera turned about the LiDAR's up axis to the yaw that
    best fits the pairs' directions of travel (camera at the LiDAR's origin), by a search over yaw."""
    yaws = np.deg2rad(np.arange(0.0, 360.0, step_deg))
    starts = np.stack([T_CAM_LIDAR_FORWARD @ make_T(so3_exp([0.0, 0.0, y]), np.zeros(3)) for y in yaws])
    errors = _heading_errors_deg(starts, pairs)
    k = int(np.argmin(errors))
    return starts[k], float(errors[k])


def turn_to_heading(R_cam_lidar: np.ndarray, pairs: list[HeadingPair]) -> tuple[np.ndarray, float]:
    """(R turned by the least rotation that sends the pairs' mean LiDAR move where the images say the camera
    went, that rotation in degrees), for a camera at the LiDAR's origin.

    It changes only the two degrees of freedom the direction of travel pins; the turn about that direction
    is left as it was. On the synthetic drives the network's rotation is 1-7 deg off, mostly across the
    direction of travel, which the pairs measure to ~0.5 deg. Used for extra refinement starts
    (RunConfig.heading_starts, off by default: docs/results.md, session 13)."""
    R = np.asarray(R_cam_lidar, np.float64)
    predicted = np.mean([R @ (p.T_lidar[:3, 3] / np.linalg.norm(p.T_lidar[:3, 3])) for p in pairs], axis=0)
    observed = np.mean([p.camera_dir for p in pairs], axis=0)
    a, b = predicted / np.linalg.norm(predicted), observed / np.linalg.norm(observed)
    axis = np.cross(a, b)
    sin = float(np.linalg.norm(axis))
    if sin < 1e-12:
        return R, 0.0
    angle = float(np.arctan2(sin, float(a @ b)))
    return so3_exp(axis / sin * angle) @ R, float(np.degrees(angle))


def heading_frame_indices(num_pairs: int, count: int) -> list[tuple[int, int]]:
    """``count`` consecutive (i, i + 1) frame-index pairs spread over a log of ``num_pairs`` synced pairs."""
    if num_pairs < 2 or count < 1:
        return []
    if count >= num_pairs - 1:  # every consecutive pair there is
        return [(i, i + 1) for i in range(num_pairs - 1)]
    firsts = np.unique(np.linspace(0, num_pairs - 2, count + 2)[1:-1].round().astype(int))  # interior points
    return [(int(i), int(i) + 1) for i in firsts]


__all__ = ["HeadingPair", "camera_direction", "heading_correction", "heading_error_deg", "heading_frame_indices",
           "heading_pair", "heading_yaw_start", "turn_to_heading", "usable_pairs"]
