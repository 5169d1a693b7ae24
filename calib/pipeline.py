"""`calib run`: log -> calibrated extrinsic with an honest verdict.

The run, per camera, is the list in design.md:
select -> per-frame network + RANSAC PnP -> fuse -> refine -> judge -> write.
Every stage is a function over arrays in its own module; this file owns the loop, the progress display and
the hand-over between stages.
"""

from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass, field, replace

import numpy as np

from calib.basin_check import apply_basin, basin_check, measured_from
from calib.errors import PipelineError
from calib.frame_workers import frame_rng
from calib.fuse import MIN_FRAME_INLIERS, FrameEstimate, FusionResult, fuse_estimates
from calib.geometry.ego_motion import deskew_notes
from calib.geometry.motion_heading import heading_pair, usable_pairs
from calib.geometry.pnp import solve_pnp_ransac
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, invert, transform_points
from calib.intensity_check import bias_stage
from calib.intrinsics_check import intrinsics_checks, judge_intrinsics
from calib.latency_check import LatencyResult, judge_latency, judge_readout, latency_check
from calib.motion_pairs import heading_frames, turn_pairs
from calib.quality import (
    Verdict,
    advise_longer_drive,
    bootstrap_covariance,
    confirm_second_start,
    heldout_rmse_px,
    jackknife_covariance,
    judge,
    judge_direction,
    judge_edge_pull,
    judge_prior_refinement,
    judge_stated_sigma,
)
from calib.refine_scene import Scene
from calib.refine_starts import START_LABELS, deviation, every_frame, refine_stage
from calib.rolling_shutter import reference_extrinsic, refine_at_rows, restore_points, scene_points
from calib.run_config import RunConfig
from calib.select import frame_quality, is_near_duplicate, pick_review_frames, spread_frames, thin_frame
from calib.start_sweep import SweepOutcome, choose_start
from calib.travel_check import apply_heading, judge_heading, note_rig_rotation, rig_rotation
from calib.types import Frame


@dataclass
class FrameRecord:
    """One row of frames.csv."""

    index: int
    stamp_ns: int
    status: str  # used | rejected | skipped
    reason: str = ""
    T_cam_lidar: np.ndarray | None = None
    num_matches: int = 0
    num_inliers: int = 0
    rmse_px: float = float("nan")
    points_in_view: int = 0
    texture: float = 0.0
    seconds: float = 0.0
    speed_mps: float = float("nan")  # ego speed from scan-to-scan registration (nan: scan not deskewed)
    turn_dps: float = float("nan")  # ... and its rate of turn (deg/s)
    point_times: str = ""  # where its deskewing took its points' times: field, sweep, none (not deskewed), or ""


@dataclass
class CameraRun:
    """Everything one camera's run produced, for the writers."""

    camera_topic: str
    lidar_topic: str
    T_init: np.ndarray
    prior_given: bool
    records: list[FrameRecord]
    estimates: list[FrameEstimate]
    fusion: FusionResult | None
    refine: object | None
    T_final: np.ndarray
    covariance: np.ndarray
    verdict: Verdict
    sync_stats: dict
    review_frames: list[Frame] = field(default_factory=list)
    all_frames: list[Frame] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    refine_start: str = "fused"  # what the refinement that gave T_final started from: a key of START_LABELS
    intensity_check: object = None  # intensity_check.IntensityCheck of T_final, or None where it did not run
    joint: bool = False  # T_final is the joint optimum of edges and NID (they disagreed; intensity_check.py)
    basin: object = None  # basin_check.BasinCheck of the edge answer, or None where it did not run
    sweep: SweepOutcome | None = None  # what picked the network's start, with no prior (start_sweep.py)
    heading_err_deg: float = float("nan")  # the answer against the direction of travel (travel_check.judge_heading)
    latency: LatencyResult | None = None  # the camera's latency solved for at the answer (calib.latency_check)
    camera_latency_ms: float = 0.0  # the latency its images were paired and its scans deskewed at
    readout_ms: float = 0.0  # the rolling shutter's readout its scans were moved with (calib.rolling_shutter)
    readout_first: LatencyResult | None = None  # a readout found on a first pass, stages 4-5 then run again over it
    motion: object = None  # hand_eye.MotionRotation: the rotation the rig's turns give, or None (travel_check)
    intrinsics: dict = field(default_factory=dict)  # intrinsics_check.IntrinsicsCheck per axis checked at the
    # answer (focal, distortion, cx, cy; none where the check did not run)
    verdict_before_intrinsics: str = ""  # what a readout found is applied by: not where the answer FAILed before
    # the intrinsics check (a rolling shutter's row-wise shift fits a principal point off too, and the run over the
    # readout checks the intrinsics again)


