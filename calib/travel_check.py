"""Stage 5's travel check: the answer's rotation against the direction of travel both sensors see.

calib.geometry.motion_heading measures, on consecutive frame pairs, where the LiDAR moved (scan
registration) and where the camera went (the essential matrix of its two images). A rigid mount maps one
onto the other, so an answer's rotation predicts where the camera went; this module judges it by that:
a FAIL beyond HEADING_FAIL_DEG (judge_heading), the 1-sigma widened by a turn beyond what the pairs' own
scatter allows (apply_heading), and another objective's optimum ruled out as a pose the truth may be
(heading_refutes, asked by calib.intensity_check of NID's). The pairs pin two of the rotation's three
degrees of freedom: a turn about the direction of travel is not seen. Where the rig turns, its turns pin
that one too (calib.geometry.hand_eye): rig_rotation gives that rotation as a start for stage 4, and
note_rig_rotation says how far the answer ended from it.
"""

from __future__ import annotations

import numpy as np

from calib.geometry.hand_eye import MAX_SIGMA_DEG, MotionRotation, motion_rotation, turning_pair
from calib.geometry.metrics import rotation_error_deg
from calib.geometry.motion_heading import heading_correction, heading_error_deg
from calib.quality import Verdict, widen_stated

HEADING_FAIL_DEG = 15.0  # the answer's rotation sends the camera this far from where its images say it went
# (calib/geometry/motion_heading.py): at the truth of synthetic drives 0.8-1.9 deg with a 1242 px camera, but
# 0.5-6 deg per pair (median 5) with the test rig's 320 x 240 one (1 px = 0.36 deg); facing back: 180
HEADING_WARN_DEG = 5.0  # the pairs' mean turn of the answer's rotation (motion_heading.heading_correction) beyond
# this, and beyond HEADING_SIGMAS standard errors of the pairs' scatter, widens the 1-sigma by it. At the truth of
# the 37 synthetic bench logs (4 pairs each; tools/bench_heading.py) the mean turn is 0.03-2.42 deg (median 0.85),
# of the test rig's 320 x 240 camera 0.3-3.9 deg (seeds 1-3); per pair up to 5.4 deg (docs/results.md, session 22)
HEADING_SIGMAS = 3.0  # ... and the scatter alone does not decide it: with 4 pairs 4 of those 37 truths lie 4.2-7.1
# standard errors out, all within 2.42 deg
HEADING_REFUTE_DEG = 2.5  # a pose whose mean turn exceeds this and HEADING_SIGMAS standard errors is not the truth
# (beyond the 2.42 deg of any of those 37 truths, 2.17 deg with 8 pairs; NID's optimum, within 3 deg of the
# answer, turns little beyond that): heading_refutes


def judge_heading(verdict: Verdict, T_cam_lidar: np.ndarray, pairs: list, notes: list[str],
                  fail_deg: float = HEADING_FAIL_DEG) -> float:
    """Check the answer's rotation against the direction of travel (motion_heading.HeadingPair list): a note,
    and a FAIL reason beyond ``fail_deg``. Returns the error in degrees (nan without pairs)."""
    err = heading_error_deg(T_cam_lidar, pairs)
    if not np.isfinite(err):
        return err
    notes.append(f"direction of travel: the answer sends the camera {err:.1f} deg from where its images say it "
                 f"went (median of {len(pairs)} frame pairs; independent of the network and of image edges)")
    if err > fail_deg:
        verdict.reasons.insert(0, f"the answer's rotation contradicts the drive: it sends the camera {err:.0f} deg "
                                  f"from the direction of travel its images show (limit {fail_deg:g}); the "
                                  "rotation is wrong, whatever the other checks say")
        verdict.verdict = "FAIL"
    return err


def mean_turn_deg(T_cam_lidar: np.ndarray, pairs: list) -> tuple[np.ndarray, float, float]:
    """(w rad, |w| deg, its standard error deg): motion_heading.heading_correction with the turn's size and
    scatter in degrees, as the thresholds below are stated (se nan with fewer than 2 pairs)."""
    w, se = heading_correction(T_cam_lidar, pairs)
    return w, float(np.degrees(np.linalg.norm(w))), float(np.degrees(se))


