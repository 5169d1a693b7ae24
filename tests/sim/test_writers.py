"""Writers round-trip through calib.io (open_log / iter_frames) and the KITTI folder reads back."""

from __future__ import annotations

import numpy as np
import pytest

from calib.export.canonical import read_calibration
from calib.io.sync import iter_frames
from calib.sim.rig import small
from calib.sim.sequence import simulate_drive
from calib.sim.writers import make_dataset, make_log, read_kitti_frame


@pytest.mark.parametrize("fmt,name", [("mcap-ros2", "d.mcap"), ("ros1-bag", "d.bag"), ("ros2-db3", "d"),
                                      ("mcap-ros1", "d.mcap")])
def test_log_round_trip(tmp_path, fmt: str, name: str) -> None:
    out = make_log(tmp_path / name, seed=4, frames=2, camera="small", fmt=fmt, column_scale=0.25, nthreads=2)
    want = list(simulate_drive(4, 2, small(), column_scale=0.25, nthreads=2))
    got = list(iter_frames(out["log"]))
    assert len(got) == 2
    for g, w in zip(got, want):
        np.testing.assert_allclose(g.cloud.xyz, w.cloud.xyz, atol=1e-6)
        np.testing.assert_allclose(g.cloud.intensity, w.cloud.intensity, atol=1e-6)
        np.testing.assert_array_equal(g.image.pixels, w.image.pixels)
        np.testing.assert_allclose(g.camera.K, w.camera.K)
        assert g.cloud.stamp_ns == w.cloud.stamp_ns and g.image.stamp_ns == w.image.stamp_ns
    gt = read_calibration(out["ground_truth"])
    np.testing.assert_allclose(gt.T_cam_lidar, small().T_cam_lidar, atol=1e-9)


def test_time_offset_shows_in_the_stamps(tmp_path) -> None:
    out = make_log(tmp_path / "o.mcap", seed=4, frames=2, camera="small", time_offset_ms=30.0, column_scale=0.25,
                   nthreads=2)
    gaps = [f.gap_ns for f in iter_frames(out["log"])]
    assert gaps == [30_000_000, 30_000_000]


def test_kitti_folder(tmp_path) -> None:
    root = make_dataset(tmp_path / "kitti", seed=2, frames=2, camera="small", column_scale=0.25, nthreads=2)
    seq = root / "sequences" / "00"
    img, xyzi, P2, Tr = read_kitti_frame(seq, 1)
    want = list(simulate_drive(2, 2, small(), column_scale=0.25, nthreads=2))[1]
    np.testing.assert_array_equal(img, want.image.pixels)
    np.testing.assert_allclose(xyzi[:, :3], want.cloud.xyz)
    np.testing.assert_allclose(Tr, small().T_cam_lidar, atol=1e-9)
    np.testing.assert_allclose(P2[:, :3], small().camera.K)
    poses = np.loadtxt(root / "poses" / "00.txt").reshape(-1, 3, 4)
    np.testing.assert_allclose(poses[0], np.eye(4)[:3], atol=1e-9)
    # the second pose moved forward along the optical axis (the vehicle drives ahead at 8 m/s)
    assert 0.6 < poses[1][2, 3] < 1.0
    np.testing.assert_allclose(read_calibration(seq / "calibration.yaml").T_cam_lidar, Tr, atol=1e-9)
