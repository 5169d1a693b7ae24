"""Refinement: LiDAR depth edges, ring recovery, and multi-frame recovery of planted offsets on synthetic drives."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.geometry.camera import resize_camera
from calib.geometry.lidar_edges import INTENSITY_STEP, depth_edges, scan_lines
from calib.geometry.metrics import pose_errors
from calib.geometry.se3 import delta_between, perturb
from calib.intensity_check import apply_check, bias_stage, disagrees, intensity_check, joint_answer, widen
from calib.pipeline import RunConfig
from calib.quality import Verdict, judge_prior_refinement
from calib.refine import RefineResult, edge_score, prepare_frames, refine_extrinsic
from calib.sim.rig import Rig, kitti_like
from calib.sim.sampler import SimSampler

N_FRAMES = 6


@pytest.fixture(scope="module")
def drive():
    """6 views of 2 procedural streets through a KITTI-like rig at half resolution (621 x 188)."""
    r = kitti_like()
    rig = Rig(r.lidar_model, r.T_vehicle_lidar, resize_camera(r.camera, 0.5, 0.5), r.T_vehicle_cam, "kitti_half")
    s = SimSampler(11, views_per_scene=3, nthreads=2, fixed_rig=rig)  # one extrinsic, as a drive's frames
    samples = [s.sample(i) for i in range(N_FRAMES)]
    frames = [(d["image"], d["camera"], d["xyz"], d["intensity"]) for d in samples]
    return frames, rig.T_cam_lidar, samples


def _offset(rng: np.random.Generator, rot_deg: float, trans_m: float) -> np.ndarray:
    w, v = rng.normal(size=3), rng.normal(size=3)
    return np.r_[w / np.linalg.norm(w) * np.deg2rad(rot_deg), v / np.linalg.norm(v) * trans_m]


def _pole_scan() -> np.ndarray:
    """32-beam spinning LiDAR at 1.7 m, ring-major storage: ground plane, a wall 20 m ahead, a 0.4 m-wide
    pole 8 m ahead (top at z = 0.5)."""
    el = np.deg2rad(np.linspace(-20, 5, 32))
    az = np.deg2rad(np.arange(-60, 60, 0.2))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < 0, -1.7 / d[:, 2], np.inf)
        t_wall = np.where(d[:, 0] > 0, 20.0 / d[:, 0], np.inf)
        t_pole = np.where(d[:, 0] > 0, 8.0 / d[:, 0], np.inf)
    hit_pole = (np.abs(t_pole * d[:, 1]) < 0.2) & (t_pole * d[:, 2] + 1.7 < 2.2) & (t_pole * d[:, 2] > -1.7)
    t = np.minimum(t_ground, t_wall)
    t = np.where(hit_pole & (t_pole < t), t_pole, t)
    ok = np.isfinite(t) & (t < 100)
    return d[ok] * t[ok, None]


def test_depth_edges_keep_the_foreground_contour_not_ground_or_background():
    xyz = _pole_scan()
    ring = scan_lines(xyz)
    assert len(np.unique(ring)) == 32
    edges = depth_edges(xyz, ring)
    assert len(edges) >= 2 * 16  # both sides of the pole on every ring that sees it, plus its top
    # every edge point lies on the pole's contour at the foreground range; none on ground or wall
    assert np.all(np.abs(edges[:, 0] - 8.0) < 0.05), edges[np.abs(edges[:, 0] - 8.0) >= 0.05]
    side = edges[np.abs(edges[:, 2] - 0.5) > 0.1]
    # midway between the last pole ray and the first background ray: within half an azimuth step of y=+-0.2
    assert np.all(np.abs(np.abs(side[:, 1]) - 0.2) < 8.0 * np.deg2rad(0.2) / 2 + 1e-3)
    assert np.any(np.abs(edges[:, 2] - 0.5) < 0.15)  # the pole's top, from the jump across rings


def test_ground_is_no_depth_edge_with_uneven_beams_and_dropped_returns():
    """Ground seen by unevenly spaced beams (VLP-32C-like: 9 deg apart at the bottom, 0.33 near the
    horizon), with 15 % of returns missing: no edges on the ground, the pole's contour still found."""
    el = np.deg2rad([-25, -15.6, -11.3, -8.8, -7.3, -6.1, -5.3, -4.7, -4.0, -3.7, -3.3, -3.0, -2.7, -2.3, -2.0,
                     -1.7, -1.3, -1.0, -0.7, -0.3, 0.0, 0.3, 0.7, 1.0, 1.3, 1.7, 2.3, 3.3, 4.7, 7.0, 10.3, 15.0])
    az = np.deg2rad(np.arange(-60, 60, 0.2))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[:, 2] < 0, -1.73 / d[:, 2], np.inf)
        t_pole = np.where(d[:, 0] > 0, 10.0 / d[:, 0], np.inf)
    hit_pole = (np.abs(t_pole * d[:, 1]) < 0.2) & (t_pole * d[:, 2] < 1.0) & (t_pole < t)
    t = np.where(hit_pole, t_pole, t)
    ring = np.repeat(np.arange(len(el)), len(az))
    keep = np.isfinite(t) & (t < 80) & (np.random.default_rng(0).random(len(t)) > 0.15)
    edges = depth_edges(d[keep] * t[keep, None], ring[keep])
    on_ground = edges[:, 2] < -1.6
    assert on_ground.sum() <= 0.01 * len(edges), edges[on_ground][:5]
    assert np.sum(np.abs(edges[:, 0] - 10.0) < 0.1) >= 10  # the pole's sides