# ------------------------------------------------------------------------------------------ stage 2


def estimate_frame(frame: Frame, T_init: np.ndarray, estimator, config: RunConfig, rng: np.random.Generator):
    """Network -> correspondences -> RANSAC PnP for one frame.

    Returns (FrameEstimate | None, reason, num_matches, correspondences_in_pixels).
    """
    xyz, intensity = frame.cloud.xyz, frame.cloud.intensity
    if len(xyz) > config.max_points:
        keep = rng.choice(len(xyz), config.max_points, replace=False)
        xyz = xyz[keep]
        intensity = intensity[keep] if intensity is not None else None
    xyz_prior = transform_points(T_init, xyz)
    corr = estimator.correspondences(frame.image.pixels, frame.camera, xyz_prior, intensity)
    n = int(len(corr.uv))
    if n == 0:
        return None, "the network found no correspondences", 0, None
    pnp = solve_pnp_ransac(corr.xyz, corr.uv, frame.camera, weights=corr.weight, reproj_px=config.ransac_px,
                           iterations=config.ransac_iterations)
    if not pnp.success:
        return None, f"PnP failed: {pnp.message}", n, corr
    T_cam_lidar = pnp.T_cam_lidar @ T_init
    inl = pnp.inliers
    est = FrameEstimate(
        index=frame.index,
        T_cam_lidar=T_cam_lidar,
        xyz_lidar=transform_points(invert(T_init), corr.xyz[inl]),
        uv=np.asarray(corr.uv[inl], dtype=np.float64),
        weights=np.asarray(corr.weight[inl], dtype=np.float64),
        num_inliers=pnp.num_inliers,
        rmse_px=pnp.rmse_px,
        camera=frame.camera,
    )
    return est, "", n, corr


def sweep_task(frame: Frame, starts: list[np.ndarray], estimator, config: RunConfig) -> list[tuple[int, float] | None]:
    """Per start T0: (PnP inliers, rotation move from T0 in degrees) of the network started there, or None.
    The frame's image is encoded once for all of them where the estimator can (``one_image``)."""
    def one(T0: np.ndarray) -> tuple[int, float] | None:
        est, _, _, _ = estimate_frame(frame, T0, estimator, config, frame_rng(config.seed, frame.index))
        return None if est is None else (est.num_inliers, deviation(T0, est.T_cam_lidar)[0])

    with getattr(estimator, "one_image", nullcontext)():
        return [one(T0) for T0 in starts]


# ------------------------------------------------------------------------------------------ the run


@dataclass
class FrameOutcome:
    """Stage 2's result for one frame (what a worker sends back)."""

    frame: Frame  # deskewed and thinned: what refinement and the review need
    record: FrameRecord
    estimate: FrameEstimate | None
    note: str  # why the scan was not deskewed, or ""
    scene: object = None  # its refine_scene.SceneFrame (edge maps, depth edges) when stage 4 runs


