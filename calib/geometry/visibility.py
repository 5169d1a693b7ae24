"""Z-buffer visibility for projected LiDAR points.

A LiDAR sees around corners the camera cannot (they sit apart), so points behind a foreground surface
project onto it. A point is hidden when a point within ``radius_px`` in the image is clearly nearer.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _scatter_min(zbuf, u, v, depth, ok):  # pragma: no cover (compiled); np.minimum.at, ~20x faster
    for i in range(u.shape[0]):
        if ok[i] and depth[i] < zbuf[v[i], u[i]]:
            zbuf[v[i], u[i]] = depth[i]


def zbuffer_visible(
    uv: np.ndarray, depth: np.ndarray, width: int, height: int, radius_px: int = 2, rel_tol: float = 0.05
) -> np.ndarray:
    """Bool (N,): True where the point is not occluded by a nearer point nearby.

    uv: (N, 2) pixels; depth: (N,) metres. Points outside the image or with depth <= 0 are False.
    ``rel_tol`` is the relative depth margin (5 %: LiDAR noise plus the slant of a surface over a few px).
    """
    uv = np.asarray(uv, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(uv).all(axis=1) & (depth > 0)
        u = np.floor(uv[:, 0]).astype(np.int64, copy=False)
        v = np.floor(uv[:, 1]).astype(np.int64, copy=False)
    ok &= (u >= 0) & (v >= 0) & (u < width) & (v < height)
    visible = np.zeros(uv.shape[0], bool)
    if not np.any(ok):
        return visible
    zbuf = np.full((height, width), np.inf)
    _scatter_min(zbuf, u, v, depth, ok)
    # the nearest depth within radius_px: a grey erosion (as scipy's minimum_filter, ~5x faster)
    near = cv2.erode(zbuf, np.ones((2 * radius_px + 1,) * 2, np.uint8), borderType=cv2.BORDER_CONSTANT,
                     borderValue=np.inf)
    visible[ok] = depth[ok] <= near[v[ok], u[ok]] * (1.0 + rel_tol) + 0.1
    return visible
