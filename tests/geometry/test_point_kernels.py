"""Stage 2's compiled passes give the numpy expressions they replaced, bit for bit (so a run's answer does
not change with them): calib.geometry.point_kernels, range_image's kernels, farthest point sampling."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from calib.geometry.lidar_edges import range_image, scan_lines
from calib.geometry.point_kernels import first_per_key, row_norms, stable_ranks
from calib.model.encoders import farthest_point_sample


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_row_norms_are_numpys(dtype):
    rng = np.random.default_rng(0)
    x = (rng.normal(size=(20000, 3)) * 30).astype(dtype)
    for a in (x, x[::3], x[:, :2], np.zeros((0, 3), dtype)):
        got, want = row_norms(a), np.linalg.norm(a, axis=1)
        assert got.dtype == want.dtype and np.array_equal(got, want)


def test_first_per_key_is_uniques_first_index():
    rng = np.random.default_rng(1)
    for trial in range(40):
        keys = rng.integers(0, int(rng.integers(1, 5000)), int(rng.integers(1, 3000)))
        assert np.array_equal(first_per_key(keys), np.unique(keys, return_index=True)[1]), trial
    huge = np.array([2**61, 5, 2**61, 5, 7])  # packing would overflow: np.unique's answer all the same
    assert np.array_equal(first_per_key(huge), np.unique(huge, return_index=True)[1])


def test_stable_ranks_are_the_stable_argsorts_inverse():
    rng = np.random.default_rng(2)
    for trial in range(80):
        n = int(rng.integers(1, 3000))
        kind = trial % 4
        if kind == 0:  # float32 values with no ties
            x = rng.normal(size=n).astype(np.float32).astype(np.float64)
        elif kind == 1:  # quantised, negative, with -0.0 and 0.0 (equal, so tied)
            x = rng.integers(-5, 5, n).astype(np.float64)
            x[rng.random(n) < 0.1] = -0.0
        elif kind == 2:  # float64 that float32 does not hold: numpy's own argsort
            x = rng.normal(size=n)
        else:  # subnormal float32
            x = (rng.normal(size=n) * 1e-40).astype(np.float32).astype(np.float64)
        want = np.empty(n, np.int64)
        want[np.argsort(x, kind="stable")] = np.arange(n)
        assert np.array_equal(stable_ranks(x), want), trial


def _numpy_range_image(xyz, ring):
    """range_image as it was written in numpy before its passes were compiled (session 23)."""
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    elev = np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1]))
    ok = ring >= 0
    ids = np.unique(ring[ok])
    ri = np.searchsorted(ids, ring[ok])
    med = np.bincount(ri, elev[ok], minlength=len(ids)) / np.maximum(np.bincount(ri, minlength=len(ids)), 1)
    row_of = np.full(int(ids.max()) + 1, -1)
    row_of[ids[np.argsort(-med)]] = np.arange(len(ids))
    order = np.lexsort((az, ring))
    same = np.diff(ring[order]) == 0
    daz = np.diff(az[order])[same]
    daz = daz[daz > 1e-6]
    step = float(np.median(daz)) if len(daz) else np.deg2rad(0.2)
    w = max(int(round(2 * np.pi / step)), 1)
    rows = row_of[ring[ok]]
    u = (az[ok] + np.pi) / (2 * np.pi) * w
    turn = 2 * np.pi * (u - np.floor(u))
    phase = np.arctan2(np.bincount(ri, np.sin(turn), minlength=len(ids)),
                       np.bincount(ri, np.cos(turn), minlength=len(ids))) / (2 * np.pi)
    cols = np.floor(u - phase[ri] + 0.5).astype(np.int64) % w
    r = np.linalg.norm(xyz[ok], axis=1)
    grid = np.full((len(ids), w), -1, dtype=np.int64)
    pts = np.flatnonzero(ok)
    far_first = np.argsort(-r)
    grid[rows[far_first], cols[far_first]] = pts[far_first]
    return grid, 2 * np.pi / w


def _spinning_scan(rng, beams=32, columns=900):
    elev = np.deg2rad(np.linspace(-25, 15, beams))[:, None]
    az = np.linspace(-np.pi, np.pi, columns, endpoint=False)[None, :] + rng.normal(0, 1e-4, (beams, columns))
    r = 5 + 40 * rng.random((beams, columns))
    r[:, 100:140] = 3.0  # a near wall: range jumps
    xyz = np.stack([r * np.cos(elev) * np.cos(az), r * np.cos(elev) * np.sin(az), r * np.sin(elev)], -1)
    return xyz.reshape(-1, 3)


def test_range_image_is_the_numpy_one():
    rng = np.random.default_rng(3)
    xyz = _spinning_scan(rng)
    ring = scan_lines(xyz).astype(np.int16)
    cases = [(xyz, ring)]
    unassigned = ring.copy()
    unassigned[::7] = -1
    cases.append((xyz, unassigned))
    cases.append((np.concatenate([xyz, xyz[:3000]]), np.concatenate([ring, ring[:3000]])))  # ties: numpy decides
    cases.append((xyz[:40], ring[:40]))
    for k, (points, rings) in enumerate(cases):
        got, want = range_image(points, rings), _numpy_range_image(points, rings)
        assert got[1] == want[1] and np.array_equal(got[0], want[0]), k


def _numpy_farthest_point_sample(p, m, start):
    x, y, z = (np.ascontiguousarray(p[:, k]) for k in range(3))
    n = len(x)
    idx, dist = np.empty(m, np.int64), np.full(n, np.inf, np.float32)
    cur = start
    for i in range(m):
        idx[i] = cur
        d2 = (x - x[cur]) * (x - x[cur])
        d2 += (y - y[cur]) * (y - y[cur])
        d2 += (z - z[cur]) * (z - z[cur])
        np.minimum(dist, d2, out=dist)
        cur = int(np.argmax(dist))
    return idx


def test_farthest_point_sample_is_the_numpy_one():
    rng = np.random.default_rng(4)
    for trial in range(20):
        n = int(rng.integers(1, 3000))
        p = (rng.normal(size=(n, 3)) * 20).astype(np.float32)
        if trial % 3 == 0:
            p = np.round(p)  # equal distances: the first farthest, as np.argmax
        m, start = min(int(rng.integers(1, 600)), n), int(rng.integers(0, n))
        got = farthest_point_sample(torch.from_numpy(p), m, start).numpy()
        assert np.array_equal(got, _numpy_farthest_point_sample(p, m, start)), trial


def _numpy_step_peaks(grid, xyz, inten, scale):
    """intensity_edges' step cells as they were computed in numpy before (session 23)."""
    from calib.geometry.lidar_edges import SAME_SURFACE_REL, STEP_MIN, STEP_RATIO

    filled = grid >= 0
    at = np.maximum(grid, 0)
    R = np.where(filled, np.linalg.norm(xyz, axis=1)[at], np.nan)
    V = np.where(filled, inten[at], np.nan)
    r = np.stack([np.roll(R, -k, axis=1) for k in (-1, 0, 1, 2)])
    v = np.stack([np.roll(V, -k, axis=1) for k in (-1, 0, 1, 2)])
    with np.errstate(invalid="ignore"):
        valid = ~np.isnan(r).any(axis=0) & ~np.isnan(v).any(axis=0)
        one_surface = r.max(axis=0) - r.min(axis=0) <= np.maximum(0.15, SAME_SURFACE_REL * r.min(axis=0))
        up = v[2:].mean(axis=0) > v[:2].mean(axis=0)
        lo = np.where(up, v[:2].max(axis=0), v[2:].max(axis=0))
        hi = np.where(up, v[2:].min(axis=0), v[:2].min(axis=0))
        step = np.where(valid & one_surface & (hi - lo >= STEP_MIN * scale) & (hi >= STEP_RATIO * lo),
                        (hi - lo) / scale, 0.0)
    return (step > 0) & (step >= np.roll(step, 1, axis=1)) & (step > np.roll(step, -1, axis=1))


