"""Stage 5's bias check: does a second, independent objective put the optimum where image edges do?

The jittered folds' spread (the stated 1-sigma) measures how well the frames pin the edge objective's
optimum, not whether that optimum is the truth. Where it is not, the spread says nothing: on the shipped
sample log (textured facades and road under a 32-beam LiDAR's sparse upper beams; docs/results.md,
session 5) the edge optimum sits 1 deg / 25 cm from the truth with folds agreeing to 0.34 deg / 8 cm,
a 3-sigma miss stated as a WARN with a confident 1-sigma.

NID between LiDAR intensity and image grey uses none of the edge objective's inputs (no depth edges, no
Canny edges), so its bias, where it has one, is a different one. Started at the final answer and bounded
like the refinement, its optimum's distance from the answer is a lower bound on the error of one of the
two. That disagreement is added to the covariance as a possible bias (its outer product: the 1-sigma
along it is at least the disagreement) and, beyond the spread a user is advised to accept, named in the
verdict. Then neither objective is trusted alone: where the answer is an accepted edge refinement it
becomes the joint optimum of edges + JOINT_NID_WEIGHT * NID (``joint_answer``), and the move to it is
counted in the covariance too, since the edge answer may be the right one: NID is weaker evidence on real
LiDARs, whose intensity follows the 905 nm reflectance far more loosely than the image's grey (on the
four real KITTI frames NID alone drifts 1.6 deg from the truth where edges stay within 0.07 deg). The move
is not counted where nothing holds out for the edge answer: NID agrees at the joint answer and the frames'
image edges do not prefer the edge answer by BASIN_LEAD_SIGMAS (``edges_lead``). And NID's optimum is no pose
the truth may be where the direction of travel rules it out and not the answer (travel_check.heading_refutes):
then neither the joint answer nor the widening follows (NID runs to its bound on some scenes, consistently over
their frames, from answers a few hundredths of a degree off).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from calib import basin_check
from calib.basin_check import BASIN_LEAD_SIGMAS
from calib.geometry.se3 import delta_size, deviation, perturb
from calib.quality import SIGMA_ROT_WARN_DEG, SIGMA_TRANS_WARN_M, Verdict, sigmas, widen
from calib.travel_check import heading_refutes

if TYPE_CHECKING:
    from calib.pipeline import RunConfig

CHECK_POINTS = 10000  # intensity samples over all frames: from the truth of the 77-frame, oblique and sample
# drives NID moved 0.03-0.04 deg / 0.1-0.5 cm with 10000 as with 20000 (the refinement's NID setting), in a third
# of the time (0.4-0.55 s against 1.4-1.7 s); 6000 moved 1.6 cm on the 77-frame drive
JOINT_NID_WEIGHT = 4.0  # the joint objective edges + w * NID where the two disagree. Sample log, from its edge
# answer (1.02 deg / 24.8 cm; 4 restarts, best joint score), seeds 0 and 1: w 2 -> 0.60 / 0.40 deg, 9.4 / 8.1 cm;
# w 3 -> 0.27 deg / 8.2 cm, and once at the bound (edges kept); w 4 -> 0.42 / 0.45 deg, 7.6 / 9.8 cm. Cached
# frames of the real KITTI four from their edge answer (0.066 deg / 5.4 cm): w 4 -> 0.059 deg / 5.0 cm
JOINT_RESTARTS = 2  # the joint objective is ragged: from single starts 0.13-0.85 deg on the sample log. With 3, 4
# and 5 restarts its no-prior answer was the same (0.42 deg, seed 0); from the 1 deg prior 3 gave 0.36 deg / 7.6 cm,
# 4 gave 0.16 deg / 1.7 cm (5 found a better-scoring optimum at the bound: hence only those inside it count). With
# the edge maps relative to their local mean (session 8), 2 gave 4's answers on the 13 runs of 5 drives where it
# runs (one 0.01 deg nearer), 3.5 s sooner on the sample log; 1 left seed 11 (HDL-64E) 0.20 deg / 5.3 cm off, not 0.16 / 3.9
JOINT_JITTER = (0.3, 0.05)  # deg, m: the restarts' distance from the edge answer
MIN_POINTS = 500  # intensity samples over all frames below this make no histogram worth trusting
MIN_INTENSITY_LEVELS = 8  # a LiDAR that writes one constant (or a few codes) has no intensity to compare


@dataclass
class IntensityCheck:
    """NID's optimum started at the answer: delta (6,) perturb() tangent [w rad, v m] from the answer."""

    delta: np.ndarray
    rot_deg: float
    trans_m: float
    at_bound: bool
    points: int
    warned: bool = False  # the disagreement is beyond the advised spread (a verdict reason; run.rrd shows it)
    refuted: str = ""  # why the direction of travel rules NID's optimum out (travel_check.heading_refutes), or ""

    def describe(self, of: str = "the answer") -> str:
        """One line for reasons and notes; ``of``: what the check ran from."""
        where = " (at the bound: further apart still)" if self.at_bound else ""
        return (f"LiDAR intensity against image grey (NID) puts the optimum {self.rot_deg:.2f} deg, "
                f"{self.trans_m:.3f} m from {of}{where}")


