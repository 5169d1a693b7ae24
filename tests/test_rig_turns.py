"""The rig's turns end to end: a weaving drive written as a real MCAP log, run through `calib run`'s stages.

Stage 2b measures more frame pairs where the deskewing twist says the rig turned fastest; their turns and
directions of travel give the camera's rotation with neither the network nor a prior (calib/geometry/
hand_eye.py), and join the direction-of-travel checks. The network is the test double of test_pipeline.py:
the rotation asserted here comes from the two sensors' own motion, never from it.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.geometry.metrics import rotation_error_deg
from calib.pipeline import RunConfig, run_camera
from calib.runner import build_calibration, write_outputs
from tests.test_pipeline import GroundTruthMatcher, _prior


@pytest.fixture(scope="module")
def weaving_run(tmp_path_factory):
    from calib.sim.writers import make_log

    out = tmp_path_factory.mktemp("weave") / "weave.mcap"
    paths = make_log(out, seed=1, frames=16, camera="kitti_like", image_encoding="jpeg", weave_m=1.5,
                     weave_period_s=5.0)  # turning at up to 17 deg/s
    T_gt = np.array(yaml.safe_load(Path(paths["ground_truth"]).read_text())["T_cam_lidar"]["matrix"])
    prior = _prior(T_gt)
    config = RunConfig(max_frames=16, refine=False, bootstrap=10, sweep_with_prior=False)
    run = run_camera(str(out), None, None, None, prior, GroundTruthMatcher(T_gt, prior), config, lambda *a: None)
    return run, T_gt, config


def test_a_weaving_drive_gives_the_cameras_rotation_from_its_turns(weaving_run, tmp_path):
    run, T_gt, config = weaving_run
    assert any(n.startswith("8 more consecutive frame pairs measured where the rig turned fastest") for n in run.notes)
    motion = run.motion
    assert motion is not None and motion.turning_pairs >= 8 and motion.sigma_deg < 1.5
    err = rotation_error_deg(motion.R, T_gt[:3, :3])
    assert err < max(1.0, 2 * motion.sigma_deg), (err, motion.describe())  # on this drive 0.84 deg, stating 1.15
    assert any(n.startswith("the rig's turns: the answer's rotation is") for n in run.notes)
    # the direction-of-travel check reads stage 2b's pairs too
    checked = next(n for n in run.notes if n.startswith("direction of travel: the answer sends"))
    assert int(re.search(r"median of (\d+) frame pairs", checked).group(1)) == 12, checked
    # frames.csv gives each frame's rate of turn beside its speed
    cal = build_calibration(run, "weave.mcap", {"weights": "ground-truth-matcher", "sha256": "", "stages": []})
    write_outputs(tmp_path, run, cal, config, False, "camera", "weave.mcap")
    rates = [float(r["turn_dps"]) for r in csv.DictReader((tmp_path / "frames.csv").open())]
    assert len(rates) == 16 and max(rates) > 15.0 and min(rates) < 4.0, rates