def test_contour_points_read_the_image_edges_of_their_own_orientation():
    """A pole's sides (jumps along a ring) read up-and-down image edges, its top (a jump between rings)
    sideways ones; with the camera rolled 90 deg the two swap. The image side: a vertical bar's edges land
    in the up-and-down channel only, a horizontal bar's in the sideways one."""
    import cv2

    from calib.geometry.lidar_edges import ACROSS_RINGS, ALONG_RING
    from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, make_T, so3_exp
    from calib.refine_points import edge_channels as _edge_channels
    from calib.refine_scene import MAP_LEVELS, SIDEWAYS, UP_DOWN, edge_cost_maps
    from calib.types import CameraModel

    xyz = _pole_scan()
    edges, kind = depth_edges(xyz, scan_lines(xyz), return_kind=True)
    top = edges[:, 2] > 0.4
    assert (kind[~top] == ALONG_RING).all() and (kind[top] == ACROSS_RINGS).any()
    camera = CameraModel(np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]), np.zeros(5), 640, 480, "plumb_bob")
    ch = _edge_channels(T_CAM_LIDAR_FORWARD, edges, kind, camera)
    assert (ch[kind == ALONG_RING] == UP_DOWN).all() and (ch[kind == ACROSS_RINGS] == SIDEWAYS).all()
    rolled = make_T(so3_exp([0.0, 0.0, np.pi / 2]), np.zeros(3)) @ T_CAM_LIDAR_FORWARD  # about the optical axis
    ch = _edge_channels(rolled, edges, kind, camera)
    assert (ch[kind == ALONG_RING] == SIDEWAYS).all() and (ch[kind == ACROSS_RINGS] == UP_DOWN).all()
    assert (_edge_channels(T_CAM_LIDAR_FORWARD, edges, np.full(len(edges), -1), camera) == -1).all()

    image = np.full((480, 640, 3), 40, np.uint8)
    cv2.rectangle(image, (100, 50), (140, 430), (220, 220, 220), -1)  # a vertical bar
    cv2.rectangle(image, (300, 200), (600, 240), (220, 220, 220), -1)  # a horizontal bar
    fine = edge_cost_maps(image)[-1].astype(np.float64) / MAP_LEVELS
    assert fine.shape == (2, 480, 640)
    side_of_vertical, top_of_horizontal = (240, 100), (200, 450)  # (row, column) on each bar's long edge
    # its own channel reads an edge; the other, with no edge of its orientation near, reads neutral ground
    assert fine[UP_DOWN][side_of_vertical] < 0.2 and fine[SIDEWAYS][side_of_vertical] > 0.45
    assert fine[SIDEWAYS][top_of_horizontal] < 0.2 and fine[UP_DOWN][top_of_horizontal] > 0.45


