"""The camera's latency: how far its stamps lag its exposures, against the LiDAR's clock.

A camera stamped late (a driver that stamps on receipt, a clock that is not synchronised) has every scan
deskewed to the wrong instant: moved by the car's motion over the latency, ``v * latency`` along the direction
of travel. At one speed that is a shifted mount, and no frame can tell the two apart: a simulated 30 ms at
~9 m/s gave a PASS 32 cm off stating 0.7 cm (docs/results.md, session 25). Where the frames move differently
(the car changes speed, or turns: each frame's scan then also turns by its own yaw rate times the latency),
they agree only at the right latency, so it is solved for with the extrinsic: each
frame's edge points moved by its own twist over the latency, ``exp(latency * xi_f) p`` (the scan at the
exposure, ``latency`` before the stamp: geometry.ego_motion.deskew's convention), on image edges.

``latency_check`` gives the estimate, its spread over folds of frames and whether it matters; the pipeline runs
the camera again with the scans deskewed to the corrected times where it does (``calib.pipeline.run_camera``),
and ``judge_latency`` says so in the verdict.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np
from scipy.optimize import minimize

from calib._jit import compiled
from calib.frame_workers import run_tasks
from calib.geometry.se3 import delta_between, perturb
from calib.quality import Verdict
from calib.refine import ORIENTED_WEIGHT, POWELL_FTOL, POWELL_XTOL, Refinement
from calib.refine_kernel import edge_cost_sums, frame_means, perturb_pose, step_pose
from calib.refine_scene import camera_key
from calib.rolling_shutter import row_times_s

# Defaults, each with why (synthetic drives only: tools/bench_latency.py).
MIN_FRAMES = 6  # frames with a measured twist; fewer cannot split into folds that each still tell speeds apart
MIN_MOTION_SPREAD_MPS = 1.0  # how differently the frames move (motion_spread_mps) below which the latency is not told
# from the mount (a straight drive at one speed: every frame moved alike). The bench's one-speed drives spread
# 0.04-0.19 m/s, its speed-changing ones 1.3-3.3, a constant-speed drive weaving 1.5 m every 5 s 2.0 (its latency
# found to 0.2 ms: turning rotates each frame's scan by its own yaw rate times the latency; a study script)
MOTION_DEPTH_M = 10.0  # the range at which a turn's rotation is weighed against a speed's translation
MAX_LATENCY_MS = 150.0  # the solve's bound either way (a camera that late wants its clock fixed, not this)
MAX_READOUT_FIT_MS = 80.0  # the readout's bound either way, beyond the one applied (negative: the bottom row first)
MIN_READOUT_SPEED_MPS = 2.0  # a readout is told by the frames' motion itself (its rows' scans moved unlike any mount
# would move them), so it is measured wherever the car moves at least this fast on average
RHO_RMS = 1 / np.sqrt(12)  # the RMS of a row's place in the readout (-1/2..1/2) over rows spread evenly: a readout's
# effect is its typical move, readout x mean speed x this (30 ms at 15 m/s: 13 cm; a 7 cm error left uncorrected)
MIN_EFFECT_M = 0.02  # a latency whose move (latency x mean speed) is below this is left alone, however well measured
SIGNIFICANT_SIGMAS = 2.6  # and one within this many fold standard errors of zero too. Where it is beyond them the
# camera is calibrated again at it, and that run measures what is left. On the bench's drives (tools/bench_latency.py)
# cameras on time gave -1.6 to 0.1 ms (under 2 cm at their speeds); of the late ones calibrated again the least
# certain lay 3.2 sigma out (45 +- 14 ms, from a 1 deg prior whose first answer FAILed 1.1 m off: then 0.3 cm)
FOLDS = 6
BOX_DEG, BOX_M = 1.5, 0.4  # the joint solve's box around where it starts, and again around where it ended (up to
ROUNDS = 3  # this many boxes) while it ends on the translation's side of it: a latency moves the translation by the
# speed times it (a 45 ms latency at ~9 m/s held at one 0.4 m box's side gave a PASS 50 cm off); one box as wide
# as three left scipy's bounded line searches sampling so far out that the solve stopped where it started
PROFILE_STEPS, PROFILE_MARGIN_MS = 25, 30.0  # report.md's plot: latencies from 30 ms below none and the estimate
# to 30 ms above them
_UNIT = np.r_[[np.deg2rad(0.1)] * 3, [0.01] * 3, 1e-3, 1e-3]  # the solve's units: 0.1 deg, 1 cm, 1 ms (8 mm at
# 8 m/s), and 1 ms of readout


@dataclass
class LatencyResult:
    """What latency_check found. ``latency_ms``: the camera's stamps minus its exposures (positive: stamped
    late); ``sigma_ms`` from the folds' spread (jackknife). ``measured``: whether the frames could tell it
    (``why_not`` otherwise, and no solve ran); ``matters``: beyond MIN_EFFECT_M and SIGNIFICANT_SIGMAS."""

    measured: bool
    why_not: str = ""
    latency_ms: float = 0.0
    sigma_ms: float = np.nan  # (nan: no folds solved, where it moves the scans MIN_EFFECT_M or less)
    fold_ms: list[float] = field(default_factory=list)
    T_joint: np.ndarray | None = None  # (4, 4) the extrinsic solved with it
    T_at: np.ndarray | None = None  # (4, 4) where it was solved from (``around`` says which)
    speeds_mps: tuple[float, float] = (np.nan, np.nan)  # the frames' slowest and fastest
    mean_speed_mps: float = np.nan
    max_turn_dps: float = np.nan  # the frames' fastest turn
    frames: int = 0
    at_bound: bool = False  # the joint solve ended at one of its bounds
    around: str = "the answer"  # what T_at is: the run's answer, or the --init prior where the answer FAILed
    profile_ms: np.ndarray | None = None  # (K,) latencies (the run's applied one included) for report.md's plot,
    profile_cost: np.ndarray | None = None  # (K,) and the frames' mean edge cost at each along the valley (below)
    readout_measured: bool = False  # a rolling shutter's readout solved with them (readout_why_not otherwise)
    readout_why_not: str = ""
    readout_ms: float = 0.0  # beyond the one the scans were moved with (calib.rolling_shutter)
    readout_sigma_ms: float = np.nan
    readout_fold_ms: list[float] = field(default_factory=list)
    readout_profile_ms: np.ndarray | None = None  # (K,) total readouts, and the frames' mean edge cost at each at
    readout_profile_cost: np.ndarray | None = None  # T_joint (report.md's plot)

    @property
    def effect_m(self) -> float:
        """How far the latency moves the scans at the frames' mean speed."""
        return abs(self.latency_ms) * 1e-3 * self.mean_speed_mps if self.measured else 0.0

    @property
    def moved_m(self) -> float:
        """How far the joint solve moved the camera from the answer it started at."""
        return float(np.linalg.norm(self.T_joint[:3, 3] - self.T_at[:3, 3])) if self.T_joint is not None else 0.0

    @property
    def matters(self) -> bool:
        """Worth calibrating again at: beyond MIN_EFFECT_M and SIGNIFICANT_SIGMAS, not at the latency's bound
        (at the translation's, the estimate still points the right way: the second run measures what is left)."""
        return (self.measured and abs(self.latency_ms) < 0.95 * MAX_LATENCY_MS and self.effect_m > MIN_EFFECT_M
                and abs(self.latency_ms) > SIGNIFICANT_SIGMAS * self.sigma_ms)

    @property
    def readout_effect_m(self) -> float:
        """How far the readout moves a typical row's scan at the frames' mean speed (RHO_RMS)."""
        return abs(self.readout_ms) * 1e-3 * self.mean_speed_mps * RHO_RMS if self.readout_measured else 0.0

    @property
    def readout_matters(self) -> bool:
        """Worth calibrating again at, as ``matters``."""
        return (self.readout_measured and abs(self.readout_ms) < 0.95 * MAX_READOUT_FIT_MS
                and self.readout_effect_m > MIN_EFFECT_M and abs(self.readout_ms) > SIGNIFICANT_SIGMAS * self.readout_sigma_ms)

    def readout_to_apply(self, verdict: str, given_ms: float = 0.0) -> bool:
        """Worth calibrating again at (readout_matters), with no readout given (``given_ms``: the user's, a
        datasheet's, is only doubted: judge_readout), and found around an extrinsic worth taking rows under: not
        a FAILed answer (the rows it puts points on are wrong, and the readout absorbs that: two 16-frame drives
        with a global shutter, answers 0.6-0.8 m off, gave -46 and 60 ms), the prior where that was the better fit."""
        return self.readout_matters and not given_ms and (verdict != "FAIL" or self.around != "the answer")

    def describe_readout(self) -> str:
        spread = f" +- {self.readout_sigma_ms:.1f}" if np.isfinite(self.readout_sigma_ms) else ""
        return f"{self.readout_ms:.1f}{spread} ms (from {self.frames} frames at {self.mean_speed_mps:.1f} m/s on average)"

    def describe(self) -> str:
        lo, hi = self.speeds_mps
        spread = f" +- {self.sigma_ms:.1f}" if np.isfinite(self.sigma_ms) else ""
        turn = f", turning up to {self.max_turn_dps:.0f} deg/s" if self.max_turn_dps >= 1.0 else ""
        return f"{self.latency_ms:.1f}{spread} ms (from {self.frames} frames at {lo:.1f}-{hi:.1f} m/s{turn})"


