"""Stage 5's intrinsics check: do the camera's focal length, radial distortion and principal point fit the
answer's image edges?

The extrinsic is solved under the intrinsics the log (or --intrinsics) gives, and a user's are often a stale or
hurried calibration, or the wrong ones for the images (raw images with the distortion left out, D all zero;
rectified ones given the raw camera's D; a nominal K with the principal point at the image's centre). The answer
then makes up for them as far as it can:
- Focal length. A forward camera's answer slides along its optical axis: moving the camera back shrinks the
  image of near things as a shorter focal length would. On the 16-frame sample log, intrinsics 2 % long put the
  camera 19 cm off along the direction of travel, and the run said PASS, stating 3 cm (docs/results.md, session
  30). The two are not the same, though: a focal length scales every depth alike, a move along the axis near
  things more than far ones, so over frames with depth in them the edges fit best at the right focal length.
- Radial distortion. The wide lens' raw images given no distortion put its camera 71 cm off, a WARN stating
  8.3 cm, and half its distortion 44-52 cm off stating 4.5-14 cm; rectified images given KITTI's raw camera's D,
  15 cm off stating 8.9 cm (docs/results.md, session 31). A radial error grows with the radius, which neither a
  turn nor a move of the camera does.
- Principal point (session 32). A principal point dx pixels off is nearly a turn of the camera by dx / f, which
  the extrinsic takes up: on the sample log, cx 10 px off gave a PASS 0.90 deg off stating 0.11 deg, and the
  principal point taken as the image's centre (11 and 14 px from KITTI's) a WARN 1.45 deg off stating 0.18 deg
  (docs/results.md, session 32). A turn moves a point at x / z from the axis by f (1 + (x / z)^2) times its
  angle, a shifted principal point by a constant, so what the turn leaves is dx (x / z)^2: weaker than a focal
  length's misfit, and weaker still across a narrow view (cy on KITTI's 29 deg tall images).

So each is an axis. The focal length's and k1's offsets are the change of the image's radius at the far
horizontal edge (the focal length scales it by 1 + offset; k1 changes by offset / r_e^2, r_e the edge's
undistorted radius (its angle, for a fisheye), so the edge moves by about the same share; the centre of the image
does not); cx's and cy's are the shift over the focal length (the angle of the turn that takes most of it up).
Along each, the edge refinement is solved again from the answer at STEP shorter and longer (the same points and
maps; calib.refine.Refinement.with_camera; the answer stands for the given intrinsics), further out where the
frames fit an end best (the axis' ``beyond`` steps), and a parabola through the best and its neighbours gives the
offset the frames fit best. Where that is OFF or more and the frames prefer the better of the tried ones to the
given by LEAD_SIGMAS standard errors of their paired per-frame differences, the intrinsics do not fit the images:
the verdict names the axis that fits best (WARN at best), and FAILs where the answer at that offset lies beyond
the advised spread from the answer (the extrinsic is then only right for intrinsics the camera does not have); an
answer that FAILs already gets a note instead (a wrong answer fits other intrinsics better too).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from calib.basin_check import paired_lead
from calib.geometry.camera import corner_radius, fold_radius, monotonic_to, undistort_pixels
from calib.geometry.se3 import deviation, perturb
from calib.quality import SIGMA_ROT_WARN_DEG, SIGMA_TRANS_WARN_M, Verdict
from calib.refine_scene import camera_key
from calib.types import CameraModel

STEP = 0.015  # the offsets tried first: the edge's radius 1.5 % shorter and longer (a focal length 2 % long moves
# a forward camera ~20 cm); the principal point 1.5 % of the focal length either way (10.8 px on KITTI)
OFF = 0.01  # the best offset this far from the given intrinsics counts (true intrinsics: the 61 seed-sweep answers
# within target, no prior and the 1 deg prior, found the focal length -0.2 to +0.6 % and k1 -0.4 to +0.3 %, the
# given always the best tried; cx -2.6 to +4.9 px and cy -15 to +10 px, led by 2.6 s.e. at most but once, a side
# camera's cy by 3.8 on a FAIL; tools/bench_intrinsics.py, sessions 31-32)
LEAD_SIGMAS = 3.0  # ... where the frames prefer the better tried offset by this many standard errors
MIN_FRAMES = 6
FOLD_MARGIN = 1.2  # a tried distortion must map radius monotonically this far past the image's corners (as
# calib.geometry.camera.project_lidar's guard): beyond a fold the kernel would project points back in


@dataclass(frozen=True)
class Axis:
    """One intrinsic tried: ``beyond`` the further offsets (in STEPs, rising) tried past an end the frames fit
    best, ``change(camera, offset)`` the camera at that offset (None where it cannot be tried), ``value(camera)``
    the given value and its change per unit offset; ``switch`` the RunConfig field that turns it on."""

    name: str
    beyond: tuple[int, ...]
    change: Callable[[CameraModel, float], CameraModel | None]
    value: Callable[[CameraModel], tuple[float, float]]
    switch: str


@dataclass
class IntrinsicsCheck:
    """One axis' outcome. ``offset``: the offset the frames fit best (the parabola's vertex, or the best tried
    where that is the last tried on its side); ``tried`` the offsets and ``scores`` their mean edge costs;
    ``lead_sigmas``: how far the frames prefer the best tried offset to the given one (paired, in standard errors;
    0 where that is the given one); ``T_best`` the answer at the best tried offset, ``rot_deg`` / ``trans_m`` its
    distance from the answer; ``given`` the given value (fx in px; k1) and ``per_offset`` its change per unit
    offset, so ``found`` is the value the frames fit best."""

    axis: str
    offset: float
    tried: tuple[float, ...]
    scores: tuple[float, ...]
    lead_sigmas: float
    T_best: np.ndarray
    rot_deg: float
    trans_m: float
    frames: int
    given: float
    per_offset: float

    @property
    def off(self) -> bool:
        """The intrinsics do not fit: the best offset OFF or more away, clearly preferred."""
        return abs(self.offset) >= OFF and self.lead_sigmas >= LEAD_SIGMAS

    @property
    def moves_answer(self) -> bool:
        return self.rot_deg > SIGMA_ROT_WARN_DEG or self.trans_m > SIGMA_TRANS_WARN_M

    @property
    def found(self) -> float:
        return self.given + self.offset * self.per_offset

    @property
    def scale(self) -> float:
        """The focal length the frames fit best, over the given one (the focal axis)."""
        return 1.0 + self.offset

    @property
    def tried_best(self) -> float:
        return self.tried[int(np.argmin(self.scores))]

    @property
    def gain(self) -> float:
        """How much lower the best tried mean edge cost is than the given intrinsics' (over this axis' points)."""
        return self.scores[self.tried.index(0.0)] - min(self.scores)

    def profile_axis(self) -> tuple[str, str, str, float]:
        """For report.md's plot: what is varied, the x axis' label, its unit, and x per unit offset."""
        if self.axis in ("focal", "distortion"):
            what = "focal length" if self.axis == "focal" else "radial distortion"
            return what, f"{what}: the image's edge moved out by (% of its radius)", "%", 100.0
        return f"principal point ({self.axis})", f"principal point: {self.axis} moved by (px)", "px", self.per_offset

    def shift(self) -> str:
        """The change the frames fit best, in words."""
        if self.axis in ("focal", "distortion"):
            return f"the image's edge {self.offset:+.1%}"
        return f"the principal point's {self.axis} {self.offset * self.per_offset:+.1f} px"

    def describe(self) -> str:
        def way(x: float, longer: str = "longer", shorter: str = "shorter") -> str:
            return f"{abs(x) * 100:.1f} % {longer if x > 0 else shorter}"

        evidence = (f"over {self.frames} frames they fit {{}} better than as given by {self.lead_sigmas:.1f} standard "
                    f"errors, and there the answer moves {self.rot_deg:.2f} deg, {self.trans_m:.3f} m")
        if self.axis == "focal":
            what = (f"fit best with a focal length {way(self.offset)} than given (fx {self.given:.1f} px given, "
                    f"about {self.found:.1f} px fits; " + evidence.format(way(self.tried_best)) + ")")
        elif self.axis == "distortion":  # k1 alone is moved, near the answer: the lens' own may lie further out
            # (half the wide lens' k1 given: found a third of the way)
            what = (f"fit a radial distortion k1 of {self.found:+.3f} better than the {self.given:+.3f} given (the "
                    f"image's edge {way(self.offset, 'further out', 'further in')}, or more; "
                    + evidence.format("the edge " + way(self.tried_best, "out", "in"))
                    + "); raw images given no distortion (D all zero), or rectified ones given the raw camera's D, "
                    "look like this")
        else:
            px = self.offset * self.per_offset
            where = ("right", "left") if self.axis == "cx" else ("down", "up")
            what = (f"fit best with the principal point {abs(px):.1f} px further {where[px < 0]} than given "
                    f"({self.axis} {self.given:.1f} px given, about {self.found:.1f} px fits; "
                    + evidence.format(f"{abs(self.tried_best * self.per_offset):.1f} px "
                                      f"{where[self.tried_best < 0]}")
                    + "); a principal point taken as the image's centre, or images cropped or resized without "
                    "their K, look like this")
        return (f"the camera's intrinsics do not fit its images: image edges {what}: calibrate the camera's "
                "intrinsics again (or pass the right ones with --intrinsics) and run again")

    def describe_fit(self) -> str:
        """The note where the given intrinsics fit (not ``off``)."""
        if self.axis == "focal":
            what = f"focal length (fx {self.given:.1f} px) as well as {STEP:.1%} shorter or longer"
            best = f"{self.offset:+.1%}"
        elif self.axis == "distortion":
            what = (f"radial distortion (k1 {self.given:+.3f}) as well as a k1 moving the image's edge {STEP:.1%} "
                    "in or out")
            best = f"{self.offset:+.1%}"
        else:
            what = (f"principal point ({self.axis} {self.given:.1f} px) as well as {STEP * self.per_offset:.1f} px "
                    f"either side")
            best = (f"{self.offset * self.per_offset:+.1f} px; each px it is off turns the answer "
                    f"{np.degrees(1.0 / self.per_offset):.3f} deg, unseen where the frames cannot tell")
        return (f"{self.axis} check: image edges fit the given {what} (best near {best}, {self.lead_sigmas:.1f} "
                "standard errors)")


def scaled_focal(camera: CameraModel, scale: float) -> CameraModel:
    """The camera with its focal lengths (and skew) times ``scale``, the principal point where it was."""
    K = np.array(camera.K, np.float64)
    K[0, :2] *= scale
    K[1, 1] *= scale
    return replace(camera, K=K)


def _edge_radius_sq(camera: CameraModel) -> float:
    """r_e^2: the undistorted radius squared at the middle row's horizontal edge farther from the principal point
    (the angle from the axis squared, for a fisheye): the variable k1 multiplies there."""
    cx, cy = camera.K[0, 2], camera.K[1, 2]
    edge = 0.0 if cx > (camera.width - 1) / 2 else camera.width - 1.0
    r = float(np.linalg.norm(undistort_pixels(np.array([[edge, cy]]), camera)))
    return float(np.arctan(r) ** 2) if camera.distortion_model == "equidistant" else r * r


def _monotonic_range(camera: CameraModel) -> float:
    """How far out (normalized radius) the lens maps radius monotonically, up to FOLD_MARGIN past the corners."""
    return fold_radius(camera, min(FOLD_MARGIN * corner_radius(camera), 20.0), samples=400)


def changed_k1(camera: CameraModel, offset: float) -> CameraModel | None:
    """The camera with k1 changed so its image's edge moves out by about ``offset`` of its radius (a camera given
    no distortion becomes plumb_bob), or None where that lens folds over sooner than the given one does (or than
    FOLD_MARGIN past the corners)."""
    none = camera.distortion_model == "none"
    D = np.zeros(5) if none else np.r_[np.asarray(camera.D, np.float64), np.zeros(max(0, 1 - camera.D.size))]
    D[0] += offset / _edge_radius_sq(camera)
    changed = replace(camera, D=D, distortion_model="plumb_bob" if none else camera.distortion_model)
    return changed if monotonic_to(changed, _monotonic_range(camera)) else None


def shifted_principal_point(camera: CameraModel, row: int, offset: float) -> CameraModel:
    """The camera with its principal point moved by ``offset`` focal lengths, along x (``row`` 0: cx) or y (1)."""
    K = np.array(camera.K, np.float64)
    K[row, 2] += offset * K[row, row]
    return replace(camera, K=K)


def _k1_value(camera: CameraModel) -> tuple[float, float]:
    given = float(camera.D[0]) if camera.distortion_model != "none" and camera.D.size else 0.0
    return given, 1.0 / _edge_radius_sq(camera)


FOCAL = Axis("focal", (2, 3), lambda camera, offset: scaled_focal(camera, 1.0 + offset),  # 4.5 % at most
             lambda camera: (float(camera.K[0, 0]),) * 2, "focal_check")
DISTORTION = Axis("distortion", (2, 4, 8, 16, 32), changed_k1, _k1_value,  # up to 48 %: raw images given D = 0
                  "distortion_check")
PRINCIPAL_X, PRINCIPAL_Y = (  # up to 6 % of the focal length (43 px on KITTI)
    Axis(name, (2, 3, 4), lambda camera, offset, row=row: shifted_principal_point(camera, row, offset),
         lambda camera, row=row: (float(camera.K[row, 2]), float(camera.K[row, row])), "principal_point_check")
    for row, name in ((0, "cx"), (1, "cy")))
AXES = (FOCAL, DISTORTION, PRINCIPAL_X, PRINCIPAL_Y)


def _vertex(x: list[float], y: list[float]) -> float | None:
    """The parabola's vertex through three points, or None where it opens downward."""
    (x0, x1, x2), (y0, y1, y2) = x, y
    a, b = (x1 - x0) * (y1 - y2), (x1 - x2) * (y1 - y0)
    den = a - b
    curve = (y0 - y1) / (x0 - x1) - (y1 - y2) / (x1 - x2)  # below 0: the slope rises, it opens upward
    if not curve < 0 or den == 0:
        return None
    return x1 - 0.5 * ((x1 - x0) * a - (x1 - x2) * b) / den


