"""Stage 4's starts (calib/refine_starts.py): a rough prior turned to the direction of travel, and the
rotation the rig's turns give.

A prior 10 deg off is beyond the refinement's 3 deg reach; where the network's rotation is beyond it too
(a fisheye the network was never good at: docs/results.md, session 27), the direction of travel both
sensors see on consecutive frames pins two of the rotation's three degrees of freedom, and where the rig
turns its turns pin the third (calib/geometry/hand_eye.py, session 28).
"""

from __future__ import annotations

import numpy as np

from calib.geometry.hand_eye import MotionRotation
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


def _motion(R: np.ndarray) -> MotionRotation:
    return MotionRotation(R, 0.8, 12, 16, 14.0)


def test_the_rotation_from_the_rigs_turns_is_a_start_where_every_other_rotation_is_beyond_reach():
    T_gt = make_T(so3_exp([0.02, -0.01, 0.03])[:3, :3] @ np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]),
                  [0.0, 0.2, -0.3])
    fused = _fusion(make_T(_across(T_gt, 8.0)[:3, :3], T_gt[:3, 3] + [1.0, 0.5, 0.0]))
    starts = {kind: T for kind, T, *_ in second_starts(fused, None, [], RunConfig(), _motion(T_gt[:3, :3]))}
    assert set(starts) == {"colocated", "colocated_motion"}
    assert rotation_error_deg(starts["colocated_motion"][:3, :3], T_gt[:3, :3]) < 1e-9
    assert not starts["colocated_motion"][:3, 3].any()  # the camera at the LiDAR's origin
    near = _motion(_across(T_gt, 8.5)[:3, :3])  # within reach of the network's rotation: nothing new
    assert [k for k, *_ in second_starts(fused, None, [], RunConfig(), near)] == ["colocated"]
    assert [k for k, *_ in second_starts(fused, None, [], RunConfig())] == ["colocated"]  # no turns measured
    # with a prior turned 8 deg about the travel (the direction of travel cannot see it): its translation
    about = make_T(so3_exp(np.radians(8.0) * T_gt[:3, :3] @ [1.0, 0.0, 0.0])[:3, :3] @ T_gt[:3, :3], T_gt[:3, 3])
    starts = {kind: T for kind, T, *_ in second_starts(None, about, [], RunConfig(), _motion(T_gt[:3, :3]))}
    assert set(starts) == {"prior", "prior_motion"} and np.array_equal(starts["prior_motion"][:3, 3], about[:3, 3])


def test_the_rigs_turns_refine_to_the_answer_where_the_network_is_off_and_answer_to_its_rivals(small_frames):  # noqa: F811
    """No prior, the network's rotation 8 deg off: its co-located start cannot reach the truth; the rotation
    the rig's turns give (0.5 deg off) can, and that answer carries the other starts' optima as its rivals
    (the basin check's, since the heading check shares its directions of travel)."""
    frames, T_gt = small_frames
    fused = make_T(so3_exp(np.radians(8.0) * np.array([0.0, 0.6, 0.8]))[:3, :3] @ T_gt[:3, :3],
                   T_gt[:3, 3] + [2.0, -1.0, 0.5])
    motion = _motion(so3_exp(np.radians(0.5) * np.array([0.6, 0.0, 0.8]))[:3, :3] @ T_gt[:3, :3])
    notes: list[str] = []
    refine, T_final, start, why = refine_stage(frames, _fusion(fused), None, RunConfig(), notes, _pairs(T_gt),
                                               motion=motion)
    assert start == "colocated_motion", (start, why, notes)
    assert refine.accepted and not refine.at_bound and refine.heading_made
    assert pose_errors(T_gt, T_final)["rot_deg"] < 1.0  # (8 frames of the small rig pin its forward axis poorly:
    # test_pipeline's co-located tests)
    _, T_alone, start_alone, _ = refine_stage(frames, _fusion(fused), None, RunConfig(), [], _pairs(T_gt))
    assert start_alone != "colocated_motion" and pose_errors(T_gt, T_alone)["rot_deg"] > 2.0
