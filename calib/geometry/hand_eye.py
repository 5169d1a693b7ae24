"""The camera's rotation from the rig's own turns (hand-eye): a start that needs neither the network nor a prior.

Between two consecutive frames the LiDAR's scans register to a move B (calib.geometry.ego_motion) and the
camera's images to a rotation and a direction of travel (the essential matrix: motion_heading.HeadingPair). A
rigid mount R = R_cam_lidar maps one onto the other: the turns' rotation vectors, ``r_cam = R @ r_lidar`` (a
rotation's angle and axis survive the change of frame), and the directions of travel, ``d_cam = R @ d_lidar``
(the camera taken at the LiDAR's origin, as the co-located starts take it). The directions alone pin two of the
rotation's three degrees of freedom (not the turn about the direction of travel); a turn about any other axis,
a car turning about its vertical while driving ahead, pins the third. Both kinds of vector are solved together
by weighted least squares on SO(3) (Wahba's problem, by SVD).

On a simulated drive weaving 1.5 m every 5 s at 8 m/s (turning at up to 17 deg/s), 29 consecutive pairs gave
the rotation 0.49 deg from the truth, each pair's turn seen by the camera within ~0.1 deg of the LiDAR's
(docs/results.md, session 28). A drive that never turns gives no answer (``motion_rotation`` returns None):
the third degree of freedom is then left to the network and image edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.geometry.se3 import nearest_rotation, so3_log

TURN_SIGMA_DEG = 0.1  # a pair's rotation vector as the camera sees it against the LiDAR's (simulated: ~0.1)
DIRECTION_SIGMA_DEG = 1.5  # a pair's direction of travel with the camera at the LiDAR's origin: 0.4-3.0 deg off
# on the simulated turning drive (a turn moves a camera off the LiDAR's origin along another path)
MIN_TURN_DEG = 0.4  # a pair whose LiDAR turned less gives its direction of travel only
MAX_TURN_MISMATCH_DEG = 0.3  # ... and one whose camera turned by an angle this far from the LiDAR's, not even
# that (a turn's angle is the same in either frame: a moving object or a bad registration does not keep it)
MAX_SIGMA_DEG = 1.5  # the answer's worst-pinned direction must be known this well (1-sigma) to be used: its
# refinement's reach is 3 deg. Each pair pins the turn about the direction of travel to ~TURN_SIGMA / its turn
# (rad): 12 pairs turning 1.1 deg on average, 1.4 deg
MIN_TURN_RATE_DPS = 4.0  # frames turning at least this fast are where RunConfig.turn_pairs are measured
OUTLIER_SIGMAS = 3.0  # a vector this many of its sigmas off the first solve's answer is dropped, once


@dataclass(frozen=True)
class MotionRotation:
    """motion_rotation's answer: R_cam_lidar and how well the pairs pin it."""

    R: np.ndarray  # (3, 3) R_cam_lidar
    sigma_deg: float  # 1-sigma about its worst-pinned axis (from the weights above, grown where the pairs scatter more)
    turning_pairs: int  # pairs whose turn went in
    pairs: int  # pairs whose direction of travel went in
    turn_deg: float  # the turns that went in, summed (the LiDAR's)

    def describe(self) -> str:
        return (f"{self.turning_pairs} turning frame pairs ({self.turn_deg:.1f} deg of turns in all) and "
                f"{self.pairs} directions of travel, 1-sigma {self.sigma_deg:.2f} deg")