def intensity_check(frames: list, T_final: np.ndarray, config: RunConfig, notes: list[str]) -> IntensityCheck | None:
    """NID refined from T_final over ``frames`` (prepare_frames' Scene or its inputs) within the refinement
    bounds; None (noted) where the frames carry no usable intensity."""
    from calib.refine import Refinement, prepare_frames, solve_all

    if not config.intensity_check:
        return None
    scene = prepare_frames(frames)
    if not has_intensity(scene):
        notes.append("no bias check against LiDAR intensity: the scans carry no intensity values")
        return None
    run = Refinement(scene, T_final, max_rot_deg=config.refine_max_rot_deg, max_trans_m=config.refine_max_trans_m,
                     objective="nid", seed=config.seed, nid_points=CHECK_POINTS)
    points = sum(len(g.nid_xyz) for g in run.groups)
    if points < MIN_POINTS:
        notes.append(f"no bias check against LiDAR intensity: only {points} points with intensity in view")
        return None
    (d,) = solve_all(run.optimum_jobs()[:1], config.workers)
    rot_deg, trans_m = delta_size(d)
    return IntensityCheck(np.asarray(d, dtype=np.float64), rot_deg, trans_m, _at_bound(rot_deg, trans_m, config),
                          int(points))


def has_intensity(scene: list) -> bool:
    """Some frame of ``scene`` (prepare_frames' SceneFrames) carries LiDAR intensity with at least
    MIN_INTENSITY_LEVELS distinct values: NID has something to compare."""
    levels = [np.unique(f.intensity).size for f in scene if f.intensity is not None]
    return bool(levels) and max(levels) >= MIN_INTENSITY_LEVELS


def _at_bound(rot_deg: float, trans_m: float, config: RunConfig) -> bool:
    """A move this close to the refinement's bounds says the minimum lies at or beyond them (refine.at_bound)."""
    from calib.refine import at_bound

    return at_bound(rot_deg, trans_m, config.refine_max_rot_deg, config.refine_max_trans_m)


@dataclass
class JointAnswer:
    """joint_answer's optimum, and where asked, its own jittered folds' optima (k, 6) as perturb() tangents
    at the edge answer (their jackknife is the joint answer's spread over frames)."""

    T: np.ndarray
    fold_deltas: np.ndarray | None = None


