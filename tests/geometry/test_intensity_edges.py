"""Intensity steps of a LiDAR scan (calib.geometry.lidar_edges.intensity_edges, scan_edges) and how refinement
takes them (calib.refine_points)."""

from __future__ import annotations

import numpy as np

from calib.geometry.lidar_edges import INTENSITY_STEP, depth_edges, intensity_edges, scan_edges, scan_lines
from calib.refine_points import STEP_SHARE, _share_steps, edge_channels
from calib.sim.rig import kitti_like

HEIGHT_M = 1.7
PAINT_Y_M, PAINT_HALF_WIDTH_M = 1.8, 0.075  # two lane lines either side of the sensor, 15 cm wide


def _road_scan(noise: float, seed: int = 0, lines: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """32 beams at 0.2 deg steps over the road ahead: asphalt (0.3) with two lane lines of paint (0.8) along
    the direction of travel, each return's intensity off by ``noise`` (relative, log-normal), and a 0.4 m pole
    10 m ahead (intensity 0.8, range jumps at its sides). (xyz, intensity, ring)."""
    el = np.deg2rad(np.linspace(-24, -2, 32))
    az = np.deg2rad(np.arange(-60, 60, 0.2))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    t = -HEIGHT_M / d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_pole = np.where(d[:, 0] > 0, 10.0 / d[:, 0], np.inf)
    pole = (np.abs(t_pole * d[:, 1]) < 0.2) & (t_pole < t)
    t = np.where(pole, t_pole, t)
    xyz = d * t[:, None]
    paint = (np.abs(np.abs(xyz[:, 1]) - PAINT_Y_M) < PAINT_HALF_WIDTH_M) & lines
    inten = np.where(paint | pole, 0.8, 0.3) * np.exp(noise * np.random.default_rng(seed).standard_normal(len(t)))
    ring = np.repeat(np.arange(len(el)), len(az))
    keep = t < 60
    return xyz[keep], inten[keep], ring[keep]


def test_intensity_steps_lie_on_the_borders_of_the_paint():
    xyz, inten, ring = _road_scan(noise=0.05)
    steps = intensity_edges(xyz, inten, ring)
    on_ground = np.abs(steps[:, 2] + HEIGHT_M) < 0.01
    border = np.abs(np.abs(np.abs(steps[:, 1]) - PAINT_Y_M) - PAINT_HALF_WIDTH_M)
    # every ring crosses both lines ahead of the sensor: their four borders on most rings
    assert np.sum(on_ground & (border < 0.05)) >= 3 * 32
    assert np.all(on_ground & (border < 0.05)), steps[~(on_ground & (border < 0.05))][:5]  # none elsewhere


def test_no_step_at_a_depth_edge_or_a_single_bright_return():
    xyz, inten, ring = _road_scan(noise=0.0)
    pole = np.abs(xyz[:, 0] - 10.0) < 0.01
    assert not np.any(np.abs(intensity_edges(xyz, inten, ring)[:, 0] - 10.0) < 0.3)  # the pole: another surface
    flat = np.full(len(xyz), 0.3)
    flat[np.flatnonzero(~pole)[::89]] = 0.9  # lone bright returns, none beside another
    assert len(intensity_edges(xyz, flat, ring)) == 0


def test_noisy_asphalt_makes_few_steps():
    """A return's intensity on asphalt varies by tens of per cent: two returns on either side must agree."""
    xyz, inten, ring = _road_scan(noise=0.2, lines=False)
    # 33 of 19200 returns here; a test of one return on either side flagged 1851 (before non-maximum suppression)
    assert len(intensity_edges(xyz, inten, ring)) <= len(xyz) / 400
    xyz, inten, ring = _road_scan(noise=0.2)
    steps = intensity_edges(xyz, inten, ring)
    cell = np.deg2rad(0.2) * np.linalg.norm(steps, axis=1)  # the azimuth step on the road there
    border = np.abs(np.abs(np.abs(steps[:, 1]) - PAINT_Y_M) - PAINT_HALF_WIDTH_M) < np.maximum(0.05, 1.5 * cell)
    assert border.sum() >= 3 * 32 and (~border).sum() <= len(xyz) / 400


def test_scan_edges_append_the_steps_to_the_depth_edges():
    xyz, inten, ring = _road_scan(noise=0.05)
    edges, idx, kinds, spans = scan_edges(xyz, ring, inten)
    alone = depth_edges(xyz, ring)
    steps = kinds == INTENSITY_STEP
    np.testing.assert_array_equal(edges[~steps], alone)
    np.testing.assert_array_equal(edges[steps], intensity_edges(xyz, inten, ring))
    assert np.all(spans[steps] == 0) and np.all((idx >= 0) & (idx < len(xyz)))
    assert np.all(np.linalg.norm(xyz[idx[steps]] - edges[steps], axis=1) < 0.1)  # one of the pair's returns
    without = scan_edges(xyz, ring, inten, steps=False)[0]
    np.testing.assert_array_equal(without, alone)
    np.testing.assert_array_equal(scan_edges(xyz, None, None)[0], depth_edges(xyz, scan_lines(xyz)))


def test_steps_are_matched_to_any_image_edge_and_take_at_most_their_share():
    rig = kitti_like()
    pts = np.array([[0.0, 2.0, -1.0], [0.0, -2.0, -1.0]]) + [10.0, 0.0, 0.0]
    kinds = np.array([0, INTENSITY_STEP])
    ch = edge_channels(rig.T_cam_lidar, pts, kinds, rig.camera)
    assert ch[0] >= 0 and ch[1] == -1
    rng = np.random.default_rng(0)
    contours, steps = np.arange(0, 1000), np.arange(1000, 3000)
    kept = _share_steps(contours, steps, rng, 1500)
    assert len(kept) == 1500 and np.all(np.diff(kept) > 0)
    assert np.sum(kept >= 1000) == int(STEP_SHARE * 1500)
    few = _share_steps(contours[:100], steps, rng, 1500)  # the steps' share does not grow where contours are few
    assert np.sum(few >= 1000) == int(STEP_SHARE * 1500) and np.sum(few < 1000) == 100
