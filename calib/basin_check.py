"""Stage 5's basin check: is the edge answer the only optimum of image edges near it?

The refinement's folds (the stated 1-sigma of a second start) start 0.5 deg / 10 cm off the answer and fall
back into its basin; the bootstrap of the network's answer never leaves it. Neither sees a second optimum a
little further away that the frames fit as well. Image edges have such optima where the structure in view
constrains a pose poorly: a side camera sees mostly road (on purpose not an edge) and facades whose edges
run up and down, so a tilt about the direction of travel traded for a move up or down fits about as well
(side_seed61_vlp32c_16: started 1 deg / 5 cm off the truth, three of four refinements ended 0.6-2.0 deg /
15-18 cm away, one of them scoring better than the truth itself; tools/bench_refine.py). The run then stated
a 1-sigma of 0.36 deg / 10.7 cm for an answer 1.47 deg / 43 cm off (docs/results.md, session 15).

So the edge refinement is started again from ``basin_starts`` poses ``basin_jitter_deg`` / ``basin_jitter_m``
off the answer (the size of a good prior's error, the bench's 1 deg prior), and each optimum it reaches is
compared with the answer frame by frame (refine.frame_edge_scores: the same points, culled at each pose).
An optimum beyond the advised spread (0.3 deg / 5 cm) that the answer does not beat by more than
BASIN_LEAD_SIGMAS standard errors of the paired per-frame differences is one the frames cannot tell from
the answer: the answer may be either. The farthest such one widens the covariance (its outer product, as
the NID check's disagreement does) and is named in the verdict, which is WARN at best then: which of the
two is right, edges cannot say. An optimum the frames prefer by more than BASIN_LEAD_SIGMAS is another
matter: the refinement stopped short of it, and it becomes the answer (RunConfig.basin_move; on the rear
VLP-32C drive of seed 61 with no prior the edge answer was 0.49 deg / 25 cm off and the restarts' optima,
preferred by 4-10 standard errors, 0.11-0.19 deg / 3.6-8.5 cm). Over the bench that brought four answers
within 0.2 deg / 3 cm and lost one, and one wrong answer's 1-sigma fell below the limit it had FAILed at:
the move follows image edges where they are biased too (docs/results.md, session 16).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from calib.frame_workers import run_tasks
from calib.geometry.se3 import delta_between, delta_size, deviation, perturb
from calib.quality import SIGMA_ROT_WARN_DEG, SIGMA_TRANS_WARN_M, Verdict, widen_stated

if TYPE_CHECKING:
    from calib.pipeline import RunConfig

BASIN_LEAD_SIGMAS = 2.0  # the answer must beat another optimum by this many standard errors of the per-frame
# score differences (their spread over frames / sqrt(frames)), or the frames do not tell the two apart; the
# same two-sigma convention as the start sweep's lead (quality.SWEEP_LEAD_SIGMAS)


@dataclass
class BasinCheck:
    """What the restarts found. ``delta`` (6,) perturb() tangent from the answer to the farthest optimum the
    frames cannot tell from it (None where there is none), its size, the answer's paired lead over it in
    standard errors (negative: it scores better), and how many optima tied so. ``moved``: the tangent from the
    edge answer to a restart's optimum the frames prefer by more than BASIN_LEAD_SIGMAS, which became the
    answer (RunConfig.basin_move; None where the answer stayed)."""

    starts: int
    delta: np.ndarray | None = None
    lead_sigmas: float = float("nan")
    ties: int = 0
    compared: int = 0  # optima beside the answer inside the bounds (the answer's own basin included)
    frames: int = 0
    moved: np.ndarray | None = None
    moved_lead: float = float("nan")
    rivals: int = 0  # of the compared: other refinement starts' optima (RefineResult.rivals), not restarts
    fled: bool = False  # every restart ran to a bound, around an answer that must show them its basin
    # (RefineResult.heading_made: the direction of travel made its start, so only image edges hold the turn about it)
    T_other: np.ndarray | None = None  # (4, 4) that farthest tied optimum (run.rrd draws it beside the answer)
    others: tuple = ()  # (4, 4) every optimum compared with the answer (measured_from counts the ties again) ...
    other_scores: tuple = ()  # ... and their per-frame edge scores (refine.frame_edge_scores)

    @property
    def rot_deg(self) -> float:
        """The tied optimum's distance from the answer: degrees (0 where there is none)."""
        return 0.0 if self.delta is None else delta_size(self.delta)[0]

    @property
    def trans_m(self) -> float:
        """... and metres."""
        return 0.0 if self.delta is None else delta_size(self.delta)[1]

    def describe(self) -> str:
        """One line for the verdict's reasons."""
        how = ("scores better than the answer" if self.lead_sigmas < 0 else
               f"the answer leads it by only {self.lead_sigmas:.1f} standard errors (at least "
               f"{BASIN_LEAD_SIGMAS:g} needed)")
        return (f"image edges fit another optimum {self.rot_deg:.2f} deg, {self.trans_m:.3f} m from the answer "
                f"as well as the answer over {self.frames} frames ({how}; {self.ties} of the {self.compared} "
                f"other optima the {self.starts} restarts" +
                (f" and {self.rivals} other refinement starts" if self.rivals else "") +
                " found tie with it): the answer may be either, and the 1-sigma includes that distance; compare "
                "the overlays in run.rrd")