def apply_heading(verdict: Verdict, covariance: np.ndarray, T_cam_lidar: np.ndarray, pairs: list,
                  warn_deg: float = HEADING_WARN_DEG, n_sigmas: float = HEADING_SIGMAS) -> np.ndarray:
    """The covariance widened by the turn the direction of travel asks of the answer's rotation
    (motion_heading.heading_correction, + w w^T), where that turn exceeds ``warn_deg`` and ``n_sigmas``
    standard errors of the pairs' scatter; the verdict's 1-sigma from it and a WARN reason (PASS becomes
    WARN). Unchanged otherwise.

    judge_heading FAILs only beyond HEADING_FAIL_DEG, a limit set for the test rig's 320 x 240 camera (~5 deg
    at the truth, median over pairs); below it a wrong rotation went out as a WARN with a small 1-sigma: a
    side camera 16 deg off, whose direction of travel read 13.2 deg, stated 0.84 deg (docs/results.md,
    session 21). Widened, its stated 1-sigma is the disagreement, and judge_stated_sigma holds it to the
    spread limits."""
    w, turn, se = mean_turn_deg(T_cam_lidar, pairs)
    if not (turn > warn_deg and turn > n_sigmas * se):  # (se nan: fewer than 2 pairs, not judged)
        return covariance
    covariance = widen_stated(verdict, covariance, np.concatenate([w, np.zeros(3)]))
    ses = turn / max(se, 1e-9)
    verdict.reasons.append(f"the direction of travel turns the answer's rotation {turn:.1f} deg (mean of {len(pairs)} "
                           f"frame pairs, {ses:.1f} x their standard error; {warn_deg:g} deg allowed): an error of "
                           "that size is possible whatever the spread says, and the 1-sigma includes it; compare "
                           "the overlays in run.rrd")
    if verdict.verdict == "PASS":
        verdict.verdict = "WARN"
    return covariance


def heading_refutes(T_answer: np.ndarray, T_other: np.ndarray, pairs: list, floor_deg: float = HEADING_REFUTE_DEG,
                    n_sigmas: float = HEADING_SIGMAS) -> str:
    """Why the direction of travel rules ``T_other`` out as the truth and not ``T_answer``, or "" where it
    does not: T_other's mean turn (motion_heading.heading_correction) exceeds ``floor_deg`` and ``n_sigmas``
    standard errors, T_answer's does not, and T_other's exceeds T_answer's by ``n_sigmas`` standard errors.

    Another objective's optimum (stage 5's NID check) widens the 1-sigma as a pose the truth may be; where
    the drive itself rules that pose out, it is no such pose. On the rear cameras of seed 61 (VLP-32C) NID
    runs to its bound, 3 deg / 15 cm from answers 0.04-0.09 deg / 0.4-2.4 cm off, preferred there by 14-15
    of 16 frames, and their runs FAILed on its offset; the direction of travel turns that optimum 2.8-3.4
    deg (4-11 standard errors) and the answers 0.2-0.6 deg (docs/results.md, session 22)."""
    if len(pairs) < 2:
        return ""
    (_, other, se), (_, answer, _) = mean_turn_deg(T_other, pairs), mean_turn_deg(T_answer, pairs)

    def ruled_out(turn: float) -> bool:
        return turn > floor_deg and turn > n_sigmas * se

    if not (ruled_out(other) and not ruled_out(answer) and other - answer > n_sigmas * se):
        return ""
    return (f"the direction of travel turns it {other:.1f} deg ({other / max(se, 1e-9):.1f} x the standard error of "
            f"{len(pairs)} frame pairs; the answer {answer:.1f} deg): the drive rules it out")


def rig_rotation(pairs: list, enabled: bool, notes: list[str]) -> MotionRotation | None:
    """The camera's rotation from the rig's turns and directions of travel (hand_eye.motion_rotation over the
    HeadingPair ``pairs``), noted, or None where they do not pin it (a drive that does not turn) or not ``enabled``."""
    motion = motion_rotation(pairs) if enabled else None
    if motion is not None:
        notes.append(f"the rig's turns give the camera's rotation without the network or a prior: {motion.describe()}")
    elif enabled and (turned := sum(turning_pair(p) for p in pairs)):
        notes.append(f"the rig turned on {turned} of the frame pairs, but their turns, as the two sensors see them, do "
                     f"not pin the camera's rotation to {MAX_SIGMA_DEG:g} deg (1-sigma): no start from them")
    return motion


def note_rig_rotation(motion: MotionRotation | None, T_cam_lidar: np.ndarray, notes: list[str]) -> None:
    """Where rig_rotation gave one: how far the answer's rotation is from it, in its own 1-sigma."""
    if motion is not None:
        err = rotation_error_deg(motion.R, np.asarray(T_cam_lidar)[:3, :3])
        notes.append(f"the rig's turns: the answer's rotation is {err:.2f} deg from theirs ({err / motion.sigma_deg:.1f} "
                     "of their 1-sigma)")


__all__ = ["rig_rotation", "note_rig_rotation", "HEADING_FAIL_DEG", "HEADING_REFUTE_DEG", "HEADING_SIGMAS", "HEADING_WARN_DEG", "apply_heading",
           "heading_refutes", "judge_heading", "mean_turn_deg"]
