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
    check = focal_check(scene, ACCEPTED, T, RunConfig(), workers=1)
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
    check = focal_check(scene, ACCEPTED, T, RunConfig(), workers=1)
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
    assert focal_check(scene, ACCEPTED, T, RunConfig(), workers=1) is None  # fewer than MIN_FRAMES
    assert focal_check(_scene(frames, rig.camera), None, T, RunConfig(), workers=1) is None
    assert focal_check(_scene(frames, rig.camera), SimpleNamespace(accepted=False, objective="edges"), T,
                       RunConfig(), workers=1) is None


def test_scaled_focal_keeps_the_principal_point(drive) -> None:
    camera = drive[0].camera
    K = scaled_focal(camera, 1.03).K
    assert np.allclose(K[:2, :2], camera.K[:2, :2] * 1.03) and np.allclose(K[:, 2], camera.K[:, 2])
