"""The intrinsics check (calib/intrinsics_check.py): a focal length or a radial distortion that does not fit the
images is found and named, true intrinsics are not."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from calib.geometry.se3 import deviation
from calib.intrinsics_check import (
    OFF,
    changed_k1,
    intrinsics_checks,
    judge_intrinsics,
    scaled_focal,
    shifted_principal_point,
)
from calib.quality import Verdict
from calib.refine import refine_extrinsic
from calib.refine_scene import prepare_frames
from calib.run_config import RunConfig

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "synthetic_drive.mcap"
ACCEPTED = SimpleNamespace(accepted=True, objective="edges")  # what intrinsics_checks reads of the refinement kept
KITTI_RAW_D = np.array([-0.3691481, 0.1968681, 0.001353473, 0.0005677587, -0.06770705])  # KITTI raw camera 2


@pytest.fixture(scope="module")
def drive():
    """The sample log's 16 frames as a run refines them (deskewed and thinned; the checks off), its camera
    (rectified: no distortion) and its truth."""
    from calib.model.api import load_estimator
    from calib.pipeline import run_camera

    config = RunConfig(focal_check=False, distortion_check=False, latency_check=False)
    run = run_camera(str(LOG), None, None, None, None, load_estimator(None), config, lambda *a: None)
    truth = yaml.safe_load((ROOT / "sample_logs" / "synthetic_drive.gt.yaml").read_text())
    return run.all_frames, run.all_frames[0].camera, np.array(truth["T_cam_lidar"]["matrix"])


def _checks(frames, camera, T_start, config=None):
    """The checks (by axis) around the answer refined from ``T_start`` under ``camera``, taken as standing."""
    scene = prepare_frames([(f.image.pixels, camera, f.cloud.xyz, f.cloud.intensity, f.cloud.ring) for f in frames])
    T = refine_extrinsic(scene, T_start, workers=1).T_cam_lidar
    return intrinsics_checks(scene, ACCEPTED, T, config or RunConfig(workers=1))


def test_true_intrinsics_are_not_named(drive) -> None:
    frames, camera, T_gt = drive
    checks = _checks(frames, camera, T_gt)
    focal, distortion, cx, cy = (checks[axis] for axis in ("focal", "distortion", "cx", "cy"))
    assert not focal.off and abs(focal.scale - 1) < OFF / 2, (focal.offset, focal.lead_sigmas)
    assert not distortion.off and abs(distortion.offset) < 2 * OFF, (distortion.offset, distortion.lead_sigmas)
    assert not cx.off and not cy.off, (cx.offset, cx.lead_sigmas, cy.offset, cy.lead_sigmas)
    verdict, notes = Verdict("PASS", []), []
    judge_intrinsics(verdict, checks, notes)
    assert verdict.verdict == "PASS" and not verdict.reasons
    assert notes[0].startswith("focal check: image edges fit the given focal length")
    assert notes[1].startswith("distortion check: image edges fit the given radial distortion")
    assert notes[2].startswith(f"cx check: image edges fit the given principal point (cx {camera.K[0, 2]:.1f} px)")
    assert notes[3].startswith("cy check: image edges fit the given principal point")


def test_focal_length_off_by_two_percent_is_named_not_the_distortion(drive) -> None:
    """2 % long: the distortion check finds a k1 that fits better too, but less well than the focal length."""
    frames, camera, T_gt = drive
    given = scaled_focal(camera, 1.02)  # a stale calibration: 2 % long
    checks = _checks(frames, given, T_gt)
    focal = checks["focal"]
    assert focal.off and focal.lead_sigmas > 3
    assert abs(focal.scale * 1.02 - 1) < 0.006, focal.scale  # the true focal length, to 0.6 %
    assert np.isclose(focal.given, given.K[0, 0])
    verdict, notes = Verdict("PASS", []), []
    judge_intrinsics(verdict, checks, notes)
    assert verdict.verdict == ("FAIL" if focal.moves_answer else "WARN")
    assert len(verdict.reasons) == 1
    assert "focal length" in verdict.reasons[0] and "--intrinsics" in verdict.reasons[0]


@pytest.mark.parametrize("D", [KITTI_RAW_D, np.r_[-0.1, np.zeros(4)]], ids=["kitti_raw_D", "k1_-0.1"])
def test_a_distortion_that_does_not_fit_is_named(drive, D) -> None:
    """The images are rectified. Given KITTI's raw camera's D (its info kept for the rectified topic), or a k1 of
    -0.1 a hurried calibration left in, the distortion is named (not the focal length) and the k1 that fits is
    nearer none."""
    frames, camera, T_gt = drive
    given = replace(camera, D=D)
    checks = _checks(frames, given, T_gt)
    distortion = checks["distortion"]
    assert distortion.off and distortion.offset > 0 and distortion.lead_sigmas > 3, (distortion.offset,
                                                                                    distortion.lead_sigmas)
    assert given.D[0] < distortion.found < 0.05
    verdict, notes = Verdict("PASS", []), []
    judge_intrinsics(verdict, checks, notes)
    assert verdict.verdict in ("WARN", "FAIL")
    assert len(verdict.reasons) == 1 and "radial distortion k1" in verdict.reasons[0], verdict.reasons
    assert "--intrinsics" in verdict.reasons[0]


def test_a_principal_point_that_does_not_fit_is_named(drive) -> None:
    """cx 30 px short of the truth: the answer turns 2.4 deg to take it up, which a reprojection under the same K
    does not show. The frames fit the true cx better, and the verdict names the principal point (not the focal
    length or the distortion, which fit better too, but less well) and FAILs: the answer moves with it."""
    frames, camera, T_gt = drive
    given = shifted_principal_point(camera, 0, -30.0 / camera.K[0, 0])
    checks = _checks(frames, given, T_gt)
    cx = checks["cx"]
    assert cx.off and cx.lead_sigmas > 3 and cx.moves_answer, (cx.offset, cx.lead_sigmas)
    assert abs(cx.found - camera.K[0, 2]) < 6.0, cx.found  # the true cx, to 6 px
    assert deviation(cx.T_best, T_gt)[0] < 0.5 and cx.rot_deg > 1.5  # there the answer turns back near the truth
    verdict, notes = Verdict("PASS", []), []
    judge_intrinsics(verdict, checks, notes)
    assert verdict.verdict == "FAIL" and len(verdict.reasons) == 1, verdict.reasons
    assert "principal point" in verdict.reasons[0] and "(cx " in verdict.reasons[0], verdict.reasons
    assert "further right" in verdict.reasons[0] and "--intrinsics" in verdict.reasons[0]


def test_shifted_principal_point_moves_it_by_focal_lengths(drive) -> None:
    camera = drive[1]
    K = shifted_principal_point(camera, 1, 0.02).K
    assert np.isclose(K[1, 2], camera.K[1, 2] + 0.02 * camera.K[1, 1])
    assert np.array_equal(np.delete(K.ravel(), 5), np.delete(camera.K.ravel(), 5))


def test_changed_k1_moves_the_edge_and_refuses_a_fold(drive) -> None:
    _, camera, _ = drive
    from calib.geometry.camera import distort_normalized, undistort_pixels

    changed = changed_k1(camera, 0.03)  # no distortion given: plumb_bob with k1 alone
    assert changed.distortion_model == "plumb_bob" and changed.D[0] > 0 and not np.any(changed.D[1:])
    edge = undistort_pixels(np.array([[camera.width - 1.0, camera.K[1, 2]]]), camera)  # cx left of the middle: the
    # right edge is the farther
    moved = distort_normalized(edge, changed)
    assert np.isclose(np.linalg.norm(moved) / np.linalg.norm(edge), 1.03)
    assert changed_k1(camera, -0.48) is None  # k1 -0.65: folds inside the image


def test_checks_need_frames_and_their_switches(drive) -> None:
    frames, camera, T = drive
    scene = prepare_frames([(f.image.pixels, camera, f.cloud.xyz, f.cloud.intensity, f.cloud.ring) for f in frames])
    few = prepare_frames([(f.image.pixels, camera, f.cloud.xyz, f.cloud.intensity, f.cloud.ring) for f in frames[:4]])
    config = RunConfig(workers=1)
    assert intrinsics_checks(few, ACCEPTED, T, config) == {}  # fewer than MIN_FRAMES
    assert intrinsics_checks(scene, ACCEPTED, T, RunConfig(workers=1, refine=False)) == {}
    off = {"focal_check": False, "distortion_check": False, "principal_point_check": False}
    assert intrinsics_checks(scene, ACCEPTED, T, RunConfig(workers=1, **off)) == {}
    checks = intrinsics_checks(scene, ACCEPTED, T, RunConfig(workers=1, **{**off, "distortion_check": True}))
    assert list(checks) == ["distortion"]
    checks = intrinsics_checks(scene, ACCEPTED, T, RunConfig(workers=1, **{**off, "principal_point_check": True}))
    assert list(checks) == ["cx", "cy"]


def test_an_answer_no_edge_refinement_gave_is_solved_at_the_given_intrinsics_too(drive) -> None:
    """No refinement kept (or NID's part in it): the given focal length is solved on edges from the answer as the
    tried ones are, so an answer off the edge optimum does not count against the given intrinsics. Here the
    truth, a degree and 5 cm off: 2 % long is still found, the true focal length still not named."""
    frames, camera, T_gt = drive
    from calib.geometry.se3 import perturb

    T_off = perturb(T_gt, np.r_[np.radians([0.6, -0.5, 0.6]), 0.03, -0.03, 0.03])
    for given, named in ((camera, False), (scaled_focal(camera, 1.02), True)):
        scene = prepare_frames([(f.image.pixels, given, f.cloud.xyz, f.cloud.intensity, f.cloud.ring) for f in frames])
        rejected = SimpleNamespace(accepted=False, objective="edges")
        focal = intrinsics_checks(scene, rejected, T_off, RunConfig(workers=1, distortion_check=False,
                                                                    principal_point_check=False))["focal"]
        assert 0.0 in focal.tried and focal.off == named, (focal.offset, focal.lead_sigmas)


def test_scaled_focal_keeps_the_principal_point(drive) -> None:
    camera = drive[1]
    K = scaled_focal(camera, 1.03).K
    assert np.allclose(K[:2, :2], camera.K[:2, :2] * 1.03) and np.allclose(K[:, 2], camera.K[:, 2])


def _intrinsics_file(path: Path, K: np.ndarray, D, camera: dict) -> Path:
    path.write_text(yaml.safe_dump({
        "image_width": camera["width"], "image_height": camera["height"], "distortion_model": "plumb_bob",
        "camera_matrix": {"rows": 3, "cols": 3, "data": np.asarray(K, float).ravel().tolist()},
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": [float(d) for d in D]}}))
    return path


def test_run_with_intrinsics_two_percent_long_fails_naming_them(tmp_path) -> None:
    """`calib run --intrinsics` with the sample log's camera 2 % long: 19 cm off, which was a PASS stating 3 cm;
    the run FAILs (exit 2), its reason names the focal length, report.md plots it."""
    camera = yaml.safe_load((ROOT / "sample_logs" / "synthetic_drive.gt.yaml").read_text())["camera"]
    K = np.array(camera["K"], float)
    K[0, 0] *= 1.02
    K[1, 1] *= 1.02
    intrinsics = _intrinsics_file(tmp_path / "cam.yaml", K, [0.0] * 5, camera)
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "calib.cli", "run", str(LOG), "--intrinsics", str(intrinsics),
                          "--no-rerun", "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 2, res.stderr[-2000:]
    calibration = yaml.safe_load((out / "calibration.yaml").read_text())
    assert calibration["quality"]["verdict"] == "FAIL"
    assert any("do not fit its images" in r and "focal length" in r for r in calibration["quality"]["reasons"])
    assert (out / "plots" / "focal.png").stat().st_size > 0 and "plots/focal.png" in (out / "report.md").read_text()


def test_report_plots_each_check_that_names_the_intrinsics(tmp_path) -> None:
    from calib.intrinsics_check import IntrinsicsCheck
    from calib.report import _check_plots

    def check(axis, lead):
        return IntrinsicsCheck(axis, 0.04, (-0.015, 0.0, 0.015, 0.03, 0.06), (0.41, 0.40, 0.39, 0.385, 0.388), lead,
                               np.eye(4), 0.2, 0.08, 16, 0.0, 1.3)

    (tmp_path / "plots").mkdir()
    run = SimpleNamespace(intrinsics={"focal": check("focal", 1.0), "distortion": check("distortion", 6.0),
                                      "cx": check("cx", 4.0)}, latency=None)
    lines = _check_plots(tmp_path, run)
    assert lines == ["![radial distortion](plots/distortion.png)",  # the focal length is not off: lead 1
                     "![principal point (cx)](plots/cx.png)"]
    assert (tmp_path / "plots" / "distortion.png").stat().st_size > 0 and (tmp_path / "plots" / "cx.png").exists()
    assert not (tmp_path / "plots" / "focal.png").exists()
