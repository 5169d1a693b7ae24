"""Stage 4's starts: the network's fused answer, and the second starts refined beside it.

With today's network (docs/network.md: not calibration-grade) the fused answer's translation can be
metres off while its rotation is within a degree or two, and a user's prior can be better or far worse
than either. refine_stage refines the fused answer and each second start that lies outside its reach,
and keeps whichever fits image edges best (docs/pipeline.md, stage 4).
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from calib.errors import GeometryError, PipelineError
from calib.frame_workers import run_tasks
from calib.fuse import FusionResult
from calib.geometry.metrics import rotation_error_deg
from calib.geometry.motion_heading import turn_to_heading
from calib.geometry.se3 import delta_size, deviation, make_T, perturb
from calib.quality import MAX_LEVER_ARM_M, lever_arm_m, plausible_mount

if TYPE_CHECKING:
    from calib.pipeline import RunConfig


# What each refinement start is, for notes, the report and calibration.yaml.
START_LABELS = {
    "fused": "the fused answer",
    "prior": "the --init prior",
    "colocated": "the network's rotation with the camera at the LiDAR's origin",
    "colocated_median": "the median of the frames' rotations with the camera at the LiDAR's origin",
    "colocated_heading": "the network's rotation turned to the direction of travel, with the camera at the LiDAR's origin",
    "colocated_median_heading": "the median of the frames' rotations turned to the direction of travel, with the "
                                "camera at the LiDAR's origin",
    "prior_translation": "the network's rotation with the --init prior's translation",
    "prior_translation_median": "the median of the frames' rotations with the --init prior's translation",
    "prior_heading": "the --init prior's rotation turned to the direction of travel, with its translation",
    "colocated_motion": "the rotation the rig's turns give (hand-eye), with the camera at the LiDAR's origin",
    "prior_motion": "the rotation the rig's turns give (hand-eye), with the --init prior's translation",
}
START_NAMES = {"fused": "fused answer", "prior": "prior", "colocated": "co-located start",
               "colocated_median": "co-located median start", "colocated_heading": "co-located heading start",
               "colocated_median_heading": "co-located median heading start",
               "prior_translation": "prior-translation start", "prior_translation_median": "prior-translation median start",
               "prior_heading": "prior heading start", "colocated_motion": "co-located motion start",
               "prior_motion": "prior-translation motion start"}  # short, for notes and plot legends
HEADING_MADE_STARTS = frozenset({"prior_heading", "colocated_motion", "prior_motion"})  # made from the
# directions of travel the heading check holds the answer to (_with_rivals)
NETWORK_FREE_STARTS = frozenset({"prior", "prior_heading", "colocated_motion", "prior_motion"})  # none of the
# network's rotation in them (calibration.yaml's method.stages: "network (not used)")


MEDIAN_START_MIN_DEG = 0.25  # the median rotation is a start of its own when this far from the fused one: the
# consensus often holds one frame (its rotation 1-2.5 deg off on synthetic drives), the median of all
# frames' rotations is often nearer (seed 3: 0.54 against 1.72 deg, from which alone the run FAILed)


def refine_stage(frames: list, fusion: FusionResult | None, prior_T: np.ndarray | None, config: RunConfig,
                 notes: list[str], heading: list = (), no_pose: str = "", motion=None) -> tuple:
    """Stage 4: (RefineResult or None, T_final, start (a key of START_LABELS), why the network lost or "").
    ``no_pose``: where ``fusion`` is None, why no frame gave a pose (default: PnP failed on every frame).
    ``motion``: the rotation the rig's turns give (hand_eye.MotionRotation), or None.

    The network's fused answer is refined first. Second starts (second_starts) are refined too when they
    lie outside that refinement's bounds (or there is no fused answer): with a --init prior, the prior, the
    fused rotation with the prior's translation (when beyond the refinement's reach of the prior's rotation)
    and the prior turned to the direction of travel (when that turn is); with no prior, the fused rotation
    with the camera at the LiDAR's origin, since the network's translation is its weakest output while most
    rigs mount the two within a few decimetres (and the median of all frames' rotations the same way, where
    it differs). The rotation starts are bounded by colocated_max_trans_m and restarted. A second start is eligible
    when its refinement was kept inside its bounds (the prior also when not: its unrefined self, a FAIL);
    the best eligible one by edge score over all frames wins if it beats the network's answer, and
    judge_prior_refinement then gives WARN at best (quality.confirm_second_start lifts it to PASS where
    evidence independent of image edges agrees).
    """
    from calib.intensity_check import JOINT_NID_WEIGHT
    from calib.refine import edge_score, prepare_frames, solve_grouped

    if not config.refine:
        return None, fusion.T_cam_lidar, "fused", ""
    frames = prepare_frames(frames)  # depth edges and edge maps once, for every start and score below
    fused = None
    if fusion is not None and not plausible_mount(fusion.T_cam_lidar):  # no 0.2 m box makes it plausible
        notes.append(f"the fused answer was not refined: it puts the camera {lever_arm_m(fusion.T_cam_lidar):.1f} m "
                     f"from the LiDAR (no rig is wider than {MAX_LEVER_ARM_M:g} m)")
    elif fusion is not None:
        fused = _refinement(frames, fusion.T_cam_lidar, config, notes, START_LABELS["fused"])
    alts = second_starts(fusion, prior_T, heading, config, motion)
    for kind, T_alt, *_ in alts:
        if kind == "prior_heading":
            turn, reach = deviation(prior_T, T_alt)[0], config.refine_max_rot_deg
            notes.append(f"the direction of travel turns the --init prior {turn:.1f} deg (beyond the refinement's "
                         f"{reach:g} deg reach): also refined from the prior turned there")
    runs = [(kind, T_alt, _refinement(frames, T_alt, config, notes, START_LABELS[kind], max_trans,
                                      second_start=True, restarts=restarts))
            for kind, T_alt, max_trans, restarts in alts]
    # Every start's all-frames optimum in one batch; then the held-out folds of only the starts the choice
    # below depends on (each start's answers are what refine_extrinsic would give).
    pending = [r for r in [fused] + [r for _, _, r in runs] if r is not None]
    found = solve_grouped([r.optimum_jobs() for r in pending], config.workers)
    validated: dict[int, object] = {}
    scores: dict[bytes, float] = _set_optima(pending, found, config.workers)

    # edge_score over all frames, each pose once; inf for an implausible lever arm (seen from far away the
    # scan shrinks into a patch of texture, which can score better than a rough prior: quality.py)
    def score(T: np.ndarray) -> float:
        key = _pose_key(T)
        if key not in scores:
            scores[key] = edge_score(frames, T) if plausible_mount(T) else np.inf
        return scores[key]

    def prefetch(poses: list[np.ndarray]) -> None:  # score's answers for several poses at once, in parallel
        todo = {_pose_key(T): T for T in poses if plausible_mount(T) and _pose_key(T) not in scores}
        scores.update(zip(todo, run_tasks([partial(edge_score, frames, T) for T in todo.values()], config.workers)))

    for r in pending:  # a start's own points are edge_score's at that pose (same culling, same subset)
        scores[_pose_key(r.T_init)] = r.score(r.T_init) if plausible_mount(r.T_init) else np.inf

    def validate(*rs) -> None:
        todo = [r for r in rs if r is not None and id(r) not in validated]
        for r, found in zip(todo, solve_grouped([r.fold_jobs() for r in todo], config.workers)):
            validated[id(r)] = r.result(found)

    if fused is not None and runs:  # an alternative that beats even the network's refined optimum wins
        prefetch([fusion.T_cam_lidar, fused.T_all, *[r.T_all for _, _, r in runs if r is not None]])
        s_fusion = score(fusion.T_cam_lidar)  # if it is usable, whatever the network's held-out check
        s_fused = score(fused.T_all)
        s_opt, kind, T_alt, run = min(((score(r.T_all), k, T, r) for k, T, r in runs if r is not None),
                                      key=lambda e: e[0], default=(np.inf, None, None, None))
        if s_opt < min(s_fusion, s_fused) and not run.optimum_at_bound:  # (one at its bounds is never taken here)
            validate(run)
            alt = validated[id(run)]
            if alt.accepted and not alt.at_bound:
                return (_with_rivals(alt, kind, [fused] + [r for _, _, r in runs if r is not run]), alt.T_cam_lidar,
                        kind, _why_lost(kind, T_alt, alt, fusion, prior_T, min(s_fusion, s_fused), s_opt,
                                        "refined " + START_NAMES[kind]))
    # The prior where edges alone ran to its bounds: solved again on edges + NID now, so that its edge folds
    # (only a FAIL's covariance then) are solved only where that answer is not kept either.
    prior_run = next((r for kind, _, r in runs if kind == "prior"), None)
    retry = _joint_retry(frames, prior_T, config, notes) if prior_run is not None and prior_run.optimum_at_bound else None
    retry_kept = retry is not None and retry.accepted and not retry.at_bound
    validate(fused, *[r for _, _, r in runs if not (retry_kept and r is prior_run)])
    refine = validated[id(fused)] if fused is not None else None
    T_net = None if fusion is None else (refine.T_cam_lidar if refine is not None and refine.accepted
                                         else fusion.T_cam_lidar)
    refined = [(kind, T_alt, retry if retry_kept and r is prior_run else None if r is None else validated[id(r)])
               for kind, T_alt, r in runs]
    if retry is not None:
        edges_alone = ("ran to its bounds ({:.2f} deg, {:.3f} m)".format(*delta_size(prior_run.d_all)) if retry_kept else
                       validated[id(prior_run)].reason.removesuffix("; kept the start"))
        notes.append(f"refinement from {START_LABELS['prior']} on image edges alone {edges_alone}; solved again on "
                     f"image edges and NID together (edges + {JOINT_NID_WEIGHT:g} x NID): " +
                     (f"kept ({retry.reason})" if retry_kept else f"not kept either ({retry.reason}); kept the start"))
    usable = {kind: alt is not None and alt.accepted and not alt.at_bound for kind, _, alt in refined}
    if fusion is None:  # no frame gave a pose: only the prior is there
        kind, _, alt = refined[0]
        no_pose = no_pose or f"PnP failed on {every_frame(len(frames))}"
        if not usable[kind]:
            raise PipelineError(
                f"{no_pose}, and edge refinement from the --init prior did not converge "
                f"({alt.reason if alt else 'no depth edges in view'}); check the camera topic, the intrinsics "
                "and the prior")
        return alt, alt.T_cam_lidar, "prior", no_pose
    s_net = score(T_net) if refined else 1.0
    eligible = []
    for kind, T_alt, alt in refined:
        if alt is None:
            continue
        what = ("refined " if alt.accepted else "") + START_NAMES[kind]
        s_alt = score(alt.T_cam_lidar)
        if usable[kind] or kind == "prior":
            eligible.append((not usable[kind], s_alt, kind, T_alt, alt, what))
        else:
            notes.append(f"the {what} was not used (refinement from {START_LABELS[kind]}: {alt.reason})")
    if not eligible:
        return refine, T_net, "fused", ""
    _, s_alt, kind, T_alt, alt, what = min(eligible, key=lambda e: e[:2])  # usable first, then by score
    if s_alt < s_net:
        return (_with_rivals(alt, kind, [fused] + [r for k, _, r in runs if k != kind]), alt.T_cam_lidar, kind,
                _why_lost(kind, T_alt, alt, fusion, prior_T, s_net, s_alt, what))
    notes.append(f"the {what} scored {s_alt:.4f} on image edges, the network's answer {s_net:.4f}: kept the "
                 "network's" + ("" if usable[kind] else f" (refinement from {START_LABELS[kind]}: {alt.reason})"))
    return refine, T_net, "fused", ""


def second_starts(fusion: FusionResult | None, prior_T: np.ndarray | None, heading: list, config: RunConfig,
                  motion=None) -> list[tuple[str, np.ndarray, float, int]]:
    """The starts refined beside the fused answer, outside its box: [(kind (a key of START_LABELS), T_start,
    translation bound, restarts)]. With a prior: the prior; the network's rotations (fused, and the frames'
    median where it differs) with the prior's translation where they lie beyond the refinement's reach of the
    prior's rotation; and the prior's rotation turned to the direction of travel (``heading``: its pairs),
    with its translation, where that turn is beyond the same reach (a rough prior: the turn fixes the two
    degrees of freedom the direction pins). With none: the network's rotations with the camera at the LiDAR's
    origin (and each turned to the direction of travel: with heading_starts_beyond_reach where that turn is
    beyond the same reach, with heading_starts every one; both off by default). And the rotation the rig's turns
    give (``motion``: hand_eye.MotionRotation, needing neither the network nor a prior), with the prior's
    translation or the camera at the LiDAR's origin, where it lies beyond that reach of every rotation above."""
    alts = []
    rotation_start = (config.colocated_max_trans_m, config.colocated_restarts)
    rotations = []  # the network's rotations to start from: the fused one, and the median where it differs
    if fusion is not None:
        rotations.append(("", fusion.T_cam_lidar[:3, :3]))
        R_med = fusion.rotation_median
        if R_med is not None and rotation_error_deg(rotations[0][1], R_med) > MEDIAN_START_MIN_DEG:
            rotations.append(("_median", R_med))
    if prior_T is not None and config.refine_from_prior:
        alts.append(("prior", prior_T, config.refine_max_trans_m, 0))
        for suffix, R in rotations:  # beyond the refinement's reach of the prior's rotation: with its translation
            if deviation(prior_T, make_T(R, prior_T[:3, 3]))[0] > config.refine_max_rot_deg:
                alts.append(("prior_translation" + suffix, make_T(R, prior_T[:3, 3]), *rotation_start))
        if heading and config.prior_heading_start:
            R_turned, turn_deg = turn_to_heading(prior_T[:3, :3], heading)
            if turn_deg > config.refine_max_rot_deg:
                alts.append(("prior_heading", make_T(R_turned, prior_T[:3, 3]), *rotation_start))
        if _beyond_reach(motion, [T[:3, :3] for _, T, *_ in alts] + [R for _, R in rotations], config):
            alts.append(("prior_motion", make_T(motion.R, prior_T[:3, 3]), *rotation_start))
    elif prior_T is None and config.refine_colocated:
        if heading and (config.heading_starts or config.heading_starts_beyond_reach):
            turned = [(suffix + "_heading", *turn_to_heading(R, heading)) for suffix, R in rotations]
            rotations += [(kind, R) for kind, R, turn_deg in turned
                          if config.heading_starts or turn_deg > config.refine_max_rot_deg]
        if _beyond_reach(motion, [R for _, R in rotations], config):
            rotations.append(("_motion", motion.R))
        alts += [("colocated" + suffix, make_T(R, np.zeros(3)), *rotation_start) for suffix, R in rotations]
    if fusion is not None:  # a start inside the fused answer's box adds nothing
        alts = [a for a in alts if not _inside(a[1], fusion.T_cam_lidar, config)]
    return alts


