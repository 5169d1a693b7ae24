"""Training data: sources (synthetic world, KITTI odometry, nuScenes, frames.json), perturbation,
augmentation and the ground truth the losses need.

Every source yields *raw* samples shaped like ``calib.sim.sampler.SimSampler.sample``: image uint8
(H, W, 3) RGB, xyz float32 (N, 3) LiDAR frame, intensity (N,), K (3, 3), D, distortion_model,
T_cam_lidar (4, 4). ``make_sample`` turns one into network input plus labels.
"""

from __future__ import annotations

import json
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


def _read_points(path: Path, fmt: str) -> tuple[np.ndarray, np.ndarray]:
    if fmt == "kitti_bin_xyzi":
        a = np.fromfile(path, np.float32).reshape(-1, 4)
        return a[:, :3], a[:, 3]
    if fmt == "nuscenes_bin_xyzir":
        a = np.fromfile(path, np.float32).reshape(-1, 5)
        return a[:, :3], a[:, 3]
    if fmt == "pcd":
        from calib._open3d import open3d

        o3d = open3d()
        pc = o3d.t.io.read_point_cloud(str(path))
        xyz = pc.point.positions.numpy().astype(np.float32)
        inten = pc.point.intensity.numpy().reshape(-1).astype(np.float32) if "intensity" in pc.point else None
        return xyz, inten
    raise InputError(f"unknown points_format {fmt!r} in frames.json: use kitti_bin_xyzi, nuscenes_bin_xyzir or pcd")


class FramesJsonSource:
    """Frames listed in a frames.json index (the format of data/real/frames.json)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"no frames.json at {self.path}: pass the index file of a frames folder")
        self.frames = json.loads(self.path.read_text())

    def __len__(self) -> int:
        return len(self.frames)

    def get(self, index: int) -> dict:
        f = self.frames[index % len(self.frames)]
        root = self.path.parent
        img = cv2.imread(str(root / f["image"]), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(f"cannot read image {root / f['image']}")
        xyz, inten = _read_points(root / f["points"], f["points_format"])
        D = np.asarray(f.get("dist") or [], np.float64)
        return {"image": cv2.cvtColor(img, cv2.COLOR_BGR2RGB), "xyz": xyz, "intensity": inten,
                "K": np.asarray(f["K"], np.float64), "D": D, "distortion_model": "plumb_bob" if D.size else "none",
                "T_cam_lidar": np.asarray(f["T_lidar_to_cam"], np.float64), "name": f"{f['source']}/{f['frame_id']}"}


class KittiOdometrySource:
    """KITTI odometry layout: <root>/sequences/<seq>/{image_2/*.png, velodyne/*.bin, calib.txt}."""

    def __init__(self, root: str | Path, sequences: tuple[str, ...] = ("00", "01", "02", "03", "04", "05", "06", "07")):
        self.items = []
        for seq in sequences:
            d = Path(root) / "sequences" / seq
            if not (d / "calib.txt").is_file():
                continue
            K, T = self._calib(d / "calib.txt")
            for b in sorted((d / "velodyne").glob("*.bin")):
                self.items.append((d / "image_2" / (b.stem + ".png"), b, K, T))
        if not self.items:
            raise InputError(f"no KITTI odometry sequences under {root}: expected sequences/<nn>/calib.txt")

    @staticmethod
    def _calib(path: Path) -> tuple[np.ndarray, np.ndarray]:
        rows = {}
        for line in path.read_text().splitlines():
            if ":" in line:
                k, v = line.split(":", 1)
                rows[k.strip()] = np.array([float(x) for x in v.split()])
        P2 = rows["P2"].reshape(3, 4)
        Tr = np.eye(4)
        Tr[:3] = rows["Tr"].reshape(3, 4)
        K = P2[:, :3]
        T = np.eye(4)
        T[:3, 3] = np.linalg.solve(K, P2[:, 3])  # camera-2 baseline (odometry images are rectified)
        return K, T @ Tr

    def __len__(self) -> int:
        return len(self.items)

    def get(self, index: int) -> dict:
        img_p, bin_p, K, T = self.items[index % len(self.items)]
        a = np.fromfile(bin_p, np.float32).reshape(-1, 4)
        img = cv2.cvtColor(cv2.imread(str(img_p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        return {"image": img, "xyz": a[:, :3], "intensity": a[:, 3], "K": K, "D": np.zeros(0),
                "distortion_model": "none", "T_cam_lidar": T}


class NuScenesSource:
    """nuScenes through nuscenes-devkit (optional extra), front camera with the LiDAR top sweep."""

    def __init__(self, dataroot: str, version: str = "v1.0-trainval", camera: str = "CAM_FRONT"):
        try:
            from nuscenes.nuscenes import NuScenes
        except ImportError as err:
            raise InputError("nuScenes needs nuscenes-devkit: pip install nuscenes-devkit") from err
        self.nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
        self.camera = camera
        self.samples = self.nusc.sample

    def __len__(self) -> int:
        return len(self.samples)

    def get(self, index: int) -> dict:
        from pyquaternion import Quaternion  # a nuscenes-devkit dependency

        n = self.nusc
        s = self.samples[index % len(self.samples)]
        cam, lid = n.get("sample_data", s["data"][self.camera]), n.get("sample_data", s["data"]["LIDAR_TOP"])

        def T_of(rec):
            T = np.eye(4)
            T[:3, :3] = Quaternion(rec["rotation"]).rotation_matrix
            T[:3, 3] = rec["translation"]
            return T

        cs_c, cs_l = n.get("calibrated_sensor", cam["calibrated_sensor_token"]), n.get("calibrated_sensor", lid["calibrated_sensor_token"])
        ep_c, ep_l = n.get("ego_pose", cam["ego_pose_token"]), n.get("ego_pose", lid["ego_pose_token"])
        # motion compensated: lidar -> ego(t_lidar) -> global -> ego(t_cam) -> camera
        T = invert(T_of(cs_c)) @ invert(T_of(ep_c)) @ T_of(ep_l) @ T_of(cs_l)
        a = np.fromfile(Path(n.dataroot) / lid["filename"], np.float32).reshape(-1, 5)
        img = cv2.cvtColor(cv2.imread(str(Path(n.dataroot) / cam["filename"])), cv2.COLOR_BGR2RGB)
        return {"image": img, "xyz": a[:, :3], "intensity": a[:, 3], "K": np.asarray(cs_c["camera_intrinsic"]),
                "D": np.zeros(0), "distortion_model": "none", "T_cam_lidar": T}


def make_source(data: str, seed: int):
    """``sim`` | ``sim:HxW`` | ``frames:INDEX`` or a frames.json path | ``kitti:ROOT`` or a root | a KITTI odometry root | ``nuscenes:<dataroot>``."""
    if data in ("sim", "synthetic"):
        return SimSource(seed)
    if data.startswith("sim:"):  # sim:HxW renders at one size (tests, quick runs)
        h, w = (int(v) for v in data[4:].lower().split("x"))
        return SimSource(seed, sizes=((h, w),))
    if data.startswith("nuscenes:"):
        return NuScenesSource(data.split(":", 1)[1])
    if data.startswith("kitti:"):
        return KittiOdometrySource(data.split(":", 1)[1])
    if data.startswith("frames:"):
        return FramesJsonSource(data.split(":", 1)[1])
    p = Path(data)
    if p.suffix == ".json":
        return FramesJsonSource(p)
    if (p / "sequences").is_dir():
        return KittiOdometrySource(p)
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