def process_frame(frame: Frame, T_init: np.ndarray, estimator, config: RunConfig) -> FrameOutcome:
    """Stage 1b-2 for one frame: deskew, network + PnP, thin for refinement."""
    t = time.perf_counter()
    rng = frame_rng(config.seed, frame.index)
    fr, motion, why = _deskew(frame, config, T_init)
    est, reason, n_matches, _ = estimate_frame(fr, T_init, estimator, config, rng)
    rec = FrameRecord(fr.index, fr.cloud.stamp_ns, "used" if est else "rejected", reason, num_matches=n_matches)
    if motion is not None and motion.ok:
        rec.speed_mps, rec.turn_dps, rec.point_times = motion.speed_mps, motion.yaw_rate_dps, fr.meta["point_times"]
    if est is not None:
        rec.T_cam_lidar, rec.num_inliers, rec.rmse_px = est.T_cam_lidar, est.num_inliers, est.rmse_px
    thin = thin_frame(fr, config.refine_points, rng)
    scene = None
    if config.refine:  # the pose-independent side of stage 4, here on the worker rather than later in series
        from calib.refine_scene import prepare_frames

        c = thin.cloud
        scene = prepare_frames([(thin.image.pixels, thin.camera, c.xyz, c.intensity, c.ring,
                                 thin.meta.get("depth_edges"), thin.meta.get("depth_edge_kinds"),
                                 thin.meta.get("depth_edge_spans"))], config.intensity_steps)[0]
        if fr.meta.get("point_times") in ("field", "sweep"):  # deskewed: what calib.latency_check moves it by (a
            # scan left smeared would tell it, and a rolling shutter's readout, wrong)
            scene = replace(scene, twist=np.asarray(motion.twist, np.float64), sweep=fr.meta.get("sweep"))
    rec.seconds = time.perf_counter() - t
    return FrameOutcome(thin, rec, est, f"scans not deskewed ({why})" if why else "", scene)


def _without_image(outcome: FrameOutcome) -> FrameOutcome:
    """What a worker sends back: the frame without its image, which the parent still holds (1.4 MB less
    to pickle per KITTI-sized frame)."""
    return replace(outcome, frame=replace(outcome.frame, image=None))


@dataclass
class _Collected:
    records: list[FrameRecord]
    estimates: list[FrameEstimate]
    frames: list[Frame]
    T_init: np.ndarray
    notes: list[str]
    scene: Scene = field(default_factory=Scene)  # refine_scene.SceneFrame per frame (stage 4 on), stacked as they come
    heading: list = field(default_factory=list)  # motion_heading.HeadingPair of the pairs that gave one (stage
    # 1c's, then stage 2b's where the rig turned: calib.motion_pairs)
    sweep: SweepOutcome | None = None  # what picked the start, with no prior


