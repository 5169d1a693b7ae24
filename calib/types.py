"""Plain data types shared by every layer. Arrays only; no I/O, no torch.

Conventions (design.md): ``T_a_b`` maps points from frame b into frame a; the camera frame is the optical
frame (x right, y down, z forward); stamps are integer nanoseconds (``stamp_ns``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DISTORTION_MODELS = ("none", "plumb_bob", "rational_polynomial", "equidistant")


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics with OpenCV-compatible distortion.

    K: (3, 3) float64. D: (n,) float64; plumb_bob k1,k2,p1,p2[,k3]; rational_polynomial 8 coefficients;
    equidistant (fisheye, Kannala-Brandt) k1..k4; ``none`` or an all-zero D means rectified.
    """

    K: np.ndarray
    D: np.ndarray
    width: int
    height: int
    distortion_model: str = "plumb_bob"

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "D", np.asarray(self.D, dtype=np.float64).reshape(-1))
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(f"unknown distortion model {self.distortion_model!r}; use one of {DISTORTION_MODELS}")

    @property
    def is_distorted(self) -> bool:
        return self.distortion_model != "none" and bool(np.any(self.D != 0))


@dataclass
class PointCloud:
    """One LiDAR scan in the LiDAR frame.

    xyz: (N, 3) float32, finite. intensity: (N,) float32 or None (raw units of the sensor).
    time_s: (N,) float32 per-point time relative to ``stamp_ns`` in seconds, or None.
    ring: (N,) int16 laser (scan line) of each point, or None (then recovered from the geometry).
    """

    xyz: np.ndarray
    intensity: np.ndarray | None = None
    time_s: np.ndarray | None = None
    stamp_ns: int = 0
    frame_id: str = ""
    ring: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


@dataclass
class Image:
    """One camera image. pixels: (H, W, 3) uint8 RGB (mono is replicated to 3 channels)."""

    pixels: np.ndarray
    stamp_ns: int = 0
    frame_id: str = ""

    @property
    def height(self) -> int:
        return int(self.pixels.shape[0])

    @property
    def width(self) -> int:
        return int(self.pixels.shape[1])


@dataclass
class Frame:
    """A synchronized LiDAR scan and camera image with the camera's intrinsics.

    gap_ns: image stamp minus scan stamp. ``T_cam_lidar_gt`` is set only where ground truth is known
    (synthetic logs, datasets); the pipeline never reads it.
    """

    index: int
    cloud: PointCloud
    image: Image
    camera: CameraModel
    gap_ns: int = 0
    camera_topic: str = ""
    lidar_topic: str = ""
    T_cam_lidar_gt: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