@compiled
def latency_edge_means(z, lim, unit, T0, twists, rho, xyz, fid, ch, gsize, flat, K, width, height, model, D, n_frames,
                       oriented):  # pragma: no cover (compiled)
    """refine_kernel.perturbed_edge_means with the latency as z[6] and a rolling shutter's readout as z[7]: each
    point first moved by its frame's twist over the latency, exp(latency * xi_f) p (refine_kernel.perturb_pose of
    the identity: Rodrigues, and the translation's V to first order, v + (w x v) / 2, as ego_motion.deskew), then
    to its row's instant, readout * rho_i later (rho_i: its row's place, -1/2 top to 1/2 bottom), to first order:
    - readout rho_i (w_f x p + v_f) (calib.rolling_shutter moves the scene's points so, exactly)."""
    dt = min(max(z[6], -lim[6]), lim[6]) * unit[6]
    readout = min(max(z[7], -lim[7]), lim[7]) * unit[7]
    moves = np.empty((n_frames, 4, 4))
    step, eye = np.empty(6), np.eye(4)
    for f in range(n_frames):
        w0, w1, w2 = twists[f, 0] * dt, twists[f, 1] * dt, twists[f, 2] * dt
        v0, v1, v2 = twists[f, 3] * dt, twists[f, 4] * dt, twists[f, 5] * dt
        step[0], step[1], step[2] = w0, w1, w2
        step[3] = v0 + 0.5 * (w1 * v2 - w2 * v1)
        step[4] = v1 + 0.5 * (w2 * v0 - w0 * v2)
        step[5] = v2 + 0.5 * (w0 * v1 - w1 * v0)
        moves[f] = perturb_pose(eye, step)
    moved = np.empty((xyz.shape[0], 3))
    for i in range(xyz.shape[0]):
        M = moves[fid[i]]
        X, Y, Z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
        for r in range(3):
            moved[i, r] = M[r, 0] * X + M[r, 1] * Y + M[r, 2] * Z + M[r, 3]
        tau = readout * rho[i]
        if tau != 0.0:
            w = twists[fid[i]]
            moved[i, 0] -= tau * (w[1] * Z - w[2] * Y + w[3])
            moved[i, 1] -= tau * (w[2] * X - w[0] * Z + w[4])
            moved[i, 2] -= tau * (w[0] * Y - w[1] * X + w[5])
    sums, counts = edge_cost_sums(step_pose(z, lim, unit, T0), moved, fid, ch, gsize, flat, K, width, height, model,
                                  D, n_frames, oriented)
    return frame_means(sums, counts, n_frames)


