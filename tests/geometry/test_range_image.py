"""The range image of a spinning LiDAR's scan (calib.geometry.lidar_edges.range_image): one cell per firing."""

from __future__ import annotations

import numpy as np
import pytest

from calib.geometry.lidar_edges import depth_edges, range_image

FIRINGS = 1800  # per turn and laser: 0.2 deg apart
RADIUS_M = 10.0


def _turn(phase_bins: np.ndarray, jitter_bins: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One turn of len(phase_bins) lasers on a cylinder around the sensor, laser r firing at azimuths
    -pi + (k + phase_bins[r]) * step (k = 0 .. FIRINGS - 1), each off by up to ``jitter_bins``. (xyz, ring)."""
    rng = np.random.default_rng(seed)
    step = 2 * np.pi / FIRINGS
    el = np.deg2rad(np.linspace(-15, 15, len(phase_bins)))
    k = np.arange(FIRINGS)
    az = -np.pi + (k[None, :] + phase_bins[:, None] + rng.uniform(-jitter_bins, jitter_bins, (len(el), FIRINGS))) * step
    E = np.repeat(el[:, None], FIRINGS, axis=1)
    xyz = RADIUS_M * np.stack([np.cos(az), np.sin(az), np.tan(E)], -1).reshape(-1, 3)
    return xyz, np.repeat(np.arange(len(el)), FIRINGS)


@pytest.mark.parametrize("phases", ["on_bin_edges", "per_laser"])
def test_every_firing_has_a_cell_of_its_own(phases):
    """Firings on the bins' edges (the simulated LiDARs: azimuths multiples of the step) and lasers each at their
    own azimuth offset (a real spinning LiDAR) both fill the image: the bins are centred on each ring's firings.
    With bins from -pi, rounding put a firing on an edge into either neighbour and left holes."""
    n = 16
    phase = np.zeros(n) if phases == "on_bin_edges" else np.random.default_rng(1).uniform(0, 1, n)
    xyz, ring = _turn(phase, jitter_bins=0.05)
    grid, step = range_image(xyz, ring)
    assert grid.shape == (n, FIRINGS) and step == pytest.approx(2 * np.pi / FIRINGS)
    assert np.mean(grid >= 0) > 0.999, np.mean(grid >= 0)
    filled = grid[grid >= 0]
    assert len(np.unique(filled)) == len(filled)  # no return in two cells
    # neighbouring cells along a ring hold neighbouring firings
    k = grid - np.arange(n)[:, None] * FIRINGS
    assert np.all(np.diff(k, axis=1) % FIRINGS == 1)


def test_a_pole_is_found_on_every_ring_whatever_the_phase():
    """A pole 5 m out in front of the cylinder: its two sides are range jumps between neighbouring cells, so
    each ring gives an edge on either side when no cell beside the pole is empty."""
    n = 16
    xyz, ring = _turn(np.zeros(n), jitter_bins=0.05)
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    pole = np.abs(az - 0.3) < np.deg2rad(2.0)  # 4 deg wide seen from the sensor
    xyz[pole] *= 0.5
    edges = depth_edges(xyz, ring)
    near = np.abs(np.linalg.norm(edges[:, :2], axis=1) - RADIUS_M * 0.5) < 0.2
    assert near.sum() >= 2 * n, near.sum()
