"""Multi-frame targetless refinement of T_cam_lidar: image edges against LiDAR depth edges, plus NID.

Starting from the fused estimate, the extrinsic is nudged (bounded: a few degrees, ~0.2 m) to make the
LiDAR's depth discontinuities land on image edges in every selected frame at once, optionally helped by
the normalised information distance (NID) between LiDAR intensity and image grey.

Why this objective and not a naive one (image gradient magnitude vs LiDAR range jumps): that score drifts
~0.8 deg / 9 cm from the truth on real drives even when started on it, because (a) the background side of a
range jump sits next to, not on, the silhouette the camera sees, and (b) gradient magnitude rewards
moving points onto strong texture. So here:

- LiDAR edges (calib/geometry/lidar_edges.py) are found along each scan line (ring) from range jumps,
  and ONLY the foreground point of a jump is kept: it lies on the occluding contour, where the image edge is.
- The image term is a truncated distance transform of Canny edges (Levinson & Thrun, RSS 2013 use an
  inverse distance transform for the same reason): every edge pulls equally, whatever its contrast.
- Points hidden from the camera (the LiDAR sees around the corner the camera cannot) are culled with a
  z-buffer at the start pose; bounded moves do not change occlusion materially.
- Coarse-to-fine: a wide, blurred distance map first (capture range), then a sharp one (accuracy).
- The result is kept only if frames held out of the refinement score better (k-fold cross-validation)
  and the optimum lies inside the bounds (a point on the bound only says the optimum is beyond it).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property, partial

import numpy as np
from scipy.optimize import minimize

from calib.errors import GeometryError, InputError
from calib.frame_workers import map_threads, run_tasks
from calib.geometry.se3 import check_rigid, delta_between, delta_size, perturb
from calib.refine_kernel import (
    camera_code,
    edge_cost_sums,
    nid_histogram,
    nid_of_histogram,
    perturbed_edge_means,
    project_transformed,
)
from calib.refine_points import MAX_EDGE_POINTS, MAX_NID_POINTS, FramePoints, frame_points, visible_mask
from calib.refine_scene import (
    SCALES,
    Scene,
    camera_key,
    prepare_frames,
)
from calib.types import CameraModel

# Defaults, each with why (tuned on synthetic drives only; never on the real validation frames).
MAX_EDGE_TOTAL = 20000  # over all frames, ~1.2 ms per objective evaluation. 77-frame drive, no prior, 50 frames,
# seeds 0/1: 10000 -> 0.14 deg / 1.2-1.9 cm, 20000 -> 0.08-0.10 deg / 0.9 cm, 40000 -> 0.08 deg / 1.1 cm
# (0.08 s per frame per doubling)
MAX_NID_TOTAL = 20000
NID_BINS = 16  # joint histogram bins; more bins are noisier at a few thousand points per frame
NID_WEIGHT = 0.5  # the NID term is weaker evidence than edges (intensity and grey are loosely related)
# Default objective "edges": on synthetic drives (8 frames, 3 scenes) edges alone reach 0.01-0.08 deg /
# 0.5-1.2 cm from a 1 deg / 5 cm start, "edges+nid" the same within noise at 3-4x the time, "nid" alone
# 0.3 deg / 4.5 cm (tools/bench_refine.py --synthetic).
POWELL_XTOL = (1.0, 0.1)  # per scale, line-search tolerance in the solve's units (0.1 deg, 1 cm), and
POWELL_FTOL = (1e-4, 1e-5)  # the relative drop of the objective per Powell iteration below which it stops. The
# coarse scale only has to bring the fine one into its basin: (1.0, 1e-4) there took a 50-frame run's solves from
# ~22000 evaluations to ~13700 and its refinement from 9-10 to 5-6 s; over the 111 synthetic bench runs 90 -> 89
# within 0.2 deg / 3 cm, PASS beyond it 3 -> 0 (docs/results.md, session 23). Loosening the fine scale as well
# ((1.0, 0.3) with ftol 1e-4) lost seed 3 (HDL-64E) to 0.40 deg / 10.7 cm (session 9).
FOLDS_SMALL, FOLDS_LARGE = 2, 3  # cross-validation folds below / from 6 frames
MIN_IMPROVEMENT = 1e-4  # held-out score must drop by at least this (relative) to accept the refinement
AT_BOUND = 0.9  # a move this close to a bound means the objective's minimum lies at or beyond it
ORIENTED_WEIGHT = 1.0  # each depth-edge point's cost: this share from image edges of its own orientation,
# the rest from any edge (refine_scene.py says why). Synthetic drives, drift from the truth (deg / cm) at
# 0 / 0.5 / 1: the sample log's street 1.05 / 13, 0.89 / 12, 0.27 / 2.3; seed 3 0.10 / 0.0, 0.31 / 4.2,
# 0.24 / 3.6; 77-frame and oblique drives within 0.01 deg / 0.5 cm (docs/results.md, session 7; raw maps)


@dataclass
class RefineResult:
    """Outcome of refine_extrinsic. Scores are the objective (lower is better) on all frames / held-out folds.

    T_cam_lidar: (4, 4) the refined answer when accepted, else the start. delta: (6,) perturb() tangent
    [w rad, v m] from the start to the refined pose (also set when rejected, for the report).
    per_frame: one dict per frame {"before", "after", "edge_points"}.
    """

    T_cam_lidar: np.ndarray
    accepted: bool
    reason: str
    score_before: float
    score_after: float
    heldout_before: float
    heldout_after: float
    delta: np.ndarray = field(default_factory=lambda: np.zeros(6))
    per_frame: list[dict] = field(default_factory=list)
    fold_deltas: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # (k, 6) each fold's optimum
    at_bound: bool = False  # the optimum sits at the bounds: the objective's minimum lies beyond them
    objective: str = "edges"  # what was optimised: "edges", "nid" or "edges+nid"
    T_start: np.ndarray | None = None  # (4, 4) where it started, and the bounds (deg, m) it kept to around it
    bounds: tuple[float, float] | None = None
    rivals: tuple = ()  # (4, 4) other starts' optima the basin check holds against this answer (refine_starts) ...
    heading_made: bool = False  # ... whose start was turned to the direction of travel (the prior heading start)


# ---------------------------------------------------------------- objective

@dataclass
class _Group:
    """Frames sharing one camera model, stacked so one projection scores them all (speed: ~50 frames)."""

    camera: CameraModel
    n_frames: int
    maps: list[np.ndarray]  # per scale, (F * CHANNELS * H * W,) uint16: the frames' cost maps flattened
    grey: np.ndarray  # (F * H * W,) uint8
    edge_xyz: np.ndarray  # (P, 3)
    edge_fid: np.ndarray  # (P,) frame index within the group
    edge_ch: np.ndarray  # (P,) image-edge channel (refine_scene.UP_DOWN, SIDEWAYS; -1: any edge)
    edge_gsize: np.ndarray  # (P,) the size of each point's group of span samples (spread_spans)
    nid_xyz: np.ndarray
    nid_fid: np.ndarray
    nid_int: np.ndarray
    frame_ids: list[int] = field(default_factory=list)  # global frame index of each group frame

    @cached_property
    def camera_code(self) -> tuple[int, np.ndarray]:
        """The camera for refine_kernel (once per group, not per objective evaluation)."""
        return camera_code(self.camera)

    def edge_subset(self, mask: np.ndarray) -> _Group:
        """The same maps with only the edge points in ``mask`` (P,)."""
        return replace(self, edge_xyz=self.edge_xyz[mask], edge_fid=self.edge_fid[mask], edge_ch=self.edge_ch[mask],
                       edge_gsize=self.edge_gsize[mask])

    def edge_in_view(self, T: np.ndarray) -> np.ndarray:
        """(P,) which edge points project into the image at ``T`` (in front of the camera): the bounds
        refine_kernel.edge_cost_sums scores a point within, not geometry.camera.in_image's."""
        c = self.camera
        uv, depth = project_transformed(T, self.edge_xyz, c.K, *self.camera_code)
        with np.errstate(invalid="ignore"):
            return ((depth > 1e-9) & (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] <= c.width - 1)
                    & (uv[:, 1] <= c.height - 1))

    def subset(self, keep: set[int]) -> _Group:
        """The same maps with only the points of the frames in ``keep`` (global indices): no copy of maps."""
        local = np.array([i in keep for i in self.frame_ids], dtype=bool)
        e, q = local[self.edge_fid], local[self.nid_fid]
        return _Group(self.camera, self.n_frames, self.maps, self.grey, self.edge_xyz[e], self.edge_fid[e],
                      self.edge_ch[e], self.edge_gsize[e], self.nid_xyz[q], self.nid_fid[q], self.nid_int[q],
                      self.frame_ids)