def test_texture_reads_as_neutral_ground_and_only_an_edge_that_stands_out_pulls(monkeypatch):
    """The cost maps are relative to their local mean: dense texture (every pixel near some Canny edge) reads
    as plain ground does, ~0.5, so LiDAR contours gain nothing by sliding into it; an isolated edge reads
    ~0. With the raw distance, texture read nearly as low as the edge itself."""
    from calib.refine_scene import MAP_LEVELS, UP_DOWN, edge_cost_maps

    rng = np.random.default_rng(0)
    image = np.full((480, 640, 3), 60, np.uint8)
    image[:, 320:] = np.repeat(rng.integers(0, 255, (480, 320, 1), dtype=np.uint8), 3, axis=2)  # noise texture
    image[100:380, 150:200] = 200  # a bright bar on plain ground: its sides are edges that stand out
    fine = edge_cost_maps(image)[-1].astype(np.float64) / MAP_LEVELS
    texture, plain, side = fine[:, 100:380, 400:600], fine[:, 100:380, 20:100], fine[UP_DOWN, 240, 145:155].min()
    assert abs(texture.mean() - 0.5) < 0.05 and abs(plain.mean() - 0.5) < 0.02
    assert side < 0.05 and side < texture.min() - 0.15  # the bar's side pulls harder than any texture does
    monkeypatch.setattr("calib.refine_scene.TEXTURE_WINDOW", 0.0)  # the raw distance: texture as low as an edge
    raw = edge_cost_maps(image)[-1].astype(np.float64) / MAP_LEVELS
    assert raw[:, 100:380, 400:600].mean() < 0.25 and raw[:, 100:380, 20:100].mean() > 0.95


def test_scan_lines_recover_rings_in_any_order(drive):
    _, _, samples = drive
    d = samples[0]
    perm = np.random.default_rng(0).permutation(len(d["xyz"]))  # column-major or shuffled: use elevations
    ring = scan_lines(d["xyz"][perm])
    true = d["ring"][perm]
    purity = np.mean([np.mean(true[ring == r] == np.bincount(true[ring == r]).argmax()) for r in np.unique(ring)])
    assert len(np.unique(ring)) == len(np.unique(true)) and purity > 0.99


def test_refine_recovers_planted_offset(drive):
    frames, T_gt, _ = drive
    T0 = perturb(T_gt, _offset(np.random.default_rng(1), 1.0, 0.05))
    res = refine_extrinsic(frames, T0)
    e = pose_errors(T_gt, res.T_cam_lidar)
    assert res.accepted, res.reason
    # 2 cm before session 7; matching each contour point to image edges of its own orientation took this
    # half-resolution drive's optimum 1-3 cm off in translation (the truth itself stays: the test below)
    # while it took the sample log's street from 1.05 deg to 0.27 deg off (docs/results.md, session 7); with
    # the maps relative to their local mean (session 8) it ends 0.08 deg / 2.8 cm off
    assert e["rot_deg"] < 0.2 and e["trans_m"] < 0.04, e
    assert res.heldout_after < res.heldout_before and res.score_after < res.score_before
    assert len(res.per_frame) == N_FRAMES and all(p["after"] <= p["before"] + 0.01 for p in res.per_frame)