def _beyond_reach(motion, rotations: list[np.ndarray], config: RunConfig) -> bool:
    """Whether the rig's turns gave a rotation (``motion``) beyond refine_max_rot_deg of each of ``rotations``."""
    return motion is not None and all(rotation_error_deg(R, motion.R) > config.refine_max_rot_deg for R in rotations)


def _set_optima(runs: list, found: list[list[np.ndarray]], workers: int) -> dict[bytes, float]:
    """Each Refinement's set_optimum from its optimum_jobs' answers, the candidates of every restarted one
    scored in one parallel batch (each edge_score culls every frame at its pose: ~0.1 s for 50 frames, and
    two starts with restarts score eight). Returns the edge scores among them, by pose (refine_stage's
    cache: a start's optimum is one of its candidates), of plausible mounts only."""
    poses = [[perturb(r.T_init, d) for d in r.optimum_candidates(f)] for r, f in zip(runs, found)]
    poses = [p if len(p) > 1 else [] for p in poses]
    got = iter(run_tasks([partial(r.candidate_score, T) for r, ps in zip(runs, poses) for T in ps], workers))
    edge_scores = {}
    for r, f, ps in zip(runs, found, poses):
        scores = [next(got) for _ in ps]
        r.set_optimum(f, scores or None)
        if r.nid_weight == 0:  # candidate_score is edge_score then (refine_stage scores no implausible mount)
            edge_scores.update({_pose_key(T): s for T, s in zip(ps, scores) if plausible_mount(T)})
    return edge_scores