def joint_answer(frames: list, T_edges: np.ndarray, config: RunConfig, notes: list[str], folds: bool = False
                 ) -> JointAnswer | None:
    """Where edges and NID disagree: the optimum of edges + JOINT_NID_WEIGHT * NID from the edge answer and
    JOINT_RESTARTS starts around it, the best joint score over all frames among the optima inside 0.9 of
    the refinement's bounds (one at a bound only says the minimum lies beyond it), or None (noted) where
    every one is at a bound. Neither objective is trusted alone then; on synthetic drives (whose
    intensity follows albedo) the joint optimum sits nearer the truth where edges alone are biased.
    folds: also solve the joint objective's folds, each started fold_jitter_deg / fold_jitter_m off the edge
    answer as the joint answer itself is (so they run in one batch with it: on the sample log they add
    ~1 s, about half what they cost solved after it from around the joint optimum), and the answer can be
    judged on its own spread."""
    from calib.refine import Refinement, prepare_frames, solve_grouped

    run = Refinement(prepare_frames(frames), T_edges, max_rot_deg=config.refine_max_rot_deg,
                     max_trans_m=config.refine_max_trans_m, objective="edges+nid", seed=config.seed,
                     restarts=JOINT_RESTARTS, restart_jitter=JOINT_JITTER, nid_weight=JOINT_NID_WEIGHT,
                     fold_jitter=(config.fold_jitter_deg, config.fold_jitter_m))  # used by folds_around only
    jobs = run.optimum_jobs()
    fold_jobs = run.folds_around(T_edges) if folds else []
    found, fold_found = solve_grouped([jobs, fold_jobs], config.workers)
    inside = [T for T in (perturb(T_s, d) for T_s, d in zip([run.T_init, *run.starts], found))
              if not _at_bound(*deviation(T_edges, T), config)]
    best = min(inside, key=run.score, default=None)
    if best is None:
        notes.append("the joint optimum of image edges and NID ran to the refinement's bounds from every start: "
                     "kept the edge answer")
        return None
    return JointAnswer(best, run.jittered_fold_deltas(fold_found) if fold_jobs else None)


def disagrees(check: IntensityCheck | None) -> bool:
    """NID's optimum lies beyond the spread a user is advised to accept (0.3 deg / 5 cm) from the answer."""
    return check is not None and (check.rot_deg > SIGMA_ROT_WARN_DEG or check.trans_m > SIGMA_TRANS_WARN_M)


def bias_stage(scene, refine, T_final: np.ndarray, covariance: np.ndarray, verdict: Verdict, config: RunConfig,
               notes: list[str], rejudge: Callable[[np.ndarray, str], Verdict] | None = None, heading: list = ()
               ) -> tuple[np.ndarray, np.ndarray, Verdict, IntensityCheck | None, bool]:
    """Stage 5's bias check on the judged answer: (T_final, covariance, verdict, check, joint).

    NID is refined from the answer; where it disagrees and the answer is an accepted edge refinement (not a
    start kept as it was), the answer becomes the joint optimum and the move to it is counted in the
    covariance (the edge answer may be the right one; not where NID agrees at the joint answer and the
    frames' edges do not prefer the edge answer: edges_lead), then the check runs again from there. The
    remaining disagreement widens the covariance and sets the verdict's 1-sigma (apply_check). Where NID's
    optimum lies at or beyond the bounds and the joint objective ran to them from every start, the two
    have no common optimum within reach: FAIL (the one case where this check fails a run).

    rejudge(covariance, what): the verdict again from a covariance of refinement folds (a second start's
    answer, judged on its folds' spread; None where the covariance is the network's bootstrap). With it, a
    joint answer is judged on its own folds (plus the move), not on the edge folds of the answer it replaced.

    heading: motion_heading.HeadingPair list. Where the direction of travel rules NID's optimum out and not
    the answer (travel_check.heading_refutes; the check's ``refuted``), NID's disagreement is no pose the
    truth may be: no joint answer is made and the covariance is not widened by it, but it stays a WARN
    reason."""
    from calib.geometry.se3 import delta_between
    from calib.quality import jackknife_covariance

    check = intensity_check(scene, T_final, config, notes) if config.refine and scene else None
    if disagrees(check):
        check.refuted = heading_refutes(T_final, perturb(T_final, check.delta), heading)
    edge_answer = refine is not None and refine.accepted
    tried = config.joint_refine and edge_answer and disagrees(check) and not check.refuted
    joint = joint_answer(scene, T_final, config, notes, folds=rejudge is not None) if tried else None
    if joint is not None:
        move = delta_between(T_final, joint.T)
        dr, dt = delta_size(move)
        T_edges, T_final, at_edges = T_final, joint.T, check
        check = intensity_check(scene, T_final, config, notes)  # what disagreement remains
        lead = edges_lead(scene, T_edges, T_final, config) if joint.fold_deltas is not None and check is not None \
            and not disagrees(check) else float("nan")
        counted = not lead < BASIN_LEAD_SIGMAS  # (nan: counted)
        if joint.fold_deltas is not None:
            covariance = widen(jackknife_covariance(joint.fold_deltas), move if counted else None)
            verdict = rejudge(covariance, "joint refinement folds" + (" (and the move to them)" if counted else ""))
        else:
            covariance = widen(covariance, move)
        verdict.reasons.append(f"{at_edges.describe('the edge answer')}: the answer is the joint optimum of both "
                               f"(edges + {JOINT_NID_WEIGHT:g} x NID), {dr:.2f} deg, {dt:.3f} m from the edge answer; "
                               + ("the 1-sigma includes that move" if counted else
                                  f"{_edges_say(lead)} and NID agrees with the joint answer, so the 1-sigma is the "
                                  "joint folds' spread"))
        verdict.verdict = "WARN" if verdict.verdict == "PASS" else verdict.verdict
    covariance = widen(covariance, None if check is None or check.refuted else check.delta)
    apply_check(verdict, covariance, check, notes)
    if tried and joint is None and check.at_bound:  # no compromise inside the bounds either
        verdict.reasons.insert(0, "image edges and LiDAR intensity cannot be reconciled within the refinement's "
                                  f"bounds: NID's optimum lies at or beyond them ({check.rot_deg:.2f} deg, "
                                  f"{check.trans_m:.3f} m) and their joint optimum ran to the bounds from every "
                                  "start, so the answer is not determined; compare the two overlays in run.rrd")
        verdict.verdict = "FAIL"
    return T_final, covariance, verdict, check, joint is not None


