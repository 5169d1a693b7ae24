"""The focal check (calib/focal_check.py): intrinsics whose focal length is off are found, true ones are not."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from calib.focal_check import FOCAL_OFF, focal_check, judge_focal, scaled_focal
from calib.io import iter_frames
from calib.quality import Verdict
from calib.refine import refine_extrinsic
from calib.refine_scene import prepare_frames
from calib.run_config import RunConfig

ROOT = Path(__file__).resolve().parents[1]

ACCEPTED = SimpleNamespace(accepted=True, objective="edges")  # what focal_check reads of the refinement kept


@pytest.fixture(scope="module")
def drive():
    """The sample log's 16 frames (a KITTI-like drive at 8 m/s; scans as logged, not deskewed) and its truth."""
    frames = list(iter_frames(ROOT / "sample_logs" / "synthetic_drive.mcap"))
    truth = yaml.safe_load((ROOT / "sample_logs" / "synthetic_drive.gt.yaml").read_text())
    return SimpleNamespace(camera=frames[0].camera), frames, np.array(truth["T_cam_lidar"]["matrix"])


def _scene(frames, camera):
    return prepare_frames([(f.image.pixels, camera, f.cloud.xyz, f.cloud.intensity, f.cloud.ring) for f in frames])


def test_true_intrinsics_are_not_named(drive) -> None:
    rig, frames, T_gt = drive
    scene = _scene(frames, rig.camera)
    T = refine_extrinsic(scene, T_gt, workers=1).T_cam_lidar
    check = focal_check(scene, ACCEPTED, T, RunConfig(workers=1))
    assert check is not None and not check.off, (check.scale, check.lead_sigmas)
    assert abs(check.scale - 1) < FOCAL_OFF / 2
    verdict, notes = Verdict("PASS", []), []
    judge_focal(verdict, check, notes)
    assert verdict.verdict == "PASS" and notes[0].startswith("focal check: image edges fit the given focal length")


def test_focal_length_off_by_two_percent_is_named_and_fails(drive) -> None:
    rig, frames, T_gt = drive
    given = scaled_focal(rig.camera, 1.02)  # a stale calibration: 2 % long
    scene = _scene(frames, given)
    T = refine_extrinsic(scene, T_gt, workers=1).T_cam_lidar  # the answer under it
    check = focal_check(scene, ACCEPTED, T, RunConfig(workers=1))
    assert check.off and check.lead_sigmas > 3
    assert abs(check.scale * 1.02 - 1) < 0.006, check.scale  # the true focal length, to 0.6 %
    assert np.isclose(check.fx, given.K[0, 0])
    verdict, notes = Verdict("PASS", []), []
    judge_focal(verdict, check, notes)
    if check.moves_answer:
        assert verdict.verdict == "FAIL"
    else:
        assert verdict.verdict == "WARN"
    assert "focal length" in verdict.reasons[0] and "--intrinsics" in verdict.reasons[0]


def test_check_needs_an_edge_refinement_and_frames(drive) -> None:
    rig, frames, T = drive
    scene = _scene(frames[:4], rig.camera)
    assert focal_check(scene, ACCEPTED, T, RunConfig(workers=1)) is None  # fewer than MIN_FRAMES
    assert focal_check(_scene(frames, rig.camera), None, T, RunConfig(workers=1)) is None
    assert focal_check(_scene(frames, rig.camera), SimpleNamespace(accepted=False, objective="edges"), T,
                       RunConfig(workers=1)) is None
    assert focal_check(_scene(frames, rig.camera), ACCEPTED, T, RunConfig(workers=1, focal_check=False)) is None


def test_scaled_focal_keeps_the_principal_point(drive) -> None:
    camera = drive[0].camera
    K = scaled_focal(camera, 1.03).K
    assert np.allclose(K[:2, :2], camera.K[:2, :2] * 1.03) and np.allclose(K[:, 2], camera.K[:, 2])


def test_run_with_intrinsics_two_percent_long_fails_naming_them(tmp_path) -> None:
    """`calib run --intrinsics` with the sample log's camera 2 % long: 19 cm off, which was a PASS stating 3 cm;
    the run FAILs (exit 2), its reason names the focal length, report.md plots it."""
    import subprocess
    import sys

    camera = yaml.safe_load((ROOT / "sample_logs" / "synthetic_drive.gt.yaml").read_text())["camera"]
    K = np.array(camera["K"], float)
    K[0, 0] *= 1.02
    K[1, 1] *= 1.02
    intrinsics = tmp_path / "cam.yaml"
    intrinsics.write_text(yaml.safe_dump({
        "image_width": camera["width"], "image_height": camera["height"], "distortion_model": "plumb_bob",
        "camera_matrix": {"rows": 3, "cols": 3, "data": K.ravel().tolist()},
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0.0] * 5}}))
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "calib.cli", "run", str(ROOT / "sample_logs" / "synthetic_drive.mcap"),
                          "--intrinsics", str(intrinsics), "--no-rerun", "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 2, res.stderr[-2000:]
    calibration = yaml.safe_load((out / "calibration.yaml").read_text())
    assert calibration["quality"]["verdict"] == "FAIL"
    assert any("do not fit its images" in r and "--intrinsics" in r for r in calibration["quality"]["reasons"])
    assert (out / "plots" / "focal.png").stat().st_size > 0 and "plots/focal.png" in (out / "report.md").read_text()