def motion_rotation(pairs: list) -> MotionRotation | None:
    """R_cam_lidar from motion_heading.HeadingPair ``pairs`` (their camera_turn where measured), or None where
    they do not pin all three degrees of freedom to MAX_SIGMA_DEG (a drive that does not turn) or give fewer than
    two turns."""
    if not pairs:
        return None
    lidar, camera, weights, is_turn = [], [], [], []
    for p in pairs:
        move = p.T_lidar[:3, 3]
        lidar.append(move / np.linalg.norm(move))
        camera.append(np.asarray(p.camera_dir, np.float64))
        weights.append(np.radians(DIRECTION_SIGMA_DEG) ** -2)
        is_turn.append(False)
        if not turning_pair(p):
            continue
        r_lidar, turn = so3_log(p.T_lidar[:3, :3]), p.camera_turn
        if abs(np.degrees(np.linalg.norm(turn) - np.linalg.norm(r_lidar))) > MAX_TURN_MISMATCH_DEG:
            continue
        lidar.append(r_lidar)
        camera.append(np.asarray(turn, np.float64))
        weights.append(np.radians(TURN_SIGMA_DEG) ** -2)
        is_turn.append(True)
    lidar, camera, weights, is_turn = (np.array(x) for x in (lidar, camera, weights, is_turn))
    if is_turn.sum() < 2:
        return None
    R = wahba(camera, lidar, weights)
    sigma = np.sqrt(1.0 / weights)  # each vector's residual scale (rad: both are angles)
    keep = np.linalg.norm(camera - lidar @ R.T, axis=1) <= OUTLIER_SIGMAS * np.sqrt(2.0) * sigma
    if keep[is_turn].sum() < 2 or not keep[~is_turn].any():
        return None
    R = wahba(camera[keep], lidar[keep], weights[keep])
    sigma_deg = worst_sigma_deg(R, lidar[keep], weights[keep]) * np.sqrt(max(1.0, _scatter_per_dof(
        R, camera[keep], lidar[keep], weights[keep], is_turn[keep])))
    if not sigma_deg <= MAX_SIGMA_DEG:
        return None
    turns = lidar[keep & is_turn]
    return MotionRotation(R, sigma_deg, int(len(turns)), int((keep & ~is_turn).sum()),
                          float(np.degrees(np.linalg.norm(turns, axis=1).sum())))


def _scatter_per_dof(R: np.ndarray, a: np.ndarray, b: np.ndarray, w: np.ndarray, is_turn: np.ndarray) -> float:
    """How much more the pairs scatter than the weights say: the median over the vectors of the weighted squared
    residual per degree of freedom (a turn has 3, a unit direction 2), over its expected median (~0.74 where
    the weights hold). A median, so that the one or two pairs just inside the outlier cut do not speak for the
    rest; above 1 where every pair scatters more (a low-resolution camera's essential matrix: 320 x 240
    pixels turned 0.1-0.85 deg from the LiDAR, and its answer 2.9 deg off), and the 1-sigma grows by its root."""
    z = w * np.sum((a - b @ R.T) ** 2, axis=1) / np.where(is_turn, 3.0, 2.0)
    return float(np.median(z)) / 0.74


def turning_pair(pair) -> bool:
    """Whether a HeadingPair's LiDAR turned MIN_TURN_DEG or more and its camera's turn was measured."""
    return pair.camera_turn is not None and np.degrees(np.linalg.norm(so3_log(pair.T_lidar[:3, :3]))) >= MIN_TURN_DEG


def wahba(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The rotation R minimising sum w_i |a_i - R b_i|^2 ((N, 3) vectors, (N,) weights): the one maximising
    trace(R^T sum w_i a_i b_i^T), the transpose of the rotation nearest to sum w_i b_i a_i^T."""
    return nearest_rotation((b * w[:, None]).T @ a).T


def worst_sigma_deg(R: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    """1-sigma (deg) of wahba's answer about its worst-pinned axis: a small turn e of R moves each R b_i by
    e x R b_i, so the information is sum w_i (|v|^2 I - v v^T), v = R b_i; inf where it is singular."""
    v = b @ R.T
    info = np.einsum("n,nk,nk->", w, v, v) * np.eye(3) - np.einsum("n,ni,nj->ij", w, v, v)
    smallest = float(np.linalg.eigvalsh(info)[0])
    return float(np.degrees(1.0 / np.sqrt(smallest))) if smallest > 0 else float("inf")


def turning_pair_indices(indices: np.ndarray, turn_rates_dps: np.ndarray, num_pairs: int, count: int) -> list:
    """Up to ``count`` consecutive (i, i + 1) frame-index pairs at the frames (``indices``, of a log of
    ``num_pairs`` synced pairs) turning fastest, at MIN_TURN_RATE_DPS or more (NaN: not measured); each frame
    pair at most once."""
    order = np.argsort(-np.nan_to_num(np.asarray(turn_rates_dps, np.float64), nan=-1.0), kind="stable")
    out: list[tuple[int, int]] = []
    for k in order:
        if len(out) >= count or not turn_rates_dps[k] >= MIN_TURN_RATE_DPS:
            break
        i = int(indices[k]) if int(indices[k]) + 1 < num_pairs else int(indices[k]) - 1
        if i >= 0 and (i, i + 1) not in out:
            out.append((i, i + 1))
    return sorted(out)


__all__ = ["MotionRotation", "motion_rotation", "turning_pair", "turning_pair_indices", "wahba", "worst_sigma_deg"]