def test_intensity_steps_are_the_numpy_ones():
    from calib.geometry.lidar_edges import _step_peaks
    from calib.geometry.point_kernels import row_norms

    rng = np.random.default_rng(5)
    xyz = _spinning_scan(rng)
    xyz[::50] = xyz[::50] * 1.02  # some cells off their surface
    ring = scan_lines(xyz).astype(np.int16)
    grid, _ = range_image(xyz, ring)
    for trial in range(6):
        inten = rng.choice([0.05, 0.1, 0.3, 0.6], len(xyz)) * rng.uniform(0.8, 1.2, len(xyz))
        if trial % 2:
            inten = np.repeat(rng.choice([0.05, 0.5], len(xyz) // 4 + 1), 4)[:len(xyz)]  # paint-like runs
        if trial == 5:
            inten[::97] = np.nan
        scale = float(np.nanpercentile(inten, 99))
        assert np.array_equal(_step_peaks(grid, row_norms(xyz), inten, scale),
                              _numpy_step_peaks(grid, xyz, inten, scale)), trial
        assert _numpy_step_peaks(grid, xyz, inten, scale).sum() > 0 or trial == 5


def _numpy_deskew(xyz, time_s, twist, t_ref_s):
    """ego_motion.deskew as it was written in numpy before its elementwise pass was compiled (session 23)."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    dt = np.asarray(time_s, dtype=np.float64).reshape(-1) - float(t_ref_s)
    speed = float(np.linalg.norm(twist[:3]))
    k = twist[:3] / speed if speed > 0 else np.zeros(3)
    angle = dt * speed
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    rotated = xyz * c + (xyz @ K.T) * s + np.outer(xyz @ k, k) * (1 - c)
    return rotated + dt[:, None] * twist[3:] + 0.5 * (dt * dt)[:, None] * np.cross(twist[:3], twist[3:])


def test_deskew_is_the_numpy_one():
    from calib.geometry.ego_motion import deskew

    rng = np.random.default_rng(6)
    for trial in range(12):
        n = int(rng.integers(1, 30000))
        xyz = (rng.normal(size=(n, 3)) * 30).astype(np.float32 if trial % 2 else np.float64)
        time_s = rng.uniform(-0.1, 0.1, n).astype(np.float32)
        twist = rng.normal(size=6) * [0.3, 0.3, 0.3, 8, 8, 1]
        if trial == 4:
            twist[:3] = 0  # no rotation: k is zero
        got, want = deskew(xyz, time_s, twist, 0.03), _numpy_deskew(xyz, time_s, twist, 0.03)
        assert got.dtype == want.dtype and np.array_equal(got, want), trial