def solve_latency(group, twists: np.ndarray, T0: np.ndarray, free: tuple[bool, bool] = (True, False)
                  ) -> tuple[np.ndarray, float, bool]:
    """Coarse-to-fine bounded Powell over [perturb() tangent (rad, m), latency (s), readout (s)] (those of the
    two ``free`` says; the others held at none) on one refine._Group's image edges, in up to ROUNDS boxes (each
    around where the last ended): the optimum as (8,) [delta_between(T0, T), latency, readout], its objective
    (the frames' mean edge cost, fine scale) and whether it still ended on a box's side. ``twists``: (group
    frames, 6), zero for a frame without one. The readout is what remains beyond the one the scene's points were
    moved with (calib.rolling_shutter)."""
    c = group.camera
    lim = np.r_[[BOX_DEG * 10] * 3, [BOX_M * 100] * 3, MAX_LATENCY_MS, MAX_READOUT_FIT_MS]
    solved = np.r_[np.arange(6), [6 + k for k in range(2) if free[k]]].astype(int)
    twists = np.ascontiguousarray(twists, np.float64)
    T, timing, f_best, edge = T0, np.zeros(2), 1.0, False
    for _ in range(ROUNDS):
        rho = row_places(group.edge_xyz, T, c) if free[1] else np.zeros(len(group.edge_xyz))
        z0 = np.r_[np.zeros(6), timing]
        x = z0[solved]
        for scale in range(len(group.maps)):
            args = (lim, _UNIT, T, twists, rho, group.edge_xyz, group.edge_fid, group.edge_ch, group.edge_gsize,
                    group.maps[scale], c.K, c.width, c.height, *group.camera_code, group.n_frames, ORIENTED_WEIGHT)
            best = [np.inf, x]

            def fun(xs: np.ndarray, best: list = best, args=args, z0=z0) -> float:
                z = z0.copy()
                z[solved] = xs
                means = latency_edge_means(z, *args)
                f = float(np.mean(means)) if means.size else 1.0
                if f < best[0]:
                    best[0], best[1] = f, np.clip(xs, -lim[solved], lim[solved])
                return f

            minimize(fun, x, method="Powell", bounds=list(zip(-lim[solved], lim[solved])),
                     options={"xtol": POWELL_XTOL[scale], "ftol": POWELL_FTOL[scale], "maxfev": 3000})
            x = best[1]
        z = z0.copy()
        z[solved] = x
        T, timing, f_best = perturb(T, z[:6] * _UNIT[:6]), z[6:], best[0]
        edge = bool(np.any(np.abs(z[3:6]) > 0.9 * lim[3:6]))
        if not edge:
            break
    return np.r_[delta_between(T0, T), timing * _UNIT[6:]], f_best, edge


