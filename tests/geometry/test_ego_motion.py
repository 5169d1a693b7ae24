"""Ego-motion from consecutive scans and deskewing: exact on planted motion, close on simulated drives."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.geometry.ego_motion import deskew, deskew_frame, estimate_ego_motion
from calib.geometry.se3 import invert, se3_exp, se3_log, transform_points


def test_deskew_undoes_a_planted_constant_twist():
    """Points of a static world seen from a LiDAR moving with twist xi, each at its own time."""
    rng = np.random.default_rng(1)
    world = rng.uniform(-30, 30, size=(5000, 3))  # in the LiDAR frame at t = 0
    t = rng.uniform(-0.05, 0.05, size=5000)
    xi = np.array([0.02, -0.01, 0.35, 12.0, 0.4, -0.1])  # 20 deg/s yaw, 12 m/s
    raw = np.array([transform_points(invert(se3_exp(xi * ti)), p[None])[0] for p, ti in zip(world, t)])
    assert np.abs(raw - world).max() > 0.5  # the smear is real
    np.testing.assert_allclose(deskew(raw, t, xi, 0.0), world, atol=2e-4)
    # to another reference time: the world seen from the pose at t_ref
    t_ref = 0.03
    np.testing.assert_allclose(deskew(raw, t, xi, t_ref), transform_points(invert(se3_exp(xi * t_ref)), world),
                               atol=2e-4)


@pytest.fixture(scope="module")
def drive():
    from calib.sim.rig import get_rig
    from calib.sim.sequence import simulate_drive

    return list(simulate_drive(5, 2, get_rig("kitti_like"), speed_mps=8.0, motion_distortion=True, nthreads=2))


def test_motion_from_consecutive_simulated_scans(drive):
    a, b = drive
    dt = (b.cloud.stamp_ns - a.cloud.stamp_ns) * 1e-9
    truth = se3_log(invert(a.meta["T_world_lidar"]) @ b.meta["T_world_lidar"]) / dt
    for xyz, nb, d in ((a.cloud.xyz, b.cloud.xyz, dt), (b.cloud.xyz, a.cloud.xyz, -dt)):
        m = estimate_ego_motion(xyz, nb, d)
        assert m.ok, m.reason
        assert abs(m.speed_mps - 8.0) < 0.1
        assert np.linalg.norm(m.twist[3:] - truth[3:]) < 0.1 and np.degrees(np.linalg.norm(m.twist[:3] - truth[:3])) < 0.5


def test_same_scans_give_the_same_twist_bit_for_bit(drive):
    """open3d's ICP differs between calls in the last bits; the twist must not (a log, one answer)."""
    a, b = drive
    twists = [estimate_ego_motion(a.cloud.xyz, b.cloud.xyz, 0.1).twist for _ in range(4)]
    assert all(np.array_equal(twists[0], t) for t in twists[1:]), twists


def test_deskewed_frame_matches_deskewing_with_the_true_motion(drive):
    """Reference: the same scan deskewed with the true twist between the two stamps (the simulated drive
    is smooth, so that reference is within 0.6 mm of every point's exact position, checked by hand)."""
    a, b = drive
    truth = se3_log(invert(a.meta["T_world_lidar"]) @ b.meta["T_world_lidar"]) / 0.1
    reference = deskew(a.cloud.xyz, a.cloud.time_s, truth)
    a.meta["neighbour_cloud"] = b.cloud
    out, motion, why = deskew_frame(a)
    assert why == "" and motion.ok and out.meta["deskewed_to_s"] == 0.0 and "neighbour_cloud" not in out.meta
    before = np.median(np.linalg.norm(a.cloud.xyz - reference, axis=1))
    after = np.linalg.norm(out.cloud.xyz - reference, axis=1)
    assert before > 0.1 and np.median(after) < 0.005 and np.percentile(after, 99) < 0.02
    # depth edges come from the raw scan (neighbouring firings), each moved with its foreground point
    from calib.geometry.lidar_edges import INTENSITY_STEP, depth_edges, intensity_edges

    raw = np.asarray(a.cloud.xyz, np.float64)
    keep = np.linalg.norm(raw, axis=1) > 1.0
    edges, near = depth_edges(raw[keep], out.cloud.ring[keep], return_near_index=True)
    np.testing.assert_array_equal(edges, depth_edges(raw[keep], out.cloud.ring[keep]))
    np.testing.assert_allclose(np.linalg.norm(edges, axis=1), np.linalg.norm(raw[keep][near], axis=1), rtol=1e-9)
    moved = deskew(edges, a.cloud.time_s[keep][near], truth)
    assert len(edges) > 500 and np.median(np.linalg.norm(out.meta["depth_edges"] - moved, axis=1)) < 0.005
    # with intensity steps: the same depth edges, then the steps, each moved with one of its pair's returns
    both = deskew_frame(replace(a, meta={**a.meta, "neighbour_cloud": b.cloud}), intensity_steps=True)[0]
    contours = both.meta["depth_edge_kinds"] != INTENSITY_STEP
    np.testing.assert_array_equal(both.meta["depth_edges"][contours], out.meta["depth_edges"])
    steps, at = intensity_edges(raw[keep], a.cloud.intensity[keep], out.cloud.ring[keep], return_near_index=True)
    moved = deskew(steps, a.cloud.time_s[keep][at], truth)
    assert len(steps) > 50 and np.median(np.linalg.norm(both.meta["depth_edges"][~contours] - moved, axis=1)) < 0.005