def test_refine_answers_the_same_in_one_process_and_on_workers(drive):
    """The independent solves (all frames, restarts, folds) on forked workers or one after another."""
    frames, T_gt, _ = drive
    T0 = perturb(T_gt, _offset(np.random.default_rng(3), 1.0, 0.05))
    kw = dict(restarts=1, restart_jitter=(0.5, 0.05), fold_jitter=(0.5, 0.05))
    one, two = refine_extrinsic(frames, T0, workers=1, **kw), refine_extrinsic(frames, T0, workers=2, **kw)
    assert np.array_equal(one.delta, two.delta) and np.array_equal(one.fold_deltas, two.fold_deltas)
    assert one.accepted == two.accepted and one.heldout_after == two.heldout_after


def test_refine_started_at_truth_stays(drive):
    frames, T_gt, _ = drive
    res = refine_extrinsic(frames, T_gt)
    dr, dt = np.rad2deg(np.linalg.norm(res.delta[:3])), np.linalg.norm(res.delta[3:])
    assert dr < 0.15 and dt < 0.015, (dr, dt)  # the optimum itself is unbiased, whatever the held-out check says
    e = pose_errors(T_gt, res.T_cam_lidar)
    assert e["rot_deg"] < 0.15 and e["trans_m"] < 0.015


def test_intensity_steps_join_the_contours_and_refinement_still_lands_on_the_truth(drive):
    """RunConfig.intensity_steps (off by default): the scan's intensity steps among the edge points."""
    frames, T_gt, _ = drive
    plain, steps = prepare_frames(frames), prepare_frames(frames, intensity_steps=True)
    assert not any(np.any(f.edge_kind == INTENSITY_STEP) for f in plain)
    assert all(np.sum(f.edge_kind == INTENSITY_STEP) > 50 for f in steps)
    for f, g in zip(plain, steps):
        np.testing.assert_array_equal(g.edge_xyz[g.edge_kind != INTENSITY_STEP], f.edge_xyz)
    res = refine_extrinsic(steps, perturb(T_gt, _offset(np.random.default_rng(1), 1.0, 0.05)))
    e = pose_errors(T_gt, res.T_cam_lidar)
    assert res.accepted and e["rot_deg"] < 0.2 and e["trans_m"] < 0.04, (res.reason, e)
    stays = refine_extrinsic(steps, T_gt)
    assert np.rad2deg(np.linalg.norm(stays.delta[:3])) < 0.15 and np.linalg.norm(stays.delta[3:]) < 0.015


def test_refine_respects_bounds(drive):
    frames, T_gt, _ = drive
    T0 = perturb(T_gt, _offset(np.random.default_rng(2), 4.0, 0.3))
    res = refine_extrinsic(frames[:4], T0, max_rot_deg=1.0, max_trans_m=0.05, objective="edges")
    d = delta_between(T0, perturb(T0, res.delta))
    assert np.rad2deg(np.linalg.norm(d[:3])) <= 1.0 + 1e-6 and np.linalg.norm(d[3:]) <= 0.05 + 1e-6
    d = delta_between(T0, res.T_cam_lidar)
    assert np.rad2deg(np.linalg.norm(d[:3])) <= 1.0 + 1e-6 and np.linalg.norm(d[3:]) <= 0.05 + 1e-6
    # the optimiser moved toward the truth (it lies beyond the bounds) and scored better than the start
    assert np.rad2deg(np.linalg.norm(res.delta[:3])) > 0.3 or np.linalg.norm(res.delta[3:]) > 0.02
    assert res.score_after < res.score_before


def test_refine_rejects_bad_input(drive):
    frames, T_gt, _ = drive
    with pytest.raises(InputError):
        refine_extrinsic(frames, T_gt, objective="magic")
    with pytest.raises(InputError):
        refine_extrinsic([], T_gt)
    res = refine_extrinsic(frames[:1], perturb(T_gt, np.r_[0.01, 0, 0, 0, 0, 0]))
    assert not res.accepted and "2 frames" in res.reason


def test_edge_score_prefers_the_truth_to_a_pose_two_degrees_off(drive):
    from calib.refine import edge_score

    frames, T_gt, _ = drive
    off = perturb(T_gt, _offset(np.random.default_rng(4), 2.0, 0.1))
    assert edge_score(frames, T_gt) < edge_score(frames, off) - 0.02