def collect_estimates(frames, prior_T, estimator, config: RunConfig, progress, skipped: list[int] | None = None,
                      heading_frames: list[tuple[Frame, Frame]] = (), available: int | None = None) -> _Collected:
    """Stages 1-2 over a stream of frames: gate on content, then network + PnP per accepted frame.
    ``skipped``: where given, the index of each frame the gates skip is appended as it is skipped.
    ``heading_frames``: consecutive frame pairs, first measured for the direction of travel (``heading``).
    ``available``: how many frames the stream can hold at most (the log's synchronized pairs): with
    max_frames, it bounds the room reserved for the scene's stacked maps (a --max-frames far beyond a short
    log's length must not reserve gigabytes).

    The first ``sweep_frames`` accepted frames pick the start (choose_start): among yaw hypotheses with no
    prior; with one (and ``sweep_with_prior``), between the prior and the hypotheses beside it. Accepted
    frames are estimated on worker processes (calib.frame_workers), a few ahead of the log's reader.
    """
    from calib.frame_workers import TaskPool, worker_count

    contest = prior_T is not None and config.sweep_with_prior
    capacity = config.max_frames if available is None else min(config.max_frames, available)
    out = _Collected([], [], [], None if contest else prior_T, [], Scene(capacity=max(capacity, 1)))
    accepted_scores, pending, submitted = {}, [], 0  # frame index -> its gate score, for near duplicates
    workers = worker_count(config.workers, estimator)
    functions = {"frame": lambda f, T: _without_image(process_frame(f, T, estimator, config)),
                 "sweep": lambda f, T: sweep_task(f, T, estimator, config),
                 "heading": heading_pair}
    images = {}  # frame index -> its image, from submission until its outcome is recorded (it comes back without)

    def record(outcomes: list[FrameOutcome]) -> None:
        for o in outcomes:
            out.records.append(o.record)
            if o.estimate is not None:
                out.estimates.append(o.estimate)
            if o.note and o.note not in out.notes:
                out.notes.append(o.note)
            out.frames.append(replace(o.frame, image=images.pop(o.frame.index)))
            if o.scene is not None:
                out.scene.append(o.scene)
            r = o.record
            progress(len(out.frames), config.max_frames, f"frame {r.index}: " + (r.reason or f"{r.num_inliers} inliers"))

    def submit(frame: Frame) -> None:
        images[frame.index] = frame.image
        pool.submit("frame", frame, out.T_init)

    def start_from(batch: list[Frame]) -> None:
        out.T_init, notes, out.sweep = choose_start(batch, pool, config, prior_T, out.heading)
        out.notes += notes
        for fr in batch:
            submit(fr)

    with TaskPool(functions, workers) as pool:
        if heading_frames:
            out.heading, why = usable_pairs(pool.map("heading", heading_frames))
            out.notes += why
        for frame in frames:
            if submitted + len(pending) >= config.max_frames:
                break
            start = next((T for T in (out.T_init, prior_T) if T is not None), T_CAM_LIDAR_FORWARD)
            score = frame_quality(frame.image.pixels, transform_points(start, frame.cloud.xyz), frame.camera,
                                  prior_trusted=prior_T is not None)  # a sweep's start is a guess: with
            # no prior only valid points and texture gate (KITTI: a start 158 deg off skipped a good frame)
            reason = score.reason
            earlier = [k for k in accepted_scores if k < frame.index]  # the accepted frame before it in the log
            if reason is None and earlier and is_near_duplicate(accepted_scores[max(earlier)], score):
                reason = "near duplicate of the previous frame (vehicle stationary)"
            if reason is not None:
                out.records.append(FrameRecord(frame.index, frame.cloud.stamp_ns, "skipped", reason,
                                               points_in_view=score.points_in_view, texture=score.texture))
                if skipped is not None:
                    skipped.append(frame.index)
                continue
            accepted_scores[frame.index] = score
            if out.T_init is None:
                pending.append(frame)
                if len(pending) >= config.sweep_frames:
                    start_from(pending)
                    submitted, pending = submitted + len(pending), []
            else:
                submit(frame)
                submitted += 1
            record(pool.collect(keep=2 * workers))  # a few frames ahead of the reader, no more
        if pending:  # fewer accepted frames than the sweep wanted
            start_from(pending)
        record(pool.collect())
    out.records.sort(key=lambda r: r.index)
    return out


def _deskew(frame: Frame, config: RunConfig, T_view: np.ndarray):
    """Stage 1b: (the frame's scan at its image's time (calib.geometry.ego_motion; a scan without per-point times
    with the camera's view taken under ``T_view``, the run's start), motion, why not or "")."""
    from calib.geometry.ego_motion import deskew_frame

    if not config.deskew:  # iter_frames was not asked for neighbour scans either
        return frame, None, ""
    return deskew_frame(frame, config.intensity_steps, config.camera_latency_ms * 1e-3, T_view)