def _pose_key(T: np.ndarray) -> bytes:
    """A pose's key in refine_stage's cache of edge scores (each pose scored once)."""
    return np.asarray(T, np.float64).tobytes()


def _with_rivals(alt, kind: str, others: list):
    """``alt`` (the chosen second start's RefineResult) with the all-frames optima of the other starts'
    refinements (``others``: Refinement runs or None) as its ``rivals``, where the answer came from one of
    HEADING_MADE_STARTS (the prior turned to the direction of travel, the rig's turns): that start was made from
    the directions the heading check holds the answer to, so the check is not independent of it, and the other
    starts' optima, where the frames' image edges cannot tell them from it, are what the basin check widens the
    1-sigma by instead; and the basin check's restarts must come back to an optimum (``heading_made``). An
    optimum at its bounds or at an implausible mount is no rival."""
    if kind not in HEADING_MADE_STARTS:
        return alt
    rivals = tuple(r.T_all for r in others if r is not None and r.T_all is not None and not r.optimum_at_bound
                   and plausible_mount(r.T_all))
    return replace(alt, rivals=rivals, heading_made=True)


def _why_lost(kind: str, T_alt: np.ndarray, alt, fusion: FusionResult, prior_T, s_net: float, s_alt: float,
              what: str) -> str:
    """Why the network's answer lost to a second start, for the verdict."""
    dr, dt = deviation(T_alt, fusion.T_cam_lidar)
    where = (f"camera {dt:.2f} m from the LiDAR" if kind.startswith("colocated") else
             f"{dr:.1f} deg, {dt:.2f} m from the prior" if kind == "prior" else
             f"translation {dt:.2f} m from the prior's")
    why = (f"its answer ({where}) fits image edges worse than the {what} "
           f"(edge score {s_net:.4f} vs {s_alt:.4f}, lower is better)" if np.isfinite(s_net) else
           f"its answer puts the camera {lever_arm_m(fusion.T_cam_lidar):.1f} m from the LiDAR (no rig is wider than "
           f"{MAX_LEVER_ARM_M:g} m): degenerate")
    if kind.startswith("prior_"):  # a start made of part of the prior: the prior itself was beyond reach
        pr, pt = deviation(prior_T, alt.T_cam_lidar)
        why += f"; the answer is {pr:.1f} deg, {pt:.2f} m from the --init prior: check the prior"
    return why


