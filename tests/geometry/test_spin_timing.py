"""Points' times from a spinning LiDAR's sweep, for clouds published without them: exact on the simulator's
firing order, the same ring by ring, refused where the order does not follow a sweep or the seam is in view."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.geometry.ego_motion import deskew, deskew_frame
from calib.geometry.se3 import make_T
from calib.geometry.spin_timing import (
    SweepTiming,
    anchor_move_s,
    point_times_s,
    stamp_phase,
    sweep_timing,
    view_azimuth_deg,
)
from calib.sim.meshes import rot_z


@pytest.fixture(scope="module")
def drive():
    """Two consecutive scans at 8 m/s, turning at ~20 deg/s (weaving), with the simulator's per-point times: a sweep starts
    facing backwards and turns clockwise; the scan's stamp and the camera's exposure are when it faces forward."""
    from calib.sim.rig import get_rig
    from calib.sim.sequence import simulate_drive

    return list(simulate_drive(3, 5, get_rig("kitti_like"), speed_mps=8.0, motion_distortion=True, nthreads=2,
                               weave_m=0.3, weave_period_s=1.6))[3:]  # turning fastest there


def test_firing_order_gives_each_points_time(drive):
    a = drive[0]
    sweep_s = (drive[1].cloud.stamp_ns - a.cloud.stamp_ns) * 1e-9
    timing, phase, why = sweep_timing(a.cloud.xyz, None, sweep_s)  # the simulator's firing order, no ring field
    assert why == "" and timing.direction == -1 and abs(timing.seam_deg - 180.0) < 1.0
    # the camera looks forward and is exposed at the scan's stamp (gap 0): the stamp is half a sweep in
    assert a.gap_ns == 0 and abs(view_azimuth_deg(a.T_cam_lidar_gt)) < 5.0
    stamp, follows_view, why = stamp_phase(timing, a.T_cam_lidar_gt, 0.0, 1.0)
    view_off = timing.phase(view_azimuth_deg(a.T_cam_lidar_gt)) - 0.5  # the camera's few degrees off forward
    assert why == "" and follows_view and stamp == pytest.approx(0.5 + view_off)
    err = point_times_s(timing, phase, stamp) - a.cloud.time_s
    near = np.linalg.norm(a.cloud.xyz, axis=1) > 1.0
    assert np.percentile(np.abs(err[near] + view_off * sweep_s), 99) < 1e-4  # to 0.1 ms but for the seam's few
    # stored ring by ring (KITTI's .bin, an organised cloud) the same times come out
    order = np.argsort(a.meta["ring"], kind="stable")
    t2, p2, why2 = sweep_timing(a.cloud.xyz[order], a.meta["ring"][order], sweep_s)
    assert why2 == "" and t2.direction == timing.direction and abs(t2.seam_deg - timing.seam_deg) < 0.2
    assert np.percentile(np.abs(p2 - phase[order]), 99) < 1e-3
    # ring by ring without a ring field (KITTI's .bin): where each ring begins cannot be told
    assert sweep_timing(a.cloud.xyz[order], None, sweep_s)[2].startswith("its points are stored ring by ring")


def test_an_order_that_is_no_sweep_is_refused(drive):
    a = drive[0]
    rng = np.random.default_rng(0)
    shuffled = rng.permutation(len(a.cloud.xyz))
    timing, phase, why = sweep_timing(a.cloud.xyz[shuffled], a.meta["ring"][shuffled], 0.1)
    assert timing is None and phase is None and "not stored in firing order" in why
    timing, _, why = sweep_timing(a.cloud.xyz[:300], a.meta["ring"][:300], 0.1)
    assert timing is None and "too few returns" in why
    front = np.abs(np.arctan2(a.cloud.xyz[:, 1], a.cloud.xyz[:, 0])) < np.pi / 4  # cropped to the front quarter
    timing, _, why = sweep_timing(a.cloud.xyz[front], None, 0.1)
    assert timing is None and "not once round" in why


def test_the_stamp_placed_by_a_triggered_camera_and_the_view_centre_taken_again():
    timing = SweepTiming(seam_deg=180.0, direction=-1, sweep_s=0.1)
    forward = make_T(np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]), np.zeros(3))
    assert abs(view_azimuth_deg(forward)) < 1e-9
    back = forward @ make_T(rot_z(np.pi), np.zeros(3))  # the camera turned to face backwards
    left = forward @ make_T(rot_z(-np.pi / 2), np.zeros(3))  # (T_cam_lidar R: the camera turned by R^T)
    assert abs(abs(view_azimuth_deg(back)) - 180.0) < 1e-9 and abs(view_azimuth_deg(left) - 90.0) < 1e-9
    # turning clockwise from behind, the LiDAR faces left a quarter sweep after the seam, forward half a sweep
    assert timing.phase(90.0) == pytest.approx(0.25) and timing.phase(0.0) == pytest.approx(0.5)
    # a forward camera's images at the scans' stamps: stamped half a sweep in; 50 ms before them: at the end
    assert stamp_phase(timing, forward, 0.0, 1.0) == (pytest.approx(0.5), True, "")
    assert stamp_phase(timing, forward, -0.05, 1.0)[0] == pytest.approx(1.0)
    # a back camera's (the seam in its view), 50 ms after a stamp at the sweep's middle: the same stamp either side
    assert stamp_phase(timing, back, 0.05, 1.0)[0] == pytest.approx(0.5)
    assert stamp_phase(timing, back @ make_T(rot_z(0.01), np.zeros(3)), 0.05, 1.0)[0] == pytest.approx(0.5, abs=0.01)
    # a free-running camera: stamped at the last firing, whatever it looks at; no extrinsic: no stamp
    assert stamp_phase(timing, left, 0.013, 0.2) == (1.0, False, "")
    assert stamp_phase(timing, None, 0.0, 1.0)[0] is None
    assert anchor_move_s(timing, forward, left) == pytest.approx(-0.025)  # faced 25 ms earlier: times 25 ms later
    assert abs(anchor_move_s(timing, back, forward)) == pytest.approx(0.05)  # across the seam: half a sweep either way


def test_a_scan_without_times_is_deskewed_from_its_sweep(drive):
    """With the camera's view where it is, the scan comes out where its logged times put it (the turn too); with
    its seam in view it is taken as it is, and says why."""
    a, b = drive
    timed, motion, _ = deskew_frame(replace(a, meta={"neighbour_cloud": b.cloud}))
    untimed = replace(a, cloud=replace(a.cloud, time_s=None))
    swept, motion2, why = deskew_frame(replace(untimed, meta={"neighbour_cloud": b.cloud}), T_view=a.T_cam_lidar_gt)
    assert why == "" and swept.meta["point_times"] == "sweep" and np.array_equal(motion.twist, motion2.twist)
    assert motion.yaw_rate_dps > 10.0  # the scan turns as well as moves
    gap = np.linalg.norm(swept.cloud.xyz - timed.cloud.xyz, axis=1)
    raw = np.linalg.norm(a.cloud.xyz - timed.cloud.xyz, axis=1)
    assert np.percentile(raw, 90) > 0.2 and np.percentile(gap, 99) < 0.003, (np.percentile(raw, 90), np.percentile(gap, 99))
    # (the camera a few degrees off forward: the times' constant differs by that, a few mm at 8 m/s)
    edges = np.linalg.norm(swept.meta["depth_edges"] - timed.meta["depth_edges"], axis=1)
    assert np.percentile(edges, 99) < 0.005
    timing, T_view, follows_view, stamp = swept.meta["sweep"]
    assert T_view is a.T_cam_lidar_gt and timing.direction == -1 and follows_view and abs(stamp - 0.5) < 0.01
    assert timing.sweep_s == pytest.approx((b.cloud.stamp_ns - a.cloud.stamp_ns) * 1e-9)
    # the sweep's period is the topic's spacing where the log's reader gives it (a dropped scan doubles a pair's)
    meta = {"neighbour_cloud": b.cloud, "lidar_period_ns": 99_000_000}
    assert deskew_frame(replace(untimed, meta=meta), T_view=a.T_cam_lidar_gt)[0].meta["sweep"][0].sweep_s == 0.099
    # a triggered camera whose images come 25 ms after a scan's stamp, looking where the sweep is 25 ms before its
    # middle (nuScenes' front cameras against the scan before): that scan was stamped at its sweep's end, 100 ms
    # after the crossing its points saw, not 25 ms before (its points a whole sweep older than the image)
    left = a.T_cam_lidar_gt @ make_T(rot_z(-np.pi / 2), np.zeros(3))
    meta = {"neighbour_cloud": b.cloud, "gap_phase_ns": 25e6, "gap_coherence": 1.0}
    late = deskew_frame(replace(untimed, meta=meta), T_view=left)[0].meta["sweep"]
    assert late[2] and abs(late[3] - 1.0) < 0.01
    # a free-running camera (its images anywhere in the sweep): the scan taken as stamped at its last firing,
    # half a sweep later than this one's (each point's time half a sweep earlier: moved by its twist over that)
    meta = {"neighbour_cloud": b.cloud, "gap_phase_ns": 0.0, "gap_coherence": 0.3}
    free, _, _ = deskew_frame(replace(untimed, meta=meta), T_view=a.T_cam_lidar_gt)
    assert free.meta["sweep"][2:] == (False, 1.0)
    want = deskew(a.cloud.xyz, a.cloud.time_s - 0.5 * timing.sweep_s, motion.twist)
    assert np.percentile(np.linalg.norm(free.cloud.xyz - want, axis=1), 99) < 3e-3
    # a camera looking back across the seam, exposed as the LiDAR faced it (at the sweep's start, 50 ms before
    # this scan's stamp): the scan's points either side of the seam a sweep apart, as they were measured
    back = a.T_cam_lidar_gt @ make_T(rot_z(np.pi), np.zeros(3))
    meta = {"neighbour_cloud": b.cloud, "gap_phase_ns": -50e6, "gap_coherence": 1.0}
    seen, _, why = deskew_frame(replace(untimed, meta=meta), T_view=back)
    assert why == "" and seen.meta["point_times"] == "sweep" and abs(seen.meta["sweep"][3] - 0.5) < 0.01
    gap = np.linalg.norm(seen.cloud.xyz - timed.cloud.xyz, axis=1)
    assert np.percentile(gap, 99) < 0.01, np.percentile(gap, 99)


# nuScenes' exposures before its LiDAR's stamp (ms), from the sample's file names in ../shared/data/real
# (n015-2018-07-24-11-22-45+0800__<sensor>__<microseconds>; LIDAR_TOP 1532402927647951)
NUSCENES_EXPOSURE_MS = {"/cam_front/image": 35.491, "/cam_front_right/image": 27.612, "/cam_front_left/image": 43.107,
                        "/cam_back/image": 10.426, "/cam_back_left/image": 0.528, "/cam_back_right/image": 20.058}


def test_nuscenes_sweep_read_from_its_order_times_its_six_cameras():
    """A real sweep (nuScenes' HDL-32E, sample_logs/real: no per-point times, no ring field as written): read from
    its storage order, it turns clockwise at 20 Hz, and with each camera exposed as the LiDAR faced its view centre
    (calib's assumption) the six exposures come out where the dataset logged them, to 0.05 ms of one another
    (the LiDAR's stamp a constant from where the sweep is read to end)."""
    from pathlib import Path

    import yaml

    from calib.io import iter_frames

    log = Path(__file__).resolve().parents[2] / "sample_logs" / "real" / "nuscenes_6cam.mcap"
    truth = yaml.safe_load(log.with_suffix("").with_suffix(".gt.yaml").read_text())["cameras"]
    cloud = next(iter_frames(str(log), camera_topic="/cam_front/image")).cloud
    assert cloud.time_s is None and cloud.ring is None
    timing, _, why = sweep_timing(cloud.xyz, None, 0.05)
    assert why == "" and timing.direction == -1
    ahead = {t: (1.0 - timing.phase(view_azimuth_deg(np.array(c["T_cam_lidar"])))) * 50.0 for t, c in truth.items()}
    residual = np.array([NUSCENES_EXPOSURE_MS[t] - ahead[t] for t in truth])
    assert len(residual) == 6 and np.ptp(residual) < 0.05, residual
    assert abs(residual.mean()) < 3.0  # the LiDAR stamped within 3 ms of the sweep's end as read
    # calib's stamp for each camera's runs, from its exposure's place (its images all there): 1.5 ms from the end
    for t, c in truth.items():
        stamp, follows_view, _ = stamp_phase(timing, np.array(c["T_cam_lidar"]), -NUSCENES_EXPOSURE_MS[t] * 1e-3, 1.0)
        assert follows_view and abs(stamp - (1.0 + residual.mean() / 50.0)) < 0.002, (t, stamp)
