"""Numpy preprocessing shared by inference and training: network image size, point sampling, intensity.

Frames: the cloud stays in whatever frame it was given (the prior camera frame at inference).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from calib.geometry.camera import resize_camera
from calib.geometry.point_kernels import first_per_key, row_norms, stable_ranks
from calib.types import CameraModel

# ImageNet statistics: a common, fixed normalisation (no pretrained weights are used).
_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
_STD = np.array([0.229, 0.224, 0.225], np.float32)


def network_size(width: int, height: int, area: int, multiple: int) -> tuple[int, int]:
    """(w, h) of the network image: about ``area`` pixels, the input's aspect, sides multiples of ``multiple``."""
    s = math.sqrt(area / float(width * height))
    w = max(multiple * 2, int(round(width * s / multiple)) * multiple)
    h = max(multiple * 2, int(round(height * s / multiple)) * multiple)
    return w, h


def resize_image(image: np.ndarray, camera: CameraModel, area: int, multiple: int):
    """Resize (H, W, 3) uint8 to the network size; returns (image_net, camera_net, (sx, sy)).

    The camera is rescaled with the same factors (pixel-centre aligned, geometry.resize_camera), so a pixel
    u_net maps back to the original as (u_net + 0.5) / sx - 0.5.
    """
    H, W = image.shape[:2]
    w, h = network_size(W, H, area, multiple)
    sx, sy = w / W, h / H
    img = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if sx < 1 else cv2.INTER_LINEAR)
    cam = resize_camera(CameraModel(camera.K, camera.D, W, H, camera.distortion_model), sx, sy)
    cam = CameraModel(cam.K, cam.D, w, h, cam.distortion_model)
    return img, cam, (sx, sy)


def uv_net_to_original(uv_net: np.ndarray, scale: tuple[float, float]) -> np.ndarray:
    """Network pixels (N, 2) -> original pixels (inverse of resize_camera's centre-aligned scaling)."""
    s = np.asarray(scale, np.float64)
    return (np.asarray(uv_net, np.float64) + 0.5) / s - 0.5


def image_to_tensor_array(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (3, H, W) float32, normalised."""
    x = image.astype(np.float32) / 255.0
    return ((x - _MEAN) / _STD).transpose(2, 0, 1).copy()


def normalize_intensity(intensity: np.ndarray | None, n: int) -> np.ndarray:
    """Per-scan rank normalisation to [0, 1] (N,): 8-bit, 16-bit, [0, 1] and reflectivity-calibrated sensors
    then look alike to the network. None or constant intensity -> 0.5 everywhere."""
    if intensity is None:
        return np.full(n, 0.5, np.float32)
    x = np.asarray(intensity, np.float64).reshape(-1)
    if x.shape[0] != n or n == 0 or not np.all(np.isfinite(x)) or np.ptp(x) <= 0:
        return np.full(n, 0.5, np.float32)
    return (stable_ranks(x) / max(n - 1, 1)).astype(np.float32)


def voxel_downsample_indices(xyz: np.ndarray, voxel_m: float, rng: np.random.Generator) -> np.ndarray:
    """Indices of one (random) point per occupied voxel."""
    if voxel_m <= 0 or xyz.shape[0] == 0:
        return np.arange(xyz.shape[0])
    perm = rng.permutation(xyz.shape[0])
    cells = np.floor(xyz[perm] / voxel_m).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    # one int64 key per voxel (row-major over the occupied box): 1-D unique is ~10x faster than axis=0
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    first = first_per_key(keys)  # first occurrence in perm order, as before
    return np.sort(perm[first])


def sample_points(
    xyz: np.ndarray, intensity: np.ndarray | None, num_points: int, voxel_m: float, max_range_m: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Network point input: (xyz (num_points, 3) float32, intensity01 (num_points,), source index (num_points,)).

    Intensity is normalised over the whole scan before sampling. Finite points within ``max_range_m``,
    voxel grid, then a random subset (with repetition only when the scan is too small).
    """
    xyz = np.asarray(xyz, np.float32).reshape(-1, 3)
    inten = normalize_intensity(intensity, xyz.shape[0])
    r = row_norms(xyz)
    ok = np.flatnonzero((r > 0.5) & (r < max_range_m))  # a NaN or infinite coordinate makes r NaN or inf
    if ok.shape[0] == 0:
        raise ValueError("the cloud has no finite points between 0.5 m and the maximum range")
    idx = ok[voxel_downsample_indices(xyz[ok], voxel_m, rng)]
    if idx.shape[0] >= num_points:
        idx = idx[rng.choice(idx.shape[0], num_points, replace=False)]
    else:
        idx = np.concatenate([idx, idx[rng.choice(idx.shape[0], num_points - idx.shape[0], replace=True)]])
    return xyz[idx], inten[idx], idx
