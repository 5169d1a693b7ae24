"""The basin check: restarts around the edge answer find the optima the frames cannot tell from it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.basin_check import (
    BASIN_LEAD_SIGMAS,
    BasinCheck,
    apply_basin,
    basin_check,
    measured_from,
    paired_lead,
)
from calib.geometry.metrics import pose_errors
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, make_T, perturb
from calib.pipeline import RunConfig
from calib.quality import Verdict
from calib.refine import RefineResult, edge_score, frame_edge_scores
from calib.types import CameraModel
from tests.test_refine import _offset, drive  # noqa: F401 (the fixture)

GROUND_Z, POLE_X, WALL_X, HALF_WIDTH = -1.73, 8.0, 20.0, 0.2  # LiDAR frame (x ahead, z up), m


def _accepted(T: np.ndarray) -> RefineResult:
    """An accepted edge refinement that ended at T (started there, the pipeline's bounds)."""
    return RefineResult(T, True, "held-out score 0.5 -> 0.4 (3/3 folds better)", 0.5, 0.4, 0.5, 0.4,
                        objective="edges", T_start=T, bounds=(3.0, 0.2))


def _pole_frame(poles_y: list[float], T_cam_lidar: np.ndarray, camera: CameraModel) -> tuple:
    """Poles far taller than the view, 8 m ahead of a wall, on flat ground: every depth edge runs up and down
    through the whole image, so a tilt about the camera's x axis or a move up or down fits image edges as
    well as the truth. (image, camera, scan) as refinement takes them."""
    el = np.deg2rad(np.linspace(-24.9, 2.0, 64))  # an HDL-64E's beams
    az = np.deg2rad(np.arange(-45, 45, 0.08))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    xyz = _cast(np.zeros(3), d, poles_y)
    H, W = camera.height, camera.width
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    rays_cam = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], -1) @ np.linalg.inv(camera.K).T
    R, t = T_cam_lidar[:3, :3], T_cam_lidar[:3, 3]
    centre = -R.T @ t
    hit = _cast(centre, rays_cam @ R, poles_y)
    grey = np.where(np.abs(hit[:, 0] - POLE_X) < 1e-6, 40, np.where(np.abs(hit[:, 0] - WALL_X) < 1e-6, 210, 120))
    image = np.repeat(grey.reshape(H, W, 1), 3, axis=2).astype(np.uint8)
    return image, camera, xyz[np.isfinite(xyz).all(1)], None