def every_frame(n: int) -> str:
    """"the one frame" or "every one of n frames", for messages."""
    return "the one frame" if n == 1 else f"every one of {n} frames"


def _inside(T: np.ndarray, T_fused: np.ndarray, config: RunConfig) -> bool:
    dr, dt = deviation(T, T_fused)
    return dr <= config.refine_max_rot_deg and dt <= config.refine_max_trans_m


def _joint_retry(frames: list, T_prior: np.ndarray, config: RunConfig, notes: list[str]):
    """The prior's refinement solved again on edges + JOINT_NID_WEIGHT x NID, for where on image edges alone
    it ran to its bounds (refine_stage keeps it when it stays inside them); None where that cannot run
    (joint refinement off, no intensity, no depth edges in view).

    Image edges can hold a degree of freedom weakly: on the sample log's street the camera's height, whose
    edge optimum lies ~16-20 cm above the truth, so from a prior 1 deg / 5 cm off edges alone ran to the
    0.2 m bound and the prior lost; edges and NID together ended 0.02 deg / 1.1 cm from the truth
    (docs/results.md, session 8). With no prior stage 5's joint answer plays this part."""
    from calib.intensity_check import JOINT_NID_WEIGHT, has_intensity
    from calib.refine import prepare_frames

    if not config.joint_refine:
        return None
    frames = prepare_frames(frames)  # refine_stage's Scene as it is
    if not has_intensity(frames):
        return None
    run = _refinement(frames, T_prior, config, notes, START_LABELS["prior"], second_start=True,
                      objective="edges+nid", nid_weight=JOINT_NID_WEIGHT)
    return None if run is None else run.solve(config.workers)