def run_camera(log_path: str, camera_topic: str | None, lidar_topic: str | None, intrinsics,
               prior_T: np.ndarray | None, estimator, config: RunConfig, progress, use_receive_time: bool = False,
               tolerance_ns: int | None = None) -> CameraRun:
    """Calibrate one camera against the LiDAR. ``progress(done, total, note)`` is called per frame. Where the
    camera's latency matters (calib.latency_check), the camera is calibrated once more, its images paired and its
    scans deskewed at the estimate (``CameraRun.camera_latency_ms``, ``readout_ms``: what the answer used)."""
    args = (log_path, camera_topic, lidar_topic, intrinsics, prior_T, estimator)
    run = _run_camera_once(*args, config, progress, use_receive_time, tolerance_ns)
    first = run.latency if run.latency is not None and run.latency.matters else None
    readout = first is not None and first.readout_to_apply(run.verdict_before_intrinsics, config.readout_ms)
    first_readout = run.readout_first or (first if readout else None)
    if first is not None:  # images paired anew: every stage again (a readout alone reruns stages 4-5 only, below)
        config = replace(config, camera_latency_ms=config.camera_latency_ms + first.latency_ms,
                         readout_ms=run.readout_ms + (first.readout_ms if readout else 0.0))
        why = f"at a {config.camera_latency_ms:.0f} ms latency" + (
            f" over a {config.readout_ms:.0f} ms readout" if readout else "")
        rows_T = run.T_final if config.readout_ms else None
        del run  # its frames go before the second run reads them again
        run = _run_camera_once(*args, config, lambda done, total, note: progress(done, total, f"again {why}: {note}"),
                               use_receive_time, tolerance_ns, rows_T, readout_again=False)
    judge_latency(run.verdict, run.latency, run.camera_latency_ms, first, run.notes)
    judge_readout(run.verdict, run.latency, run.readout_ms, first_readout, run.notes, run.verdict_before_intrinsics)
    return run


def _run_camera_once(log_path: str, camera_topic: str | None, lidar_topic: str | None, intrinsics,
                     prior_T: np.ndarray | None, estimator, config: RunConfig, progress, use_receive_time: bool,
                     tolerance_ns: int | None, shutter_T: np.ndarray | None = None, readout_again: bool = True
                     ) -> CameraRun:
    """Stages 1-5 once. Where the latency check finds a rolling shutter's readout that matters (and no latency
    that does: run_camera runs everything again then), stages 4-5 again over it (``CameraRun.readout_first``)."""
    from calib._memory import return_freed_memory
    from calib._threads import one_thread_libraries
    from calib.io import open_log, plan_sync

    one_thread_libraries()  # small products only; BLAS threads would fight the workers
    return_freed_memory()  # what an earlier run in this process left to the allocator
    t0 = time.perf_counter()
    with open_log(log_path) as log:
        # 1. Select candidates from stamps alone, spread over the drive; content gates come per frame.
        plan = plan_sync(log, camera_topic=camera_topic, lidar_topic=lidar_topic, intrinsics=intrinsics,
                         use_receive_time=use_receive_time, tolerance_ns=tolerance_ns,
                         latency_ns=int(round(config.camera_latency_ms * 1e6)))
        skipped: list[int] = []  # filled by the content gates as the frames stream past
        # 2. Per frame: network -> correspondences -> RANSAC PnP (first, the direction of travel).
        got = collect_estimates(spread_frames(log, plan, config.max_frames, config.candidate_factor, config.deskew,
                                              skipped), prior_T, estimator, config, progress,
                                skipped, heading_frames(log, plan, config), len(plan.pairs))
        got.heading += turn_pairs(log, plan, got.records, config, got.heading, got.notes,  # 2b: where it turned
                                  lambda note: progress(len(got.frames), len(got.frames), note))
    if not got.frames:
        reasons = sorted({r.reason for r in got.records if r.reason})
        raise PipelineError(f"no frames left after selection ({len(got.records)} looked at): "
                            + ("; ".join(reasons[:3]) or "the log has no synchronized frames"))
    got.notes += deskew_notes(got.frames, [r.speed_mps for r in got.records if np.isfinite(r.speed_mps)])
    if not got.estimates and (prior_T is None or not (config.refine and config.refine_from_prior)):
        raise PipelineError(f"PnP failed on {every_frame(len(got.frames))}; check the camera topic, "
                            "the intrinsics and the --init prior")
    t_net = time.perf_counter()

    # 3. Fuse: consensus over frames, then one joint PnP over the pooled inliers.
    fusion, no_pose = _fuse_or_fall_back(got, prior_T, config)
    for rec in got.records:
        if fusion is not None and rec.index in fusion.rejected:
            rec.status, rec.reason = "rejected", fusion.rejected[rec.index]
    t_fuse = time.perf_counter()
    times = (t0, t_net, t_fuse)
    unmoved, mark = scene_points(got.scene), len(got.notes)
    run = _refine_and_judge(plan, got, fusion, no_pose, prior_T, config, progress, shutter_T, times)
    found = run.latency
    if (readout_again and found is not None and found.readout_to_apply(run.verdict_before_intrinsics, config.readout_ms)
            and not found.matters):
        restore_points(got.scene, unmoved)  # the scene as stage 3 left it
        del got.notes[mark:]
        config = replace(config, readout_ms=config.readout_ms + found.readout_ms)
        run = _refine_and_judge(plan, got, fusion, no_pose, prior_T, config, lambda done, total, note: progress(
            done, total, f"again over a {config.readout_ms:.0f} ms readout: {note}"), run.T_final, times)
        run.readout_first = found
    return run


