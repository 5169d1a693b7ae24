"""`calib run` through a lens with strong distortion: a 180 deg fisheye (equidistant, cv2.fisheye's model).

The stages project, undistort and cull through the camera's own model (calib.geometry.camera); the
benchmark's drives (tools/bench_run.py, ``wide`` and ``fisheye`` rigs) measure the accuracy, this test that
every stage takes such a camera: PnP on its matches, the refinement on its image edges, the outputs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.export.canonical import read_calibration
from calib.geometry.metrics import pose_errors
from calib.geometry.se3 import make_T, so3_exp
from calib.pipeline import RunConfig, run_camera
from calib.runner import build_calibration, write_outputs
from calib.sim.rig import Rig, camera_across, camera_pose, lidar_pose
from tests.test_pipeline import GroundTruthMatcher


@pytest.fixture(scope="module")
def fisheye_log(tmp_path_factory):
    from calib.sim.writers import make_log

    camera = camera_across(480, 360, 180.0, np.array([0.035, -0.012, 0.004, -0.0006]), "equidistant")
    rig = Rig("vlp32c", lidar_pose((0.0, 0.0, 1.73)), camera, camera_pose((0.25, 0.01, 1.53), 0.5, 15.0, -0.6),
              name="fisheye_480")
    paths = make_log(tmp_path_factory.mktemp("logs") / "fisheye.mcap", seed=3, frames=10, camera=rig,
                     image_encoding="jpeg")
    gt = yaml.safe_load(Path(paths["ground_truth"]).read_text())
    assert gt["camera"]["distortion_model"] == "equidistant"
    return paths["log"], np.array(gt["T_cam_lidar"]["matrix"])


def test_a_fisheye_is_calibrated_through_its_own_model_and_every_output_written(fisheye_log, tmp_path):
    log, T_gt = fisheye_log
    prior = make_T(so3_exp(np.radians(1.0) * np.array([0.0, 0.6, 0.8]))[:3, :3] @ T_gt[:3, :3],
                   T_gt[:3, 3] + [0.03, -0.04, 0.0])
    config = RunConfig(max_frames=10, bootstrap=5, sweep_with_prior=False)
    run = run_camera(str(log), None, None, None, prior, GroundTruthMatcher(T_gt, prior), config, lambda *a: None)
    # PnP on the fisheye's matches (0.7 px noise, 30 % wrong) lands on the truth; the refinement on its image
    # edges keeps it there
    fused = pose_errors(T_gt, run.fusion.T_cam_lidar)
    assert fused["rot_deg"] < 0.1 and fused["trans_m"] < 0.01, fused
    e = pose_errors(T_gt, run.T_final)
    assert e["rot_deg"] < 0.2 and e["trans_m"] < 0.03, e
    assert run.verdict.verdict in ("PASS", "WARN"), run.verdict
    cal = build_calibration(run, Path(log).name, {"weights": "ground-truth-matcher", "sha256": "", "stages": []})
    write_outputs(tmp_path, run, cal, config, True, "camera", Path(log).name)
    back = read_calibration(tmp_path / "calibration.yaml")
    assert back.camera.distortion_model == "equidistant" and np.allclose(back.camera.D, [0.035, -0.012, 0.004, -0.0006])
    assert all((tmp_path / "plots" / f).stat().st_size > 1000 for f in ("overlay_0_frame0.jpg", "frame_spread.png"))
