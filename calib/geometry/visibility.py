"""Z-buffer visibility for projected LiDAR points.

A LiDAR sees around corners the camera cannot (they sit apart), so points behind a foreground surface
project onto it. A point is hidden when a point within ``radius_px`` in the image is clearly nearer.
"""

from __future__ import annotations

import numpy as np

from calib._jit import compiled


@compiled
def _visible(u, v, depth, width, height, radius, rel_tol, n_query):  # pragma: no cover (compiled)
    n = u.shape[0]
    ok = np.zeros(n, np.bool_)
    zbuf = np.full((height, width), np.inf)
    for i in range(n):  # the nearest depth per pixel
        d = depth[i]
        if np.isfinite(u[i]) and np.isfinite(v[i]) and d > 0:
            x, y = np.floor(u[i]), np.floor(v[i])
            if x >= 0 and y >= 0 and x < width and y < height:
                ok[i] = True
                xi, yi = int(x), int(y)
                if d < zbuf[yi, xi]:
                    zbuf[yi, xi] = d
    visible = np.zeros(n_query, np.bool_)
    for i in range(n_query):  # against the nearest depth within radius (pixels outside the image: none)
        if not ok[i]:
            continue
        xi, yi = int(np.floor(u[i])), int(np.floor(v[i]))
        near = np.inf
        for y in range(max(yi - radius, 0), min(yi + radius + 1, height)):
            for x in range(max(xi - radius, 0), min(xi + radius + 1, width)):
                if zbuf[y, x] < near:
                    near = zbuf[y, x]
        visible[i] = depth[i] <= near * (1.0 + rel_tol) + 0.1
    return visible


def zbuffer_visible(
    uv: np.ndarray, depth: np.ndarray, width: int, height: int, radius_px: int = 2, rel_tol: float = 0.05,
    query: int | None = None,
) -> np.ndarray:
    """Bool (N,): True where the point is not occluded by a nearer point nearby.

    uv: (N, 2) pixels; depth: (N,) metres. Points outside the image or with depth <= 0 are False.
    query: answer for the first ``query`` points only (bool (query,)); every point still fills the
    z-buffer. Refinement asks about its few thousand depth-edge points in front of a 200k-point scan.
    ``rel_tol`` is the relative depth margin (5 %: LiDAR noise plus the slant of a surface over a few px).
    The nearest depth within ``radius_px`` is a grey erosion of the z-buffer, read only at the points'
    pixels (compiled: ~3x faster than a full-image cv2.erode, the same answer).
    """
    uv = np.asarray(uv, dtype=np.float64)
    depth = np.ascontiguousarray(depth, dtype=np.float64).reshape(-1)
    n_query = len(depth) if query is None else min(max(int(query), 0), len(depth))
    return _visible(np.ascontiguousarray(uv[:, 0]), np.ascontiguousarray(uv[:, 1]), depth, int(width), int(height),
                    int(radius_px), float(rel_tol), n_query)