def _refine_and_judge(plan, got: _Collected, fusion: FusionResult | None, no_pose: str, prior_T: np.ndarray | None,
                      config: RunConfig, progress, shutter_T: np.ndarray | None, times: tuple) -> CameraRun:
    """Stages 4 and 5 on stage 3's outcome (``times``: when the run began, stage 2 and stage 3 ended)."""
    t0, t_net, t_fuse = times

    # 4. Refine over all selected frames, bounded, kept only if held-out frames agree better; with a prior
    #    the prior is a second start, kept when image edges prefer it to the network's answer.
    scene = got.scene  # one stack of edge maps for every start, score and the bias check
    n = len(got.frames)  # the frames are done; the bar's note says what runs now (no per-frame progress)
    progress(n, n, f"refining on image edges over {n} frames" if config.refine else "judging")
    motion = rig_rotation(got.heading, config.motion_start, got.notes)  # a start: the rig's turns
    (refine, T_final, start, why), _ = refine_at_rows(  # (a rolling shutter's rows: calib.rolling_shutter)
        scene, config.readout_ms, reference_extrinsic(fusion, prior_T, shutter_T), got.notes,
        lambda: refine_stage(scene, fusion, prior_T, config, got.notes, got.heading, no_pose, motion))
    if config.refine and config.basin_starts:
        progress(n, n, "looking for other optima of image edges around the answer")
    refine, T_final, basin = basin_check(scene, refine, T_final, config, got.notes, refold=start != "fused")
    t_refine = time.perf_counter()

    # 5. Judge: spread over frames, held-out reprojection, verdict with reasons.
    rejudge = None  # the verdict from a covariance of refinement folds, where the answer is judged on them
    if start != "fused":
        def rejudge(cov: np.ndarray, folds: str = "refinement folds") -> Verdict:
            return judge_prior_refinement(refine, cov, len(got.frames), why, START_LABELS[start], folds=folds)

        covariance = jackknife_covariance(refine.fold_deltas)
        verdict = rejudge(covariance)
    else:
        covariance = bootstrap_covariance(got.estimates, fusion, n_boot=config.bootstrap, seed=config.seed)
        heldout = heldout_rmse_px(got.estimates, fusion)
        verdict = judge(fusion, refine, covariance, prior_T=prior_T, heldout_rmse=heldout,
                        frames_total=len(got.frames))
        covariance = judge_edge_pull(verdict, refine, covariance)
    if config.refine and config.intensity_check:
        progress(n, n, "checking the answer against LiDAR intensity (NID)")
    T_final, covariance, verdict, check, joint = bias_stage(scene, refine, T_final, covariance, verdict, config,
                                                            got.notes, rejudge, got.heading)
    if joint:  # the basin check ran around the edge answer the joint answer replaced
        basin = measured_from(basin, T_final, scene, config, got.notes)
    covariance = apply_basin(verdict, covariance, basin)
    heading_err = judge_heading(verdict, T_final, got.heading, got.notes)
    covariance = apply_heading(verdict, covariance, T_final, got.heading)
    if judge_direction(verdict, got.sweep, heading_err, prior_T is not None):
        covariance = np.full((6, 6), np.inf)  # the camera may be turned about: no spread over frames bounds that
    judge_stated_sigma(verdict)  # the bias check widened the 1-sigma without judging it again (after the FAILs
    # that say more: a FAIL keeps its reasons)
    if start != "fused":  # WARN at best so far: lifted where evidence independent of image edges agrees
        confirm_second_start(verdict, refine, check, heading_err, prior_T, T_final, fusion is not None, got.notes)
    advise_longer_drive(verdict, len(got.frames), config.max_frames)
    before_intrinsics = verdict.verdict
    intrinsics = judge_intrinsics(verdict, intrinsics_checks(scene, refine, T_final, config), got.notes)  # last
    note_rig_rotation(motion, T_final, got.notes)
    latency = None
    if config.refine and config.latency_check:
        progress(n, n, "solving for the camera's latency")
        starts = [("the answer", T_final)]  # and where that FAILed, the prior too: what the user trusts
        starts += [("the --init prior", prior_T)] if verdict.verdict == "FAIL" and prior_T is not None else []
        latency = latency_check(scene, starts, config.workers, config.seed, config.camera_latency_ms,
                                config.readout_ms, config.readout_check)
    t_judge = time.perf_counter()
    return CameraRun(
        camera_topic=plan.camera_topic,
        lidar_topic=plan.lidar_topic,
        T_init=got.T_init,
        prior_given=prior_T is not None,
        records=got.records,
        estimates=got.estimates,
        fusion=fusion,
        refine=refine,
        T_final=T_final,
        covariance=covariance,
        verdict=verdict,
        sync_stats={"summary": plan.describe(), "gap_ms": plan.gap_stats_ms, "dropped": plan.dropped,
                    "pairs": len(plan.pairs), "intrinsics": plan.intrinsics_source},
        review_frames=pick_review_frames(got.frames, 3),
        all_frames=got.frames,
        notes=got.notes,
        refine_start=start,
        intensity_check=check,
        basin=basin,
        joint=joint,
        sweep=got.sweep,
        heading_err_deg=heading_err,
        latency=latency,
        motion=motion,
        intrinsics=intrinsics,
        verdict_before_intrinsics=before_intrinsics,
        camera_latency_ms=config.camera_latency_ms,
        readout_ms=config.readout_ms,
        timings={"network_s": t_net - t0, "fuse_s": t_fuse - t_net, "refine_s": t_refine - t_fuse,
                 "judge_s": t_judge - t_refine, "total_s": t_judge - t0, "frames": len(got.frames)},
    )