def _fit(T: np.ndarray, groups: list) -> tuple:
    """(pose, the refinement's groups under one camera, per group its edge points in view at the pose)."""
    return T, groups, [g.edge_in_view(T) for g in groups]


def given_fit(run, T_answer: np.ndarray, workers: int, stands: bool) -> tuple:
    """The given intrinsics' fit, offset 0 of every axis: the answer where it is the edge optimum under them
    (``stands``), else the edge refinement solved from it, as the tried offsets are."""
    if stands:
        return _fit(T_answer, run.groups)
    from calib.refine import solve_all

    (d,) = solve_all([(run.groups, T_answer, *run.bounds)], workers)
    return _fit(perturb(T_answer, d), run.groups)


def check_axis(axis: Axis, run, T_answer: np.ndarray, workers: int, given: tuple) -> IntrinsicsCheck:
    """One axis around ``T_answer`` (``run``: a calib.refine.Refinement there; ``given``: given_fit's, offset 0):
    solved at -STEP and +STEP from the answer, and where the frames fit a tried end best, at the next of the
    axis' ``beyond`` steps on that side, from the pose at that end."""
    from calib.refine import solve_all

    camera = run.groups[0].camera
    fits = {0.0: given}  # offset -> _fit's (pose, groups, edge points in view)

    def solve(offsets: list[float], starts: list[np.ndarray]) -> None:
        groups = [run.with_camera(lambda c, x=x: axis.change(c, x)) for x in offsets]
        found = solve_all([(g, T0, *run.bounds) for g, T0 in zip(groups, starts)], workers)
        for x, g, T0, d in zip(offsets, groups, starts, found):
            fits[x] = _fit(perturb(T0, d), g)

    def frame_scores() -> dict[float, np.ndarray]:
        """Per tried offset, each frame's mean edge cost over the points in view at every one tried: a point
        off the image costs the most, so one a lens or focal length pushes out would count against it."""
        keep = [np.logical_and.reduce(masks) for masks in zip(*(views for _, _, views in fits.values()))]
        return {x: run.frame_scores(T, groups, keep) for x, (T, groups, _) in fits.items()}

    first = [x for x in (-STEP, STEP) if axis.change(camera, x) is not None]
    solve(first, [T_answer] * len(first))
    while True:
        tried = sorted(fits)
        scores = frame_scores()
        mean = [float(np.nanmean(scores[x])) for x in tried]
        best = int(np.argmin(mean))
        if 0 < best < len(tried) - 1:
            break
        end = tried[best]
        side = -1.0 if best == 0 else 1.0
        further = [round(side * k * STEP, 6) for k in axis.beyond if k * STEP > abs(end) + 1e-9]
        if not further or axis.change(camera, further[0]) is None:
            break
        solve([further[0]], [fits[end][0]])
    x_best = tried[best]
    lead, m = paired_lead(scores[x_best], scores[0.0]) if x_best != 0.0 else (0.0, int(np.isfinite(scores[0.0]).sum()))
    offset = x_best
    if 0 < best < len(tried) - 1:
        vertex = _vertex(tried[best - 1:best + 2], mean[best - 1:best + 2])
        offset = x_best if vertex is None else vertex
    rot, trans = deviation(T_answer, fits[x_best][0])
    given, per_offset = axis.value(camera)
    return IntrinsicsCheck(axis.name, float(offset), tuple(tried), tuple(mean), float(lead), fits[x_best][0],
                           float(rot), float(trans), m, given, per_offset)


