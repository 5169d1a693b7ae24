"""Camera imaging: linear radiance -> an 8-bit RGB image with the artefacts of a real camera.

Auto-exposure with a random bias, white-balance error, vignetting, gamma, shot + read noise, defocus or
motion blur and JPEG compression. Every effect is drawn from ``rng``, so an image is reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class ImagingParams:
    """Exposure bias (stops), white-balance gains (RGB), noise sigma (linear), blur sigma (px), JPEG quality
    (0: none), vignetting strength."""

    exposure_stops: float = 0.0
    wb_gains: tuple[float, float, float] = (1.0, 1.0, 1.0)
    noise_sigma: float = 0.004
    blur_px: float = 0.0
    motion_blur_px: int = 0
    jpeg_quality: int = 0
    vignetting: float = 0.2


def random_imaging(rng: np.random.Generator) -> ImagingParams:
    """Typical automotive camera variation (drawn per image)."""
    return ImagingParams(
        exposure_stops=float(rng.normal(0.0, 0.45)),
        wb_gains=tuple(float(g) for g in np.exp(rng.normal(0.0, 0.06, 3))),
        noise_sigma=float(rng.uniform(0.002, 0.015)),
        blur_px=float(rng.uniform(0.0, 1.0)) if rng.random() < 0.4 else 0.0,
        motion_blur_px=int(rng.integers(2, 6)) if rng.random() < 0.1 else 0,
        jpeg_quality=int(rng.integers(40, 95)) if rng.random() < 0.6 else 0,
        vignetting=float(rng.uniform(0.0, 0.4)),
    )


def develop(radiance: np.ndarray, params: ImagingParams, rng: np.random.Generator,
            meter_mask: np.ndarray | None = None) -> np.ndarray:
    """Linear radiance (H, W, 3) -> uint8 RGB (H, W, 3). ``meter_mask`` (H, W) bool: the pixels the
    auto-exposure meters (the sensor passes "not sky", as a camera exposing for the road would)."""
    H, W, _ = radiance.shape
    lum = 0.2126 * radiance[..., 0] + 0.7152 * radiance[..., 1] + 0.0722 * radiance[..., 2]  # no BLAS call
    if meter_mask is not None and meter_mask.sum() > 0.05 * meter_mask.size:
        lum = lum[meter_mask]
    # auto-exposure puts the median scene luminance at 0.07 linear (KITTI's median pixel is ~64/255 after
    # gamma: automotive cameras expose for the road and let the sky clip), then the random bias
    gain = 0.07 / max(float(np.median(lum)), 1e-4) * 2.0 ** params.exposure_stops
    img = (radiance * np.asarray(params.wb_gains, np.float32) * np.float32(gain)).astype(np.float32)
    if params.vignetting > 0:
        yy, xx = np.mgrid[0:H, 0:W]
        r2 = ((xx - W / 2) / (W / 2)) ** 2 + ((yy - H / 2) / (W / 2)) ** 2
        img *= (1.0 - params.vignetting * np.clip(r2, 0, 2) / 2)[..., None].astype(np.float32)
    if params.blur_px > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), params.blur_px)
    if params.motion_blur_px > 1:
        k = np.full((1, params.motion_blur_px), 1.0 / params.motion_blur_px)
        img = cv2.filter2D(img, -1, k)
    # sensor noise: shot noise grows with the signal, read noise is constant
    sigma = np.sqrt(np.float32(params.noise_sigma**2) + np.float32(0.01 * params.noise_sigma) * np.clip(img, 0, None))
    img = img + rng.standard_normal(img.shape, dtype=np.float32) * sigma
    img = np.clip(img / (1.0 + 0.15 * img), 0.0, 1.0)  # soft shoulder so highlights do not clip hard
    out = (np.float32(255.0) * img ** np.float32(1 / 2.2) + np.float32(0.5)).astype(np.uint8)
    if params.jpeg_quality > 0:
        ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, params.jpeg_quality])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy()
    return out
