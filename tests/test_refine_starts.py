"""Stage 4's starts (calib/refine_starts.py): a rough prior turned to the direction of travel.

A prior 10 deg off is beyond the refinement's 3 deg reach; where the network's rotation is beyond it too
(a fisheye the network was never good at: docs/results.md, session 27), the direction of travel both
sensors see on consecutive frames pins two of the rotation's three degrees of freedom.
"""

from __future__ import annotations

import numpy as np

from calib.geometry.metrics import pose_errors, rotation_error_deg
from calib.geometry.motion_heading import HeadingPair
from calib.geometry.se3 import invert, make_T, so3_exp
from calib.pipeline import RunConfig
from calib.refine_starts import refine_stage, second_starts
from tests.test_pipeline import _fusion, small_frames, small_log  # noqa: F401 (fixtures)


def _pairs(T_cam_lidar: np.ndarray, n: int = 4) -> list[HeadingPair]:
    """The pairs a rig with this extrinsic records driving straight ahead (LiDAR x) 0.8 m a frame."""
    pairs = []
    for k in range(n):
        T_lidar = make_T(np.eye(3), [0.8, 0.01 * (k - 1.5), 0.0])
        move = (T_cam_lidar @ T_lidar @ invert(T_cam_lidar))[:3, 3]
        pairs.append(HeadingPair(k, T_lidar, move / np.linalg.norm(move), 500))
    return pairs


def _across(T_cam_lidar: np.ndarray, deg: float) -> np.ndarray:
    """T_cam_lidar turned ``deg`` about an axis square to the travel (LiDAR x, seen in the camera) and to the
    camera's y: a forward camera pitched."""
    travel = T_cam_lidar[:3, :3] @ [1.0, 0.0, 0.0]
    axis = np.cross(travel, [0.0, 1.0, 0.0])
    axis *= np.radians(deg) / np.linalg.norm(axis)
    return make_T(so3_exp(axis)[:3, :3] @ T_cam_lidar[:3, :3], T_cam_lidar[:3, 3])


def test_a_rough_prior_is_turned_to_the_direction_of_travel_a_close_one_is_not():
    T_gt = make_T(so3_exp([0.02, -0.01, 0.03])[:3, :3] @ np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]),
                  [0.0, 0.2, -0.3])
    pairs = _pairs(T_gt)
    rough = _across(T_gt, 8.0)
    rough[:3, 3] += [0.05, 0.0, 0.0]
    kinds = {kind: (T, trans, restarts) for kind, T, trans, restarts in second_starts(None, rough, pairs, RunConfig())}
    assert set(kinds) == {"prior", "prior_heading"}
    T_turned, trans_bound, restarts = kinds["prior_heading"]
    assert rotation_error_deg(T_turned[:3, :3], T_gt[:3, :3]) < 1e-6  # the tilt across the travel, undone
    assert np.array_equal(T_turned[:3, 3], rough[:3, 3]) and trans_bound == RunConfig().colocated_max_trans_m
    assert restarts == RunConfig().colocated_restarts
    # a turn about the travel itself is not seen; a turn within the refinement's reach adds nothing; nor do
    # no pairs, or the switch off
    about = make_T(so3_exp(np.radians(8.0) * T_gt[:3, :3] @ [1.0, 0.0, 0.0])[:3, :3] @ T_gt[:3, :3], T_gt[:3, 3])
    close = _across(T_gt, 2.0)
    for prior, heading, config in ((about, pairs, RunConfig()), (close, pairs, RunConfig()), (rough, [], RunConfig()),
                                   (rough, pairs, RunConfig(prior_heading_start=False))):
        assert [k for k, *_ in second_starts(None, prior, heading, config)] == ["prior"]
    assert second_starts(None, None, pairs, RunConfig()) == []  # no prior, no fused answer: nothing to turn


def test_a_rough_prior_turned_to_the_direction_of_travel_is_refined_to_the_answer(small_frames):  # noqa: F811
    """Prior 9 deg off across the travel (5 cm off), the network's rotation 8 deg off and its translation
    metres off: neither the prior nor the network's rotation with the prior's translation can be refined to
    the truth; the prior turned to the direction of travel is, and the reasons say it came from the prior."""
    frames, T_gt = small_frames
    prior = _across(T_gt, 9.0)
    prior[:3, 3] += [0.03, -0.04, 0.0]
    fused = make_T(so3_exp(np.radians(8.0) * np.array([0.0, 0.6, 0.8]))[:3, :3] @ T_gt[:3, :3],
                   T_gt[:3, 3] + [2.0, -1.0, 0.5])
    notes: list[str] = []
    refine, T_final, start, why = refine_stage(frames, _fusion(fused), prior, RunConfig(), notes, _pairs(T_gt))
    assert start == "prior_heading" and "from the --init prior: check the prior" in why, (start, why, notes)
    assert refine.accepted and not refine.at_bound
    e = pose_errors(T_gt, T_final)
    assert e["rot_deg"] < 0.6 and e["trans_m"] < 0.1, e
    # without it the answer is not there: the prior's own refinement ran to its bounds
    _, T_without, start_without, _ = refine_stage(frames, _fusion(fused), prior, RunConfig(prior_heading_start=False),
                                                  [], _pairs(T_gt))
    assert start_without != "prior_heading" and pose_errors(T_gt, T_without)["rot_deg"] > 2.0