def _fuse_or_fall_back(got: _Collected, prior_T: np.ndarray | None, config: RunConfig
                       ) -> tuple[FusionResult | None, str]:
    """Stage 3: (fusion, ""), or (None, why) where there is nothing to fuse but a prior to refine: no frame
    gave a pose, or every pose rests on too few inliers (then each such frame is recorded as rejected, and
    stage 4 refines the prior alone, as when PnP failed everywhere)."""
    if not got.estimates:
        return None, ""  # refine_stage says it: PnP failed on every frame
    try:
        return fuse_estimates(got.estimates, seed=config.seed), ""
    except PipelineError:
        if prior_T is None or not (config.refine and config.refine_from_prior):
            raise
    for rec in got.records:
        if rec.status == "used":
            rec.status, rec.reason = "rejected", f"only {rec.num_inliers} PnP inliers (need {MIN_FRAME_INLIERS})"
    solved, n = len(got.estimates), len(got.frames)
    got.estimates.clear()
    return None, f"PnP kept fewer than {MIN_FRAME_INLIERS} inliers on " + (
        every_frame(n) if solved == n else f"{solved} of {n} frames and failed on the rest")


__all__ = ["START_LABELS", "RunConfig", "CameraRun", "FrameRecord", "run_camera", "estimate_frame", "refine_stage", "deviation"]