def edges_lead(scene, T_edges: np.ndarray, T_joint: np.ndarray, config: RunConfig) -> float:
    """How many standard errors the frames' image edges prefer the edge answer over the joint answer
    (basin_check.edges_lead, the basin check's comparison; nan with fewer than 3 frames to compare).

    The move to the joint answer is counted in the 1-sigma because the edge answer may be the right one.
    Where the frames' edges barely prefer it (less than BASIN_LEAD_SIGMAS, the basin check's convention) and
    NID, started again from the joint answer, agrees with it, neither objective holds anything against the
    joint answer, and the move says nothing of its error: over the bench the 6 joint answers so judged were
    0.01-0.10 deg / 0.3-2.4 cm from the truth with moves of 0.19-2.6 deg / 6.6-17 cm counted (two FAILs and
    four WARNs stating 0.24-2.6 deg / 11-19 cm; the wrong joint answers all had NID disagreeing at them:
    docs/results.md, session 19)."""
    lead, m = basin_check.edges_lead(scene, T_edges, T_joint, config)
    return lead if m >= 3 else float("nan")


def _edges_say(lead: float) -> str:
    """edges_lead's verdict in words, where it is short of BASIN_LEAD_SIGMAS."""
    if lead < 0:
        return f"the frames' image edges prefer it to the edge answer ({-lead:.1f} standard errors)"
    return (f"the frames' image edges prefer the edge answer by only {lead:.1f} standard errors "
            f"({BASIN_LEAD_SIGMAS:g} needed)")


def apply_check(verdict: Verdict, covariance: np.ndarray, check: IntensityCheck | None, notes: list[str]) -> None:
    """The verdict's 1-sigma from the widened ``covariance``; a WARN reason when the two objectives
    disagree beyond the advised spread (0.3 deg / 5 cm), a note when they agree. Never FAIL here:
    which of the two is off cannot be told from one check (bias_stage fails a run only where no joint
    optimum exists within the bounds either; run_camera then holds the widened 1-sigma to judge()'s
    spread limits, quality.judge_stated_sigma)."""
    if check is None:
        return
    verdict.sigma_rot_deg, verdict.sigma_trans_m = sigmas(covariance)
    if disagrees(check):
        check.warned = True
        verdict.reasons.append(f"{check.describe()}: " + (
            f"but {check.refuted}, so the 1-sigma does not include it; compare the two overlays in run.rrd"
            if check.refuted else "an error of that size is possible whatever the spread says, and the 1-sigma "
            "includes it; compare the two overlays in run.rrd"))
        if verdict.verdict == "PASS":
            verdict.verdict = "WARN"
    else:
        notes.append(f"bias check: {check.describe()}")


__all__ = ["IntensityCheck", "JointAnswer", "intensity_check", "has_intensity", "disagrees", "joint_answer", "widen", "edges_lead",
           "apply_check", "bias_stage"]
