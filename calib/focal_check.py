"""Stage 5's focal check: do the camera's intrinsics fit the answer's image edges?

The extrinsic is solved under the intrinsics the log (or --intrinsics) gives. Where the focal length is off, a
forward camera's answer slides along its optical axis to make up for it: moving the camera back shrinks the
image of near things as a shorter focal length would. On the 16-frame sample log, intrinsics 2 % long put the
camera 19 cm off along the direction of travel, and the run said PASS, stating 3 cm (docs/results.md, session
30). The two are not the same, though: a focal length scales every depth alike, a move along the axis near
things more than far ones, so over frames with depth in them the edges fit best at the right focal length.

So the edge refinement is solved again from the answer with the focal length FOCAL_STEP shorter and longer (the
same points and maps; calib.refine.Refinement.with_camera; the answer stands for the given one), a step further
where the frames fit an end best, and a parabola through the best and its neighbours gives the focal length the
frames fit best. Where that lies FOCAL_OFF or more from the given one
and the frames prefer the better of the tried ones to the given by FOCAL_LEAD_SIGMAS standard errors of their
paired per-frame differences, the intrinsics do not fit the images: the verdict names it (WARN at best), and
FAILs where the answer at that focal length lies beyond the advised spread from the answer (the extrinsic is
then only right for intrinsics the camera does not have); an answer that FAILs already gets a note instead (a
wrong answer fits another focal length better too). Only the focal length is tried: a principal point that is
off is nearly a turn of the camera, which the extrinsic takes up, and a distortion that is off is not looked for.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calib.basin_check import paired_lead
from calib.geometry.se3 import deviation, perturb
from calib.quality import SIGMA_ROT_WARN_DEG, SIGMA_TRANS_WARN_M, Verdict
from calib.refine_scene import camera_key
from calib.types import CameraModel

FOCAL_STEP = 0.015  # the focal lengths tried: 1.5 % shorter and longer (a 2 % error moves a forward camera ~20 cm)
FOCAL_OFF = 0.01  # the best focal length this far from the given one counts (with the true intrinsics the 26
# seed-sweep answers within target found 0.9983-1.0063, none preferred to the given; tools/bench_focal.py)
FOCAL_LEAD_SIGMAS = 3.0  # ... where the frames prefer the better tried focal length by this many standard errors
MAX_STEPS = 3  # FOCAL_STEP steps from the given focal length at most, on the side the frames fit best (4.5 %)
MIN_FRAMES = 6


@dataclass
class FocalCheck:
    """``scale``: the focal length the frames fit best, over the given one (the parabola's vertex, or the best
    tried where that is the last tried); ``tried`` the scales and ``scores`` their mean edge costs; ``lead_sigmas``: how
    far the frames prefer the best tried scale to the given one (paired, in standard errors; 0 where that is the
    given one); ``T_best`` the answer at the best tried scale, ``rot_deg`` / ``trans_m`` its distance from the
    answer; ``fx`` the given focal length (px)."""

    scale: float
    tried: tuple[float, ...]
    scores: tuple[float, ...]
    lead_sigmas: float
    T_best: np.ndarray
    rot_deg: float
    trans_m: float
    frames: int
    fx: float

    @property
    def off(self) -> bool:
        """The intrinsics do not fit: the best focal length FOCAL_OFF or more away, clearly preferred."""
        return abs(self.scale - 1.0) >= FOCAL_OFF and self.lead_sigmas >= FOCAL_LEAD_SIGMAS

    @property
    def moves_answer(self) -> bool:
        return self.rot_deg > SIGMA_ROT_WARN_DEG or self.trans_m > SIGMA_TRANS_WARN_M

    def describe(self) -> str:
        def way(x: float) -> str:
            return f"{abs(x) * 100:.1f} % {'longer' if x > 0 else 'shorter'}"

        return (f"the camera's intrinsics do not fit its images: image edges fit best with a focal length "
                f"{way(self.scale - 1)} than given (fx {self.fx:.1f} px given, about {self.fx * self.scale:.1f} px "
                f"fits; over {self.frames} frames they fit {way(self.tried_best)} better than as given by "
                f"{self.lead_sigmas:.1f} standard errors, and there the answer moves "
                f"{self.rot_deg:.2f} deg, {self.trans_m:.3f} m): calibrate the camera's intrinsics again (or pass the "
                "right ones with --intrinsics) and run again")

    @property
    def tried_best(self) -> float:
        return self.tried[int(np.argmin(self.scores))] - 1.0


def scaled_focal(camera: CameraModel, scale: float) -> CameraModel:
    """The camera with its focal lengths (and skew) times ``scale``, the principal point where it was."""
    K = np.array(camera.K, np.float64)
    K[0, :2] *= scale
    K[1, 1] *= scale
    return replace(camera, K=K)


def focal_check(scene, refine, T_answer: np.ndarray, config) -> FocalCheck | None:
    """The check around ``T_answer`` (``scene``: prepare_frames' Scene; ``refine``: the accepted RefineResult on
    image edges it came from; solved on ``config.workers``), or None where it does not apply (``config.refine`` or
    ``config.focal_check`` off, no edge refinement kept, fewer than MIN_FRAMES frames, several camera models).
    The answer stands for the given focal length (it is the optimum there); where the frames fit a tried end
    best, the next step beyond it is solved too, up to MAX_STEPS steps from the given one."""
    from calib.refine import Refinement, solve_all

    if (not (config.refine and config.focal_check) or refine is None or not refine.accepted
            or refine.objective != "edges" or len(scene) < MIN_FRAMES or len({camera_key(f.camera) for f in scene}) > 1):
        return None
    run = Refinement(scene, T_answer, max_rot_deg=config.refine_max_rot_deg, max_trans_m=config.refine_max_trans_m,
                     seed=config.seed)
    fits = {1.0: (T_answer, run.frame_scores(T_answer))}  # scale -> (pose, per-frame scores)

    def solve(scales: list[float], starts: list[np.ndarray]) -> None:
        groups = [run.with_camera(lambda c, s=s: scaled_focal(c, s)) for s in scales]
        found = solve_all([(g, T0, *run.bounds) for g, T0 in zip(groups, starts)], config.workers)
        for s, g, T0, d in zip(scales, groups, starts, found):
            T = perturb(T0, d)
            fits[s] = (T, run.frame_scores(T, g))

    solve([1.0 - FOCAL_STEP, 1.0 + FOCAL_STEP], [T_answer, T_answer])
    while True:
        tried = sorted(fits)
        mean = [float(np.nanmean(fits[s][1])) for s in tried]
        best = int(np.argmin(mean))
        if 0 < best < len(tried) - 1 or len(tried) >= 2 + MAX_STEPS:
            break
        end = tried[best]  # the frames fit an end best: one step further, from the pose there
        solve([round(end + (FOCAL_STEP if best else -FOCAL_STEP), 6)], [fits[end][0]])
    s_best = tried[best]
    lead, m = paired_lead(fits[s_best][1], fits[1.0][1]) if s_best != 1.0 else (0.0, int(np.isfinite(fits[1.0][1]).sum()))
    scale = s_best
    if 0 < best < len(tried) - 1:  # the parabola through the best and its neighbours (equally spaced)
        lo, mid, hi = mean[best - 1:best + 2]
        curve = lo - 2 * mid + hi
        scale = s_best + FOCAL_STEP * (lo - hi) / (2 * curve) if curve > 0 else s_best
    rot, trans = deviation(T_answer, fits[s_best][0])
    return FocalCheck(float(scale), tuple(tried), tuple(mean), float(lead), fits[s_best][0], float(rot), float(trans),
                      m, float(scene[0].camera.K[0, 0]))


def judge_focal(verdict: Verdict, check: FocalCheck | None, notes: list[str]) -> FocalCheck | None:
    """The verdict with the check's reason where the intrinsics do not fit (WARN at best; FAIL where the answer
    moves beyond the advised spread with the focal length), a note otherwise; returns ``check`` as it is. An
    answer that FAILs already is not judged on it: a wrong answer fits another focal length better too (seed
    sweep, true intrinsics: five answers 38-87 cm off by 3-20 standard errors), so the note says to look at the
    intrinsics only once the answer holds."""
    if check is None:
        return None
    if not check.off:
        notes.append(f"focal check: image edges fit the given focal length (fx {check.fx:.1f} px) as well as "
                     f"{FOCAL_STEP:.1%} shorter or longer (best near {check.scale - 1:+.1%}, "
                     f"{check.lead_sigmas:.1f} standard errors)")
    elif verdict.verdict == "FAIL":
        notes.append(f"focal check: image edges fit a focal length {check.scale - 1:+.1%} from the given one "
                     f"better ({check.lead_sigmas:.1f} standard errors), but the answer FAILs for other reasons and "
                     "a wrong answer fits another focal length better too: check the intrinsics only once it holds")
    else:
        verdict.reasons.append(check.describe())
        verdict.verdict = "FAIL" if check.moves_answer else "WARN"
    return check


__all__ = ["FOCAL_LEAD_SIGMAS", "FOCAL_OFF", "FOCAL_STEP", "FocalCheck", "focal_check", "judge_focal", "scaled_focal"]
