"""Occluding contours of a spinning-LiDAR scan: scan lines (rings), the range image, depth edges, and the
steps of reflectivity along a ring (intensity edges).

The LiDAR half of the edge-alignment objective in calib/refine.py (kept here: it is geometry of one scan,
with no image or optimiser in it). A depth edge is the FOREGROUND side of a range jump that is a true
occlusion (the far return lies behind the continuation of the near surface), placed on the ray midway
between the two cells: that is where the camera sees the silhouette.
"""

from __future__ import annotations

import numpy as np

from calib._jit import compiled
from calib.geometry.point_kernels import row_norms

JUMP_MIN_M = 0.3  # a range jump smaller than this is surface relief or noise, not an occlusion
JUMP_REL = 0.1  # ... or smaller than 10 % of the near range (grazing surfaces step by r * dtheta / tan)
MIN_RANGE_M = 1.0  # returns nearer than this are the vehicle itself (not scene edges)
FILL_CELLS = 2  # an empty cell behind a near one is read from its ring this many columns either side


def scan_lines(xyz: np.ndarray) -> np.ndarray:
    """Ring id (N,) for each point of a spinning-LiDAR scan (-1: unassigned).

    Clouds stored ring by ring (KITTI .bin, Ouster, most organised clouds) show a backwards jump of the
    azimuth at each new ring; that split is used when it gives plausible rings (8-256 of them, each
    narrow in elevation). Otherwise rings are recovered by clustering elevation angles (peaks of a fine
    histogram), which works for sensors with well separated beams.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    n = len(xyz)
    if n < 10:
        return np.full(n, -1)
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    elev = np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1]))
    d = np.diff(az)
    step = np.median(np.abs(d))
    ring = np.r_[0, np.cumsum(d < -np.pi / 4)]
    nr = int(ring[-1]) + 1
    if 8 <= nr <= 256 and step < np.deg2rad(1.0):
        # storage-order rings are contiguous: elevation spread per ring from reduceat over the splits
        starts = np.r_[0, np.flatnonzero(np.diff(ring)) + 1]
        spread = np.maximum.reduceat(elev, starts) - np.minimum.reduceat(elev, starts)
        if np.median(spread) < np.deg2rad(2.0):
            return ring
    # elevation clustering: histogram at 0.05 deg, peaks separated by empty-ish valleys
    bins = np.arange(elev.min() - 1e-3, elev.max() + np.deg2rad(0.05), np.deg2rad(0.05))
    h, e = np.histogram(elev, bins=bins)
    hs = np.convolve(h, np.ones(3) / 3, mode="same")
    peaks = np.flatnonzero((hs > np.r_[hs[1:], 0]) & (hs >= np.r_[0, hs[:-1]]) & (hs > 0.2 * np.median(hs[hs > 0])))
    if len(peaks) < 2:
        return np.zeros(n, dtype=np.int64)
    centres = 0.5 * (e[peaks] + e[peaks + 1])  # ascending
    j = np.clip(np.searchsorted(centres, elev), 1, len(centres) - 1)
    return np.where(elev - centres[j - 1] < centres[j] - elev, j - 1, j)


def range_image(xyz: np.ndarray, ring: np.ndarray) -> tuple[np.ndarray, float]:
    """(H, W) int64 grid of point indices (-1: empty): rows = rings by elevation, columns = azimuth bins.

    The azimuth bin is the median azimuth step within rings, so each cell holds about one return; when
    two land in one cell the nearer is kept (it is the one the camera can see). Returns (grid, step rad).
    Each ring's bins are centred on its firings: a spinning LiDAR fires each laser at a fixed azimuth
    phase (its own offset; the simulated ones at multiples of the step), so the circular mean of
    azimuth / bin modulo one bin is where that ring's returns sit within a bin. Bins with a fixed phase
    put the simulated returns on their edges, where rounding left a sixth to a third of the cells empty
    and others holding two (docs/results.md, sessions 20 and 21).
    """
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    elev = np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1]))
    ok = ring >= 0
    ids = np.unique(ring[ok])
    if len(ids) == 0:
        return np.full((0, 0), -1, dtype=np.int64), 0.0
    ri = np.searchsorted(ids, ring[ok])
    med = np.bincount(ri, elev[ok], minlength=len(ids)) / np.maximum(np.bincount(ri, minlength=len(ids)), 1)
    row_of = np.full(int(ids.max()) + 1, -1)
    row_of[ids[np.argsort(-med)]] = np.arange(len(ids))  # row 0 = highest beam
    daz = _ring_azimuth_steps(np.asarray(ring, np.int64), az)  # (mean elevation above: rows only need the beams' order)
    step = float(np.median(daz)) if len(daz) else np.deg2rad(0.2)
    w = max(int(round(2 * np.pi / step)), 1)
    rows = row_of[ring[ok]]
    u, turn = _azimuth_bins(az[ok], w)  # turn: modulo one bin first: sin/cos of 2 pi u lose the last bits (real
    # scans' weak phase then lands some returns a cell over)
    phase = np.arctan2(np.bincount(ri, np.sin(turn), minlength=len(ids)),
                       np.bincount(ri, np.cos(turn), minlength=len(ids))) / (2 * np.pi)  # (-0.5, 0.5] bin
    r = row_norms(xyz[ok])
    pts = np.flatnonzero(ok)
    grid, tied = _nearest_per_cell(rows, u, phase[ri], r, pts, len(ids), w)
    if tied:  # two returns at one range in one cell (duplicated points): numpy's order decides, as it always did
        cols = np.floor(u - phase[ri] + 0.5).astype(np.int64) % w
        grid = np.full((len(ids), w), -1, dtype=np.int64)
        far_first = np.argsort(-r)  # later writes win: the nearest return of a cell is written last
        grid[rows[far_first], cols[far_first]] = pts[far_first]
    return grid, 2 * np.pi / w


# range_image's per-point passes, compiled (a lexsort of the scan and an argsort of its ranges were two
# thirds of its time); each gives what the numpy it replaced gave (tests/geometry/test_point_kernels.py).
@compiled
def _ring_azimuth_steps(ring, az):  # pragma: no cover (compiled)
    """The positive (> 1e-6 rad) azimuth steps between a ring's returns in azimuth order, every ring (-1
    too) in turn: the steps np.diff(az[np.lexsort((az, ring))]) gives within rings, in some order."""
    lo, hi = ring.min(), ring.max()
    start = np.zeros(hi - lo + 2, np.int64)
    for q in ring:
        start[q - lo + 1] += 1
    for k in range(1, start.shape[0]):
        start[k] += start[k - 1]
    fill = start.copy()
    grouped = np.empty(az.shape[0])
    for i in range(az.shape[0]):
        g = ring[i] - lo
        grouped[fill[g]] = az[i]
        fill[g] += 1
    steps = np.empty(az.shape[0])
    n = 0
    for g in range(start.shape[0] - 1):
        seg = np.sort(grouped[start[g]:start[g + 1]])
        for k in range(1, seg.shape[0]):
            d = seg[k] - seg[k - 1]
            if d > 1e-6:
                steps[n] = d
                n += 1
    return steps[:n]


@compiled
def _azimuth_bins(az, w):  # pragma: no cover (compiled)
    """u = (az + pi) / (2 pi) * w (azimuth in bins) and 2 pi (u - floor(u)), as numpy computes them."""
    u = np.empty_like(az)
    turn = np.empty_like(az)
    for i in range(az.shape[0]):
        u[i] = (az[i] + np.pi) / (2 * np.pi) * w
        turn[i] = 2 * np.pi * (u[i] - np.floor(u[i]))
    return u, turn


@compiled
def _nearest_per_cell(rows, u, phase, r, pts, height, w):  # pragma: no cover (compiled)
    """The grid of the nearest return per cell, column floor(u - phase + 0.5) mod w; and whether any cell
    had two nearest returns at exactly one range, or any range was NaN (the caller then lets numpy's sort
    order decide)."""
    grid = np.full((height, w), -1, np.int64)
    best = np.full((height, w), np.inf)
    tied = False
    for i in range(u.shape[0]):
        col = np.int64(np.floor(u[i] - phase[i] + 0.5)) % w
        row = rows[i]
        if r[i] < best[row, col]:
            best[row, col] = r[i]
            grid[row, col] = pts[i]
        elif r[i] == best[row, col] or r[i] != r[i]:  # (a NaN range: numpy's sort puts it last)
            tied = True
    return grid, tied


ALONG_RING, ACROSS_RINGS = 0, 1  # depth_edges' kinds: where the jump was found (see there)
INTENSITY_STEP = 2  # intensity_edges' kind: a reflectivity step on one surface (matched against any image edge)
STEP_MIN = 0.15  # an intensity step: at least this much of the scan's 99th-percentile intensity ...
STEP_RATIO = 1.6  # ... and the brighter side at least this many times the darker (paint on asphalt ~2x)
SAME_SURFACE_REL = 0.03  # both returns of a step on one surface: ranges within 3 % (and 0.15 m) of each other


def depth_edges(xyz: np.ndarray, ring: np.ndarray | None = None, return_near_index: bool = False,
                return_kind: bool = False, return_span: bool = False, grid: np.ndarray | None = None):
    """(E, 3) LiDAR-frame points on occluding contours, from range jumps in the range image (and, with
    ``return_near_index``, the (E,) index of each edge's foreground point, e.g. to look up its time; with
    ``return_kind``, the (E,) kind of each: ALONG_RING for a jump between neighbours on one ring, whose
    contour runs across the rings (up the side of a pole), ACROSS_RINGS for a jump between rings, whose
    contour runs along them (a roof line); refine matches each to image edges of its own orientation;
    with ``return_span``, the (E, 3) half-span of each: from the point to the background cell's ray at the
    foreground range, so the contour lies somewhere on point +- span; ``grid``: the scan's range_image,
    where already made).

    A jump between neighbouring cells (along a ring, and between adjacent rings) is an occlusion when
    r_far - r_near > max(JUMP_MIN_M, JUMP_REL * r_near) AND the far return lies behind the continuation of
    the near surface: on any plane the inverse range is linear in the ray direction, so the near cell and
    the one behind it predict where the near surface would be on the far ray. Ground seen by two rings or
    a wall at grazing incidence follows the prediction; a concave crease (ground meeting a wall) returns
    in front of it; neither is an occluding contour. Only the foreground side is kept (the background side
    sits beside the silhouette the camera sees, not on it), and the point is placed on the ray midway
    between the two cells at the foreground range: the true contour lies anywhere between the two rays,
    so the midpoint is unbiased where the last foreground ray alone sits half a step inside the object
    (for the ~0.4 deg ring spacing that is a systematic pitch bias, since object tops dominate). Where
    the step is wide (a VLP-16's 2 deg, a VLP-32C's outer beams: up to 9 deg) the midpoint is that far
    from the contour; refine then reads the whole span, where it is not so long that texture anywhere
    along it would do (calib/refine_points.py, spread_spans).
    A near cell in the lowest ring with a farther one above it has no cell behind it to test the plane
    with, and that is what the ground does under a sparse LiDAR's lowest beam (a VLP-16's -15 deg, the
    next beam 2 deg up and 15 % farther): taken as occluding, it made ~750 false contours per frame
    there, so none is kept. (The top ring's case, a farther cell below it, is never the ground: kept.)
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if ring is None:
        ring = scan_lines(xyz)
    parts = (np.zeros((0, 3)),) + (np.zeros(0, np.int64),) * (return_near_index + return_kind) \
        + (np.zeros((0, 3)),) * return_span
    empty = parts if len(parts) > 1 else parts[0]
    if len(xyz) < 3:
        return empty
    if grid is None:
        grid, _ = range_image(xyz, ring)
    if grid.size == 0:
        return empty
    rng = row_norms(xyz)
    R = np.where(grid >= 0, rng[np.maximum(grid, 0)], np.nan)
    unit = xyz / np.maximum(rng, 1e-9)[:, None]
    # The cell behind the near one only predicts where the near surface continues; an empty one (a
    # dropped return, or two returns sharing a cell) is read from its ring's neighbours (FILL_CELLS either
    # side). Taken as "unknown, so occluding", it flagged the ground wherever a ring had a gap.
    grid_pred = _fill_along_rings(grid)
    out, near_idx, kinds, spans = [], [], [], []
    for axis in (1, 0):  # along rings, then across rings
        Rp = np.moveaxis(R, axis, 0)
        G = np.moveaxis(grid, axis, 0)
        Gb = np.moveaxis(grid_pred, axis, 0)
        wrap = axis == 1  # azimuth wraps around; elevation does not
        for sgn in (1, -1):  # the near cell is before / after the far one
            near = Rp[:-1] if sgn == 1 else Rp[1:]
            far = Rp[1:] if sgn == 1 else Rp[:-1]
            # the cell behind the near one (continuing away from the far cell), as a point index (-1: none)
            behind = np.full(near.shape, -1, dtype=np.int64)
            if sgn == 1:
                behind[1:] = Gb[:-2]
                if wrap:
                    behind[0] = Gb[-1]
            else:
                behind[:-1] = Gb[2:]
                if wrap:
                    behind[-1] = Gb[0]
            with np.errstate(invalid="ignore"):
                jump = (far - near) > np.maximum(JUMP_MIN_M, JUMP_REL * near)
            gi_near = G[:-1] if sgn == 1 else G[1:]
            gi_far = G[1:] if sgn == 1 else G[:-1]
            i, j = np.nonzero(jump)
            a, b, c = gi_near[i, j], gi_far[i, j], behind[i, j]
            keep = _occluding(xyz, rng, a, b, c, axis)
            if not wrap and sgn == -1:  # the near cell in the lowest ring, a farther one above it (see above)
                keep &= i != near.shape[0] - 1
            a, b = a[keep], b[keep]
            mid = unit[a] + unit[b]
            mid /= np.linalg.norm(mid, axis=1, keepdims=True)
            out.append(mid * rng[a][:, None])
            spans.append((unit[b] - mid) * rng[a][:, None])
            near_idx.append(a)
            kinds.append(np.full(len(a), ALONG_RING if axis == 1 else ACROSS_RINGS, np.int64))
    if not out:
        return empty
    got = (np.concatenate(out),) + ((np.concatenate(near_idx).astype(np.int64),) if return_near_index else ()) \
        + ((np.concatenate(kinds),) if return_kind else ()) + ((np.concatenate(spans),) if return_span else ())
    return got if len(got) > 1 else got[0]


def intensity_edges(xyz: np.ndarray, intensity: np.ndarray, ring: np.ndarray | None = None,
                    return_near_index: bool = False, grid: np.ndarray | None = None):
    """(E, 3) LiDAR-frame points where the reflectivity steps along a ring on one surface: lane paint on
    asphalt, a sign's sheeting, a window in a car's door (and, with ``return_near_index``, the (E,) index
    of one of each pair's returns, e.g. to look up its time). Placed midway between the two returns.

    Depth edges (depth_edges) pin a pose only where something stands in front of something else; a camera
    that looks mostly at the road (a side or rear camera) sees few of them, and those mostly at one depth,
    so a tilt traded for a move up or down fits them as well. Paint on the road lies at every depth.

    A step lies between two neighbouring cells of a ring, with two cells on either side of it on one surface
    (ranges within SAME_SURFACE_REL), every cell of the bright side brighter than every cell of the dark
    side by STEP_MIN of the scan's 99th-percentile intensity and by the ratio STEP_RATIO (a single return's
    intensity is noisy: on asphalt it varies by tens of per cent from one return to the next, and a
    one-cell test flagged the whole road), and it is the largest step of the three around it (a return
    straddling the boundary makes a ramp of two: one edge, not two). Steps between rings are not looked
    for: on the ground rings lie metres apart.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    inten = np.asarray(intensity, dtype=np.float64).reshape(-1)
    empty = (np.zeros((0, 3)), np.zeros(0, np.int64)) if return_near_index else np.zeros((0, 3))
    if len(xyz) < 3 or len(inten) != len(xyz):
        return empty
    if grid is None:
        grid, _ = range_image(xyz, scan_lines(xyz) if ring is None else ring)
    if grid.size == 0:
        return empty
    scale = float(np.percentile(inten[np.isfinite(inten)], 99)) if np.isfinite(inten).any() else 0.0
    if not scale > 0:
        return empty
    i, j = np.nonzero(_step_peaks(grid, row_norms(xyz), inten, scale))
    pa, pb = grid[i, j], grid[i, (j + 1) % grid.shape[1]]
    points = 0.5 * (xyz[pa] + xyz[pb])
    return (points, pa.astype(np.int64)) if return_near_index else points


@compiled
def _step_peaks(grid, rng, inten, scale):  # pragma: no cover (compiled)
    """(H, W) bool: the cells after which intensity_edges finds a step (a loop per cell over its four
    neighbours along the ring, azimuth wrapping, in the float64 steps the numpy version took over stacked
    rolled copies of the grid: the same cells, tests/geometry/test_point_kernels.py)."""
    height, width = grid.shape
    step = np.zeros((height, width))
    r, v = np.empty(4), np.empty(4)
    for a in range(height):
        for b in range(width):
            valid = True
            for k in range(4):  # cells b-1, b, b+1, b+2: two before the step (between b and b+1), two after
                g = grid[a, (b + k - 1) % width]
                if g < 0 or np.isnan(rng[g]) or np.isnan(inten[g]):
                    valid = False
                    break
                r[k], v[k] = rng[g], inten[g]
            if not valid:
                continue
            r_min, r_max = min(min(r[0], r[1]), min(r[2], r[3])), max(max(r[0], r[1]), max(r[2], r[3]))
            if not r_max - r_min <= max(0.15, SAME_SURFACE_REL * r_min):  # one surface
                continue
            if (v[2] + v[3]) / 2 > (v[0] + v[1]) / 2:  # the far side is the bright one
                lo, hi = max(v[0], v[1]), min(v[2], v[3])  # the dark side's brightest, the bright side's darkest
            else:
                lo, hi = max(v[2], v[3]), min(v[0], v[1])
            if hi - lo >= STEP_MIN * scale and hi >= STEP_RATIO * lo:
                step[a, b] = (hi - lo) / scale
    peak = np.zeros((height, width), np.bool_)
    for a in range(height):
        for b in range(width):
            s = step[a, b]
            peak[a, b] = s > 0 and s >= step[a, (b - 1) % width] and s > step[a, (b + 1) % width]
    return peak


def scan_edges(xyz: np.ndarray, ring: np.ndarray | None, intensity: np.ndarray | None = None, steps: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(edges (E, 3), the index of each one's (foreground) return (E,), kinds (E,), half-spans (E, 3)): the
    scan's depth edges and, with ``steps`` and an intensity, its intensity steps after them (kind
    INTENSITY_STEP, span zero: the step lies between two neighbouring returns), both from one range image."""
    xyz = np.asarray(xyz, dtype=np.float64)
    ring = scan_lines(xyz) if ring is None else np.asarray(ring).reshape(-1)
    grid = range_image(xyz, ring)[0] if len(xyz) >= 3 else None
    edges, idx, kinds, spans = depth_edges(xyz, ring, return_near_index=True, return_kind=True, return_span=True,
                                           grid=grid)
    if not steps or intensity is None or grid is None:
        return edges, idx, kinds, spans
    found, at = intensity_edges(xyz, intensity, ring, return_near_index=True, grid=grid)
    return (np.concatenate([edges, found]), np.concatenate([idx, at]),
            np.concatenate([kinds, np.full(len(found), INTENSITY_STEP, np.int64)]),
            np.concatenate([spans, np.zeros((len(found), 3))]))


def _fill_along_rings(grid: np.ndarray) -> np.ndarray:
    """(rings, columns) point indices with empty (-1) cells taken from the nearest filled cell of their
    ring, at most FILL_CELLS columns away (azimuth wraps)."""
    out = grid.copy()
    for shift in range(1, FILL_CELLS + 1):
        for step in (shift, -shift):
            gap = out < 0
            if not gap.any():
                return out
            out[gap] = np.roll(grid, step, axis=1)[gap]
    return out


def _occluding(xyz: np.ndarray, rng: np.ndarray, near: np.ndarray, far: np.ndarray, behind: np.ndarray,
               axis: int) -> np.ndarray:
    """Bool per range jump (point indices near, far, behind; behind -1 where unknown): the far return lies
    clearly behind the near surface's planar continuation.

    In a plane through the sensor 1/r is linear in (cos a, sin a) of the ray angle a (azimuth along rings,
    axis 1; elevation across them, axis 0), so the near and behind returns predict 1/r on the far ray; on
    evenly spaced rays that is 2/near - 1/behind, but beams are not evenly spaced (HDL-64 blocks, VLP-32C)
    and there that shortcut flags ground. Sines of angle differences come from the coordinates (no trig).
    In front of the continuation (or level with it) is a crease or the same surface at grazing incidence.
    """
    known = behind >= 0
    b = np.where(known, behind, near)

    def cos_sin(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rho = np.hypot(xyz[k, 0], xyz[k, 1])
        if axis == 1:
            return xyz[k, 0] / np.maximum(rho, 1e-12), xyz[k, 1] / np.maximum(rho, 1e-12)
        return rho / np.maximum(rng[k], 1e-12), xyz[k, 2] / np.maximum(rng[k], 1e-12)

    (cn, sn), (cf, sf), (cb, sb) = cos_sin(near), cos_sin(far), cos_sin(b)
    sin_fb, sin_fn, span = sf * cb - cf * sb, sf * cn - cf * sn, sn * cb - cn * sb
    with np.errstate(invalid="ignore", divide="ignore"):
        span = np.where(np.abs(span) > 1e-6, span, np.nan)
        pred = (sin_fb / rng[near] - sin_fn / rng[b]) / span
        behind_it = 1.0 / rng[far] < pred - JUMP_REL / rng[near]
    return ~known | behind_it


__all__ = ["ACROSS_RINGS", "ALONG_RING", "INTENSITY_STEP", "depth_edges", "intensity_edges", "range_image",
           "scan_edges", "scan_lines"]