def test_refine_reports_fold_optima_and_the_bound(drive):
    frames, T_gt, _ = drive
    far = perturb(T_gt, _offset(np.random.default_rng(5), 6.0, 0.0))  # twice the 3 deg bound away
    res = refine_extrinsic(frames, far, max_rot_deg=3.0)
    assert res.at_bound and res.fold_deltas.shape == (3, 6)
    near = refine_extrinsic(frames, perturb(T_gt, _offset(np.random.default_rng(6), 0.5, 0.02)))
    assert not near.at_bound and near.accepted


def test_jittered_folds_start_off_the_start_and_still_land_on_the_truth(drive):
    """fold_jitter moves each fold's start, not the answer: on a well-posed drive the folds still agree."""
    frames, T_gt, _ = drive
    start = perturb(T_gt, _offset(np.random.default_rng(6), 0.5, 0.02))
    plain = refine_extrinsic(frames, start)
    jit = refine_extrinsic(frames, start, fold_jitter=(0.5, 0.1))
    np.testing.assert_allclose(jit.T_cam_lidar, plain.T_cam_lidar)  # the all-frames solve is untouched
    assert not np.allclose(jit.fold_deltas, plain.fold_deltas)
    for d in jit.fold_deltas:  # each fold ends near the truth, whichever way its start was pushed
        e = pose_errors(T_gt, perturb(start, d))
        assert e["rot_deg"] < 0.3 and e["trans_m"] < 0.05, e


def test_restarts_keep_the_best_optimum_inside_the_bounds(drive):
    frames, T_gt, _ = drive
    start = perturb(T_gt, _offset(np.random.default_rng(8), 1.5, 0.15))
    plain = refine_extrinsic(frames, start, max_trans_m=0.3)
    multi = refine_extrinsic(frames, start, max_trans_m=0.3, restarts=2, restart_jitter=(0.5, 0.15))
    # the restarts' candidates include the plain optimum, ranked as set_optimum ranks them (each culled at itself)
    assert edge_score(frames, perturb(start, multi.delta)) <= edge_score(frames, perturb(start, plain.delta)) + 1e-12
    assert np.linalg.norm(multi.delta[3:]) <= 0.3 * 1.001 and np.degrees(np.linalg.norm(multi.delta[:3])) <= 3.0 * 1.001
    e = pose_errors(T_gt, perturb(start, multi.delta))
    assert e["rot_deg"] < 0.3 and e["trans_m"] < 0.05, e


def test_intensity_check_is_quiet_at_the_truth_and_flags_a_biased_answer(drive):
    """The bias check (NID from the answer): agreeing at the truth is a note; an answer 1 deg / 5 cm off
    (as a biased edge objective would give) is a WARN reason, with the 1-sigma widened to cover it."""
    frames, T_gt, _ = drive
    config = RunConfig()
    notes: list[str] = []
    at_truth = intensity_check(frames, T_gt, config, notes)
    # quiet: within the advised spread. NID's optimum from the truth of this drive scatters along the camera's
    # forward axis with the points drawn: RunConfig(seed=0..9) 0.1-2.2 cm with session 20's range image,
    # 0.2-4.0 cm with session 21's (the edges drawn first change which intensity samples follow)
    assert at_truth is not None and at_truth.rot_deg < 0.2 and at_truth.trans_m < 0.05, at_truth
    assert not disagrees(at_truth)
    passed = Verdict("PASS", [], 6, 6, 0.8, 1.0, 1.0, np.zeros(3), np.zeros(3))
    apply_check(passed, widen(np.zeros((6, 6)), at_truth.delta), at_truth, notes)
    assert passed.verdict == "PASS" and not passed.reasons and notes[-1].startswith("bias check")

    T_off = perturb(T_gt, _offset(np.random.default_rng(0), 1.0, 0.05))
    off = intensity_check(frames, T_off, config, notes)
    assert off.rot_deg > 0.5, off  # NID pulls back towards the truth
    assert pose_errors(T_gt, perturb(T_off, off.delta))["rot_deg"] < 0.6
    verdict = Verdict("PASS", [], 6, 6, 0.8, 1.0, 1.0, np.zeros(3), np.zeros(3))
    covariance = widen(np.diag(np.full(6, 1e-8)), off.delta)
    apply_check(verdict, covariance, off, notes)
    assert verdict.verdict == "WARN" and "NID" in verdict.reasons[0]
    assert np.all(np.deg2rad(verdict.sigma_rot_deg) >= np.abs(off.delta[:3]) - 1e-9)
    assert np.all(verdict.sigma_trans_m >= np.abs(off.delta[3:]) - 1e-9)


