"""The camera's rotation from the rig's turns: exact on planted turns, robust to a bad pair, silent on a drive
that does not turn, and the essential matrix's turn in the frame hand_eye expects on a simulated drive."""

from __future__ import annotations

import numpy as np
import pytest

from calib.geometry.hand_eye import (
    MAX_SIGMA_DEG,
    MIN_TURN_RATE_DPS,
    motion_rotation,
    turning_pair_indices,
    wahba,
    worst_sigma_deg,
)
from calib.geometry.metrics import rotation_error_deg
from calib.geometry.motion_heading import HeadingPair, heading_pair
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, invert, make_T, so3_exp, so3_log

R_TRUE = so3_exp([0.03, -0.05, 0.2]) @ T_CAM_LIDAR_FORWARD[:3, :3]


def _pairs(turns_deg, rng, turn_noise_deg: float = 0.0, dir_noise_deg: float = 0.0) -> list[HeadingPair]:
    """Pairs of a rig (camera at the LiDAR's origin, R_TRUE) driving ahead, turning by each of turns_deg about
    the LiDAR's up axis; noise added to the camera's turn and direction."""
    pairs = []
    for k, turn in enumerate(turns_deg):
        T_lidar = make_T(so3_exp([0.0, 0.0, np.radians(turn)]), [0.8, 0.01 * k, 0.005])
        T_cam = make_T(R_TRUE, np.zeros(3)) @ T_lidar @ invert(make_T(R_TRUE, np.zeros(3)))
        d = T_cam[:3, 3] / np.linalg.norm(T_cam[:3, 3])
        d = so3_exp(rng.normal(0, np.radians(dir_noise_deg), 3)) @ d
        r = so3_log(T_cam[:3, :3]) + rng.normal(0, np.radians(turn_noise_deg), 3)
        pairs.append(HeadingPair(k, T_lidar, d / np.linalg.norm(d), 500, r))
    return pairs


def test_planted_turns_give_the_rotation_exactly_and_with_noise_within_its_sigma():
    rng = np.random.default_rng(0)
    exact = motion_rotation(_pairs([3.0, -4.0, 5.0, 2.5], rng))
    assert exact is not None and rotation_error_deg(exact.R, R_TRUE) < 1e-6
    assert exact.turning_pairs == 4 and exact.pairs == 4 and abs(exact.turn_deg - 14.5) < 1e-6
    noisy = motion_rotation(_pairs(rng.uniform(-2.0, 2.0, 16), rng, turn_noise_deg=0.06, dir_noise_deg=0.5))
    assert noisy is not None and noisy.sigma_deg < MAX_SIGMA_DEG
    assert rotation_error_deg(noisy.R, R_TRUE) < 2.0 * noisy.sigma_deg
    assert "turning frame pairs" in noisy.describe()


def test_a_drive_that_does_not_turn_gives_no_rotation():
    from calib.travel_check import rig_rotation

    rng = np.random.default_rng(1)
    assert motion_rotation(_pairs([0.1, -0.2, 0.05, 0.0, 0.15], rng)) is None  # turns below MIN_TURN_DEG
    notes: list[str] = []
    assert rig_rotation(_pairs([0.1, -0.2, 0.05], rng), True, notes) is None and notes == []  # nothing to say
    assert rig_rotation(_pairs([1.0, 0.1, -0.8], rng), True, notes) is None  # too little turn to pin it: said
    assert notes and notes[0].startswith("the rig turned on 2 of the frame pairs, but their turns"), notes
    assert motion_rotation([]) is None
    one = _pairs([2.0, 0.1, 0.0], rng)
    assert motion_rotation(one) is None  # one turn: fewer than two
    without = [HeadingPair(p.index, p.T_lidar, p.camera_dir, p.inliers) for p in _pairs([2.0, -2.0, 1.5], rng)]
    assert motion_rotation(without) is None  # pairs from before camera turns were measured