def test_what_cannot_be_deskewed_says_why(drive):
    a, b = drive
    m = estimate_ego_motion(a.cloud.xyz, b.cloud.xyz, 2.0)
    assert not m.ok and "ms away" in m.reason
    rng = np.random.default_rng(0)
    m = estimate_ego_motion(rng.uniform(-20, 20, (20000, 3)), rng.uniform(-20, 20, (20000, 3)), 0.1)
    assert not m.ok and m.reason
    frame, motion, why = deskew_frame(type(a)(a.index, a.cloud, a.image, a.camera))
    assert motion is None and "no neighbouring scan" in why
    far = replace(b.cloud, stamp_ns=a.cloud.stamp_ns + 900_000_000)
    frame, motion, why = deskew_frame(replace(a, meta={"neighbour_cloud": far}))
    assert "ms away" in why and not motion.ok and "deskewed_to_s" not in frame.meta


def test_a_scan_without_point_times_is_taken_at_its_image_stamp(drive):
    """Where its sweep cannot give its points' times (here: no extrinsic to find the camera's view under;
    calib.geometry.spin_timing and tests/geometry/test_spin_timing.py the rest), its motion is measured all
    the same; it is moved by it over a latency only; the view's smear is stated."""
    a, b = drive
    no_time = replace(a, cloud=replace(a.cloud, time_s=None))
    frame, motion, why = deskew_frame(replace(no_time, meta={"neighbour_cloud": b.cloud}))
    assert why == "" and motion.ok and abs(motion.speed_mps - 8.0) < 0.2
    assert frame.meta["point_times"] == "none" and frame.cloud.time_s is None
    assert frame.meta["why_no_times"] == "no extrinsic to find the camera's view under"
    np.testing.assert_array_equal(frame.cloud.xyz, a.cloud.xyz)  # taken at its image's stamp: where it was
    assert len(frame.meta["depth_edges"]) > 1000  # found on the raw scan, as a deskewed one's
    dt = (b.cloud.stamp_ns - a.cloud.stamp_ns) * 1e-9
    hfov = 2 * np.degrees(np.arctan(a.camera.width / 2 / a.camera.K[0, 0]))  # KITTI-like: no distortion
    assert frame.meta["view_smear_m"] == pytest.approx(motion.speed_mps * dt * hfov / 360, rel=0.01)
    late, _, _ = deskew_frame(replace(no_time, meta={"neighbour_cloud": b.cloud}), latency_s=0.02)
    shift = late.cloud.xyz.astype(np.float64) - a.cloud.xyz
    np.testing.assert_allclose(np.median(shift, axis=0), 0.02 * motion.twist[3:], atol=2e-3)  # exp(latency xi) p
    timed, _, _ = deskew_frame(replace(a, meta={"neighbour_cloud": b.cloud}))
    assert timed.meta["point_times"] == "field" and "view_smear_m" not in timed.meta
