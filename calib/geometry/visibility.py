"""Z-buffer visibility for projected LiDAR points.

A LiDAR sees around corners the camera cannot (they sit apart), so points behind a foreground surface
project onto it. A point is hidden when a point within ``radius_px`` in the image is clearly nearer.
"""

from __future__ import annotations

import numpy as np

from calib._jit import compiled

RADIUS_PX = 2  # the neighbourhood a nearer point hides a point from
REL_TOL = 0.05  # the relative depth margin (5 %: LiDAR noise plus the slant of a surface over a few px)


@compiled
def zbuffer_put(zbuf, u, v, d):  # pragma: no cover (compiled)
    """Enter one projected point into the z-buffer (H, W) of nearest depths; False where it falls outside
    the image, behind the camera or on a NaN pixel (then it enters nothing)."""
    height, width = zbuf.shape
    if not (np.isfinite(u) and np.isfinite(v) and d > 0):
        return False
    x, y = np.floor(u), np.floor(v)
    if not (x >= 0 and y >= 0 and x < width and y < height):
        return False
    xi, yi = int(x), int(y)
    if d < zbuf[yi, xi]:
        zbuf[yi, xi] = d
    return True


@compiled
def zbuffer_sees(zbuf, u, v, d, radius, rel_tol):  # pragma: no cover (compiled)
    """A point that zbuffer_put entered is visible: no depth within ``radius`` pixels is clearly nearer
    (the nearest depth in that window: a grey erosion of the z-buffer read at the point's pixel)."""
    height, width = zbuf.shape
    xi, yi = int(np.floor(u)), int(np.floor(v))
    near = np.inf
    for y in range(max(yi - radius, 0), min(yi + radius + 1, height)):
        for x in range(max(xi - radius, 0), min(xi + radius + 1, width)):
            if zbuf[y, x] < near:
                near = zbuf[y, x]
    return d <= near * (1.0 + rel_tol) + 0.1


@compiled
def _visible(u, v, depth, width, height, radius, rel_tol, n_query):  # pragma: no cover (compiled)
    n = u.shape[0]
    ok = np.zeros(n, np.bool_)
    zbuf = np.full((height, width), np.inf)
    for i in range(n):  # the nearest depth per pixel
        ok[i] = zbuffer_put(zbuf, u[i], v[i], depth[i])
    visible = np.zeros(n_query, np.bool_)
    for i in range(n_query):  # against the nearest depth within radius (pixels outside the image: none)
        if ok[i]:
            visible[i] = zbuffer_sees(zbuf, u[i], v[i], depth[i], radius, rel_tol)
    return visible


def zbuffer_visible(
    uv: np.ndarray, depth: np.ndarray, width: int, height: int, radius_px: int = RADIUS_PX, rel_tol: float = REL_TOL,
    query: int | None = None,
) -> np.ndarray:
    """Bool (N,): True where the point is not occluded by a nearer point nearby.

    uv: (N, 2) pixels; depth: (N,) metres. Points outside the image or with depth <= 0 are False.
    query: answer for the first ``query`` points only (bool (query,)); every point still fills the
    z-buffer. Refinement asks about its few thousand depth-edge points in front of a 200k-point scan.
    ``rel_tol`` is the relative depth margin (REL_TOL).
    The nearest depth within ``radius_px`` is a grey erosion of the z-buffer, read only at the points'
    pixels (compiled: ~3x faster than a full-image cv2.erode, the same answer).
    """
    uv = np.asarray(uv, dtype=np.float64)
    depth = np.ascontiguousarray(depth, dtype=np.float64).reshape(-1)
    n_query = len(depth) if query is None else min(max(int(query), 0), len(depth))
    return _visible(np.ascontiguousarray(uv[:, 0]), np.ascontiguousarray(uv[:, 1]), depth, int(width), int(height),
                    int(radius_px), float(rel_tol), n_query)