def test_intensity_check_needs_intensity(drive):
    frames, T_gt, _ = drive
    notes: list[str] = []
    assert intensity_check([f[:3] + (None,) for f in frames], T_gt, RunConfig(), notes) is None
    assert "carry no intensity" in notes[0]
    assert intensity_check(frames, T_gt, RunConfig(intensity_check=False), []) is None


def test_joint_answer_of_edges_and_nid_lands_near_the_truth(drive):
    """Where edges and NID disagree the answer is their joint optimum, refined from the edge answer: from
    one 1 deg / 5 cm off (as a biased edge objective would give) it lands near the truth; one that would
    run to the refinement's bounds is refused."""
    frames, T_gt, _ = drive
    T_off = perturb(T_gt, _offset(np.random.default_rng(0), 1.0, 0.05))
    joint = joint_answer(frames, T_off, RunConfig(), [])
    e = pose_errors(T_gt, joint.T)
    assert e["rot_deg"] < 0.3 and e["trans_m"] < 0.03, e
    assert joint.fold_deltas is None  # only asked for where the answer is judged on folds
    notes: list[str] = []
    far = perturb(T_gt, _offset(np.random.default_rng(1), 2.0, 0.15))
    assert joint_answer(frames, far, RunConfig(refine_max_rot_deg=0.5, refine_max_trans_m=0.02), notes) is None
    assert "bounds" in notes[0]


@pytest.mark.parametrize("edges_hold_out", [True, False])
def test_a_joint_answer_is_judged_on_its_own_folds(drive, monkeypatch, edges_hold_out):
    """Where the answer is a second start's edge refinement, judged on its folds, and the joint answer
    replaces it, the verdict is judged again on the joint objective's own jittered folds, not on the folds
    of the edge answer it replaced; the written 1-sigma covers the move to it where the frames' edges
    prefer the edge answer (here made so by asking for a lead of -inf), and not where they prefer the joint
    answer and NID agrees with it (the planted edge answer is no edge optimum: the frames prefer the truth)."""
    import calib.intensity_check as intensity

    if edges_hold_out:
        monkeypatch.setattr(intensity, "BASIN_LEAD_SIGMAS", -np.inf)
    frames, T_gt, _ = drive
    T_edges = perturb(T_gt, _offset(np.random.default_rng(0), 1.0, 0.05))  # a biased edge answer
    refine = RefineResult(T_edges, True, "held-out score 0.5 -> 0.4 (3/3 folds better)", 0.5, 0.4, 0.5, 0.4)
    asked: list[str] = []

    def rejudge(cov, folds="refinement folds"):
        asked.append(folds)
        return judge_prior_refinement(refine, cov, len(frames), "its translation was metres off", folds=folds)

    edge_folds = np.diag(np.r_[[np.deg2rad(2.0) ** 2] * 3, [0.5 ** 2] * 3])  # edge folds that disagree: FAIL
    verdict = rejudge(edge_folds)
    assert verdict.verdict == "FAIL" and "refinement folds disagree" in verdict.reasons[0]
    T, cov, verdict, check, joint = bias_stage(frames, refine, T_edges, edge_folds, verdict, RunConfig(), [], rejudge)
    assert joint and asked[-1].startswith("joint refinement folds"), asked
    assert pose_errors(T_gt, T)["rot_deg"] < 0.3
    assert not any("refinement folds disagree" in r and not r.startswith("joint") for r in verdict.reasons)
    assert any("joint optimum" in r for r in verdict.reasons)
    move = delta_between(T_edges, T)
    covered = np.all(np.deg2rad(verdict.sigma_rot_deg) >= np.abs(move[:3]) - 1e-9) and \
        np.all(verdict.sigma_trans_m >= np.abs(move[3:]) - 1e-9)
    assert covered == edges_hold_out, (verdict.sigma_rot_deg, verdict.sigma_trans_m, move)
    said = next(r for r in verdict.reasons if "joint optimum" in r)
    assert ("includes that move" in said) == edges_hold_out and ("joint folds' spread" in said) != edges_hold_out
    assert asked[-1] == "joint refinement folds" + (" (and the move to them)" if edges_hold_out else "")
    assert verdict.verdict == "WARN" and verdict.largest_sigma[0] < 1.0  # the truth is near: folds agree
    assert np.all(np.isfinite(cov)) and cov[0, 0] < edge_folds[0, 0]  # the edge folds' spread is gone


