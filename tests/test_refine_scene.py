"""edge_cost_maps' compiled per-pixel steps give the numpy expressions they replaced, bit for bit."""

from __future__ import annotations

import cv2
import numpy as np

from calib.refine_scene import (
    CANNY_PERCENTILE,
    EDGE_BLUR_PX,
    MAP_LEVELS,
    ORIENTATION_SLACK_DEG,
    REF_WIDTH,
    SCALES,
    TEXTURE_WINDOW,
    _percentile_of_magnitude,
    edge_cost_maps,
)


def _numpy_edge_cost_maps(img):
    """edge_cost_maps as it was written in numpy before its per-pixel steps were compiled (session 23)."""
    s = img.shape[1] / REF_WIDTH
    grey = cv2.GaussianBlur(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), (0, 0), max(EDGE_BLUR_PX * s, 0.5))
    gx, gy = cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1)
    hi = float(np.percentile(np.hypot(gx, gy), CANNY_PERCENTILE)) + 1e-3
    edges = cv2.Canny(gx.astype(np.int16), gy.astype(np.int16), 0.4 * hi, hi, L2gradient=True)
    tan = np.tan(np.radians(90.0 - ORIENTATION_SLACK_DEG))
    channels = [(edges > 0) & (np.abs(gx) >= tan * np.abs(gy)), (edges > 0) & (np.abs(gy) >= tan * np.abs(gx))]
    dists = [cv2.distanceTransform((~c).astype(np.uint8), cv2.DIST_L2, 5) for c in channels]
    maps = []
    for trunc, sigma in SCALES:
        t = trunc * s
        per = []
        for dist in dists:
            m = np.minimum(dist, t) / t
            m = cv2.GaussianBlur(m, (0, 0), max(sigma * s, 0.3)) if sigma > 0 else m
            k = 2 * int(round(TEXTURE_WINDOW * t)) + 1
            m = 0.5 + m - cv2.boxFilter(m, -1, (k, k), borderType=cv2.BORDER_REFLECT)
            per.append(np.round(np.clip(m, 0.0, 1.0) * MAP_LEVELS).astype(np.uint16))
        maps.append(np.stack(per))
    return maps


def _street(rng, h=240, w=640):
    img = np.full((h, w, 3), 90, np.uint8)
    for _ in range(25):  # boxes, poles and paint at random
        x0, y0 = int(rng.integers(0, w - 20)), int(rng.integers(0, h - 20))
        img[y0:y0 + int(rng.integers(5, 120)), x0:x0 + int(rng.integers(2, 200))] = rng.integers(0, 256, 3)
    return np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)


def test_edge_cost_maps_are_the_numpy_ones():
    rng = np.random.default_rng(0)
    images = [_street(rng), _street(rng, 375, 1242), rng.integers(0, 256, (97, 203, 3)).astype(np.uint8),
              (rng.integers(0, 4, (120, 160, 3)) * 64).astype(np.uint8), np.zeros((40, 60, 3), np.uint8)]
    for k, img in enumerate(images):
        got, want = edge_cost_maps(img), _numpy_edge_cost_maps(img)
        assert len(got) == len(want) and all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(got, want)), k


def test_gradient_percentile_is_numpys():
    rng = np.random.default_rng(1)
    for trial in range(30):
        shape = (int(rng.integers(1, 200)), int(rng.integers(1, 300)))
        gx, gy = (rng.normal(0, 50, shape).astype(np.float32) for _ in range(2))
        if trial % 2:  # quantised: many equal magnitudes, and zeros
            gx, gy = np.round(gx / 40) * 4, np.round(gy / 40) * 4
        q = float(rng.uniform(0, 100)) if trial % 3 else CANNY_PERCENTILE
        assert _percentile_of_magnitude(gx, gy, q) == float(np.percentile(np.hypot(gx, gy), q)), trial