def _groups(frames: list[FramePoints], scene: Scene) -> list[_Group]:
    """frames: the frame_points of each of scene's frames, in order."""
    keyed: dict[tuple, list[int]] = {}
    for i, f in enumerate(frames):
        keyed.setdefault(camera_key(f.camera), []).append(i)
    out = []
    for ids in keyed.values():
        fs = [frames[i] for i in ids]
        cat = lambda arrs, shape: np.concatenate(arrs) if arrs else np.zeros(shape)  # noqa: E731
        maps, grey = scene.stacked(ids)
        out.append(_Group(
            camera=fs[0].camera, n_frames=len(fs), maps=maps, grey=grey,
            edge_xyz=cat([f.edge_xyz for f in fs], (0, 3)),
            edge_fid=cat([np.full(len(f.edge_xyz), i) for i, f in enumerate(fs)], (0,)).astype(np.int64),
            edge_ch=cat([f.edge_ch for f in fs], (0,)).astype(np.int64),
            edge_gsize=cat([f.edge_gsize for f in fs], (0,)).astype(np.int64),
            nid_xyz=cat([f.nid_xyz for f in fs], (0, 3)),
            nid_fid=cat([np.full(len(f.nid_xyz), i) for i, f in enumerate(fs)], (0,)).astype(np.int64),
            nid_int=cat([f.nid_int for f in fs], (0,)),
            frame_ids=ids,
        ))
    return out