def test_a_pair_whose_turns_disagree_or_point_elsewhere_is_left_out():
    rng = np.random.default_rng(2)
    pairs = _pairs([3.0, -2.5, 3.5, -3.0, 2.8, -3.2], rng, turn_noise_deg=0.03, dir_noise_deg=0.3)
    good = motion_rotation(pairs)
    bigger = pairs[0].camera_turn * 1.3  # its angle 0.9 deg larger than the LiDAR's: a bad pair
    flipped = so3_exp([0.3, 0.0, 0.0]) @ pairs[1].camera_turn  # the same angle about an axis 17 deg off
    bad = [HeadingPair(0, pairs[0].T_lidar, pairs[0].camera_dir, 500, bigger),
           HeadingPair(1, pairs[1].T_lidar, pairs[1].camera_dir, 500, flipped), *pairs[2:]]
    got = motion_rotation(bad)
    assert got is not None and got.turning_pairs == len(pairs) - 2  # both dropped (angle test, then residual)
    assert rotation_error_deg(got.R, R_TRUE) < max(0.5, 2 * got.sigma_deg)
    assert rotation_error_deg(good.R, R_TRUE) < 0.5


def test_wahba_and_its_sigma():
    rng = np.random.default_rng(3)
    b = rng.normal(size=(10, 3))
    assert rotation_error_deg(wahba(b @ R_TRUE.T, b, np.ones(10)), R_TRUE) < 1e-6
    along = np.tile([[1.0, 0.0, 0.0]], (5, 1))  # every vector along one axis: the turn about it is free
    assert worst_sigma_deg(np.eye(3), along, np.ones(5)) == np.inf
    assert np.isfinite(worst_sigma_deg(np.eye(3), np.eye(3), np.ones(3)))


def test_turning_pair_indices_takes_the_fastest_turns_once_each():
    idx = np.array([0, 5, 9, 12, 20])
    rates = np.array([1.0, 12.0, np.nan, 6.0, 30.0])
    assert turning_pair_indices(idx, rates, num_pairs=21, count=2) == [(5, 6), (19, 20)]  # the last pairs back
    assert turning_pair_indices(idx, rates, num_pairs=21, count=10) == [(5, 6), (12, 13), (19, 20)]
    assert turning_pair_indices(idx, np.full(5, MIN_TURN_RATE_DPS - 0.1), 21, 10) == []
    assert turning_pair_indices(np.array([3, 4]), np.array([10.0, 10.0]), num_pairs=5, count=5) == [(3, 4)]


@pytest.fixture(scope="module")
def weaving():
    from calib.sim.rig import get_rig
    from calib.sim.sequence import simulate_drive

    rig = get_rig("kitti_like")
    return rig, list(simulate_drive(3, 3, rig, speed_mps=8.0, motion_distortion=True, nthreads=2, weave_m=1.5,
                                    weave_period_s=2.0))


def test_the_essential_matrix_turn_is_the_cameras_own_in_the_frame_hand_eye_expects(weaving):
    """camera_turn is the second optical frame's rotation in the first (as the simulator's poses give it), and
    the LiDAR's turn, mapped by the true extrinsic, points the same way. (A weave this sharp turns the rig 2.5-5
    deg a pair with its rate changing fast: the registration of raw scans then comes out short of the turn,
    which hand_eye's angle test drops; on the bench's 5 s weave the two agree to ~0.1 deg.)"""
    rig, frames = weaving
    R_gt = (invert(rig.T_vehicle_cam) @ rig.T_vehicle_lidar)[:3, :3]
    for a, b in zip(frames[:-1], frames[1:]):
        pair, why = heading_pair(a, b)
        assert pair is not None, why
        true_cam = so3_log((invert(a.meta["T_world_cam"]) @ b.meta["T_world_cam"])[:3, :3])
        true_lidar = so3_log((invert(a.meta["T_world_lidar"]) @ b.meta["T_world_lidar"])[:3, :3])
        assert np.degrees(np.linalg.norm(true_cam)) > 2.0  # the weave turns the rig
        assert np.degrees(np.linalg.norm(R_gt @ true_lidar - true_cam)) < 1e-6  # the relation hand_eye solves
        assert np.degrees(np.linalg.norm(pair.camera_turn - true_cam)) < 0.3
        mapped = R_gt @ so3_log(pair.T_lidar[:3, :3])
        assert mapped @ pair.camera_turn / (np.linalg.norm(mapped) * np.linalg.norm(pair.camera_turn)) > 0.99