def row_places(xyz: np.ndarray, T_cam_lidar: np.ndarray, camera) -> np.ndarray:
    """(N,) where each point's row lies in the readout, -1/2 (top) to 1/2 (bottom), under ``T_cam_lidar``."""
    return row_times_s(xyz, T_cam_lidar, camera, 1.0)


def motion_spread_mps(twists: np.ndarray) -> float:
    """How differently frames move, (F, 6) twists [w rad/s, v m/s]: the RMS departure of their velocities from the
    mean, with their angular velocities' weighed at MOTION_DEPTH_M (a latency moves each frame by its twist times
    it, and only the departures from the mean are not absorbed by the mount)."""
    dv = twists[:, 3:] - twists[:, 3:].mean(axis=0)
    dw = twists[:, :3] - twists[:, :3].mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(dv ** 2, axis=1)) + MOTION_DEPTH_M ** 2 * np.mean(np.sum(dw ** 2, axis=1))))


def frame_twists(scene, frame_ids: list[int]) -> np.ndarray:
    """(len(frame_ids), 6) each scene frame's twist (refine_scene.SceneFrame.twist), NaN where it has none."""
    return np.array([scene[i].twist if scene[i].twist is not None else np.full(6, np.nan) for i in frame_ids])


def latency_check(scene, starts: list[tuple[str, np.ndarray]], workers: int = 0, seed: int = 0,
                  applied_ms: float = 0.0, applied_readout_ms: float = 0.0, readout: bool = True) -> LatencyResult:
    """The camera's latency, solved with the extrinsic on the frames with a measured twist, where they move
    differently enough to tell it (motion_spread_mps), and with ``readout`` a rolling shutter's readout too,
    where they move fast enough (MIN_READOUT_SPEED_MPS): from each of ``starts`` ((what it is, T); the frames
    culled at the first), the one whose optimum fits image edges best then solved again on FOLDS folds (in
    parallel). ``applied_ms`` / ``applied_readout_ms``: the latency the scene's scans were deskewed at and the
    readout its points were moved with (the profiles' axes are the totals)."""
    twists = frame_twists(scene, list(range(len(scene))))
    has = np.flatnonzero(np.all(np.isfinite(twists), axis=1))
    speeds = np.linalg.norm(twists[has, 3:], axis=1)
    lo_hi = (float(speeds.min()), float(speeds.max())) if len(has) else (np.nan, np.nan)
    turn = float(np.degrees(np.max(np.linalg.norm(twists[has, :3], axis=1)))) if len(has) else np.nan
    mean_speed = float(np.mean(speeds)) if len(has) else np.nan
    common = dict(speeds_mps=lo_hi, mean_speed_mps=mean_speed, frames=len(has), max_turn_dps=turn)
    why = why_readout = ""
    if len(has) < MIN_FRAMES:
        why = why_readout = (f"{len(has)} frames with a measured ego-motion (scans deskewed: with per-point times, "
                             f"or timed from their sweep, and a neighbouring scan; {MIN_FRAMES} needed)")
    elif len({camera_key(scene[i].camera) for i in has}) > 1:
        why = why_readout = "the frames have several camera models"
    else:
        if motion_spread_mps(twists[has]) < MIN_MOTION_SPREAD_MPS:
            lo, hi = lo_hi
            why = (f"the frames move too alike (at {lo:.1f}-{hi:.1f} m/s, turning at most {turn:.1f} deg/s) to tell a "
                   f"latency from the mount: each 10 ms the camera's stamps lag its exposures moves the answer "
                   f"{100 * 0.01 * mean_speed:.0f} cm along the direction of travel, unseen")
        if not readout:
            why_readout = "the check was switched off (readout_check)"
        elif mean_speed < MIN_READOUT_SPEED_MPS:
            why_readout = (f"the car moved too slowly ({mean_speed:.1f} m/s on average, {MIN_READOUT_SPEED_MPS:g} "
                           "needed) for the rows' instants to show")
    free = (not why, not why_readout)
    common.update(readout_why_not=why_readout)
    if not any(free):
        return LatencyResult(False, why, **common)
    ref = Refinement(scene, starts[0][1], seed=seed)  # culled and drawn at the answer, on the scene's own maps
    (group,) = [g for g in ref.groups if set(has) <= set(g.frame_ids)]
    tw = np.nan_to_num(twists[np.asarray(group.frame_ids)])  # a frame without one is left out below anyway
    subsets = [set(has)] + [{int(i) for j, i in enumerate(has) if j % FOLDS != k} for k in range(FOLDS)]
    every = group.subset(subsets[0])
    # A readout's rows and a latency move the scans alike where the edge points sit off the middle row, so a readout
    # left free costs the latency accuracy (a global-shutter drive 20 ms late from the 1 deg prior: 18.2 +- 0.6 ms
    # against 19.9 +- 0.2). The latency is solved alone, as it was before the readout was; the joint fit replaces
    # it only where the readout matters (a rolling shutter: there it would otherwise pull the latency, 15.8 for 20).
    result = LatencyResult(free[0], why, readout_measured=free[1], **common)
    if free[1]:
        _take(result, _fit(every, group, subsets, tw, starts, free, workers, mean_speed), readout=True)
    if free[0] and not result.readout_matters:  # (where it matters, the latency alone is never solved)
        _take(result, _fit(every, group, subsets, tw, starts, (True, False), workers, mean_speed), readout=False)
    if free[0]:
        result.profile_ms, result.profile_cost = _profile(every, tw, result, applied_ms)
    if free[1]:
        result.readout_profile_ms, result.readout_profile_cost = _readout_profile(every, tw, result, applied_readout_ms)
    return result


