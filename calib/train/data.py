"""Training data: sources (synthetic world, KITTI odometry, nuScenes, frames.json), perturbation,
augmentation and the ground truth the losses need.

Files are read by calib.io.datasets only. Every source yields *raw* samples shaped like ``calib.sim.sampler.SimSampler.sample``: image uint8
(H, W, 3) RGB, xyz float32 (N, 3) LiDAR frame, intensity (N,), K (3, 3), D, distortion_model,
T_cam_lidar (4, 4). ``make_sample`` turns one into network input plus labels.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from calib.errors import InputError
from calib.geometry.camera import in_image, project_points
from calib.geometry.se3 import invert, transform_points
from calib.geometry.visibility import zbuffer_visible
from calib.model.config import NetConfig
from calib.model.preprocess import image_to_tensor_array, resize_image, sample_points
from calib.train.protocols import sample_init, sample_mixed_init
from calib.types import CameraModel

# network-image sizes (h, w) the synthetic world renders at: the aspects of KITTI (3.3:1), nuScenes
# (16:9) and 1920x1200 (16:10) cameras at the cpu config's pixel budget, so the net sees each shape.
SIM_SIZES = ((176, 576), (160, 512), (208, 384), (192, 320))


# ------------------------------------------------------------------------------------------- sources
class SimSource:
    """On-the-fly synthetic samples from calib.sim (several image shapes, random LiDAR models)."""

    def __init__(self, seed: int, sizes=SIM_SIZES, nthreads: int = 1):
        from calib.sim.sampler import SimSampler  # the synthetic world is only needed when training on it

        self.samplers = [
            SimSampler(seed * 100 + i, image_size=s, lidar_model="random", distortion=("none", "plumb_bob"),
                       nthreads=nthreads)
            for i, s in enumerate(sizes)
        ]

    def __len__(self) -> int:
        return 10**9

    def get(self, index: int) -> dict:
        s = self.samplers[index % len(self.samplers)]
        return s.sample(index // len(self.samplers))


class RefSource:
    """Real frames through calib.io.datasets (the only place that reads dataset files): frames.json
    indexes, KITTI odometry, nuScenes (optional nuscenes-devkit)."""

    def __init__(self, refs: list):
        if not refs:
            raise InputError("the training data holds no frames: check the path")
        self.refs = refs

    def __len__(self) -> int:
        return len(self.refs)

    def get(self, index: int) -> dict:
        s = self.refs[index % len(self.refs)].load()
        cam = s.camera
        return {"image": s.image, "xyz": s.xyz, "intensity": s.intensity, "K": cam.K, "D": cam.D,
                "distortion_model": cam.distortion_model, "T_cam_lidar": s.T_cam_lidar_gt, "name": s.key}


def make_source(data: str, seed: int):
    """``sim`` | ``sim:HxW`` | ``frames:INDEX`` or a frames.json path | ``kitti:ROOT`` or a root |
    ``nuscenes:DATAROOT``."""
    from calib.io import datasets

    if data in ("sim", "synthetic"):
        return SimSource(seed)
    if data.startswith("sim:"):  # sim:HxW renders at one size (tests, quick runs)
        h, w = (int(v) for v in data[4:].lower().split("x"))
        return SimSource(seed, sizes=((h, w),))
    if data.startswith("nuscenes:"):
        return RefSource(datasets.nuscenes(data.split(":", 1)[1]))
    if data.startswith("kitti:"):
        return RefSource(datasets.kitti_odometry(data.split(":", 1)[1]))
    if data.startswith("frames:"):
        return RefSource(datasets.frames_index(data.split(":", 1)[1]))
    p = Path(data)
    if p.suffix == ".json":
        return RefSource(datasets.frames_index(p))
    if (p / "sequences").is_dir():
        return RefSource(datasets.kitti_odometry(p))
    raise InputError(f"unknown training data {data!r}: use sim, frames:INDEX, kitti:PATH or nuscenes:PATH")


# ------------------------------------------------------------------------------------------ augment
def augment_image(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Colour (per-channel gain, gamma), blur, noise, occlusion patches. (H, W, 3) uint8 -> same."""
    x = img.astype(np.float32) / 255.0
    x = x * rng.uniform(0.7, 1.3, 3)[None, None] * rng.uniform(0.6, 1.4)
    x = np.clip(x, 0, 1) ** rng.uniform(0.7, 1.4)
    if rng.random() < 0.3:
        k = int(rng.choice([3, 5]))
        x = cv2.GaussianBlur(x, (k, k), 0)
    x = x + rng.normal(0, rng.uniform(0, 0.04), x.shape).astype(np.float32)
    H, W = x.shape[:2]
    for _ in range(int(rng.integers(0, 3))):
        h, w = int(rng.integers(H // 10, H // 3)), int(rng.integers(W // 20, W // 6))
        y0, x0 = int(rng.integers(0, H - h)), int(rng.integers(0, W - w))
        x[y0 : y0 + h, x0 : x0 + w] = rng.uniform(0, 1, 3)
    return (np.clip(x, 0, 1) * 255).astype(np.uint8)


def augment_cloud(xyz: np.ndarray, inten, ring, rng: np.random.Generator):
    """Dropout, range noise, beam subsampling (every other ring, like a 32-beam sensor from a 64-beam)."""
    keep = rng.random(xyz.shape[0]) < rng.uniform(0.6, 1.0)
    if rng.random() < 0.3:
        if ring is None:  # no ring channel: elevation bins of ~0.4 deg stand in for beams
            el = np.degrees(np.arctan2(xyz[:, 2], np.linalg.norm(xyz[:, :2], axis=1)))
            ring = np.floor(el / 0.4).astype(np.int64)
        keep &= (np.asarray(ring) % 2) == int(rng.integers(0, 2))
    if keep.sum() < 1000:
        keep[:] = True
    xyz = xyz[keep] + rng.normal(0, 0.02, (int(keep.sum()), 3)).astype(np.float32)
    return xyz, None if inten is None else np.asarray(inten)[keep]


# ------------------------------------------------------------------------------------------ samples
def make_sample(raw: dict, cfg: NetConfig, rng: np.random.Generator, protocol: str | None = None,
                augment: bool = True, T_init: np.ndarray | None = None) -> dict:
    """Network input and labels for one raw sample.

    protocol None: a 70/30 mix of calib-prior and calib-global. Returns numpy arrays: img (3, h, w),
    K (3, 3) and D of the network image, xyz (N, 3) in the prior camera frame, inten (N,), uv_gt (N, 2)
    network pixels under the truth, vis (N,) bool (in front, in the image, not occluded),
    T_gt (4, 4) = T_cam_prior (what PnP must return), T_init (4, 4).
    """
    T_cam_lidar = np.asarray(raw["T_cam_lidar"], np.float64)
    if T_init is None:
        T_init = sample_mixed_init(T_cam_lidar, rng)[0] if protocol is None else sample_init(T_cam_lidar, protocol, rng)
    xyz, inten = np.asarray(raw["xyz"], np.float32), raw.get("intensity")
    if augment:
        xyz, inten = augment_cloud(xyz, inten, raw.get("ring"), rng)
    xyz_prior = transform_points(T_init, xyz).astype(np.float32)
    H, W = raw["image"].shape[:2]
    cam = CameraModel(raw["K"], raw["D"], W, H, raw.get("distortion_model", "plumb_bob"))
    img, cam_net, _ = resize_image(raw["image"], cam, cfg.image_area, cfg.image_multiple)
    if augment:
        img = augment_image(img, rng)
    pts, pin, _ = sample_points(xyz_prior, inten, cfg.num_points, cfg.voxel_m, cfg.max_range_m, rng)
    T_gt = T_cam_lidar @ invert(T_init)
    uv, depth = project_points(transform_points(T_gt, pts), cam_net)
    vis = in_image(uv, cam_net) & (depth > 0.5)
    vis &= zbuffer_visible(np.nan_to_num(uv, nan=-1.0), depth, cam_net.width, cam_net.height, radius_px=1)
    D = cam_net.D if cam_net.is_distorted else np.zeros(0)
    return {"img": image_to_tensor_array(img), "K": cam_net.K.astype(np.float32), "D": D.astype(np.float32),
            "xyz": pts, "inten": pin, "uv_gt": np.nan_to_num(uv, nan=-1e4).astype(np.float32), "vis": vis,
            "T_gt": T_gt, "T_init": T_init}
