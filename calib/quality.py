"""Judge the result: covariance over frames, held-out reprojection, and a PASS / WARN / FAIL verdict.

The covariance is 6x6 in the tangent space of ``calib.geometry.se3.perturb`` (left, decoupled): rotation
(rad) first, then translation (m). The default estimate is a bootstrap over frames of the joint PnP: the
frames, not the individual matches, are the independent samples (matches within one frame share that
frame's network errors and timing), so resampling frames gives an honest spread. The Hessian of the joint
PnP (FusionResult.information) is the fallback for fewer than 3 frames and is usually optimistic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.errors import PipelineError
from calib.fuse import (
    JOINT_INLIER_PX,
    MIN_FRAME_INLIERS,
    FrameEstimate,
    FusionResult,
    joint_pnp,
    pool_correspondences,
    reprojection_residuals,
)
from calib.geometry.se3 import delta_between, delta_size, deviation

# Verdict thresholds, each with why. "sigma" is the 1-sigma from the covariance.
MIN_FRAMES_FAIL = 2  # one frame cannot reveal its own failure: no consensus, no spread
MIN_FRAMES_WARN = 5  # below ~5 frames the median and the bootstrap are themselves unreliable
SIGMA_ROT_WARN_DEG = 0.3  # 0.3 deg ~ 5 px at 1000 px focal: visible in overlays, marginal for fusion
SIGMA_ROT_FAIL_DEG = 1.0  # frames disagree by degrees: the estimate is not determined
SIGMA_TRANS_WARN_M = 0.05  # 5 cm: the usual tolerance of downstream LiDAR-camera fusion
SIGMA_TRANS_FAIL_M = 0.20  # 20 cm: as large as the typical LiDAR-camera lever arm itself
INLIER_RATIO_WARN = 0.3  # pooled matches consistent with the fused pose; CrossI2P runs ~0.5-0.8 when right
INLIER_RATIO_FAIL = 0.1  # below this the joint pose is carried by a few lucky matches
REJECTED_FRACTION_WARN = 0.5  # more than half the frames disagree: the consensus may be the wrong mode
HELDOUT_RMSE_WARN_PX = 4.0  # a held-out frame's matches should land within a few px of the joint pose
HELDOUT_RMSE_FAIL_PX = 10.0  # held-out frames do not agree: the pose overfits the frames it saw
PRIOR_ROT_WARN_DEG = 10.0  # a CAD/URDF prior is good to a few degrees; more means the prior or the result is off
PRIOR_TRANS_WARN_M = 0.3  # same for translation: mounts are measured to ~ten centimetres
SWEEP_LEAD_SIGMAS = 2.0  # no prior, no direction of travel: the start sweep alone decides which way the camera
# faces; its winner must lead the best start pointing elsewhere by this many times the counts' noise,
# sqrt(winner + rival) inliers (counting statistics), or the direction is a coin toss
MAX_LEVER_ARM_M = 5.0  # no vehicle mounts a camera this far from its LiDAR (a bus or truck: ~3 m). Beyond it
# the answer is degenerate: seen from 50 m away the scan shrinks into a patch of image texture, and on the
# real KITTI frames such a network answer scored better on image edges than a prior 10 deg off


def lever_arm_m(T_cam_lidar: np.ndarray) -> float:
    """Distance between the two sensors (m): the camera's position in the LiDAR frame, or vice versa."""
    return float(np.linalg.norm(np.asarray(T_cam_lidar, dtype=np.float64)[:3, 3]))


def plausible_mount(T_cam_lidar: np.ndarray) -> bool:
    """The lever arm is one a vehicle can have (at most MAX_LEVER_ARM_M)."""
    return lever_arm_m(T_cam_lidar) <= MAX_LEVER_ARM_M


@dataclass
class Verdict:
    """PASS / WARN / FAIL with one reason per threshold crossed (empty reasons means PASS)."""

    verdict: str
    reasons: list[str]
    frames_total: int = 0
    frames_used: int = 0
    inlier_ratio: float = 0.0
    reprojection_rmse_px: float = 0.0
    heldout_rmse_px: float = float("nan")
    sigma_rot_deg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sigma_trans_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    single_source: list[str] = field(default_factory=list)  # judge_prior_refinement's reasons where they are
    # the only ones: the WARN says only that image edges alone gave the answer (confirm_second_start)
    confirmation: str = ""  # a PASS of such an answer: the independent evidence that agrees (confirm_second_start)

    @property
    def largest_sigma(self) -> tuple[float, float]:
        """(deg, m): the largest per-axis 1-sigma of the rotation and of the translation."""
        return float(np.max(self.sigma_rot_deg)), float(np.max(self.sigma_trans_m))

    @property
    def beyond_advised_spread(self) -> bool:
        """The 1-sigma exceeds the spread a user is advised to accept (SIGMA_ROT_WARN_DEG, SIGMA_TRANS_WARN_M)."""
        r_max, t_max = self.largest_sigma
        return r_max > SIGMA_ROT_WARN_DEG or t_max > SIGMA_TRANS_WARN_M


