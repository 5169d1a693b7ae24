"""The direction of travel seen by both sensors: exact on planted moves, ~1 deg on a simulated drive, and it
tells a camera facing ahead from one facing back (which PnP inliers on a street do not)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.geometry.motion_heading import (
    HeadingPair,
    heading_correction,
    heading_error_deg,
    heading_frame_indices,
    heading_pair,
    heading_yaw_start,
    turn_to_heading,
    usable_pairs,
)
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, invert, make_T, so3_exp, so3_log
from calib.quality import Verdict
from calib.start_sweep import start_candidates
from calib.travel_check import apply_heading, heading_refutes, judge_heading


def _turned(T: np.ndarray, yaw_deg: float) -> np.ndarray:
    """T with the camera turned about the LiDAR's up axis (z)."""
    return T @ make_T(so3_exp([0.0, 0.0, np.radians(yaw_deg)]), np.zeros(3))


def _planted_pair(T_cam_lidar: np.ndarray, move_lidar: np.ndarray, turn_deg: float = 2.0) -> HeadingPair:
    """The pair a rig with this extrinsic records when its LiDAR moves by move_lidar (its own frame)."""
    T_lidar = make_T(so3_exp([0.0, 0.0, np.radians(turn_deg)]), move_lidar)
    T_cam = T_cam_lidar @ T_lidar @ invert(T_cam_lidar)  # the second camera's pose in the first's frame
    return HeadingPair(0, T_lidar, T_cam[:3, 3] / np.linalg.norm(T_cam[:3, 3]), 500)


def test_planted_moves_give_zero_at_the_truth_and_180_for_a_camera_facing_back():
    T = make_T(T_CAM_LIDAR_FORWARD[:3, :3] @ so3_exp([0.01, -0.02, 0.3])[:3, :3], [0.06, -0.08, -0.27])
    pairs = [_planted_pair(T, np.array([0.8, 0.05 * k, 0.01])) for k in range(3)]
    assert heading_error_deg(T, pairs) < 1e-6
    assert heading_error_deg(_turned(T, 180.0), pairs) > 170.0
    assert 19.0 < heading_error_deg(_turned(T, 20.0), pairs) < 21.0
    assert np.isnan(heading_error_deg(T, []))
    # the yaw search lands beside the truth's yaw; the hypotheses it allows include the nearest one only
    T_fit, err = heading_yaw_start(pairs)
    assert err < 2.0 and heading_error_deg(T_fit, pairs) == err  # the truth is tilted ~1 deg off the family
    labels = [label for label, _ in start_candidates(None, 16, pairs)]
    assert labels[0] == "yaw fitted to the direction of travel" and len(labels) <= 4
    assert all("180.0" not in label for label in labels)
    back = [_planted_pair(_turned(T, 180.0), np.array([0.8, 0.0, 0.0]))]
    assert any("180.0" in label for label, _ in start_candidates(None, 16, back))
    assert len(start_candidates(None, 16, [])) == 16  # nothing measured: every hypothesis is swept


def test_turning_to_the_heading_undoes_a_tilt_across_the_travel_and_leaves_a_roll_about_it():
    T = make_T(T_CAM_LIDAR_FORWARD[:3, :3] @ so3_exp([0.01, -0.02, 0.3])[:3, :3], [0.0, 0.0, 0.0])
    R = T[:3, :3]
    pairs = [_planted_pair(T, np.array([0.8, 0.05 * k, 0.01]), turn_deg=0.0) for k in range(3)]
    travel = np.mean([p.camera_dir for p in pairs], axis=0)
    travel /= np.linalg.norm(travel)
    across = np.cross(travel, [0.0, 1.0, 0.0])
    across /= np.linalg.norm(across)
    tilted = so3_exp(across * np.radians(3.0))[:3, :3] @ R
    turned, deg = turn_to_heading(tilted, pairs)
    assert abs(deg - 3.0) < 1e-6 and np.degrees(np.linalg.norm(so3_log(turned.T @ R))) < 1e-6
    rolled = so3_exp(travel * np.radians(3.0))[:3, :3] @ R  # about the travel: the pairs cannot see it
    same, deg = turn_to_heading(rolled, pairs)
    assert deg < 1e-6 and np.allclose(same, rolled)


def test_the_verdict_fails_an_answer_that_contradicts_the_drive():
    T = T_CAM_LIDAR_FORWARD.copy()
    pairs = [_planted_pair(T, np.array([0.8, 0.0, 0.0]))]
    ok, bad = Verdict("PASS", []), Verdict("PASS", [])
    notes: list[str] = []
    assert judge_heading(ok, T, pairs, notes) < 1e-6 and ok.verdict == "PASS" and "direction of travel" in notes[0]
    assert judge_heading(bad, _turned(T, 30.0), pairs, notes) > 29.0
    assert bad.verdict == "FAIL" and "contradicts the drive" in bad.reasons[0]
    assert np.isnan(judge_heading(Verdict("WARN", []), T, [], notes)) and len(notes) == 2


def test_pairs_are_consecutive_and_spread_over_the_drive():
    assert heading_frame_indices(77, 4) == [(15, 16), (30, 31), (45, 46), (60, 61)]
    assert heading_frame_indices(3, 4) == [(0, 1), (1, 2)]
    assert heading_frame_indices(1, 4) == [] and heading_frame_indices(10, 0) == []


@pytest.fixture(scope="module")
def drive():
    from calib.sim.rig import get_rig
    from calib.sim.sequence import simulate_drive

    rig = get_rig("kitti_like")
    return rig, list(simulate_drive(3, 3, rig, speed_mps=8.0, motion_distortion=True, nthreads=2))


