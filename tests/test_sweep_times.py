"""A LiDAR that publishes no per-point times (KITTI's, nuScenes', older Velodyne drivers), end to end.

The drive is written as a real MCAP log whose PointCloud2 has x, y, z and intensity only. Each point's time comes
from its azimuth in the sweep (calib/geometry/spin_timing.py), the camera's view centre taken under the run's
start at stage 1b and again under stage 3's answer at stage 4 (calib/sweep_anchor.py): the scans are deskewed as
a timed LiDAR's are, and the run measures their motion (speed, turns, latency) as it does for those. The network
is the test double of test_pipeline.py; the prior is turned 8 deg about the camera's vertical and 25 cm off, so
the first view centre is 8 deg off (at 12 m/s the scans then sit 2.7 cm from where the answer's puts them).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.geometry.metrics import pose_errors
from calib.geometry.se3 import make_T, so3_exp
from calib.pipeline import RunConfig, run_camera
from calib.runner import build_calibration, write_outputs
from tests.test_pipeline import GroundTruthMatcher


@pytest.fixture(scope="module")
def untimed_log(tmp_path_factory):
    from calib.sim.writers import make_log

    out = tmp_path_factory.mktemp("untimed") / "untimed.mcap"
    paths = make_log(out, seed=2, frames=10, camera="kitti_like", image_encoding="jpeg", speed_mps=12.0,
                     point_times=False)
    T_gt = np.array(yaml.safe_load(Path(paths["ground_truth"]).read_text())["T_cam_lidar"]["matrix"])
    return out, T_gt


def _run(log, T_gt, **config):
    prior = make_T(so3_exp(np.radians(8.0) * np.array([0.0, 1.0, 0.0])) @ T_gt[:3, :3], T_gt[:3, 3] + [0.25, 0, 0])
    config = RunConfig(max_frames=10, bootstrap=10, sweep_with_prior=False, basin_starts=0, **config)
    return run_camera(str(log), None, None, None, prior, GroundTruthMatcher(T_gt, prior), config, lambda *a: None), config


def test_scans_without_point_times_are_deskewed_from_their_sweep(untimed_log, tmp_path):
    log, T_gt = untimed_log
    from calib.io import iter_frames

    assert next(iter_frames(str(log))).cloud.time_s is None  # the log's clouds have no time field
    run, config = _run(log, T_gt)
    assert any(n.startswith("10 of 10 scans have no per-point times: each point's time taken from its azimuth in the "
                            "sweep (stored in firing order, turning clockwise from 180 deg)") for n in run.notes), run.notes
    assert any("taken again with the camera's view centre where stage 4 starts it" in n for n in run.notes)
    e = pose_errors(T_gt, run.T_final)
    assert e["rot_deg"] < 0.1 and e["trans_m"] < 0.01, e
    # its motion was measured as a timed LiDAR's is: frames.csv has each frame's speed, the latency check ran
    cal = build_calibration(run, "untimed.mcap", {"weights": "ground-truth-matcher", "sha256": "", "stages": []})
    write_outputs(tmp_path, run, cal, config, False, "camera", "untimed.mcap")
    rows = list(csv.DictReader((tmp_path / "frames.csv").open()))
    speeds = [float(r["speed_mps"]) for r in rows]
    assert len(speeds) == 10 and all(abs(s - 12.0) < 0.3 for s in speeds), speeds
    assert {r["point_times"] for r in rows} == {"sweep"}
    assert any(n.startswith("the camera's latency was not measured: the frames move too alike") for n in run.notes)
