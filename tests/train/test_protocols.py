"""Protocols draw perturbations inside design.md's ranges, reproducibly."""

import numpy as np
import pytest

from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, invert, rpy_from_R
from calib.train.protocols import fixed_inits, sample_init, sample_mixed_init

T_GT = T_CAM_LIDAR_FORWARD.copy()
T_GT[:3, 3] = [0.05, -0.3, -0.2]


def _deltas(protocol, n=400):
    rng = np.random.default_rng(0)
    return np.stack([invert(T_GT) @ sample_init(T_GT, protocol, rng) for _ in range(n)])


def test_calib_prior_ranges():
    d = _deltas("calib-prior")
    rpy = np.degrees(np.stack([rpy_from_R(x[:3, :3]) for x in d]))
    assert np.abs(rpy).max() <= 15.0 + 1e-6 and np.abs(rpy).max() > 13.0
    assert np.abs(d[:, :3, 3]).max() <= 0.5 and np.abs(d[:, :3, 3]).max() > 0.45


def test_i2p_is_yaw_and_ground_plane_only():
    d = _deltas("i2p")
    rpy = np.degrees(np.stack([rpy_from_R(x[:3, :3]) for x in d]))
    assert np.abs(rpy[:, :2]).max() < 1e-6 and np.abs(rpy[:, 2]).max() > 170
    assert np.abs(d[:, 2, 3]).max() < 1e-12 and np.abs(d[:, :2, 3]).max() > 9


def test_calib_global_ranges():
    d = _deltas("calib-global")
    rpy = np.degrees(np.stack([rpy_from_R(x[:3, :3]) for x in d]))
    assert np.abs(rpy[:, :2]).max() <= 15 + 1e-6 and np.abs(rpy[:, 2]).max() > 170
    assert np.abs(d[:, :3, 3]).max() <= 2.0


def test_fixed_inits_reproducible_and_prefix_stable():
    a = fixed_inits(T_GT, "calib-prior", seed=3, count=5)
    b = fixed_inits(T_GT, "calib-prior", seed=3, count=8)
    assert np.array_equal(a, b[:5])
    assert not np.allclose(a, fixed_inits(T_GT, "calib-prior", seed=4, count=5))


def test_mix_and_bad_names():
    rng = np.random.default_rng(1)
    names = {sample_mixed_init(T_GT, rng)[1] for _ in range(50)}
    assert names == {"calib-prior", "calib-global"}
    with pytest.raises(ValueError, match="unknown protocol"):
        sample_init(T_GT, "bogus", rng)


def test_frames_json_source_reads_a_kitti_bin_frame(tmp_path):
    """The frames.json adapter returns a raw sample in the SimSampler layout (written here, read back)."""
    import json

    import cv2

    from calib.train.data import make_source

    xyz = np.random.default_rng(0).uniform(-10, 10, (500, 4)).astype(np.float32)
    xyz.tofile(tmp_path / "p.bin")
    cv2.imwrite(str(tmp_path / "i.png"), np.full((20, 30, 3), (10, 20, 30), np.uint8))
    (tmp_path / "frames.json").write_text(json.dumps([{
        "source": "t", "frame_id": "0", "points": "p.bin", "points_format": "kitti_bin_xyzi", "image": "i.png",
        "image_size": [30, 20], "K": np.eye(3).tolist(), "dist": [], "T_lidar_to_cam": T_GT.tolist()}]))
    raw = make_source(f"frames:{tmp_path / 'frames.json'}", 0).get(0)
    assert np.array_equal(raw["xyz"], xyz[:, :3]) and np.array_equal(raw["intensity"], xyz[:, 3])
    assert tuple(raw["image"][0, 0]) == (30, 20, 10)  # BGR on disk -> RGB
    assert np.allclose(raw["T_cam_lidar"], T_GT) and raw["distortion_model"] == "none"