def _objective(T: np.ndarray, groups: list[_Group], scale: int, nid_weight: float) -> float:
    """Mean over frames of the edge cost, plus nid_weight * NID pooled over frames. Lower is better.

    Points that leave the image score the truncation value 1, so moving points out is never a gain.
    """
    hist = None  # the joint intensity/grey histogram pooled over every group
    for g in groups:
        c = g.camera
        if nid_weight > 0 and len(g.nid_xyz):
            h = nid_histogram(T, g.nid_xyz, g.nid_fid, g.nid_int, g.grey, c.K, c.width, c.height, *g.camera_code,
                              NID_BINS)
            hist = h if hist is None else hist + h
    score = 1.0
    edge_groups = [g for g in groups if len(g.edge_xyz)]
    if edge_groups:
        s, n, _ = _edge_sums(T, edge_groups, scale)
        score = float(np.mean(s[n > 0] / n[n > 0])) if np.any(n > 0) else 1.0
    if hist is not None:
        score += nid_weight * nid_of_histogram(hist.reshape(NID_BINS, NID_BINS))
    return score


def _edge_sums(T: np.ndarray, groups: list[_Group], scale: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame of ``groups`` (each with edge points): the summed edge cost, the points it sums over, and the
    frame's global index; concatenated over groups."""
    sums, counts, ids = [], [], []
    for g in groups:
        c = g.camera
        s, n = edge_cost_sums(T, g.edge_xyz, g.edge_fid, g.edge_ch, g.edge_gsize, g.maps[scale], c.K, c.width, c.height,
                              *g.camera_code, g.n_frames, ORIENTED_WEIGHT)
        sums.append(s)
        counts.append(n)
        ids.append(np.asarray(g.frame_ids, dtype=np.int64))
    return np.concatenate(sums), np.concatenate(counts), np.concatenate(ids)


def _step_objective(groups: list[_Group], T0: np.ndarray, unit: np.ndarray, lim: np.ndarray, scale: int,
                    nid_weight: float):
    """z -> _objective at perturb(T0, clip(z, -lim, lim) * unit): the function _optimise's Powell steps on.
    One camera on image edges alone (every solve but NID's) in one compiled call, refine_kernel's
    perturbed_edge_means: the same bits, 0.625 -> 0.541 ms a step on 50 frames (docs/results.md, session 23)."""
    g = groups[0]
    if len(groups) > 1 or not len(g.edge_xyz) or (nid_weight > 0 and len(g.nid_xyz)):
        return lambda z: _objective(perturb(T0, np.clip(z, -lim, lim) * unit), groups, scale, nid_weight)
    c = g.camera
    args = (lim, unit, T0, g.edge_xyz, g.edge_fid, g.edge_ch, g.edge_gsize, g.maps[scale], c.K, c.width, c.height,
            *g.camera_code, g.n_frames, ORIENTED_WEIGHT)

    def edges_alone(z: np.ndarray) -> float:
        means = perturbed_edge_means(z, *args)
        return float(np.mean(means)) if means.size else 1.0

    return edges_alone


def _optimise(frames: list[_Group], T0: np.ndarray, max_rot: float, max_trans: float, nid_weight: float
              ) -> np.ndarray:
    """Coarse-to-fine bounded Powell over the perturb() tangent at T0. Returns delta (6,) [rad, m]."""
    # Optimise in units of 0.1 deg and 1 cm so Powell's line searches see comparable curvature.
    unit = np.r_[[np.deg2rad(0.1)] * 3, [0.01] * 3]
    lim = np.r_[[max_rot] * 3, [max_trans] * 3] / unit
    x = np.zeros(6)
    for scale in range(len(frames[0].maps)):
        best = [np.inf, x]
        objective = _step_objective(frames, T0, unit, lim, scale, nid_weight)

        def fun(z: np.ndarray, best: list = best, objective=objective) -> float:
            f = objective(z)
            if f < best[0]:
                best[0], best[1] = f, np.clip(z, -lim, lim)
            return f

        # A coarse stage can settle in a wide false basin (a horizon or a roof line ~20 px off); each finer
        # stage starts from the coarse answer only if that already scores better than the start does.
        if scale > 0 and fun(np.zeros(6)) < fun(x):
            x = np.zeros(6)
        minimize(fun, x, method="Powell", bounds=list(zip(-lim, lim)),
                 options={"xtol": POWELL_XTOL[scale], "ftol": POWELL_FTOL[scale], "maxfev": 1500})
        # keep the best point evaluated: scipy's bounded Powell can return a worse point than it visited
        x = best[1]
    d = x * unit
    # the box allows sqrt(3) x the limits on the diagonal: pull back onto the stated bounds
    nr, nt = np.linalg.norm(d[:3]), np.linalg.norm(d[3:])
    if nr > max_rot:
        d[:3] *= max_rot / nr
    if nt > max_trans:
        d[3:] *= max_trans / nt
    return d


def refine_extrinsic(frames: list, T_init: np.ndarray, max_rot_deg: float = 3.0, max_trans_m: float = 0.2,
                     objective: str = "edges", seed: int = 0, workers: int = 0,
                     fold_jitter: tuple[float, float] = (0.0, 0.0), restarts: int = 0,
                     restart_jitter: tuple[float, float] = (0.0, 0.0)) -> RefineResult:
    """Refine T_cam_lidar over several frames; keep the result only if held-out frames agree better.

    fold_jitter (deg, m): the folds are solved a second time, each from a start this far (random direction)
    from the all-frames answer, and those optima are RefineResult.fold_deltas (the jackknife covariance):
    their spread then also shows an answer the frames do not hold in place (a flat or ragged objective).
    Acceptance (the held-out check) always uses folds started at T_init. restarts: that many extra
    all-frames solves from starts ``restart_jitter`` (deg, m) off T_init; the best-scoring optimum within
    the bounds is the answer (for a start that is a guess, e.g. the sensors co-located, whose basin may be
    the wrong one). workers: processes for those independent solves (0: one per available core, at most
    frame_workers.MAX_WORKERS; 1: in this process); the answer does not depend on it.

    frames: list of (image_rgb (H, W, 3) uint8, camera, xyz_lidar (N, 3) m in the LiDAR frame,
    intensity (N,) or None), or their prepare_frames (to share that work between several starts). T_init: (4, 4) start (the fused estimate). The answer stays within
    max_rot_deg (geodesic) and max_trans_m of T_init. objective: "edges", "nid" or "edges+nid".
    """
    return Refinement(frames, T_init, max_rot_deg, max_trans_m, objective, seed, fold_jitter, restarts,
                      restart_jitter).solve(workers)


class Refinement:
    """refine_extrinsic in phases, so refine_stage can solve several starts' optima in one batch and then
    cross-validate only the starts its choice depends on: ``optimum_jobs`` -> ``set_optimum`` (the
    all-frames answer, ``T_all``) -> ``fold_jobs`` -> ``result``. Each phase draws from the same random
    stream in the same order as one refine_extrinsic call, so the answers are the same."""

    def __init__(self, frames: list, T_init: np.ndarray, max_rot_deg: float = 3.0, max_trans_m: float = 0.2,
                 objective: str = "edges", seed: int = 0, fold_jitter: tuple[float, float] = (0.0, 0.0),
                 restarts: int = 0, restart_jitter: tuple[float, float] = (0.0, 0.0),
                 nid_points: int = MAX_NID_TOTAL, nid_weight: float = NID_WEIGHT) -> None:
        T_init = check_rigid(np.asarray(T_init, dtype=np.float64), "T_init")
        if objective not in ("edges", "nid", "edges+nid"):
            raise InputError(f"unknown refinement objective {objective!r}: use edges, nid or edges+nid")
        if not frames:
            raise InputError("refinement got no frames: select at least one frame")
        if max_rot_deg < 0 or max_trans_m < 0:
            raise InputError("refinement bounds must be non-negative")
        self.rng = rng = np.random.default_rng(seed)
        want_nid = "nid" in objective
        self.nid_weight = nid_weight if want_nid else 0.0
        self.objective = objective
        self.n = n = len(frames)
        per_edge, per_nid = min(MAX_EDGE_POINTS, MAX_EDGE_TOTAL // n), min(MAX_NID_POINTS, nid_points // n)
        self.scene = scene = prepare_frames(frames)
        culled = map_threads(lambda f: visible_mask(f, T_init, want_nid), scene)  # ~2 ms a frame, set up in series
        prep = [frame_points(f, T_init, rng, want_nid, per_edge, per_nid, seen) for f, seen in zip(scene, culled)]
        if objective == "nid":  # no edge term: zero the edge points so only NID is scored
            empty = np.zeros(0, np.int64)
            prep = [replace(p, edge_xyz=np.zeros((0, 3)), edge_ch=empty, edge_gsize=empty) for p in prep]
            self.nid_weight = 1.0
        self.n_pts = [p.contours for p in prep]
        n_edge = sum(self.n_pts)
        if objective != "nid" and n_edge < 50:
            raise GeometryError(
                f"only {n_edge} LiDAR depth-edge points in view over {len(frames)} frames: "
                "refinement needs scenes with objects in front of the camera (or use --no-refine)"
            )
        self.T_init, self.max_rot_deg, self.max_trans_m = T_init, max_rot_deg, max_trans_m
        self.max_rot, self.fold_jitter = np.deg2rad(max_rot_deg), fold_jitter
        self.groups = _groups(prep, scene)
        self.k = k = FOLDS_SMALL if n < 6 else FOLDS_LARGE
        self.trains = [self._sub([i for i in range(n) if i % k != f]) for f in range(k)] if n >= 2 else []
        self.starts = [perturb(T_init, _jitter(rng, *restart_jitter))
                       for _ in range(restarts if any(restart_jitter) else 0)]
        self.bounds = (self.max_rot, max_trans_m, self.nid_weight)
        self.d_all = self.T_all = None

    def solve(self, workers: int = 0) -> RefineResult:
        """Every phase in turn (refine_extrinsic's answer): the optimum and the plain folds in one batch
        (independent), then the jittered folds (they start from the optimum)."""
        optimum, plain = solve_grouped([self.optimum_jobs(), self.plain_fold_jobs()], workers)
        self.set_optimum(optimum)
        return self.result(plain + solve_all(self.jittered_fold_jobs(), workers))

    def _sub(self, keep: list[int]) -> list[_Group]:
        return [g.subset(set(keep)) for g in self.groups]

    def score(self, T: np.ndarray, groups: list[_Group] | None = None) -> float:
        return _objective(T, self.groups if groups is None else groups, len(SCALES) - 1, self.nid_weight)

    def with_camera(self, change) -> list[_Group]:
        """The groups with each camera model put through ``change`` (CameraModel -> CameraModel: another focal
        length or distortion, calib.intrinsics_check), the same points and maps (nothing copied)."""
        return [replace(g, camera=change(g.camera)) for g in self.groups]

    def frame_scores(self, T: np.ndarray, groups: list[_Group] | None = None,
                     keep: list[np.ndarray] | None = None) -> np.ndarray:
        """(n,) each frame's mean fine-scale edge cost at ``T`` over this refinement's points (``groups``: with
        another camera, with_camera; ``keep``: per group, only the edge points it marks), nan where none is in
        view: paired per frame (basin_check.paired_lead)."""
        groups = self.groups if groups is None else groups
        if keep is not None:
            groups = [g.edge_subset(k) for g, k in zip(groups, keep)]
        return _frame_means(T, groups, self.n, len(SCALES) - 1)

    def optimum_jobs(self) -> list[tuple]:
        """The all-frames solve and its restarts."""
        return [(self.groups, T_s, *self.bounds) for T_s in [self.T_init, *self.starts]]

    def optimum_candidates(self, found: list[np.ndarray]) -> list[np.ndarray]:
        """optimum_jobs' answers as tangents at T_init: the all-frames optimum, then each restart's optimum
        that stayed inside the bounds (set_optimum keeps the best-scoring of them)."""
        moves = [delta_between(self.T_init, perturb(T_s, d_s)) for T_s, d_s in zip(self.starts, found[1:])]
        return [found[0]] + [d for d in moves if np.linalg.norm(d[:3]) <= self.max_rot * 1.001
                             and np.linalg.norm(d[3:]) <= self.max_trans_m * 1.001]

    def candidate_score(self, T: np.ndarray) -> float:
        """How set_optimum ranks a candidate optimum: each scored with occlusion culled at itself (edge_score;
        culled at the start, 0.3 m from the camera for a co-located start, the sample log's two basins
        0.28 deg / 2.4 cm and 0.56 deg / 20 cm from the truth scored the wrong way round). NID has no
        self-culled score of its own: with it, the objective as prepared."""
        return edge_score(self.scene, T) if self.nid_weight == 0 else self.score(T)

    def set_optimum(self, found: list[np.ndarray], scores: list[float] | None = None) -> None:
        """From optimum_jobs' answers: the best optimum within the bounds (d_all, T_all). scores: the
        candidate_score of each optimum_candidates pose (perturb(T_init, d)), where already computed (in
        parallel: refine_starts); scored here otherwise."""
        inside = self.optimum_candidates(found)
        if len(inside) > 1 and scores is None:
            scores = [self.candidate_score(perturb(self.T_init, d)) for d in inside]
        d_all = inside[min(range(len(inside)), key=lambda i: scores[i])] if len(inside) > 1 else inside[0]
        self.d_all, self.T_all = d_all, perturb(self.T_init, d_all)
        # the jittered folds' starts (drawn now, as one refine_extrinsic call draws them)
        self._fold_starts = ([perturb(self.T_all, _jitter(self.rng, *self.fold_jitter)) for _ in self.trains]
                             if any(self.fold_jitter) and self.n >= 2 else [])

    def plain_fold_jobs(self) -> list[tuple]:
        """Folds started at T_init: the held-out check (independent of the optimum)."""
        return [(train, self.T_init, *self.bounds) for train in self.trains]

    def jittered_fold_jobs(self) -> list[tuple]:
        """Folds started off T_all (after set_optimum): the spread of a second start's answer."""
        return [(tr, T_s, *self.bounds) for tr, T_s in zip(self.trains, self._fold_starts)]

    def folds_around(self, T: np.ndarray) -> list[tuple]:
        """Jittered folds started fold_jitter off ``T`` instead of off the optimum: jobs that do not wait for
        it (stage 5's joint answer solves them beside its optimum); jittered_fold_deltas reads their answers."""
        self._fold_starts = [perturb(T, _jitter(self.rng, *self.fold_jitter)) for _ in self.trains]
        return self.jittered_fold_jobs()

    def jittered_fold_deltas(self, found: list[np.ndarray]) -> np.ndarray:
        """(k, 6) the jittered folds' optima (jittered_fold_jobs' answers) as tangents at T_init."""
        return np.array([delta_between(self.T_init, perturb(T_s, d)) for T_s, d in zip(self._fold_starts, found)])

    def fold_jobs(self) -> list[tuple]:
        return self.plain_fold_jobs() + self.jittered_fold_jobs()

    @property
    def optimum_at_bound(self) -> bool:
        """After set_optimum: the result's at_bound, known before its folds are solved."""
        return self.n >= 2 and at_bound(*delta_size(self.d_all), self.max_rot_deg, self.max_trans_m)

    def result(self, found_folds: list[np.ndarray]) -> RefineResult:
        """The RefineResult from fold_jobs' answers (in that order)."""
        n, k, T_init, T_all, d_all = self.n, self.k, self.T_init, self.T_all, self.d_all
        per_frame = [{"before": self.score(T_init, self._sub([i])), "after": self.score(T_all, self._sub([i])),
                      "edge_points": self.n_pts[i]} for i in range(n)]
        before, after = self.score(T_init), self.score(T_all)
        if n < 2:
            return RefineResult(T_init, False, "needs at least 2 frames to cross-validate; kept the start",
                                before, after, float("nan"), float("nan"), d_all, per_frame)
        plain_folds, jittered = found_folds[:k], found_folds[k:]
        ho_before, ho_after, wins = 0.0, 0.0, 0
        for f, d_f in enumerate(plain_folds):
            test = self._sub([i for i in range(n) if i % k == f])
            b, a = self.score(T_init, test), self.score(perturb(T_init, d_f), test)
            ho_before += b / k
            ho_after += a / k
            wins += a < b
        fold_deltas = self.jittered_fold_deltas(jittered) if self._fold_starts else plain_folds
        improved = ho_after < ho_before * (1 - MIN_IMPROVEMENT) and wins > k // 2
        dr, dt = delta_size(d_all)
        at_bound = self.optimum_at_bound
        extra = dict(fold_deltas=np.asarray(fold_deltas), at_bound=at_bound, objective=self.objective, T_start=T_init,
                     bounds=(self.max_rot_deg, self.max_trans_m))
        if improved and at_bound:
            reason = (f"ran to its bounds ({dr:.2f} deg, {dt:.3f} m; held-out score {ho_before:.4f} -> {ho_after:.4f}): "
                      "the optimum lies beyond them, so the point on the bound means nothing; kept the start")
            return RefineResult(T_init, False, reason, before, after, ho_before, ho_after, d_all, per_frame, **extra)
        if improved:
            reason = f"held-out score {ho_before:.4f} -> {ho_after:.4f} ({wins}/{k} folds better); moved {dr:.2f} deg, {dt:.3f} m"
            return RefineResult(T_all, True, reason, before, after, ho_before, ho_after, d_all, per_frame, **extra)
        reason = f"held-out frames did not agree better ({ho_before:.4f} -> {ho_after:.4f}, {wins}/{k} folds); kept the start"
        return RefineResult(T_init, False, reason, before, after, ho_before, ho_after, d_all, per_frame, **extra)


def at_bound(rot_deg: float, trans_m: float, max_rot_deg: float, max_trans_m: float) -> bool:
    """A move this close to its bounds (AT_BOUND of either) says the objective's minimum lies at or beyond them."""
    return bool(rot_deg >= AT_BOUND * max_rot_deg or trans_m >= AT_BOUND * max_trans_m)


def solve_all(jobs: list[tuple], workers: int = 0) -> list[np.ndarray]:
    """_optimise(*job) for every job (groups, T0, max_rot, max_trans, nid_weight), in order, on forked
    workers (frame_workers.run_tasks). Each solve is the same either way."""
    return run_tasks([partial(_optimise, *job) for job in jobs], workers)


def solve_grouped(job_lists: list[list[tuple]], workers: int = 0) -> list[list[np.ndarray]]:
    """solve_all over several lists of jobs in one batch; the answers split back per list."""
    found = solve_all([job for jobs in job_lists for job in jobs], workers)
    out = []
    for jobs in job_lists:
        out.append(found[:len(jobs)])
        found = found[len(jobs):]
    return out


def _jitter(rng: np.random.Generator, deg: float, m: float) -> np.ndarray:
    """A perturb() delta of exactly ``deg`` and ``m`` in random directions."""
    a, b = rng.normal(size=3), rng.normal(size=3)
    return np.r_[np.deg2rad(deg) * a / np.linalg.norm(a), m * b / np.linalg.norm(b)]


def edge_score(frames: list, T_cam_lidar: np.ndarray, seed: int = 0, scale: int = -1) -> float:
    """The fine-scale edge objective of ``T_cam_lidar`` over ``frames`` (as refine_extrinsic), lower is better.

    Self-consistent: the depth-edge points are culled for occlusion at T_cam_lidar itself, so two candidate
    extrinsics far apart (the network's answer and a user's prior) can be compared on the same frames.
    1.0 (the truncation value) when no depth edge is in view. scale: index into SCALES (-1: the sharpest;
    0: the widest, which ranks poses degrees apart).
    """
    per_frame = frame_edge_scores(frames, T_cam_lidar, seed, scale)
    return float(np.mean(per_frame[np.isfinite(per_frame)])) if np.isfinite(per_frame).any() else 1.0


def frame_edge_scores(frames: list, T_cam_lidar: np.ndarray, seed: int = 0, scale: int = -1) -> np.ndarray:
    """(len(frames),) each frame's mean edge cost at ``T_cam_lidar`` (edge_score is their mean), nan where
    none of its depth edges is in view: per frame, so that two poses can be compared paired (basin_check)."""
    T = check_rigid(np.asarray(T_cam_lidar, dtype=np.float64), "T_cam_lidar")
    if not frames:
        raise InputError("edge_score got no frames")
    rng = np.random.default_rng(seed)
    per_edge = min(MAX_EDGE_POINTS, MAX_EDGE_TOTAL // len(frames))
    scene = prepare_frames(frames)
    groups = _groups([frame_points(f, T, rng, False, per_edge, 0) for f in scene], scene)
    return _frame_means(T, groups, len(scene), scale % len(SCALES))


def _frame_means(T: np.ndarray, groups: list[_Group], n_frames: int, scale: int) -> np.ndarray:
    """(n_frames,) each frame's mean edge cost at ``T`` on ``scale`` over the groups' points (global frame
    indices), nan where none of its points is in view."""
    out = np.full(n_frames, np.nan)
    groups = [g for g in groups if len(g.edge_xyz)]
    if groups:
        s, n, ids = _edge_sums(T, groups, scale)
        out[ids[n > 0]] = s[n > 0] / n[n > 0]
    return out