def _refinement(frames: list, T_start: np.ndarray, config: RunConfig, notes: list[str], what: str,
                max_trans_m: float | None = None, second_start: bool = False, restarts: int = 0, **objective):
    """A refine.Refinement from one start, or None (noted) where it cannot run. A second start's covariance
    comes from jittered folds; its restarts start fold_jitter_deg and half the translation bound off it.
    ``objective``: Refinement's objective and nid_weight, where not edges alone."""
    from calib.refine import Refinement

    max_trans_m = config.refine_max_trans_m if max_trans_m is None else max_trans_m
    try:
        return Refinement(frames, T_start, max_rot_deg=config.refine_max_rot_deg, max_trans_m=max_trans_m,
                          **objective, fold_jitter=(config.fold_jitter_deg, config.fold_jitter_m) if second_start else (0.0, 0.0),
                          restarts=restarts, restart_jitter=(config.fold_jitter_deg, max_trans_m / 2))
    except GeometryError as err:  # e.g. no depth edges in view: the start stands
        notes.append(f"refinement from {what} skipped: {err}")
        return None


__all__ = ["START_LABELS", "START_NAMES", "HEADING_MADE_STARTS", "NETWORK_FREE_STARTS", "refine_stage", "second_starts",
           "deviation", "every_frame"]