@dataclass
class _Fit:
    around: str  # which start it was solved from
    T_at: np.ndarray
    d: np.ndarray  # (8,) solve_latency's optimum
    edge: bool
    fold_ms: np.ndarray | None  # (FOLDS, 2) latency and readout per fold (ms), None where neither can matter
    sigma_ms: np.ndarray  # (2,) their jackknife standard errors (nan without folds)


def _fit(every, group, subsets: list[set], twists: np.ndarray, starts: list, free: tuple[bool, bool], workers: int,
         mean_speed: float) -> _Fit:
    """solve_latency from each start on every frame, the best kept, then on the folds where what it found moves the
    scans beyond MIN_EFFECT_M (neither can matter otherwise, however well measured: ~1 s saved)."""
    tried = run_tasks([partial(solve_latency, every, twists, T, free) for _, T in starts], workers)
    k = int(np.argmin([f for _, f, _ in tried]))
    (around, T), (d, _, edge) = starts[k], tried[k]
    if max(abs(d[6]), abs(d[7]) * RHO_RMS) * mean_speed <= MIN_EFFECT_M:
        return _Fit(around, T, d, edge, None, np.full(2, np.nan))
    folds = np.array([x[6:] * 1e3 for x, _, _ in
                      run_tasks([partial(solve_latency, group.subset(keep), twists, T, free) for keep in subsets[1:]],
                                workers)])
    return _Fit(around, T, d, edge, folds, np.sqrt((FOLDS - 1) / FOLDS * np.sum((folds - folds.mean(axis=0)) ** 2,
                                                                              axis=0)))