def basin_check(scene, refine, T_answer: np.ndarray, config: RunConfig, notes: list[str], refold: bool = False
                ) -> tuple[object, np.ndarray, BasinCheck | None]:
    """(refine, T_answer, BasinCheck): restart the edge refinement around the edge answer ``T_answer``
    (``refine``, an accepted RefineResult; ``scene``: prepare_frames' Scene). With config.basin_move, a
    restart's optimum that the frames prefer by more than BASIN_LEAD_SIGMAS and that lies inside the
    refinement's bounds around its own start becomes the answer (``refine`` updated to it, noted); ties are
    then judged against the answer that stands. ``refold``: the answer is judged on its refinement folds (a
    second start's jittered folds, the jackknife 1-sigma): after a move they are solved again around the new
    answer (folds_at), since those of the edge answer measured the spread about a pose that is not the answer
    any more. The check is None where it does not apply (no accepted edge refinement, fewer than 3 frames to
    compare) or is switched off (basin_starts 0)."""
    from calib.refine import Refinement, frame_edge_scores, solve_all

    if (config.basin_starts < 1 or not config.refine or refine is None or not refine.accepted
            or refine.objective != "edges" or len(scene) < 3):
        return refine, T_answer, None
    run = Refinement(scene, T_answer, max_rot_deg=config.refine_max_rot_deg, max_trans_m=config.refine_max_trans_m,
                     seed=config.seed, restarts=config.basin_starts,
                     restart_jitter=(config.basin_jitter_deg, config.basin_jitter_m))
    found = solve_all(run.optimum_jobs()[1:], config.workers)  # the restarts only: the answer is the optimum
    optima = [T_answer] + [T for T in (perturb(T_s, d) for T_s, d in zip(run.starts, found))
                           if _inside(T, T_answer, refine, config)]
    restarted = len(optima)
    optima += list(refine.rivals)  # other starts' optima (refine_starts._with_rivals): tied with, never moved to
    # each optimum's per-frame scores on the workers (the same numbers as in series; ~0.1 s each on 50 frames)
    scores = run_tasks([partial(frame_edge_scores, scene, T, seed=config.seed) for T in optima], config.workers)
    out = BasinCheck(starts=len(run.starts), compared=len(optima) - 1, rivals=len(refine.rivals),
                     fled=refine.heading_made and restarted == 1)
    best = 0
    if config.basin_move:  # the restart the frames prefer most, where they prefer it clearly
        leads = {k: paired_lead(scores[k], scores[0])[0] for k in range(1, restarted)}  # how far k beats the answer
        k = max(leads, key=lambda k: np.nan_to_num(leads[k], nan=-np.inf), default=0)
        if k and leads[k] > BASIN_LEAD_SIGMAS:
            best, out.moved, out.moved_lead = k, delta_between(T_answer, optima[k]), float(leads[k])
    rest = [k for k in range(len(optima)) if k != best]
    out = _tally(out, optima[best], scores[best], [optima[k] for k in rest], [scores[k] for k in rest])
    if out.moved is not None:
        dr, dt = delta_size(out.moved)
        notes.append(f"basin check: image edges restarted {out.starts} times {config.basin_jitter_deg:g} deg / "
                     f"{config.basin_jitter_m:g} m off the refined answer found an optimum {dr:.2f} deg, {dt:.3f} m "
                     f"from it that the frames prefer by {out.moved_lead:.1f} standard errors: it is the answer")
        T_new = optima[best]
        refine = replace(refine, T_cam_lidar=T_new, delta=refine.delta if refine.T_start is None else
                         delta_between(refine.T_start, T_new),
                         reason=refine.reason + f"; then {dr:.2f} deg, {dt:.3f} m to a better optimum nearby")
        if refold:
            refine = replace(refine, fold_deltas=folds_at(scene, T_new, config))
        T_answer = T_new
    elif out.delta is None:
        found_what = ("ran to the refinement's bounds every time" if restarted == 1 else
                      "found no other optimum the frames fit as well")
        notes.append(f"basin check: image edges restarted {out.starts} times {config.basin_jitter_deg:g} deg / "
                     f"{config.basin_jitter_m:g} m off the answer {found_what}")
    return refine, T_answer, out


