"""Points coloured by depth drawn on an image: the same rendering for synthetic and real frames (docs)."""

from __future__ import annotations

import cv2
import numpy as np

from calib.geometry.camera import project_lidar
from calib.types import CameraModel


def depth_overlay(image: np.ndarray, xyz_lidar: np.ndarray, T_cam_lidar: np.ndarray, camera: CameraModel,
                  max_depth: float = 50.0, radius: int = 1) -> np.ndarray:
    """RGB uint8 (H, W, 3) with every in-view point drawn as a dot, colour = depth (jet, near = red... far = blue)."""
    uv, depth, ok = project_lidar(T_cam_lidar, xyz_lidar, camera)
    out = image.copy()
    uv, depth = uv[ok], depth[ok]
    order = np.argsort(-depth)  # far first, near on top
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_JET)[:, 0, ::-1]
    col = lut[(255 - np.clip(depth / max_depth, 0, 1) * 255).astype(np.uint8)]
    for (u, v), c in zip(uv[order].astype(int), col[order]):
        cv2.circle(out, (int(u), int(v)), radius, tuple(int(x) for x in c), -1)
    return out
