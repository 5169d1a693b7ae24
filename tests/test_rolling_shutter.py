"""A rolling shutter (calib/rolling_shutter.py, and its readout solved in calib/latency_check.py): the points moved
to their rows' instants, and end to end on simulated drives whose camera reads its rows out over 40 ms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.errors import InputError
from calib.geometry.ego_motion import deskew
from calib.latency_check import READOUT_REASON, LatencyResult, judge_readout
from calib.pipeline import RunConfig, run_camera
from calib.quality import Verdict
from calib.refine_scene import SceneFrame
from calib.rolling_shutter import correct_scene, refine_at_rows, row_time_change_m, row_times_s, shutter_moved
from calib.runner import build_calibration, load_config, write_outputs
from calib.types import CameraModel
from tests.test_pipeline import GroundTruthMatcher, _prior

READOUT_MS = 40.0
CAMERA = CameraModel(K=np.array([[400.0, 0.0, 160.0], [0.0, 400.0, 100.0], [0.0, 0.0, 1.0]]), D=np.zeros(5),
                     width=320, height=201)


def test_each_point_moves_to_its_rows_instant_top_row_first():
    """Optical frame as the LiDAR frame (T = I): a point on the top row was exposed R/2 before the middle one,
    so it is where deskewing puts it for that instant; one on the middle row stays put."""
    xyz = np.array([[0.0, -2.5, 10.0], [1.0, 0.0, 10.0], [-1.0, 2.5, 10.0], [0.0, 0.0, -5.0]])  # top, middle, bottom, behind
    tau = row_times_s(xyz, np.eye(4), CAMERA, READOUT_MS * 1e-3)
    assert tau == pytest.approx([-0.02, 0.0, 0.02, 0.0])
    twist = np.array([0.0, 0.1, 0.0, 0.0, 0.0, 12.0])  # forward at 12 m/s, turning
    moved = shutter_moved(xyz, twist, np.eye(4), CAMERA, READOUT_MS * 1e-3)
    assert np.allclose(moved[1], xyz[1], atol=1e-3) and np.allclose(moved[3], xyz[3])
    # each is where it is at the instant of the row it lands on when moved there (the rows taken again at the
    # moved points: the top one lands 2 rows lower, 0.5 ms later, 6 mm nearer)
    at = row_times_s(moved, np.eye(4), CAMERA, READOUT_MS * 1e-3)
    for i in (0, 2):
        assert np.allclose(moved[i], deskew(xyz[i:i + 1], [0.0], twist, at[i])[0], atol=2e-4)
    assert moved[0, 2] - xyz[0, 2] == pytest.approx(0.24, abs=0.01)  # ~20 ms before: ~24 cm farther ahead
    assert moved[2, 2] - xyz[2, 2] == pytest.approx(-0.24, abs=0.01)
    assert row_time_change_m([], np.eye(4), np.eye(4), READOUT_MS) == 0.0


def _scene_frame(rng) -> SceneFrame:
    xyz = np.c_[rng.uniform(-4, 4, 200), rng.uniform(-3, 3, 200), rng.uniform(8, 20, 200)]
    return SceneFrame(camera=CAMERA, cost_maps=[], grey=np.zeros((201, 320), np.uint8), xyz=xyz, intensity=None,
                      edge_xyz=xyz[:50].copy(), edge_kind=np.full(50, -1), edge_span=np.full((50, 3), 0.1),
                      twist=np.array([0.0, 0.05, 0.0, 0.0, 0.0, 15.0]))


def test_stage_4_takes_the_rows_again_under_its_answer_where_they_move_the_points():
    """A refinement that lands far from the start's rows (0.1 rad of pitch: ~40 of 201 rows, ~12 cm at 15 m/s over
    40 ms) has the scene moved again from where it was, under its answer, and is run once more; one that lands
    on them runs once."""
    rng = np.random.default_rng(0)
    raw = [_scene_frame(rng) for _ in range(3)]
    tilted = np.eye(4)
    tilted[1:3, 1:3] = [[np.cos(0.1), -np.sin(0.1)], [np.sin(0.1), np.cos(0.1)]]
    for T_answer, calls_expected in ((tilted, 2), (np.eye(4), 1)):
        scene, notes, calls = list(raw), ["before"], []
        out, T_rows = refine_at_rows(scene, READOUT_MS, np.eye(4), notes, lambda c=calls, T=T_answer: c.append(1) or ("r", T))
        assert out == ("r", T_answer) and len(calls) == calls_expected
        assert np.allclose(T_rows, T_answer)
        expected = list(raw)
        correct_scene(expected, T_answer, READOUT_MS)
        for got, want in zip(scene, expected):
            assert np.array_equal(got.xyz, want.xyz) and np.array_equal(got.edge_span, want.edge_span)
        assert notes[0] == "before" and sum(n.startswith("rolling shutter: 3 of 3 scans moved") for n in notes) == 1
        assert any(n.startswith("the rows were taken again") for n in notes) == (calls_expected == 2)
    scene = list(raw)
    assert refine_at_rows(scene, 0.0, np.eye(4), [], lambda: ("r", tilted)) == (("r", tilted), None)
    assert all(a is b for a, b in zip(scene, raw))  # no readout: nothing moved


@pytest.fixture(scope="module")
def rolling_logs(tmp_path_factory):
    """One 16-frame drive at 15 m/s (a 64-beam LiDAR: the 32-beam one gives 43 +- 12 ms for 60 over 16 frames), its
    camera reading its rows out over 0 and READOUT_MS."""
    from calib.sim.writers import make_log

    out = tmp_path_factory.mktemp("rolling")
    logs = {}
    for readout in (0.0, READOUT_MS):
        paths = make_log(out / f"rs{readout:g}.mcap", seed=1, frames=16, camera="small", lidar_model="hdl64",
                         image_encoding="jpeg", speed_mps=15.0, readout_ms=readout)
        gt = yaml.safe_load(Path(paths["ground_truth"]).read_text())
        logs[readout] = (paths["log"], np.array(gt["T_cam_lidar"]["matrix"]), gt)
    return logs


def _run(log, T_gt, **settings):
    prior = _prior(T_gt, 1.0, 0.05)
    config = RunConfig(max_frames=16, bootstrap=10, sweep_with_prior=False, **settings)
    return run_camera(str(log), None, None, None, prior, GroundTruthMatcher(T_gt, prior), config, lambda *a: None)


def test_a_rolling_shutter_is_measured_and_the_camera_calibrated_again_over_it(rolling_logs, tmp_path):
    log, T_gt, gt = rolling_logs[READOUT_MS]
    assert gt["method"]["readout_ms"] == READOUT_MS
    run = _run(log, T_gt)
    assert abs(run.readout_ms - READOUT_MS) < 8.0, run.readout_ms
    assert run.verdict.verdict in ("WARN", "FAIL") and not run.verdict.confirmation
    reason = next(r for r in run.verdict.reasons if r.startswith(READOUT_REASON))
    assert f"--readout-ms {run.readout_ms:.1f}" in reason
    assert run.latency.readout_measured and not run.latency.readout_matters  # what was left, within its spread
    profile, cost = run.latency.readout_profile_ms, run.latency.readout_profile_cost
    assert abs(profile[np.argmin(cost)] - run.readout_ms) < 10.0 and cost.min() < np.interp(0.0, profile, cost)
    assert any(n.startswith("rolling shutter: 16 of 16 scans moved") for n in run.notes)
    cal = build_calibration(run, log.name, {"weights": "ground-truth-matcher", "sha256": "", "stages": []})
    write_outputs(tmp_path, run, cal, RunConfig(max_frames=16, readout_ms=run.readout_ms), False, "camera", log.name)
    report = (tmp_path / "report.md").read_text()
    assert "![rolling shutter readout](plots/readout.png)" in report and (tmp_path / "plots" / "readout.png").stat().st_size > 1000
    assert f"over a {run.readout_ms:.1f} ms readout" in report
    assert yaml.safe_load((tmp_path / "config.yaml").read_text())["pipeline"]["readout_ms"] == run.readout_ms


def test_a_given_readout_is_applied_and_a_global_shutter_left_alone(rolling_logs):
    log, T_gt, _ = rolling_logs[READOUT_MS]
    given = _run(log, T_gt, readout_ms=READOUT_MS, readout_check=False)
    assert given.readout_ms == READOUT_MS and not given.latency.readout_measured
    assert not any(r.startswith(READOUT_REASON) for r in given.verdict.reasons)
    off = _run(log, T_gt, readout_check=False)
    assert off.readout_ms == 0.0
    err = [np.linalg.norm(r.T_final[:3, 3] - T_gt[:3, 3]) for r in (given, off)]
    assert err[0] < err[1], err  # the drive's 15 m/s over 40 ms moves the rows' scans 30 cm top to bottom
    log0, T_gt0, _ = rolling_logs[0.0]
    run0 = _run(log0, T_gt0)
    assert run0.readout_ms == 0.0 and run0.latency.readout_measured and not run0.latency.readout_matters
    assert not any(r.startswith(READOUT_REASON) for r in run0.verdict.reasons)


@pytest.mark.parametrize("readout", [float("nan"), 250.0, -101.0])
def test_a_readout_out_of_range_is_one_clear_error(readout):
    with pytest.raises(InputError, match="--readout-ms"):
        load_config(None, 50, None, readout)


def test_a_readout_in_a_config_file_is_checked_too(tmp_path):
    path = tmp_path / "config.yaml"
    path.write_text("readout_ms: fast\n")
    with pytest.raises(InputError, match="readout_ms"):
        load_config(str(path), 50)
    path.write_text("readout_ms: -30\n")  # the bottom row first (a camera mounted upside down)
    assert load_config(str(path), 50).readout_ms == -30.0


def test_a_readout_found_around_a_failed_answer_is_not_applied_and_the_note_says_why():
    """Rows taken under a wrong answer mislead the readout (two global-shutter drives whose answers FAILed 0.6-0.8 m
    off found -46 and 60 ms): from a FAILed answer a readout that matters is a note, not a second run; around the
    prior (the better fit where the answer FAILed) it is applied."""
    found = LatencyResult(False, T_joint=np.eye(4), T_at=np.eye(4), speeds_mps=(8.0, 8.0), mean_speed_mps=8.0,
                          frames=16, readout_measured=True, readout_ms=-46.0, readout_sigma_ms=9.0)
    assert found.readout_matters and found.readout_to_apply("WARN") and not found.readout_to_apply("FAIL")
    failed, notes = Verdict("FAIL", ["a reason"]), []
    judge_readout(failed, found, 0.0, None, notes)
    assert failed.reasons == ["a reason"] and "which FAILed: not applied" in notes[-1] and "--readout-ms" in notes[-1]
    found.around = "the --init prior"
    assert found.readout_to_apply("FAIL")
    found.readout_sigma_ms = 20.0  # within 2.6 fold standard errors of none: nothing to apply anywhere
    assert not found.readout_to_apply("PASS")


def test_a_given_readout_the_frames_disagree_with_is_doubted_not_replaced():
    """A readout given (--readout-ms: a datasheet's) is not re-fitted: where the frames point beyond it by more than
    their spread, the verdict is WARN at best and the reason gives the value they point at."""
    found = LatencyResult(False, T_joint=np.eye(4), T_at=np.eye(4), speeds_mps=(12.0, 12.0), mean_speed_mps=12.0,
                          frames=50, readout_measured=True, readout_ms=6.3, readout_sigma_ms=2.1)
    verdict, notes = Verdict("PASS", [], confirmation="NID agrees"), []
    judge_readout(verdict, found, 30.0, None, notes)
    assert verdict.verdict == "WARN" and not verdict.confirmation and "--readout-ms 36.3" in verdict.reasons[0]
    assert verdict.reasons[0].startswith(READOUT_REASON) and "beyond the 30.0 ms given" in verdict.reasons[0]