def folds_at(scene, T: np.ndarray, config: RunConfig) -> np.ndarray:
    """(k, 6) the refinement's jittered folds solved around ``T``: each fold's frames, started fold_jitter_deg /
    fold_jitter_m off T (as a second start's folds are off its optimum), bounded around T; their optima as
    tangents at T (quality.jackknife_covariance reads their spread)."""
    from calib.refine import Refinement, solve_all

    run = Refinement(scene, T, max_rot_deg=config.refine_max_rot_deg, max_trans_m=config.refine_max_trans_m,
                     seed=config.seed, fold_jitter=(config.fold_jitter_deg, config.fold_jitter_m))
    return run.jittered_fold_deltas(solve_all(run.folds_around(T), config.workers))


def _tally(basin: BasinCheck, T_answer: np.ndarray, answer_scores: np.ndarray, others: list[np.ndarray],
           other_scores: list[np.ndarray]) -> BasinCheck:
    """``basin`` with its ties counted against ``T_answer``: an optimum outside the answer's own basin (the
    advised spread) ties where the frames' image edges do not prefer the answer to it by BASIN_LEAD_SIGMAS
    (3 frames compared at least); the farthest tie (in units of the advised spread) is ``delta``."""
    out = replace(basin, delta=None, T_other=None, ties=0, lead_sigmas=float("nan"), frames=0, others=tuple(others),
                  other_scores=tuple(other_scores))
    farthest = 0.0
    for T_c, s_c in zip(others, other_scores):
        dr, dt = deviation(T_answer, T_c)
        if dr <= SIGMA_ROT_WARN_DEG and dt <= SIGMA_TRANS_WARN_M:
            continue  # the answer's own basin
        lead, m = paired_lead(answer_scores, s_c)
        if m < 3 or lead > BASIN_LEAD_SIGMAS:
            continue
        out.ties += 1
        size = max(dr / SIGMA_ROT_WARN_DEG, dt / SIGMA_TRANS_WARN_M)
        if size > farthest:
            farthest = size
            out.delta, out.lead_sigmas, out.frames, out.T_other = delta_between(T_answer, T_c), lead, m, T_c
    return out


def _inside(T: np.ndarray, T_answer: np.ndarray, refine, config: RunConfig) -> bool:
    """A restart's optimum counts where it lies inside the bounds around the answer it restarted from and, where
    known, inside the refinement's own bounds around its start (an optimum at a bound only says the minimum
    lies beyond it)."""
    from calib.refine import at_bound

    if at_bound(*deviation(T_answer, T), config.refine_max_rot_deg, config.refine_max_trans_m):
        return False
    return refine.T_start is None or not at_bound(*deviation(refine.T_start, T), *refine.bounds)


