"""Sparse LiDARs: a contour found between two rings lies anywhere on the step between them (its span), and
refinement reads the whole span; the ground under the lowest beam is no contour."""

from __future__ import annotations

import numpy as np
import pytest

from calib.geometry.camera import resize_camera
from calib.geometry.lidar_edges import ACROSS_RINGS, depth_edges
from calib.geometry.metrics import pose_errors
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, perturb
from calib.refine import edge_score, refine_extrinsic
from calib.refine_points import SPAN_MAX_PX, SPAN_MAX_SAMPLES, SPAN_MIN_PX, spread_spans
from calib.refine_scene import prepare_frames
from calib.sim.rig import Rig, kitti_like
from calib.sim.sampler import SimSampler
from calib.types import CameraModel

VLP16_DEG = np.arange(-15.0, 15.1, 2.0)


def _sparse_scan(top_z: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
    """A 16-beam LiDAR (2 deg apart, -15..+15) at 1.73 m over flat ground, a box 10 m ahead (1.6 m wide,
    its top at z = top_z), a wall 30 m ahead: (xyz, ring)."""
    el, az = np.deg2rad(VLP16_DEG), np.deg2rad(np.arange(-50, 50, 0.2))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    ring = np.repeat(np.arange(len(el)), len(az))
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < 0, -1.73 / d[:, 2], np.inf)
        t_wall = np.where(d[:, 0] > 0, 30.0 / d[:, 0], np.inf)
        t_box = np.where(d[:, 0] > 0, 10.0 / d[:, 0], np.inf)
    hit_box = (np.abs(t_box * d[:, 1]) < 0.8) & (t_box * d[:, 2] < top_z) & (t_box < t_ground)
    t = np.where(hit_box, t_box, np.minimum(t_ground, t_wall))
    ok = np.isfinite(t) & (t < 90)
    return d[ok] * t[ok, None], ring[ok]


def test_the_ground_under_the_lowest_beam_is_no_contour_and_a_top_lies_within_its_span():
    xyz, ring = _sparse_scan()
    edges, kind, span = depth_edges(xyz, ring, return_kind=True, return_span=True)
    assert not np.any(edges[:, 2] < -1.5), edges[edges[:, 2] < -1.5][:5]  # the -15 deg beam's ground is no edge
    top = (kind == ACROSS_RINGS) & (np.abs(edges[:, 0] - 10.0) < 0.1) & (edges[:, 2] > 0)
    assert top.sum() >= 20  # the box's top, seen along the beam just below it
    r = np.linalg.norm(edges[top], axis=1)
    half_gap = np.degrees(np.linalg.norm(span[top], axis=1) / r)
    np.testing.assert_allclose(half_gap, 1.0, atol=0.02)  # half the 2 deg step, either way from the point
    low, high = (edges[top] - span[top])[:, 2], (edges[top] + span[top])[:, 2]
    assert np.all(np.minimum(low, high) < 0.45) and np.all(np.maximum(low, high) > 0.45)  # the top is on it
    assert np.all(np.abs(edges[top, 2] - 0.45) > 0.05)  # while the midpoint itself is off it


def test_a_wide_span_is_read_along_its_length_and_a_narrow_one_at_its_point():
    xyz, ring = _sparse_scan()
    edges, kind, span = depth_edges(xyz, ring, return_kind=True, return_span=True)
    camera = CameraModel(np.array([[720.0, 0, 621], [0, 720.0, 188], [0, 0, 1]]), np.zeros(5), 1242, 375, "none")
    T = T_CAM_LIDAR_FORWARD
    samples, of, size = spread_spans(T, edges, span, camera)
    wide = np.bincount(of, minlength=len(edges)) > 1
    assert wide[kind == ACROSS_RINGS].all() and not wide[kind != ACROSS_RINGS].any()  # 2 deg: ~25 px; 0.2 deg: 2.5
    assert np.all(size[np.isin(of, np.flatnonzero(wide))] == SPAN_MAX_SAMPLES)
    first = np.flatnonzero(np.r_[True, of[1:] != of[:-1]])  # each group's samples run from one end to the other
    last = np.r_[first[1:], len(of)] - 1
    w = wide[of[first]]
    np.testing.assert_allclose(samples[first[w]], (edges - span)[of[first[w]]])
    np.testing.assert_allclose(samples[last[w]], (edges + span)[of[last[w]]])
    np.testing.assert_array_equal(samples[first[~w]], edges[of[first[~w]]])
    # a budget thins the wide ones (every narrow one kept), and no budget at all leaves every point alone
    _, of_b, _ = spread_spans(T, edges, span, camera, budget=(~wide).sum() + 10 * SPAN_MAX_SAMPLES)
    assert np.unique(of_b[np.isin(of_b, np.flatnonzero(wide))]).size == 10
    assert np.isin(np.flatnonzero(~wide), of_b).all()
    assert spread_spans(T, edges, None, camera)[0] is edges
    assert SPAN_MIN_PX > 6  # a 64-beam LiDAR's 0.4 deg step (6 px at KITTI's width) stays at its midpoint
    # a longer lens makes the same 2 deg step ~56 px: beyond SPAN_MAX_PX, every contour is read at its midpoint
    tele = CameraModel(np.array([[1600.0, 0, 621], [0, 1600.0, 188], [0, 0, 1]]), np.zeros(5), 1242, 375, "none")
    assert 2 * np.deg2rad(1.0) * 1600 > SPAN_MAX_PX
    samples, of, size = spread_spans(T, edges, span, tele)
    assert (size == 1).all() and samples is edges


@pytest.fixture(scope="module")
def vlp16_drive():
    """6 views of 2 procedural streets through a KITTI-like rig (half resolution) with a VLP-16 on the roof."""
    r = kitti_like()
    rig = Rig("vlp16", r.T_vehicle_lidar, resize_camera(r.camera, 0.5, 0.5), r.T_vehicle_cam, "kitti_half_vlp16")
    s = SimSampler(11, views_per_scene=3, nthreads=2, fixed_rig=rig)
    frames = [(d["image"], d["camera"], d["xyz"], d["intensity"]) for d in (s.sample(i) for i in range(6))]
    return frames, rig.T_cam_lidar


def test_a_vlp16_refinement_started_at_the_truth_stays_where_midpoints_drift(vlp16_drive):
    """Read at their midpoints (up to 1 deg off the contour) the roof lines pulled the optimum 0.54 deg /
    12 cm off the truth, and held-out frames accepted it; read along their spans it stays."""
    frames, T_gt = vlp16_drive
    scene = prepare_frames(frames)
    res = refine_extrinsic(scene, T_gt)
    e = pose_errors(T_gt, perturb(T_gt, res.delta))
    assert e["rot_deg"] < 0.3 and e["trans_m"] < 0.03, e
    assert pose_errors(T_gt, res.T_cam_lidar)["rot_deg"] < 0.3
    midpoints = prepare_frames(frames)
    for f in midpoints:
        f.edge_span = None
    drifted = pose_errors(T_gt, perturb(T_gt, refine_extrinsic(midpoints, T_gt).delta))
    assert drifted["rot_deg"] > 2 * e["rot_deg"] and drifted["trans_m"] > 0.05, drifted
    # and the truth scores better than a pose 1 deg off, as it must for the refinement to stay
    assert edge_score(scene, T_gt) < edge_score(scene, perturb(T_gt, np.r_[np.deg2rad([1.0, 0, 0]), 0, 0, 0]))
