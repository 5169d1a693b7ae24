"""The camera's latency (calib/latency_check.py): its kernel against the deskew it stands for, and end to end on
simulated drives whose camera stamps lie (calib.sim's stamp_latency_ms) and whose speed changes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.errors import InputError
from calib.geometry.ego_motion import deskew
from calib.io import plan_sync
from calib.latency_check import (
    LATENCY_REASON,
    MOTION_DEPTH_M,
    LatencyResult,
    judge_latency,
    latency_edge_means,
    motion_spread_mps,
    row_places,
)
from calib.pipeline import RunConfig, run_camera
from calib.quality import Verdict
from calib.refine_kernel import perturbed_edge_means
from calib.refine_scene import CHANNELS
from calib.runner import build_calibration, load_config, write_outputs
from tests.test_pipeline import GroundTruthMatcher, _prior, small_log  # noqa: F401 (a fixture)

LATENCY_MS = 40.0


def _kernel_inputs(seed=0, frames=3, points=400):
    rng = np.random.default_rng(seed)
    K = np.array([[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]])
    xyz = np.c_[rng.uniform(-4, 4, points), rng.uniform(-2, 2, points), rng.uniform(6, 20, points)]
    fid = np.sort(rng.integers(0, frames, points)).astype(np.int64)
    flat = rng.integers(0, 60000, frames * CHANNELS * 240 * 320).astype(np.uint16)
    twists = np.c_[rng.normal(0, 0.2, (frames, 3)), rng.normal(0, 6, (frames, 3))]
    lim = np.r_[[30.0] * 6, 150.0, 80.0]
    unit = np.r_[[np.deg2rad(0.1)] * 3, [0.01] * 3, 1e-3, 1e-3]
    rest = (fid, np.full(points, -1, np.int64), np.ones(points, np.int64), flat, K, 320, 240, 0, np.zeros(8), frames, 1.0)
    return xyz, twists, lim, unit, rest


def test_the_kernel_at_no_latency_is_the_refinement_objective_to_the_bit():
    xyz, twists, lim, unit, rest = _kernel_inputs()
    z = np.array([1.5, -2.0, 0.7, 3.0, -1.0, 2.0, 0.0, 0.0])
    got = latency_edge_means(z, lim, unit, np.eye(4), twists, np.linspace(-0.5, 0.5, len(xyz)), xyz, *rest)
    want = perturbed_edge_means(z[:6], lim[:6], unit[:6], np.eye(4), xyz, *rest)
    assert got.size == 3 and np.array_equal(got, want)


@pytest.mark.parametrize("latency_ms", [-60.0, 25.0, 140.0])
def test_the_kernel_moves_each_frame_as_deskewing_to_the_exposure_does(latency_ms):
    """A latency L: the exposure came L before the stamp the scan was deskewed to, so each frame's points are
    where ego_motion.deskew puts them for a reference time L earlier."""
    xyz, twists, lim, unit, rest = _kernel_inputs(seed=1)
    fid = rest[0]
    moved = np.concatenate([deskew(xyz[fid == f], np.zeros(int(np.sum(fid == f))), twists[f], -latency_ms * 1e-3)
                            for f in range(len(twists))])
    z = np.array([0.5, 0.0, -0.3, 1.0, 2.0, -1.0, latency_ms, 0.0])
    got = latency_edge_means(z, lim, unit, np.eye(4), twists, np.zeros(len(xyz)), xyz, *rest)
    want = perturbed_edge_means(z[:6], lim[:6], unit[:6], np.eye(4), moved, *rest)
    assert np.allclose(got, want, rtol=0, atol=1e-9)
    assert not np.allclose(got, perturbed_edge_means(z[:6], lim[:6], unit[:6], np.eye(4), xyz, *rest), atol=1e-6)


@pytest.mark.parametrize("readout_ms", [-40.0, 30.0])
def test_the_kernel_moves_each_point_to_its_rows_instant_as_the_rolling_shutter_correction_does(readout_ms):
    """A readout R: a point on row place rho was exposed R rho after the middle row, so it is where
    rolling_shutter.shutter_moved puts it (the kernel's first order against its exact motion, to 1e-4 of the cost)."""
    from calib.rolling_shutter import shutter_moved
    from calib.types import CameraModel

    xyz, twists, lim, unit, rest = _kernel_inputs(seed=2)
    fid, K = rest[0], rest[4]
    camera = CameraModel(K=K, D=np.zeros(5), width=320, height=240)
    T = np.eye(4)
    moved = np.concatenate([shutter_moved(xyz[fid == f], twists[f], T, camera, readout_ms * 1e-3)
                            for f in range(len(twists))])
    rho = row_places(xyz, T, camera)
    assert rho.min() < -0.3 and rho.max() > 0.3
    z = np.array([0.5, 0.0, -0.3, 1.0, 2.0, -1.0, 0.0, readout_ms])
    got = latency_edge_means(z, lim, unit, T, twists, rho, xyz, *rest)
    want = perturbed_edge_means(z[:6], lim[:6], unit[:6], T, moved, *rest)
    unmoved = perturbed_edge_means(z[:6], lim[:6], unit[:6], T, xyz, *rest)
    assert np.max(np.abs(got - want)) < 0.1 * np.max(np.abs(unmoved - want)), (got, want, unmoved)


def test_frames_move_differently_when_the_car_changes_speed_or_turns():
    """A latency moves each frame by its twist times it; only the departures from the mean motion tell it."""
    steady = np.tile([0.0, 0.0, 0.01, 8.0, 0.0, 0.0], (10, 1))
    assert motion_spread_mps(steady) == pytest.approx(0.0, abs=1e-12)
    speeding = steady.copy()
    speeding[:, 3] = np.linspace(4.0, 12.0, 10)
    assert motion_spread_mps(speeding) == pytest.approx(np.std(speeding[:, 3]))
    turning = steady.copy()
    turning[:, 2] = np.where(np.arange(10) % 2, 0.2, -0.2)  # yaw rate +-0.2 rad/s at one speed
    assert motion_spread_mps(turning) == pytest.approx(0.2 * MOTION_DEPTH_M)


@pytest.fixture(scope="module")
def speed_changing_logs(tmp_path_factory):
    """The same 16-frame drive (a 32-beam LiDAR: the 16-beam one of "small" measures the latency 17-41 ms over
    folds) speeding up from 8 to ~12.5 m/s, its camera stamped on time and LATENCY_MS late."""
    from calib.sim.writers import make_log

    out = tmp_path_factory.mktemp("latency")
    logs = {}
    for latency in (0.0, LATENCY_MS):
        paths = make_log(out / f"late{latency:g}.mcap", seed=1, frames=16, camera="small", lidar_model="vlp32c",
                         image_encoding="jpeg",
                         speed_swing_mps=5.0, stamp_latency_ms=latency)
        gt = yaml.safe_load(Path(paths["ground_truth"]).read_text())
        logs[latency] = (paths["log"], np.array(gt["T_cam_lidar"]["matrix"]), gt)
    return logs


def _run(log, T_gt, **settings):
    prior = _prior(T_gt, 1.0, 0.05)
    config = RunConfig(max_frames=16, bootstrap=10, sweep_with_prior=False, **settings)
    return run_camera(str(log), None, None, None, prior, GroundTruthMatcher(T_gt, prior), config, lambda *a: None)


def test_the_simulated_stamps_lie_by_the_latency_and_the_speed_changes(speed_changing_logs):
    (log0, _, gt0), (log_late, _, gt_late) = speed_changing_logs[0.0], speed_changing_logs[LATENCY_MS]
    gaps0 = np.array([p.gap_ns for p in plan_sync(str(log0)).pairs])
    gaps = np.array([p.gap_ns for p in plan_sync(str(log_late)).pairs])
    assert np.all(np.abs(gaps - gaps0 - LATENCY_MS * 1e6) <= 1), (gaps - gaps0)[:4]
    assert gt_late["method"]["stamp_latency_ms"] == LATENCY_MS and gt0["method"]["speed_swing_mps"] == 5.0
    # given the latency, images are paired and their gaps taken at the exposure: the gaps of the log stamped on time
    given = np.array([p.gap_ns for p in plan_sync(str(log_late), latency_ns=int(LATENCY_MS * 1e6)).pairs])
    assert np.array_equal(given, gaps0)


def test_a_late_camera_is_found_and_calibrated_again_at_its_latency(speed_changing_logs, tmp_path):
    log, T_gt, _ = speed_changing_logs[LATENCY_MS]
    run = _run(log, T_gt)
    assert abs(run.camera_latency_ms - LATENCY_MS) < 10.0, run.camera_latency_ms
    assert run.verdict.verdict in ("WARN", "FAIL") and not run.verdict.confirmation
    reason = next(r for r in run.verdict.reasons if r.startswith(LATENCY_REASON))
    assert f"--camera-latency-ms {run.camera_latency_ms:.1f}" in reason
    # the second run measured what was left: within its spread of none
    assert run.latency.measured and not run.latency.matters
    assert abs(run.latency.latency_ms) < 5.0
    # report.md draws the edge cost against the latency: lowest near the latency used, higher at none
    profile, cost = run.latency.profile_ms, run.latency.profile_cost
    assert profile.min() < 0.0 < run.camera_latency_ms < profile.max()
    assert abs(profile[np.argmin(cost)] - run.camera_latency_ms) < 10.0 and cost.min() < np.interp(0.0, profile, cost)
    cal = build_calibration(run, log.name, {"weights": "ground-truth-matcher", "sha256": "", "stages": []})
    config = RunConfig(max_frames=16, camera_latency_ms=run.camera_latency_ms)
    write_outputs(tmp_path, run, cal, config, False, "camera", log.name)
    report = (tmp_path / "report.md").read_text()
    assert "![camera latency](plots/latency.png)" in report and (tmp_path / "plots" / "latency.png").stat().st_size > 1000
    assert f"scans deskewed {run.camera_latency_ms:.1f} ms before each image's stamp" in report


def test_a_camera_on_time_is_left_alone_and_the_note_says_so(speed_changing_logs):
    log, T_gt, _ = speed_changing_logs[0.0]
    run = _run(log, T_gt)
    assert run.camera_latency_ms == 0.0 and run.latency.measured and not run.latency.matters
    assert not any(r.startswith(LATENCY_REASON) for r in run.verdict.reasons)
    note = next(n for n in run.notes if n.startswith("the camera's latency: "))
    assert "not worth a second run" in note or "within what the frames tell apart" in note, note


def test_a_given_latency_is_applied_and_switching_the_check_off_leaves_the_answer(speed_changing_logs):
    log, T_gt, _ = speed_changing_logs[LATENCY_MS]
    run = _run(log, T_gt, camera_latency_ms=LATENCY_MS, latency_check=False)
    assert run.latency is None and run.camera_latency_ms == LATENCY_MS
    assert not any("latency" in r for r in run.verdict.reasons)


def test_at_one_speed_the_latency_is_not_measured_and_the_note_says_what_it_would_move(small_log):  # noqa: F811
    log, T_gt = small_log
    prior = _prior(T_gt, 1.0, 0.05)
    config = RunConfig(max_frames=8, bootstrap=10, sweep_with_prior=False)
    run = run_camera(str(log), None, None, None, prior, GroundTruthMatcher(T_gt, prior), config, lambda *a: None)
    assert run.latency is not None and not run.latency.measured and run.camera_latency_ms == 0.0
    note = next(n for n in run.notes if n.startswith("the camera's latency was not measured"))
    assert "move too alike" in note and "8 cm along the direction of travel" in note


def test_judging_a_repeated_run_warns_at_best():
    found = LatencyResult(True, latency_ms=30.0, sigma_ms=1.0, T_joint=np.eye(4), T_at=np.eye(4),
                          speeds_mps=(3.0, 13.0), mean_speed_mps=9.0, frames=50)
    verdict = Verdict("PASS", [], confirmation="NID agrees")
    judge_latency(verdict, None, 30.0, found, [])
    assert verdict.verdict == "WARN" and not verdict.confirmation and verdict.reasons[0].startswith(LATENCY_REASON)
    failed = Verdict("FAIL", ["a reason"])
    judge_latency(failed, None, 30.0, found, [])
    assert failed.verdict == "FAIL" and len(failed.reasons) == 2


@pytest.mark.parametrize("latency", [float("nan"), 5000.0, -2000.0])
def test_a_latency_in_the_wrong_units_is_one_clear_error(latency):
    with pytest.raises(InputError, match="--camera-latency-ms"):
        load_config(None, 50, latency)