def test_edges_lead_says_which_pose_the_frames_edges_prefer(drive):
    """edges_lead: the paired per-frame lead of one pose's edge scores over another's, in standard errors."""
    from calib.intensity_check import edges_lead

    frames, T_gt, _ = drive
    T_off = perturb(T_gt, _offset(np.random.default_rng(0), 1.0, 0.05))
    config = RunConfig()
    assert edges_lead(frames, T_gt, T_off, config) > 2 and edges_lead(frames, T_off, T_gt, config) < -2
    assert np.isnan(edges_lead(frames[:2], T_gt, T_off, config))  # too few frames to say


def test_edges_and_nid_that_cannot_be_reconciled_within_the_bounds_fail(drive):
    """NID's optimum at or beyond the bounds and no joint optimum inside them from any start: the two
    independent objectives leave the answer undetermined (a held-out drive wrote 2.7 deg / 64 cm as a WARN)."""
    frames, T_gt, _ = drive
    far = perturb(T_gt, _offset(np.random.default_rng(1), 2.0, 0.15))  # an edge answer well off the truth
    refine = RefineResult(far, True, "held-out score 0.5 -> 0.4 (3/3 folds better)", 0.5, 0.4, 0.5, 0.4)
    config = RunConfig(refine_max_rot_deg=0.5, refine_max_trans_m=0.02)  # bounds it cannot cross
    warned = Verdict("WARN", ["the answer is a second start refined on image edges alone"])
    _, _, verdict, check, joint = bias_stage(frames, refine, far, np.diag(np.full(6, 1e-8)), warned, config, [])
    assert check.at_bound and not joint
    assert verdict.verdict == "FAIL" and "cannot be reconciled" in verdict.reasons[0], verdict.reasons


def test_a_scene_stacked_as_frames_come_equals_one_stacked_at_once(drive):
    """Scene(capacity=...) copies each frame's maps into its camera's stack as it is appended (the
    pipeline's way, past its capacity too); the stacks, the frames' own views and the objective are those
    of a scene stacked on first use."""
    from calib.refine import Refinement
    from calib.refine_scene import Scene, prepare_frames

    frames, T, _ = drive
    at_once = prepare_frames(frames)
    grown = Scene(capacity=4)
    for f in prepare_frames(frames):  # 6 frames: the stacks double once
        grown.append(f)
    ids = list(range(len(frames)))
    (maps_a, grey_a), (maps_b, grey_b) = at_once.stacked(ids), grown.stacked(ids)
    assert grey_b.dtype == np.uint8 and len(grey_b) == len(grey_a)
    np.testing.assert_array_equal(grey_a, grey_b)
    for a, b in zip(maps_a, maps_b):
        np.testing.assert_array_equal(a, b)
    for fa, fb in zip(at_once, grown):  # each frame's maps are views into its scene's stack
        np.testing.assert_array_equal(fa.grey, fb.grey)
        assert all(np.shares_memory(m, maps_b[k]) for k, m in enumerate(fb.cost_maps))
    T_off = perturb(T, np.r_[np.deg2rad([0.3, -0.2, 0.1]), 0.02, 0.0, -0.03])
    score_a = Refinement(at_once, T, objective="edges+nid").score(T_off)
    score_b = Refinement(grown, T, objective="edges+nid").score(T_off)
    assert score_a == score_b and np.isfinite(score_a)