def _pole_shift_px(frames: list, T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Median image shift (px) of the poles' LiDAR points from T_a to T_b: (across the poles, along them)."""
    from calib.geometry.camera import project_points

    across, along = [], []
    for _, camera, xyz, _ in frames:
        pole = xyz[np.abs(xyz[:, 0] - POLE_X) < 1e-6]
        (a, _), (b, _) = (project_points(pole @ T[:3, :3].T + T[:3, 3], camera) for T in (T_a, T_b))
        seen = np.isfinite(a).all(1) & np.isfinite(b).all(1)
        across.append(np.abs(b[seen, 0] - a[seen, 0]))
        along.append(np.abs(b[seen, 1] - a[seen, 1]))
    return float(np.median(np.concatenate(across))), float(np.median(np.concatenate(along)))


def _cast(origin: np.ndarray, d: np.ndarray, poles_y: list[float]) -> np.ndarray:
    """Where rays from ``origin`` along ``d`` (N, 3) first hit the poles' front faces, the wall or the ground."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < 0, (GROUND_Z - origin[2]) / d[:, 2], np.inf)
        t_wall = np.where(d[:, 0] > 0, (WALL_X - origin[0]) / d[:, 0], np.inf)
        t_pole = np.where(d[:, 0] > 0, (POLE_X - origin[0]) / d[:, 0], np.inf)
    y = origin[1] + t_pole * d[:, 1]
    on_pole = np.any(np.abs(y[:, None] - np.asarray(poles_y)[None]) < HALF_WIDTH, axis=1) & (t_pole < t_ground)
    t = np.where(on_pole, t_pole, np.minimum(t_ground, t_wall))
    return np.where(np.isfinite(t)[:, None] & (t < 200)[:, None], origin + t[:, None] * d, np.nan)


@pytest.fixture(scope="module")
def poles():
    camera = CameraModel(np.array([[360.0, 0, 310.5], [0, 360.0, 93.5], [0, 0, 1]]), np.zeros(5), 621, 188, "none")
    T = make_T(T_CAM_LIDAR_FORWARD[:3, :3], np.array([0.06, 0.08, -0.27]))
    layouts = [[-3.0, -1.2, 0.5, 2.6], [-2.4, -0.3, 1.4, 3.1], [-3.3, -1.8, 0.9, 2.0], [-2.0, 0.0, 1.8, 3.5]]
    return [_pole_frame(p, T, camera) for p in layouts], T


def test_paired_lead_counts_standard_errors_of_the_per_frame_differences():
    base = np.array([0.40, 0.42, 0.38, 0.41, np.nan])
    lead, m = paired_lead(base, base + np.array([0.02, 0.01, 0.03, 0.02, 0.5]))
    diff = np.array([0.02, 0.01, 0.03, 0.02])
    assert m == 4 and lead == pytest.approx(diff.mean() / (diff.std(ddof=1) / 2))
    assert paired_lead(base, base - 0.01)[0] == -np.inf  # better on every frame by the same amount
    assert paired_lead(base, base + np.array([0.02, -0.02, 0.01, -0.01, 0.0]))[0] == pytest.approx(0.0)


def test_frame_edge_scores_average_to_edge_score(drive):  # noqa: F811
    frames, T_gt, _ = drive
    per_frame = frame_edge_scores(frames, T_gt)
    assert per_frame.shape == (len(frames),) and np.all(np.isfinite(per_frame))
    assert float(np.mean(per_frame)) == pytest.approx(edge_score(frames, T_gt), rel=1e-12)


def test_a_well_posed_drive_has_one_optimum_and_the_answer_stays(drive):  # noqa: F811
    frames, T_gt, _ = drive
    notes: list[str] = []
    refine, T, basin = basin_check(frames, _accepted(T_gt), T_gt, RunConfig(), notes)
    assert basin is not None and basin.delta is None and basin.moved is None, basin
    np.testing.assert_array_equal(T, T_gt)
    assert notes[-1].startswith("basin check") and "no other optimum" in notes[-1]
    verdict = Verdict("PASS", [], 6, 6, 0.8, 1.0, 1.0, np.zeros(3), np.zeros(3))
    assert apply_basin(verdict, np.zeros((6, 6)), basin) is not None and verdict.verdict == "PASS"


def test_poles_taller_than_the_view_leave_height_open_and_the_one_sigma_says_so(poles):
    """Every depth edge runs up and down through the image: the restarts slide along the camera's y axis
    (down the poles), where the frames cannot tell the optima apart; the 1-sigma must cover that."""
    frames, T_gt = poles
    refine, T, basin = basin_check(frames, _accepted(T_gt), T_gt, RunConfig(basin_move=False), [])
    assert basin.delta is not None and basin.ties >= 1 and basin.lead_sigmas <= BASIN_LEAD_SIGMAS, basin
    np.testing.assert_array_equal(T, T_gt)  # not moved: told not to
    w, v = np.abs(basin.delta[:3]), np.abs(basin.delta[3:])
    assert v[1] > 0.05 and v[1] > 2 * max(v[0], v[2]) and np.degrees(w.max()) < 1.0, basin.delta  # up / down
    verdict = Verdict("PASS", [], 4, 4, 0.8, 1.0, 1.0, np.zeros(3), np.zeros(3))
    cov = apply_basin(verdict, np.diag(np.full(6, 1e-8)), basin)
    assert verdict.verdict == "WARN" and "another optimum" in verdict.reasons[0]
    assert np.all(np.deg2rad(verdict.sigma_rot_deg) >= np.abs(basin.delta[:3]) - 1e-9)
    assert np.all(np.sqrt(np.diag(cov)[3:]) >= np.abs(basin.delta[3:]) - 1e-9)
    # by default the answer moves where the frames clearly prefer: a pixel or two across the poles (what they
    # see: 0.8-0.9 px), and along them wherever the restarts stopped in the valley (2.5 -> 5.9 px as Powell's
    # coarse tolerance went 0.1 -> 1.0); what still ties with it there is in the 1-sigma too
    _, moved, basin = basin_check(frames, _accepted(T_gt), T_gt, RunConfig(), [])
    assert basin.moved is not None and basin.moved_lead > BASIN_LEAD_SIGMAS, basin
    assert _pole_shift_px(frames, T_gt, moved)[0] < 3.0, basin.moved
    np.testing.assert_allclose(moved, perturb(T_gt, basin.moved), atol=1e-12)
    assert basin.delta is not None, basin


def test_a_refinement_stopped_short_of_a_better_optimum_moves_there_unless_told_not_to(drive):  # noqa: F811
    frames, T_gt, _ = drive
    T_short = perturb(T_gt, _offset(np.random.default_rng(3), 1.0, 0.05))  # as if the refinement ended here
    kept_refine, kept, basin = basin_check(frames, _accepted(T_short), T_short, RunConfig(basin_move=False), [])
    np.testing.assert_array_equal(kept, T_short)
    assert basin.moved is None and basin.delta is not None and basin.lead_sigmas < 0  # a better one, not taken
    notes: list[str] = []
    moved_refine, moved, basin = basin_check(frames, _accepted(T_short), T_short, RunConfig(), notes)
    e = pose_errors(T_gt, moved)
    assert basin.moved is not None and e["rot_deg"] < 0.5, e  # half the way back at least, in one step
    assert edge_score(frames, moved) < edge_score(frames, T_short)
    np.testing.assert_array_equal(moved_refine.T_cam_lidar, moved)
    assert "better optimum nearby" in moved_refine.reason and "it is the answer" in notes[-1]
    assert basin.moved_lead > BASIN_LEAD_SIGMAS


def test_after_a_move_the_folds_are_solved_again_around_the_new_answer(drive):  # noqa: F811
    frames, T_gt, _ = drive
    T_short = perturb(T_gt, _offset(np.random.default_rng(3), 1.0, 0.05))
    stale = np.tile(_offset(np.random.default_rng(4), 1.5, 0.1), (3, 1))  # the folds of the edge answer
    given = replace(_accepted(T_short), fold_deltas=stale)
    kept_folds, moved, basin = basin_check(frames, given, T_short, RunConfig(), [])
    assert basin.moved is not None
    np.testing.assert_array_equal(kept_folds.fold_deltas, stale)  # an answer judged otherwise keeps them
    refolded, moved_again, _ = basin_check(frames, given, T_short, RunConfig(), [], refold=True)
    np.testing.assert_array_equal(moved_again, moved)  # the same answer, only its folds are new
    folds = refolded.fold_deltas
    assert folds.shape == (3, 6) and not np.array_equal(folds, stale)
    for d in folds:  # tangents at the moved answer: each fold's optimum near it on this well-posed drive
        rot_deg, trans_m = np.degrees(np.linalg.norm(d[:3])), np.linalg.norm(d[3:])
        assert rot_deg < 0.5 and trans_m < 0.1, (rot_deg, trans_m)


def test_the_basin_check_runs_only_on_an_accepted_edge_refinement(drive):  # noqa: F811
    frames, T_gt, _ = drive
    rejected = RefineResult(T_gt, False, "kept the start", 0.5, 0.5, 0.5, 0.5)
    joint = RefineResult(T_gt, True, "", 0.5, 0.4, 0.5, 0.4, objective="edges+nid")
    for refine, config in [(None, RunConfig()), (rejected, RunConfig()), (joint, RunConfig()),
                           (_accepted(T_gt), RunConfig(basin_starts=0))]:
        assert basin_check(frames, refine, T_gt, config, [])[2] is None


def test_a_tie_found_around_the_edge_answer_is_held_against_the_joint_answer_that_replaced_it(drive, poles):  # noqa: F811
    """After a joint answer of edges and NID the written answer is no longer the edge answer the basin
    check restarted around. The tied optimum is measured from the written answer; it is no tie there where
    it lies within the advised spread of it, or where the frames' edges clearly prefer the answer to it; the
    ties are counted again over every optimum the restarts found, each measured from the written answer."""
    from calib.geometry.se3 import delta_between, delta_size

    frames, T_gt, _ = drive
    T_edges = perturb(T_gt, _offset(np.random.default_rng(3), 1.0, 0.05))  # an edge answer the joint one beat

    def tie(T_other):
        return BasinCheck(4, delta_between(T_edges, T_other), lead_sigmas=0.5, ties=2, compared=4, frames=6,
                          T_other=T_other)

    notes: list[str] = []
    beside_edges = tie(perturb(T_edges, [0.0, 0.0, 0.0, 0.0, 0.03, 0.0]))
    gone = measured_from(beside_edges, T_gt, frames, RunConfig(), notes)
    assert gone.delta is None and gone.T_other is None and gone.ties == 0, gone
    assert "none of the 1 optima" in notes[-1] and "(2 tied with the edge answer)" in notes[-1], notes
    beside_answer = tie(perturb(T_gt, [0.0, 0.0, np.deg2rad(0.1), 0.0, 0.02, 0.0]))
    same = measured_from(beside_answer, T_gt, frames, RunConfig(), notes)
    assert same.delta is None and same.ties == 0 and "joint answer's basin" in notes[-1]
    verdict = Verdict("WARN", [], 6, 6, 0.8, 1.0, 1.0, np.zeros(3), np.zeros(3))
    assert apply_basin(verdict, np.zeros((6, 6)), same) is not None and not verdict.reasons
    assert measured_from(None, T_gt, frames, RunConfig(), notes) is None

    pole_frames, T_poles = poles  # height is open there: 17 cm lower ties with the truth
    T_edges = perturb(T_poles, [0.0, 0.0, 0.0, 0.0, -0.08, 0.0])
    lower = perturb(T_poles, [0.0, 0.0, 0.0, 0.0, 0.17, 0.0])
    kept = measured_from(tie(lower), T_poles, pole_frames, RunConfig(), notes)
    assert kept.T_other is not None and np.allclose(delta_size(kept.delta), (0.0, 0.17), atol=1e-9)
    assert kept.lead_sigmas <= BASIN_LEAD_SIGMAS and "0.170 m from the answer" in kept.describe()
    # two optima tied with the edge answer; one of them, the camera turned 1 deg to the side (every pole 6 px
    # off), does not tie with the written answer: the count the verdict gives is of the ties with that answer
    turned = perturb(T_poles, [0.0, np.deg2rad(1.0), 0.0, 0.0, 0.0, 0.0])
    both = replace(tie(lower), compared=2, others=(turned, lower))
    kept = measured_from(both, T_poles, pole_frames, RunConfig(), notes)
    assert kept.ties == 1 and kept.compared == 2 and np.allclose(kept.T_other, lower), kept
    assert "1 of the 2 other optima" in kept.describe() and "(2 tied with the edge answer)" in notes[-1], notes
    # a basin check's own optima carry their scores: counted again from them, the same as scored afresh
    _, _, found = basin_check(pole_frames, _accepted(T_edges), T_edges, RunConfig(basin_move=False), [])
    assert len(found.others) == found.compared == len(found.other_scores) > 0, found
    again, fresh = (measured_from(b, T_poles, pole_frames, RunConfig(), []) for b in (found, replace(found, other_scores=())))
    assert again.ties == fresh.ties and (again.delta is None) == (fresh.delta is None), (again, fresh)
    assert again.delta is None or np.allclose(again.delta, fresh.delta)


def test_another_starts_optimum_the_frames_cannot_tell_from_the_answer_widens_it_one_they_reject_does_not(
        drive, poles):  # noqa: F811
    """RefineResult.rivals (a prior heading answer's other starts, refine_starts._with_rivals) are tied with
    the answer as the restarts' optima are, but never moved to: up the poles 0.4 m (the frames cannot tell)
    the rival is the farthest tie; on the street a rival 2.5 deg off is rejected by the frames."""
    frames, T_gt = poles
    up = perturb(T_gt, np.r_[0.0, 0.0, 0.0, 0.0, -0.4, 0.0])  # the camera's -y: up the poles
    refine = replace(_accepted(T_gt), rivals=(up,), heading_made=True)
    _, T, basin = basin_check(frames, refine, T_gt, RunConfig(basin_move=False), [])
    assert basin.rivals == 1 and basin.compared == len([o for o in basin.others]) and not basin.fled
    np.testing.assert_allclose(basin.T_other, up, atol=1e-12)
    assert "and 1 other refinement starts" in basin.describe()
    street, T_street, _ = drive
    rejected = perturb(T_street, np.r_[0.0, np.deg2rad(2.5), 0.0, 0.0, 0.0, 0.0])
    _, _, basin = basin_check(street, replace(_accepted(T_street), rivals=(rejected,)), T_street, RunConfig(), [])
    assert basin.rivals == 1 and basin.delta is None and basin.moved is None, basin


def test_restarts_that_all_flee_an_answer_turned_to_the_direction_of_travel_fail_it(drive):  # noqa: F811
    """An answer whose start the direction of travel made (RefineResult.heading_made) must keep the basin
    check's restarts: where every one ran to a bound (here: bounds of 0.05 deg / 1 mm around its start),
    it FAILs; any other answer only has its note say so."""
    frames, T_gt, _ = drive
    tight = replace(_accepted(T_gt), bounds=(0.05, 0.001))
    for made, verdict_after in ((True, "FAIL"), (False, "PASS")):
        notes: list[str] = []
        _, _, basin = basin_check(frames, replace(tight, heading_made=made), T_gt, RunConfig(), notes)
        assert basin.compared == 0 and basin.fled == made, basin
        assert notes[-1].endswith("ran to the refinement's bounds every time"), notes
        verdict = Verdict("PASS", [], 6, 6, 0.8, 1.0, 1.0, np.zeros(3), np.zeros(3))
        apply_basin(verdict, np.zeros((6, 6)), basin)
        assert verdict.verdict == verdict_after and (not made or "ran to the refinement's bounds" in verdict.reasons[0])