def test_a_simulated_drive_measures_the_travel_direction_to_a_degree_or_two(drive):
    rig, frames = drive
    T_gt = invert(rig.T_vehicle_cam) @ rig.T_vehicle_lidar
    results = [heading_pair(a, b) for a, b in zip(frames[:-1], frames[1:])]
    pairs, notes = usable_pairs(results)
    assert len(pairs) == 2 and "measured on 2 of 2" in notes[0]
    assert 0.6 < pairs[0].baseline_m < 1.0  # 8 m/s over 100 ms
    assert heading_error_deg(T_gt, pairs) < 3.0
    assert heading_error_deg(_turned(T_gt, 180.0), pairs) > 170.0
    assert heading_error_deg(heading_yaw_start(pairs)[0], pairs) < 3.0


def test_pairs_that_cannot_give_a_direction_say_why(drive):
    _, frames = drive
    a, b = frames[0], frames[1]
    standing = replace(b, cloud=replace(a.cloud, stamp_ns=b.cloud.stamp_ns))  # the same scan again: parked
    got, why = heading_pair(a, standing)
    assert got is None and "moved 0.00 m" in why
    far = replace(b, cloud=replace(b.cloud, stamp_ns=a.cloud.stamp_ns + 2_000_000_000))
    got, why = heading_pair(a, far)
    assert got is None and "consecutive frames" in why
    pairs, notes = usable_pairs([(None, why)])
    assert pairs == [] and "not measured on any of 1" in notes[0]
    _, notes = usable_pairs([(None, "scans did not register (overlap 14%)"), (None, "scans did not register (overlap 6%)"),
                             (None, "too little texture to track")])
    assert "(overlap 14%) and 1 more like it; too little texture to track" in notes[0], notes


def test_a_turn_beyond_the_pairs_scatter_widens_the_1_sigma_and_one_within_it_does_not():
    T = T_CAM_LIDAR_FORWARD.copy()
    rng = np.random.default_rng(3)
    pairs = []
    for k in range(6):  # each pair's camera direction off by ~1.5 deg of noise
        p = _planted_pair(T, np.array([0.8, 0.04 * (k - 3), 0.0]))
        d = so3_exp(rng.normal(scale=np.radians(1.5), size=3))[:3, :3] @ p.camera_dir
        pairs.append(replace(p, camera_dir=d / np.linalg.norm(d)))
    w, se = heading_correction(T, pairs)
    assert np.degrees(np.linalg.norm(w)) < 2.0 and 0.1 < np.degrees(se) < 1.5
    across = np.array([0.0, 1.0, 0.0])  # the camera's down axis: across its direction of travel (optical z)
    tilted = make_T(so3_exp(across * np.radians(8.0))[:3, :3] @ T[:3, :3], T[:3, 3])
    w, _ = heading_correction(tilted, pairs)
    assert 6.0 < np.degrees(np.linalg.norm(w)) < 10.0 and abs(w[2]) < np.radians(0.5)  # across only
    cov = np.diag(np.full(6, 1e-8))
    right, wrong = Verdict("PASS", []), Verdict("PASS", [])
    assert np.array_equal(apply_heading(right, cov, T, pairs), cov) and right.verdict == "PASS"
    widened = apply_heading(wrong, cov, tilted, pairs)
    assert wrong.verdict == "WARN" and "direction of travel turns" in wrong.reasons[0]
    assert 6.0 < wrong.largest_sigma[0] < 10.0  # the 1-sigma is the turn
    assert np.allclose(widened[3:, 3:], cov[3:, 3:])  # the translation is not touched
    # the same turn over noisy pairs is within their scatter: not judged
    noisy = [replace(p, camera_dir=so3_exp(rng.normal(scale=np.radians(25.0), size=3))[:3, :3] @ p.camera_dir)
             for p in pairs[:3]]
    unsure = Verdict("PASS", [])
    assert np.array_equal(apply_heading(unsure, cov, tilted, noisy), cov) and unsure.verdict == "PASS"
    assert np.array_equal(apply_heading(unsure, cov, tilted, pairs[:1]), cov)  # one pair: no scatter to judge by


def test_the_drive_rules_out_a_pose_turned_across_its_travel_but_not_one_rolled_about_it():
    T = T_CAM_LIDAR_FORWARD.copy()
    rng = np.random.default_rng(5)
    pairs = []
    for k in range(6):
        p = _planted_pair(T, np.array([0.8, 0.04 * (k - 3), 0.0]))
        d = so3_exp(rng.normal(scale=np.radians(1.0), size=3))[:3, :3] @ p.camera_dir
        pairs.append(replace(p, camera_dir=d / np.linalg.norm(d)))

    def turned(axis: list[float], deg: float) -> np.ndarray:
        return make_T(so3_exp(np.array(axis) * np.radians(deg))[:3, :3] @ T[:3, :3], T[:3, 3])

    said = heading_refutes(T, turned([0.0, 1.0, 0.0], 4.0), pairs)  # across the travel (optical z)
    assert "rules it out" in said and 3.0 < float(said.split("turns it ")[1].split(" deg")[0]) < 5.0
    assert heading_refutes(T, turned([0.0, 0.0, 1.0], 4.0), pairs) == ""  # about the travel: not seen
    assert heading_refutes(T, turned([0.0, 1.0, 0.0], 1.5), pairs) == ""  # within what a truth may read
    assert heading_refutes(turned([0.0, 1.0, 0.0], 4.0), turned([0.0, 1.0, 0.0], 8.0), pairs) == ""  # both off
    assert heading_refutes(T, turned([0.0, 1.0, 0.0], 4.0), pairs[:1]) == ""  # one pair: no scatter to judge by