def test_a_nid_optimum_the_drive_rules_out_neither_moves_nor_widens_the_answer(drive, monkeypatch):
    """Where the direction of travel rules NID's optimum out (and not the answer), its disagreement is no pose
    the truth may be: no joint answer, no FAIL for want of one, the covariance as it was; a WARN reason says
    why. Heading pairs planted for the answer; the floor lowered to fit this test's 0.5 deg bounds."""
    from functools import partial

    import calib.intensity_check as ic
    from calib.geometry.motion_heading import HeadingPair
    from calib.geometry.se3 import invert, make_T, so3_exp
    from calib.travel_check import heading_refutes

    frames, T_gt, _ = drive
    far = perturb(T_gt, _offset(np.random.default_rng(1), 2.0, 0.15))  # as the test above: NID at its bound
    refine = RefineResult(far, True, "held-out score 0.5 -> 0.4 (3/3 folds better)", 0.5, 0.4, 0.5, 0.4)
    config = RunConfig(refine_max_rot_deg=0.5, refine_max_trans_m=0.02)
    rng = np.random.default_rng(2)
    pairs = []
    for k in range(6):  # the rig drives ahead (LiDAR x); the camera directions those of the answer, +-0.02 deg
        T_lidar = make_T(so3_exp([0.0, 0.0, 0.01 * (k - 3)]), [0.8, 0.03 * (k - 3), 0.0])
        move = (far @ T_lidar @ invert(far))[:3, 3] + rng.normal(scale=3e-4, size=3)
        pairs.append(HeadingPair(k, T_lidar, move / np.linalg.norm(move), 500))
    monkeypatch.setattr(ic, "heading_refutes", partial(heading_refutes, floor_deg=0.05))
    cov = np.diag(np.full(6, 1e-8))
    warned = Verdict("WARN", ["the answer is a second start refined on image edges alone"])
    T, got, verdict, check, joint = bias_stage(frames, refine, far, cov, warned, config, [], heading=pairs)
    assert check.at_bound and check.refuted and not joint and np.array_equal(T, far)
    assert np.array_equal(got, cov) and verdict.verdict == "WARN"
    assert any("rules it out" in r and "does not include it" in r for r in verdict.reasons), verdict.reasons


def test_the_compiled_step_objective_scores_as_the_objective(drive):
    """Powell's objective on image edges alone (refine._step_objective: one compiled call) gives
    _objective's score at the same clipped step, inside and beyond the bounds; with NID it is _objective."""
    from calib.refine import Refinement, _objective, _step_objective

    frames, T, _ = drive
    unit = np.r_[[np.deg2rad(0.1)] * 3, [0.01] * 3]
    lim = np.r_[[3.0] * 3, [0.2] * 3] / unit
    rng = np.random.default_rng(5)
    for objective, weight in (("edges", 0.0), ("edges+nid", 0.25)):
        groups = Refinement(frames, T, objective=objective).groups
        for scale in range(len(groups[0].maps)):
            step = _step_objective(groups, T, unit, lim, scale, weight)
            for z in [np.zeros(6), *rng.normal(0, 5, (6, 6)), 3 * lim * np.sign(rng.normal(size=6))]:
                want = _objective(perturb(T, np.clip(z, -lim, lim) * unit), groups, scale, weight)
                assert step(z) == pytest.approx(want, rel=1e-12, abs=1e-15)