def _subset(estimates: list[FrameEstimate], used: list[int]) -> list[FrameEstimate]:
    by_index = {e.index: e for e in estimates}
    missing = [i for i in used if i not in by_index]
    if missing:
        raise PipelineError(f"fusion used frames {missing} that are not among the estimates passed to quality")
    return [by_index[i] for i in used]


def bootstrap_covariance(
    estimates: list[FrameEstimate], fusion: FusionResult, n_boot: int = 40, seed: int = 0, max_per_frame: int = 400
) -> np.ndarray:
    """(6, 6) covariance of the joint PnP under resampling the used frames with replacement.

    Each replicate re-solves the joint PnP from fusion.T_cam_lidar on a bootstrap sample of frames; the
    deltas ``delta_between(T_fused, T_b)`` give the covariance. ``max_per_frame`` subsamples each frame's
    matches (fixed per frame) to keep 40 solves at ~a second. With fewer than 3 used frames the spread is
    meaningless and the inverse Hessian of the joint solve is returned instead.
    """
    frames = _subset(estimates, fusion.used)
    if len(frames) < 3:
        return hessian_covariance(fusion)
    rng = np.random.default_rng(seed)
    xyz, uv, w, cams = pool_correspondences(frames)
    for k in range(len(xyz)):
        if len(xyz[k]) > max_per_frame:
            sel = rng.choice(len(xyz[k]), max_per_frame, replace=False)
            xyz[k], uv[k], w[k] = xyz[k][sel], uv[k][sel], w[k][sel]
    deltas = []
    for _ in range(n_boot):
        pick = rng.integers(0, len(frames), len(frames))
        T_b, _ = joint_pnp([xyz[i] for i in pick], [uv[i] for i in pick], [w[i] for i in pick],
                           [cams[i] for i in pick], fusion.T_cam_lidar, max_nfev=30)
        deltas.append(delta_between(fusion.T_cam_lidar, T_b))
    d = np.asarray(deltas)
    return np.cov(d.T, ddof=1)


def hessian_covariance(fusion: FusionResult) -> np.ndarray:
    """(6, 6) inverse of the joint PnP information; assumes independent matches, so it is optimistic."""
    info = np.asarray(fusion.information, dtype=np.float64)
    if not np.all(np.isfinite(info)) or np.linalg.matrix_rank(info) < 6:
        return np.full((6, 6), np.inf)
    return np.linalg.inv(info)


def heldout_rmse_px(estimates: list[FrameEstimate], fusion: FusionResult, folds: int = 5) -> float:
    """RMSE (px) of each used frame's matches under a joint PnP solved WITHOUT that frame's fold.

    Only matches within JOINT_INLIER_PX of the held-out pose count (the network's outlier matches are
    not the calibration's error); the fraction kept enters the verdict through the inlier ratio. NaN with
    fewer than 2 used frames.
    """
    frames = _subset(estimates, fusion.used)
    if len(frames) < 2:
        return float("nan")
    k = min(folds, len(frames))
    xyz, uv, w, cams = pool_correspondences(frames)
    sq, cnt = 0.0, 0
    for f in range(k):
        test = [i for i in range(len(frames)) if i % k == f]
        train = [i for i in range(len(frames)) if i % k != f]
        T, _ = joint_pnp([xyz[i] for i in train], [uv[i] for i in train], [w[i] for i in train],
                         [cams[i] for i in train], fusion.T_cam_lidar, max_nfev=30)
        r = reprojection_residuals(T, [xyz[i] for i in test], [uv[i] for i in test], [np.ones(len(xyz[i])) for i in test],
                       [cams[i] for i in test])
        rn = np.linalg.norm(r.reshape(-1, 2), axis=1)
        rn = rn[rn < JOINT_INLIER_PX]
        sq += float((rn**2).sum())
        cnt += len(rn)
    return float(np.sqrt(sq / cnt)) if cnt else float("inf")


