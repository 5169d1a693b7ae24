"""The pose-independent side of refinement (calib/refine.py): each frame's image edge cost maps and
LiDAR depth edges, computed once per run and shared by every start and score.

Image side: Canny edges with thresholds from the image's own gradient distribution, their distance
transform truncated and blurred at two scales (capture, then accuracy). LiDAR side: the occluding
contours of calib/geometry/lidar_edges.py (or the deskewed ones a frame brings with it).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calib.errors import InputError
from calib.geometry.lidar_edges import MIN_RANGE_M, depth_edges, scan_lines
from calib.types import CameraModel

# Defaults, each with why (tuned on synthetic drives only; never on the real validation frames).
REF_WIDTH = 1242.0  # pixel constants below are for a KITTI-width image and scale with the image width
EDGE_BLUR_PX = 1.0  # Gaussian blur before the image gradient (at KITTI width)
CANNY_PERCENTILE = 80.0  # Canny's high threshold: this percentile of the image's gradient magnitude
SCALES = ((30.0, 3.0), (10.0, 1.0))  # (truncation px, blur sigma px): capture ~3 deg, then sharpen


def edge_cost_maps(image_rgb: np.ndarray, scales: tuple = SCALES) -> list[np.ndarray]:
    """One (H, W) float32 map in [0, 1] per scale: truncated, blurred distance to the nearest Canny edge.

    Canny's hysteresis thresholds come from the image's own gradient distribution (80th percentile and
    0.4 of it), so dim and bright frames give comparable edge densities.
    """
    img = np.asarray(image_rgb)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"refinement needs (H, W, 3) RGB images, got shape {img.shape}")
    s = img.shape[1] / REF_WIDTH
    grey = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_RGB2GRAY)
    grey = cv2.GaussianBlur(grey, (0, 0), max(EDGE_BLUR_PX * s, 0.5))
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1)
    mag = np.hypot(gx, gy)
    hi = float(np.percentile(mag, CANNY_PERCENTILE)) + 1e-3
    edges = cv2.Canny(np.ascontiguousarray(gx).astype(np.int16), np.ascontiguousarray(gy).astype(np.int16),
                      0.4 * hi, hi, L2gradient=True)
    dist = cv2.distanceTransform((edges == 0).astype(np.uint8), cv2.DIST_L2, 5)
    maps = []
    for trunc, sigma in scales:
        t = trunc * s
        m = np.minimum(dist, t) / t
        m = cv2.GaussianBlur(m, (0, 0), max(sigma * s, 0.3)) if sigma > 0 else m
        maps.append(m.astype(np.float32))
    return maps


@dataclass
class SceneFrame:
    """The pose-independent part of one frame (depth edges, edge cost maps, grey): computed once by
    prepare_frames and shared by every start refine_extrinsic and edge_score are given."""

    camera: CameraModel
    cost_maps: list[np.ndarray]
    grey: np.ndarray  # (H, W) float32 [0, 1]
    xyz: np.ndarray  # (P, 3) finite points beyond 1 m, LiDAR frame
    intensity: np.ndarray | None  # (P,) of those points
    edge_xyz: np.ndarray  # (E, 3) every depth-edge point, before occlusion culling


class Scene(list):
    """prepare_frames' answer: its SceneFrames, plus their maps stacked per camera model (built on first
    use, then shared by every start and score: stacking 50 full-size frames copies ~280 MB)."""

    def __init__(self, frames=()):
        super().__init__(frames)
        self._stacks: dict[tuple[int, ...], tuple[list[np.ndarray], np.ndarray]] = {}

    def stacked(self, ids: list[int]) -> tuple[list[np.ndarray], np.ndarray]:
        """(cost maps per scale, grey), each (F * H * W,) float32, of frames ``ids`` (one camera model)."""
        key = tuple(ids)
        if key not in self._stacks:
            fs = [self[i] for i in ids]
            maps = [np.concatenate([f.cost_maps[k].ravel() for f in fs]) for k in range(len(fs[0].cost_maps))]
            grey = np.concatenate([f.grey.ravel() for f in fs])
            # each frame's own maps become views into the stack: one copy in memory, not two (50 frames
            # of a 1920x1200 camera are 1.4 GB per copy)
            for i, f in enumerate(fs):
                h, w = f.grey.shape
                cut = slice(i * h * w, (i + 1) * h * w)
                f.cost_maps, f.grey = [m[cut].reshape(h, w) for m in maps], grey[cut].reshape(h, w)
            self._stacks[key] = (maps, grey)
        return self._stacks[key]


def prepare_frames(frames: list) -> Scene:
    """frames: (image_rgb (H, W, 3) uint8, camera, xyz_lidar (N, 3), intensity (N,) or None[, ring (N,) or
    None[, depth edges (E, 3) or None]]) tuples, or SceneFrames, or a Scene (returned as it is). Without
    rings, scan lines come from the geometry; without edges, they are found here (deskewed scans bring
    their own: calib.geometry.ego_motion.deskew_frame)."""
    if isinstance(frames, Scene):
        return frames
    out = Scene()
    for frame in frames:
        if isinstance(frame, SceneFrame):
            out.append(frame)
            continue
        image, camera, xyz, intensity, ring, edges = (*frame, None, None)[:6]
        if np.asarray(image).shape[:2] != (camera.height, camera.width):
            raise InputError(f"image is {np.asarray(image).shape[:2]} (H, W) but its camera is "
                             f"{camera.height}x{camera.width}: pass the camera model of this image")
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        ok = np.all(np.isfinite(xyz), axis=1) & (np.linalg.norm(xyz, axis=1) > MIN_RANGE_M)
        inten = None if intensity is None else np.asarray(intensity, dtype=np.float64).reshape(-1)[ok]
        grey = cv2.cvtColor(np.asarray(image).astype(np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
        if edges is None:
            lines = scan_lines(xyz[ok]) if ring is None else np.asarray(ring).reshape(-1)[ok]
            edges = depth_edges(xyz[ok], lines)
        out.append(SceneFrame(camera, edge_cost_maps(image), grey, xyz[ok], inten,
                              np.asarray(edges, np.float64).reshape(-1, 3)))
    return out


__all__ = ["edge_cost_maps", "prepare_frames", "Scene", "SceneFrame"]