def paired_lead(base: np.ndarray, other: np.ndarray) -> tuple[float, int]:
    """(how many standard errors ``other``'s per-frame scores exceed ``base``'s on average, frames compared):
    the mean of the paired differences over its standard error (inf where they are all equal and positive)."""
    ok = np.isfinite(base) & np.isfinite(other)
    diff = other[ok] - base[ok]
    m = int(ok.sum())
    if m < 2:
        return float("nan"), m
    se = float(diff.std(ddof=1)) / np.sqrt(m)
    mean = float(diff.mean())
    if se == 0.0:
        return (np.inf if mean > 0 else -np.inf if mean < 0 else 0.0), m
    return mean / se, m


def measured_from(basin: BasinCheck | None, T_answer: np.ndarray, scene, config: RunConfig, notes: list[str]
                  ) -> BasinCheck | None:
    """The basin check of an edge answer that the joint answer of edges and NID (calib/intensity_check.py)
    has replaced, held against the written answer ``T_answer``: the optima the restarts found (the edge
    answer's basin-check ``others``, the edge answer itself not among them: the joint answer moved from it
    on purpose) are tied with it again, each measured from there. An optimum within the advised spread of
    the answer is its own basin; one the frames' image edges prefer the answer to by more than
    BASIN_LEAD_SIGMAS is no tie (seed 7's from a 10 deg prior tied with an edge answer 2.5 deg off that none
    of the 16 frames preferred to the joint answer); what ties is counted and the farthest is ``delta``."""
    if basin is None or not (basin.others or basin.T_other is not None):
        return basin
    from calib.refine import frame_edge_scores

    others = list(basin.others) or [basin.T_other]
    scores = list(basin.other_scores) if len(basin.other_scores) == len(others) else \
        [frame_edge_scores(scene, T, seed=config.seed) for T in others]
    before = basin.ties
    out = _tally(basin, T_answer, frame_edge_scores(scene, T_answer, seed=config.seed), others, scores)
    if out.delta is None:
        notes.append(f"basin check: none of the {len(others)} optima the restarts found ties with the joint answer "
                     f"that replaced the edge answer ({before} tied with the edge answer): each lies in the joint "
                     "answer's basin or the frames' image edges prefer the joint answer to it")
    elif before != out.ties or basin.T_other is None or not np.array_equal(basin.T_other, out.T_other):
        notes.append(f"basin check: {out.ties} of the {len(others)} optima the restarts found tie with the joint "
                     f"answer that replaced the edge answer ({before} tied with the edge answer)")
    return out


def edges_lead(scene, T_base: np.ndarray, T_other: np.ndarray, config: RunConfig) -> tuple[float, int]:
    """(standard errors by which the frames' image edges prefer ``T_base`` to ``T_other``, frames compared):
    paired_lead of their per-frame edge scores (refine.frame_edge_scores)."""
    from calib.refine import frame_edge_scores

    return paired_lead(frame_edge_scores(scene, T_base, seed=config.seed),
                       frame_edge_scores(scene, T_other, seed=config.seed))


def apply_basin(verdict: Verdict, covariance: np.ndarray, basin: BasinCheck | None) -> np.ndarray:
    """The covariance widened by the farthest optimum the frames cannot tell from the answer, the verdict's
    1-sigma from it, and a WARN reason naming it (PASS becomes WARN). Unchanged where there is none. FAIL
    where the restarts fled an answer that must show them its basin (BasinCheck.fled)."""
    if basin is not None and basin.fled:
        verdict.reasons.insert(0, f"image edges restarted {basin.starts} times around the answer ran to the "
                                  "refinement's bounds every time: the frames hold no optimum there, and its start "
                                  "was turned to the direction of travel, which leaves the turn about that direction "
                                  "to image edges alone; give a closer --init prior")
        verdict.verdict = "FAIL"
    if basin is None or basin.delta is None:
        return covariance
    covariance = widen_stated(verdict, covariance, basin.delta)
    verdict.reasons.append(basin.describe())
    if verdict.verdict == "PASS":
        verdict.verdict = "WARN"
    return covariance


__all__ = ["BASIN_LEAD_SIGMAS", "BasinCheck", "apply_basin", "basin_check", "edges_lead", "folds_at",
           "measured_from", "paired_lead"]