def sigmas(covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1-sigma per axis from a (6, 6) covariance: (rotation deg (3,), translation m (3,)); inf where unknown."""
    var = np.diag(np.asarray(covariance, dtype=np.float64).reshape(6, 6))
    sig_r = np.rad2deg(np.sqrt(np.clip(var[:3], 0, None))) if np.all(np.isfinite(var[:3])) else np.full(3, np.inf)
    sig_t = np.sqrt(np.clip(var[3:], 0, None)) if np.all(np.isfinite(var[3:])) else np.full(3, np.inf)
    return sig_r, sig_t


def widen(covariance: np.ndarray, delta: np.ndarray | None) -> np.ndarray:
    """The (6, 6) covariance plus a possible bias ``delta`` (a perturb() tangent): + delta delta^T."""
    cov = np.asarray(covariance, dtype=np.float64)
    if delta is None or not np.all(np.isfinite(cov)):
        return cov
    return cov + np.outer(delta, delta)


def widen_stated(verdict: Verdict, covariance: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """widen(covariance, delta), with the verdict's stated 1-sigma taken from the result (the checks of stage 5
    that count a possible error in the 1-sigma: basin_check, travel_check, judge_edge_pull)."""
    covariance = widen(covariance, delta)
    verdict.sigma_rot_deg, verdict.sigma_trans_m = sigmas(covariance)
    return covariance


def from_prior(prior_T: np.ndarray, T: np.ndarray, rot_warn_deg: float = PRIOR_ROT_WARN_DEG,
               trans_warn_m: float = PRIOR_TRANS_WARN_M) -> tuple[float, float, bool]:
    """(degrees, metres, far): how far T lies from the user's prior, and whether beyond the distance a
    CAD / URDF prior is good to (judge's "far from the prior", confirm_second_start's check of it)."""
    dr, dt = deviation(np.asarray(prior_T, dtype=np.float64), T)
    return dr, dt, dr > rot_warn_deg or dt > trans_warn_m


def judge(
    fusion: FusionResult,
    refine: object | None,
    covariance: np.ndarray,
    prior_T: np.ndarray | None = None,
    heldout_rmse: float = float("nan"),
    frames_total: int | None = None,
    min_frames_fail: int = MIN_FRAMES_FAIL,
    min_frames_warn: int = MIN_FRAMES_WARN,
    sigma_rot_warn_deg: float = SIGMA_ROT_WARN_DEG,
    sigma_rot_fail_deg: float = SIGMA_ROT_FAIL_DEG,
    sigma_trans_warn_m: float = SIGMA_TRANS_WARN_M,
    sigma_trans_fail_m: float = SIGMA_TRANS_FAIL_M,
    inlier_ratio_warn: float = INLIER_RATIO_WARN,
    inlier_ratio_fail: float = INLIER_RATIO_FAIL,
    heldout_warn_px: float = HELDOUT_RMSE_WARN_PX,
    heldout_fail_px: float = HELDOUT_RMSE_FAIL_PX,
    prior_rot_warn_deg: float = PRIOR_ROT_WARN_DEG,
    prior_trans_warn_m: float = PRIOR_TRANS_WARN_M,
) -> Verdict:
    """Verdict on the final extrinsic.

    fusion: the FusionResult; refine: the RefineResult or None (its T_cam_lidar is the final answer when
    accepted); covariance: (6, 6) as bootstrap_covariance; prior_T: the user's prior (4, 4) or None;
    heldout_rmse: heldout_rmse_px(...); frames_total: frames that went into fusion (default used +
    rejected). Each threshold crossed adds a reason; any FAIL reason makes the verdict FAIL.
    """
    fails: list[str] = []
    warns: list[str] = []
    n_used = len(fusion.used)
    n_total = frames_total if frames_total is not None else n_used + len(fusion.rejected)
    T_final = fusion.T_cam_lidar
    if refine is not None and getattr(refine, "accepted", False):
        T_final = refine.T_cam_lidar

    if n_used < min_frames_fail:
        fails.append(f"too few frames: {n_used} used (need at least {min_frames_fail}; {min_frames_warn}+ advised)")
    elif n_used < min_frames_warn:
        warns.append(f"few frames: {n_used} used ({min_frames_warn}+ advised): record a longer drive")
    if n_total and (n_total - n_used) / n_total > REJECTED_FRACTION_WARN:
        warns.append(f"{n_total - n_used} of {n_total} frames disagree with the consensus")

    sig_r, sig_t = sigmas(covariance)
    r_max, t_max = float(np.max(sig_r)), float(np.max(sig_t))
    if r_max > sigma_rot_fail_deg:
        fails.append(f"high rotation spread over frames: 1-sigma {r_max:.2f} deg (limit {sigma_rot_fail_deg:g})")
    elif r_max > sigma_rot_warn_deg:
        warns.append(f"rotation spread over frames: 1-sigma {r_max:.2f} deg (advised < {sigma_rot_warn_deg:g})")
    if t_max > sigma_trans_fail_m:
        fails.append(f"high translation spread over frames: 1-sigma {t_max:.3f} m (limit {sigma_trans_fail_m:g})")
    elif t_max > sigma_trans_warn_m:
        warns.append(f"translation spread over frames: 1-sigma {t_max:.3f} m (advised < {sigma_trans_warn_m:g})")

    ratio = fusion.joint_inliers / fusion.pooled_count if fusion.pooled_count else 0.0
    if ratio < inlier_ratio_fail:
        fails.append(f"low inlier ratio: {ratio:.2f} of pooled matches fit (limit {inlier_ratio_fail:g})")
    elif ratio < inlier_ratio_warn:
        warns.append(f"low inlier ratio: {ratio:.2f} of pooled matches fit (advised > {inlier_ratio_warn:g})")

    if np.isfinite(heldout_rmse) or np.isinf(heldout_rmse):
        if heldout_rmse > heldout_fail_px:
            fails.append(f"held-out frames reproject at {heldout_rmse:.1f} px RMSE (limit {heldout_fail_px:g})")
        elif heldout_rmse > heldout_warn_px:
            warns.append(f"held-out frames reproject at {heldout_rmse:.1f} px RMSE (advised < {heldout_warn_px:g})")

    if not plausible_mount(T_final):
        fails.append(f"the answer puts the camera {lever_arm_m(T_final):.1f} m from the LiDAR (no rig is wider than "
                     f"{MAX_LEVER_ARM_M:g} m): the network's answer is degenerate; give an --init prior")

    if prior_T is not None:
        dr, dt, far = from_prior(prior_T, T_final, prior_rot_warn_deg, prior_trans_warn_m)
        if far:
            warns.append(f"far from the prior: {dr:.1f} deg, {dt:.2f} m (check the prior or the result)")

    verdict = "FAIL" if fails else ("WARN" if warns else "PASS")
    return Verdict(
        verdict=verdict, reasons=fails + warns, frames_total=int(n_total), frames_used=n_used,
        inlier_ratio=float(ratio), reprojection_rmse_px=float(fusion.joint_rmse_px),
        heldout_rmse_px=float(heldout_rmse), sigma_rot_deg=sig_r, sigma_trans_m=sig_t,
    )


def jackknife_covariance(fold_deltas: np.ndarray) -> np.ndarray:
    """(6, 6) delete-a-group jackknife covariance from the refinement's k fold optima (k, 6).

    Fold f optimises on every frame group but f, so its optimum is a leave-one-group-out replicate:
    cov = (k - 1) / k * sum_f (d_f - mean)(d_f - mean)^T. With k = 2-3 folds it is a rough spread; inf
    with fewer than 2 folds.
    """
    d = np.asarray(fold_deltas, dtype=np.float64).reshape(-1, 6)
    k = len(d)
    if k < 2:
        return np.full((6, 6), np.inf)
    c = d - d.mean(0)
    return (k - 1) / k * (c.T @ c)


def judge_prior_refinement(refine, covariance: np.ndarray, frames_total: int, why_not_network: str,
                           start: str = "the --init prior", min_frames_fail: int = MIN_FRAMES_FAIL,
                           min_frames_warn: int = MIN_FRAMES_WARN, folds: str = "refinement folds") -> Verdict:
    """Verdict when the answer is a second start refined on image edges (the network's answer lost): the
    user's prior, or the network's rotation with the sensors co-located (``start`` names it).

    WARN at best here: one source of evidence (edge alignment), from a start the network did not give.
    confirm_second_start lifts that WARN to PASS once evidence independent of image edges agrees. FAIL when
    the refinement was not kept, sits at its bounds, or its folds disagree beyond the spread limits of judge().
    folds: what the covariance's spread is of, for the reasons.
    Its inlier ratio and reprojection RMSEs are NaN (not 0.0, which reads as "no match fitted"): the
    network's matches are not part of the answer.
    """
    fails: list[str] = []
    warns = [f"the network's answer was not used: {why_not_network}",
             (f"the answer is {start} refined on " + ("image edges alone" if refine.objective == "edges" else
                                                     "image edges and NID together") if refine.accepted else
              f"the written extrinsic is {start} unchanged") + f" ({refine.reason}); check the overlays"]
    if not refine.accepted:
        fails.append(f"edge refinement from {start} was not kept by the held-out frames")
    if refine.at_bound:
        fails.append(f"edge refinement from {start} ran to its bounds: the start is further off than it can correct")
    if frames_total < min_frames_fail:
        fails.append(f"too few frames: {frames_total} (need at least {min_frames_fail}; {min_frames_warn}+ advised)")
    elif frames_total < min_frames_warn:
        warns.append(f"few frames: {frames_total} ({min_frames_warn}+ advised): record a longer drive")
    sig_r, sig_t = sigmas(covariance)
    r_max, t_max = float(np.max(sig_r)), float(np.max(sig_t))
    if r_max > SIGMA_ROT_FAIL_DEG or t_max > SIGMA_TRANS_FAIL_M:
        fails.append(f"{folds} disagree: 1-sigma {r_max:.2f} deg, {t_max:.3f} m")
    elif r_max > SIGMA_ROT_WARN_DEG or t_max > SIGMA_TRANS_WARN_M:
        warns.append(f"{folds} spread: 1-sigma {r_max:.2f} deg, {t_max:.3f} m")
    return Verdict(verdict="FAIL" if fails else "WARN", reasons=fails + warns, frames_total=int(frames_total),
                   frames_used=int(frames_total), inlier_ratio=float("nan"), reprojection_rmse_px=float("nan"),
                   heldout_rmse_px=float("nan"), sigma_rot_deg=sig_r, sigma_trans_m=sig_t,
                   single_source=list(warns) if not fails and len(warns) == 2 else [])


def confirm_second_start(verdict: Verdict, refine, check, heading_err_deg: float, prior_T: np.ndarray | None,
                         T_final: np.ndarray, network_found: bool, notes: list[str]) -> bool:
    """A second start's WARN (judge_prior_refinement) lifted to PASS where evidence independent of image
    edges agrees with the answer, and nothing else was said against it since. Returns whether it was.

    judge_prior_refinement's "never PASS" predates two independent checks of the answer: LiDAR intensity
    against image grey (stage 5's NID check, ``check``: it uses no depth edge and no image edge) and the
    direction of travel both sensors see (``heading_err_deg``, nan where no frame pair gave it). Together
    they cover what edges alone cannot vouch for: a biased edge optimum (NID would put its own elsewhere)
    and a rotation in the wrong basin (the heading check; or, with a prior, the answer within judge()'s
    distance of it). All of these must hold:
    - the verdict's reasons are still only judge_prior_refinement's two (no joint answer, no NID
      disagreement, no heading FAIL, no spread or few-frames warning was added);
    - the answer was refined on image edges alone (an edges + NID answer leaves NID no independent say);
    - the NID check ran, agreed within the advised spread and did not end at its bound;
    - the stated 1-sigma (widened by the NID check's offset) is within the advised spread;
    - the rotation's direction is checked: the heading was measured, or a prior is given and the answer
      lies within judge()'s PRIOR_ROT_WARN_DEG / PRIOR_TRANS_WARN_M of it;
    - the network found matches on some frame (PnP failing everywhere says the inputs may be off).
    On a PASS the two reasons move to ``notes`` (the network's answer was still not used) and
    ``verdict.confirmation`` says what agreed; otherwise, where only the independent evidence was missing,
    a third reason says which."""
    if verdict.verdict != "WARN" or not verdict.single_source or verdict.reasons != verdict.single_source:
        return False
    missing = []
    if not network_found:
        missing.append("the network found no matches on any frame")
    if getattr(refine, "objective", "edges") != "edges":
        missing.append("the answer was refined on image edges and NID together, so NID cannot confirm it")
    if check is None:
        missing.append("no LiDAR intensity check ran")
    elif check.warned or check.at_bound:
        return False  # bias_stage has said so already
    r_max, t_max = verdict.largest_sigma
    if verdict.beyond_advised_spread:
        missing.append(f"the 1-sigma with the NID check's offset is {r_max:.2f} deg, {t_max:.3f} m "
                       f"(advised < {SIGMA_ROT_WARN_DEG:g} deg, {SIGMA_TRANS_WARN_M:g} m)")
    if prior_T is not None:
        dr, dt, far = from_prior(prior_T, T_final)
        if far:
            missing.append(f"the answer is far from the prior ({dr:.1f} deg, {dt:.2f} m)")
    elif not np.isfinite(heading_err_deg):
        missing.append("the direction of travel could not be measured (no consecutive scans), so nothing "
                       "independent of the network checks the rotation's direction")
    if missing:
        verdict.reasons.append("not a PASS, though the answer fits image edges: " + "; ".join(missing))
        return False
    notes.extend(verdict.reasons)
    checked = [f"LiDAR intensity against image grey (NID): its optimum {check.rot_deg:.2f} deg, {check.trans_m:.3f} m "
               "from the answer"]
    if np.isfinite(heading_err_deg):
        checked.append(f"the direction of travel within {heading_err_deg:.1f} deg")
    if prior_T is not None:
        checked.append(f"the prior within {dr:.1f} deg, {dt:.2f} m")
    verdict.confirmation = ("the answer rests on image edges (the network's answer was not used), and evidence "
                            "independent of them agrees: " + "; ".join(checked) +
                            f"; the 1-sigma is {r_max:.2f} deg, {t_max:.3f} m")
    verdict.verdict, verdict.reasons, verdict.single_source = "PASS", [], []
    return True


def judge_edge_pull(verdict: Verdict, refine, covariance: np.ndarray) -> np.ndarray:
    """Independent evidence: image edges should agree with the fused answer, not pull it to the bound.

    A network that leans on its prior, or is wrong the same way on every frame, agrees with itself (low
    spread, PASS) and is still wrong; the edge objective does not use the network at all. Its optimum at
    or beyond the bound means the answer is off by about the bound or more (degrees, decimetres): FAIL,
    and the covariance (returned) widened by that pull, so the stated 1-sigma is at least the error the
    reason names (the bootstrap over frames alone stated 0.15 deg / 7 cm for a rear camera 1.6 deg / 1.5 m
    off once NID's disagreement no longer widened it: docs/results.md, session 22).
    """
    if refine is None or not refine.at_bound:
        return covariance
    covariance = widen_stated(verdict, covariance, refine.delta)
    dr, dt = delta_size(refine.delta)
    verdict.reasons.insert(0,
        f"image edges pull the answer to the refinement bound ({dr:.2f} deg, {dt:.3f} m): the network's answer "
        "is off by at least that much, whatever its spread over frames says; check the overlays"
    )
    verdict.verdict = "FAIL"
    return covariance


def judge_direction(verdict: Verdict, sweep, heading_err_deg: float, prior_given: bool,
                    min_inliers: int = MIN_FRAME_INLIERS, lead_sigmas: float = SWEEP_LEAD_SIGMAS) -> bool:
    """FAIL where nothing but an undecided start sweep says which way the camera faces. Returns whether it did.

    With a prior, or with the direction of travel measured (``heading_err_deg`` finite: judge_heading checks
    it), the camera's direction is checked by evidence of its own. Without either it rests on the start
    sweep alone (``sweep``, a start_sweep.SweepOutcome): the yaw hypothesis whose PnP gathered most inliers.
    Every later stage starts from it, and image edges fit a camera turned the wrong way too (its folds
    agree, its 1-sigma is small: the real KITTI frames, 157 deg off). The sweep decided nothing where its
    winner has fewer than ``min_inliers`` PnP inliers a frame (fuse.MIN_FRAME_INLIERS: fewer do not fix a
    frame's pose), or leads the best start more than one hypothesis step away by no more than
    ``lead_sigmas`` x sqrt(both counts): KITTI 37 against 36, the sample log without its consecutive scans
    81 against 68 for the camera turned around (its answer right, by luck). On a FAIL the verdict's 1-sigma
    is infinite (the caller sets the covariance so too): the spread over frames is that of one basin."""
    if prior_given or sweep is None or np.isfinite(heading_err_deg):
        return False
    why = []
    if sweep.inliers < min_inliers * sweep.frames:
        why.append(f"its best start, the {sweep.label}, gathered {sweep.inliers} PnP inliers over {sweep.frames} "
                   f"frames (fewer than {min_inliers} a frame)")
    lead, noise = sweep.inliers - sweep.runner_up, np.sqrt(sweep.inliers + sweep.runner_up)
    if sweep.runner_up_label and lead <= lead_sigmas * noise:
        why.append(f"its best start, the {sweep.label}, gathered {sweep.inliers} PnP inliers and the "
                   f"{sweep.runner_up_label}, a different direction, {sweep.runner_up}: a lead within "
                   f"{lead_sigmas:g} x the counts' noise ({noise:.0f})")
    if not why:
        return False
    verdict.reasons.insert(0, "the camera's direction is not determined: with no prior, and no direction of travel "
                              "measured from consecutive scans, only the start sweep says which way the camera "
                              "faces, and " + "; ".join(why) + ". Give --init a prior (a drawing or tape measure "
                              "within ~10 deg) or record a log whose scans follow each other; the 1-sigma is "
                              "unbounded (the camera may be turned about, whatever the frames' spread)")
    verdict.verdict, verdict.single_source = "FAIL", []
    verdict.sigma_rot_deg, verdict.sigma_trans_m = np.full(3, np.inf), np.full(3, np.inf)
    return True


def advise_longer_drive(verdict: Verdict, frames_used: int, max_frames: int) -> bool:
    """Where the answer is short of a PASS with a 1-sigma beyond the advised spread, and fewer frames went in
    than --max-frames would use, say that a longer drive is the remedy (a last reason). Returns whether it did.

    The spread over frames shrinks with their number: the 16-beam LiDAR's 16-frame drive (seed 47) FAILs with
    no prior or a 10 deg prior (2.9-3.0 deg off), and the 50-frame drive made with the same seed lands within
    0.03 deg / 1.1 cm from all three starts; two more (seeds 53, 59) within 0.12 deg / 3.3 cm (docs/results.md,
    session 18). Under MIN_FRAMES_WARN judge() already says so."""
    if (verdict.verdict == "PASS" or not verdict.beyond_advised_spread or frames_used >= max_frames
            or frames_used < MIN_FRAMES_WARN):
        return False
    verdict.reasons.append(f"only {frames_used} frames went in (up to {max_frames} are used: --max-frames): "
                           "a longer drive, with the vehicle moving past structure, pins the answer better")
    return True


STATED_SIGMA_REASON = "the stated 1-sigma"  # how judge_stated_sigma's reason begins (tools/bench_run.py counts them)


def judge_stated_sigma(verdict: Verdict, rot_fail_deg: float = SIGMA_ROT_FAIL_DEG,
                       trans_fail_m: float = SIGMA_TRANS_FAIL_M) -> bool:
    """FAIL where the 1-sigma the run states exceeds judge()'s spread limits. Returns whether it did.

    judge() and judge_prior_refinement() hold the spread over frames or folds to those limits; the bias
    check (calib.intensity_check) then widens the 1-sigma by what LiDAR intensity (NID) says against image
    edges, and by the move to their joint answer, the basin check (calib.basin_check) by another optimum
    of image edges the frames fit as well, and travel_check.apply_heading by the direction of travel, without
    judging again. A run could so state 2 deg and say WARN: held-out side cameras wrote WARNs 4.8-14.3 deg
    off that way. A 1-sigma beyond the limit where frames "disagree by degrees" means the answer is not
    determined, whichever part of the evidence made it so; the limits are judge()'s own, none set anew.
    Over the bench it failed 10 WARNs, 8 of them
    0.07-14.3 deg / 3.8-68 cm off, and the real KITTI log's from the 1 deg prior (0.16 deg / 2.9 cm, stated
    1.5 deg / 15 cm): docs/results.md, session 15."""
    r_max, t_max = verdict.largest_sigma
    if verdict.verdict == "FAIL" or (r_max <= rot_fail_deg and t_max <= trans_fail_m):
        return False
    verdict.reasons.insert(0, f"{STATED_SIGMA_REASON}, {r_max:.2f} deg / {t_max:.3f} m with the disagreements of "
                              "image edges, LiDAR intensity and the direction of travel counted, exceeds the limits "
                              f"of {rot_fail_deg:g} deg / {trans_fail_m:g} m: the answer is not determined; compare "
                              "the overlays in run.rrd, and give a closer --init prior or a drive with more "
                              "structure in view")
    verdict.verdict, verdict.single_source = "FAIL", []
    return True