def intrinsics_checks(scene, refine, T_answer: np.ndarray, config) -> dict[str, IntrinsicsCheck]:
    """Each axis of AXES whose switch is on, around ``T_answer`` (``scene``: prepare_frames' Scene; ``refine``:
    the RefineResult of stage 4, or None; solved on ``config.workers``), by name; none where the check does not
    apply (``config.refine`` off, fewer than MIN_FRAMES frames, several camera models). Where the answer is not an
    edge refinement kept (held-out frames did not agree, NID had a part, or none ran), the given intrinsics are
    solved on image edges from it too, as the tried ones are."""
    from calib.refine import Refinement

    axes = [axis for axis in AXES if getattr(config, axis.switch)]
    if not config.refine or not axes or len(scene) < MIN_FRAMES or len({camera_key(f.camera) for f in scene}) > 1:
        return {}
    stands = refine is not None and refine.accepted and refine.objective == "edges"
    run = Refinement(scene, T_answer, max_rot_deg=config.refine_max_rot_deg, max_trans_m=config.refine_max_trans_m,
                     seed=config.seed)
    given = given_fit(run, T_answer, config.workers, stands)  # once for every axis
    return {axis.name: check_axis(axis, run, T_answer, config.workers, given) for axis in axes}


def judge_intrinsics(verdict: Verdict, checks: dict[str, IntrinsicsCheck],
                     notes: list[str]) -> dict[str, IntrinsicsCheck]:
    """The verdict with each check's reason where the intrinsics do not fit (WARN at best; FAIL where the answer
    moves beyond the advised spread with them; nothing after it lifts it), a note otherwise; returns ``checks``.
    Where several axes are off, the one the frames fit best is named and the others are notes: one misfit is
    taken up in part by each axis searched alone (a principal point 10 px off fits a k1 and a cy off too). An
    answer that FAILs already is not judged on them: a wrong answer fits other intrinsics better too (seed sweep,
    true intrinsics: five answers 38-87 cm off fit other intrinsics by 6-27 standard errors), so the note says to
    look at the intrinsics only once the answer holds."""
    failed = verdict.verdict == "FAIL"
    off = [check for check in checks.values() if check.off]
    named = max(off, key=lambda check: check.gain) if off else None  # the one whose change the frames fit best
    # (each against the given intrinsics over its own points: an axis that pushes points off the image scores
    # fewer): a focal length 2 % long fits a k1 moving the edge 7 % out too, but less well
    for check in checks.values():
        if not check.off:
            notes.append(check.describe_fit())
        elif check is not named or failed:
            found = f"{check.axis} check: image edges fit {check.shift()} from the given intrinsics better"
            notes.append(f"{found} ({check.lead_sigmas:.1f} standard errors), but the answer FAILs for other reasons "
                         "and a wrong answer fits other intrinsics better too: check the intrinsics only once it holds"
                         if failed else f"{found} too ({check.lead_sigmas:.1f} standard errors), but less well than "
                         f"the {named.axis} check's change, which takes up the same misfit")
        else:
            verdict.reasons.append(check.describe())
            if check.moves_answer:
                verdict.verdict = "FAIL"
            elif verdict.verdict != "FAIL":
                verdict.verdict = "WARN"
    return checks


__all__ = ["AXES", "DISTORTION", "FOCAL", "LEAD_SIGMAS", "OFF", "PRINCIPAL_X", "PRINCIPAL_Y", "STEP", "Axis",
           "IntrinsicsCheck", "changed_k1", "check_axis", "given_fit", "intrinsics_checks", "judge_intrinsics",
           "scaled_focal", "shifted_principal_point"]