def _take(result: LatencyResult, fit: _Fit, readout: bool) -> None:
    """Fill ``result`` from ``fit``: the extrinsic and the latency, and with ``readout`` the readout too."""
    result.latency_ms, result.sigma_ms = float(fit.d[6] * 1e3), float(fit.sigma_ms[0])
    result.fold_ms = [] if fit.fold_ms is None or not result.measured else list(fit.fold_ms[:, 0])
    result.T_joint, result.T_at, result.around = perturb(fit.T_at, fit.d[:6]), fit.T_at, fit.around
    result.at_bound = bool(abs(fit.d[6]) * 1e3 > 0.95 * MAX_LATENCY_MS or fit.edge)
    if readout:
        result.readout_ms, result.readout_sigma_ms = float(fit.d[7] * 1e3), float(fit.sigma_ms[1])
        result.readout_fold_ms = [] if fit.fold_ms is None else list(fit.fold_ms[:, 1])


def _profile(group, twists: np.ndarray, found: LatencyResult, applied_ms: float) -> tuple[np.ndarray, np.ndarray]:
    """The frames' mean edge cost along the valley a latency and the translation share, for report.md: at each
    total latency from below both none and the estimate to above them, the joint answer with its translation
    moved by what the mean motion over the difference moves the scans (T (p + dt v_mean) = R p + t + dt R v_mean),
    so that only the frames' departures from the mean motion show. Flat where the frames move alike."""
    est = applied_ms + found.latency_ms
    total = np.linspace(min(0.0, est) - PROFILE_MARGIN_MS, max(0.0, est) + PROFILE_MARGIN_MS, PROFILE_STEPS)
    moving = np.flatnonzero(np.any(twists != 0, axis=1))
    v_mean = twists[moving, 3:].mean(axis=0)
    args = _profile_args(group, twists, found)
    cost = []
    for t_ms in total:
        dt_s = (t_ms - est) * 1e-3
        shift = -found.T_joint[:3, :3] @ v_mean * dt_s  # the translation that undoes the mean motion's share
        z = np.r_[0.0, 0.0, 0.0, shift / _UNIT[3:6], t_ms - applied_ms, found.readout_ms]  # (the solve's units: cm, ms)
        means = latency_edge_means(z, *args)
        cost.append(float(np.mean(means)) if means.size else 1.0)
    return total, np.array(cost)


