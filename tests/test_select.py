"""Frame selection: spread over the drive, gates on points/texture, duplicate detection."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.select import frame_quality, is_near_duplicate, replacements, select_from_stamps
from calib.types import CameraModel

CAM = CameraModel(np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]), np.zeros(5), 640, 480, "plumb_bob")


def test_select_spreads_over_time_not_over_messages():
    # 10 s at 10 Hz, then a 60 s stop logged at 100 Hz, then 10 s at 10 Hz
    a = np.arange(0, 10, 0.1)
    b = 10 + np.arange(0, 60, 0.01)
    c = 70 + np.arange(0, 10, 0.1)
    stamps = (np.concatenate([a, b, c]) * 1e9).astype(np.int64)
    idx = select_from_stamps(stamps, 20)
    assert len(idx) == 20 and len(set(idx.tolist())) == 20
    t = stamps[idx] / 1e9
    # evenly spaced in time (80 s / 19 ~ 4.2 s), not piled into the 100 Hz stretch that holds 94 % of messages
    assert np.max(np.diff(np.sort(t))) < 6.0
    assert np.sum((t > 10) & (t < 70)) <= 16


def test_select_keeps_all_when_under_budget_and_handles_unsorted():
    assert select_from_stamps([5, 1, 3], 10).tolist() == [0, 1, 2]
    idx = select_from_stamps(np.array([40, 0, 30, 10, 20]) * 10**9, 3)
    assert idx.tolist() == [0, 1, 4]  # stamps 40, 0 and 20 s
    with pytest.raises(InputError):
        select_from_stamps([1, 2], 0)


def _scene(rng: np.random.Generator, n: int = 20000) -> np.ndarray:
    z = rng.uniform(2, 50, n)
    return np.stack([rng.uniform(-0.6, 0.6, n) * z, rng.uniform(-0.45, 0.45, n) * z, z], 1)


def test_frame_quality_gates_points_and_texture():
    rng = np.random.default_rng(0)
    textured = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    blank = np.full((480, 640, 3), 128, np.uint8)
    xyz = _scene(rng)
    s = frame_quality(textured, xyz, CAM)
    assert s.accepted and s.points_in_view > 15000 and s.texture > 1e-2
    s = frame_quality(blank, xyz, CAM)
    assert not s.accepted and "texture" in s.reason
    behind = xyz * np.array([1, 1, -1])  # the prior points the camera away from every point
    s = frame_quality(textured, behind, CAM)
    assert not s.accepted and "view" in s.reason and s.points_in_view == 0
    s = frame_quality(textured, behind, CAM, prior_trusted=False)  # without a prior any direction counts
    assert s.accepted
    s = frame_quality(textured, xyz[:100], CAM)
    assert not s.accepted and "usable range" in s.reason


def test_near_duplicate_detects_a_stationary_car_not_a_moving_one():
    rng = np.random.default_rng(1)
    base = (rng.random((60, 80)) * 255).astype(np.uint8)
    world = np.kron(base, np.ones((8, 8), np.uint8))  # (480, 640) blocky world
    img = np.repeat(world[..., None], 3, 2)
    xyz = _scene(rng)
    s0 = frame_quality(img, xyz, CAM)
    noisy = np.clip(img.astype(int) + rng.normal(0, 3, img.shape) + 20, 0, 255).astype(np.uint8)  # noise + exposure
    moved = np.roll(img, 40, axis=1)  # the view slid by 40 px: the car moved
    assert is_near_duplicate(s0, frame_quality(noisy, xyz, CAM))
    assert not is_near_duplicate(s0, frame_quality(moved, xyz, CAM))
    assert not is_near_duplicate(None, s0)


def test_replacements_stay_in_the_skipped_frames_part_of_the_drive():
    stamps = (np.arange(1000) * 1e8).astype(np.int64)  # 100 s at 10 Hz
    primary = select_from_stamps(stamps, 10)  # 11.1 s apart
    skipped = [int(primary[3]), int(primary[7]), int(primary[9])]
    got = replacements(stamps, primary, skipped, limit=10)
    assert len(got) == 3 and not set(got) & set(primary.tolist())
    for k, r in zip(skipped, sorted(got)):
        assert 3e9 < abs(int(stamps[r]) - int(stamps[k])) < 4.5e9  # a third of the spacing away
    assert int(stamps[max(got)]) < int(stamps[primary[9]])  # the last frame's replacement comes before it
    assert len(replacements(stamps, primary, skipped, limit=2)) == 2
    assert replacements(stamps, primary, [], 10) == []
    sparse = np.array([0, 1, 2, 50, 100]) * 10**9  # nothing within half the spacing of the skipped frame 50
    assert replacements(sparse, [0, 3, 4], [3], 5) == []