def _readout_profile(group, twists: np.ndarray, found: LatencyResult, applied_ms: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The frames' mean edge cost at T_joint (and the latency found) against the total readout, for report.md:
    from 30 ms below both none and the estimate to 30 ms above them."""
    est = applied_ms + found.readout_ms
    total = np.linspace(min(0.0, est) - PROFILE_MARGIN_MS, max(0.0, est) + PROFILE_MARGIN_MS, PROFILE_STEPS)
    args = _profile_args(group, twists, found)
    latency = found.latency_ms if found.measured else 0.0
    cost = []
    for r_ms in total:
        means = latency_edge_means(np.r_[np.zeros(6), latency, r_ms - applied_ms], *args)
        cost.append(float(np.mean(means)) if means.size else 1.0)
    return total, np.array(cost)


def _profile_args(group, twists: np.ndarray, found: LatencyResult) -> tuple:
    """latency_edge_means' arguments after z at T_joint, unbounded, on the finest maps."""
    c = group.camera
    rho = row_places(group.edge_xyz, found.T_joint, c) if found.readout_measured else np.zeros(len(group.edge_xyz))
    return (np.full(8, 1e9), _UNIT, found.T_joint, np.ascontiguousarray(twists), rho, group.edge_xyz, group.edge_fid,
            group.edge_ch, group.edge_gsize, group.maps[-1], c.K, c.width, c.height, *group.camera_code,
            group.n_frames, ORIENTED_WEIGHT)


LATENCY_REASON = "the camera's stamps lag its exposures"  # (the start of judge_latency's reason: tests, the bench)


def judge_latency(verdict: Verdict, found: LatencyResult | None, applied_ms: float, first: LatencyResult | None,
                  notes: list[str]) -> None:
    """The verdict and notes on the camera's latency. ``applied_ms``: the latency this run's scans were deskewed
    with (the user's --camera-latency-ms, plus ``first``'s estimate where the run was repeated at it)."""
    if first is not None:  # this run was repeated at an estimate: the stamps need the same correction downstream
        verdict.reasons.append(
            f"{LATENCY_REASON} by {first.describe()}: solved with the extrinsic around {first.around} of a first run, "
            f"which it moved {100 * first.moved_m:.0f} cm (along the direction of travel), so the images were "
            f"paired and the scans deskewed {applied_ms:.1f} ms before each image's stamp and the camera "
            "calibrated again. Correct the camera's stamps in your stack by as much (or LiDAR points land off "
            f"their image as the car moves); `calib run --camera-latency-ms {applied_ms:.1f}` gives this answer directly")
        _at_best_warn(verdict)
    if found is None:
        return
    if not found.measured:
        notes.append(f"the camera's latency was not measured: {found.why_not}"
                     + ("" if applied_ms == 0 else f" (the scans were deskewed {applied_ms:.1f} ms before the stamps)"))
        return
    if found.at_bound and not found.matters:
        notes.append(f"the camera's latency ran to the solve's bounds ({found.describe()}, around {found.around}): "
                     "check the camera's stamps against the LiDAR's")
        return
    if found.matters and first is not None:  # still there after one correction: said, not chased further
        verdict.reasons.append(f"{LATENCY_REASON} by a further {found.describe()} after that correction")
        _at_best_warn(verdict)
        return
    what = "the stamps' remaining latency" if applied_ms else "the camera's latency"
    why = (f"it moves the scans {100 * found.effect_m:.1f} cm at the mean speed: not worth a second run"
           if found.effect_m <= MIN_EFFECT_M else "within what the frames tell apart from none")
    notes.append(f"{what}: {found.describe()}, {why}")


READOUT_REASON = "the camera has a rolling shutter"


def judge_readout(verdict: Verdict, found: LatencyResult | None, applied_ms: float, first: LatencyResult | None,
                  notes: list[str], applied_by: str = "") -> None:
    """The verdict and notes on a rolling shutter's readout, as judge_latency: ``applied_ms`` the readout this
    run's scans were moved with (the user's --readout-ms, plus ``first``'s estimate where the run was repeated);
    ``applied_by`` the verdict a readout found was applied by (the answer's before the intrinsics check; the
    verdict's own where empty)."""
    if first is not None:
        verdict.reasons.append(
            f"{READOUT_REASON}: its rows were read out over {first.describe_readout()} more than the "
            f"{applied_ms - first.readout_ms:.1f} ms assumed (solved with the extrinsic around {first.around} of a first "
            f"run, which it moved {100 * first.moved_m:.0f} cm), so each scan point was moved to its row's instant "
            f"over a {applied_ms:.1f} ms readout and the camera calibrated again. Check it against the sensor's "
            f"datasheet (line time x rows; your stack's projection wants it too); `calib run --readout-ms "
            f"{applied_ms:.1f}` gives this answer directly")
        _at_best_warn(verdict)
    if found is None:
        return
    if not found.readout_measured:
        notes.append(f"a rolling shutter's readout was not measured: {found.readout_why_not}"
                     + (f" (the scans were moved over a {applied_ms:.1f} ms readout)" if applied_ms else ""))
        return
    if found.readout_matters and first is not None:  # still there after one correction: said, not chased further
        verdict.reasons.append(f"{READOUT_REASON}: a further {found.describe_readout()} after that correction")
        _at_best_warn(verdict)
        return
    if found.readout_matters and applied_ms:  # the user's (a datasheet's): not replaced by a fit, only doubted
        verdict.reasons.append(
            f"{READOUT_REASON}: image edges point at a readout {found.describe_readout()} beyond the {applied_ms:.1f} ms "
            f"given (--readout-ms); check it against the sensor's datasheet (line time x rows): `calib run "
            f"--readout-ms {applied_ms + found.readout_ms:.1f}` calibrates over the frames' instead")
        _at_best_warn(verdict)
        return
    if found.readout_matters and not found.readout_to_apply(applied_by or verdict.verdict):
        notes.append(f"a rolling shutter's readout of {found.describe_readout()} fits image edges best around the "
                     "answer, which FAILed: not applied (rows taken under a wrong answer mislead it); if the camera "
                     "has a rolling shutter, give its readout (`--readout-ms`, the datasheet's)")
        return
    what = f"the readout beyond the {applied_ms:.1f} ms applied" if applied_ms else "a rolling shutter's readout"
    why = (f"it moves a typical row's scan {100 * found.readout_effect_m:.1f} cm at the mean speed: not worth a second run"
           if found.readout_effect_m <= MIN_EFFECT_M else "within what the frames tell apart from none")
    notes.append(f"{what}: {found.describe_readout()}, {why}")


def _at_best_warn(verdict: Verdict) -> None:
    if verdict.verdict == "PASS":
        verdict.verdict, verdict.confirmation = "WARN", ""


__all__ = ["LatencyResult", "latency_check", "judge_latency", "judge_readout", "solve_latency", "LATENCY_REASON",
           "READOUT_REASON"]
