"""Dataset readers: ``frames.json`` indexes (as ../shared/data/real), KITTI odometry, nuScenes.

Each adapter yields ``SampleRef`` objects in a fixed, sorted order: the key, the shared-calibration group
and the ground-truth extrinsic are known up front (the perturbations need only those), the heavy arrays
load on demand. Used by `calib eval`, `calib train` and tools/make_real_logs.py.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calib.errors import InputError
from calib.geometry.se3 import check_rigid, invert, make_T
from calib.io.pcd import read_pcd_xyzi
from calib.io.pointcloud import finite_rows
from calib.types import CameraModel


@dataclass
class Sample:
    """One test pair. image: (H, W, 3) uint8 RGB; xyz: (N, 3) float32 LiDAR frame (m); intensity: (N,) or None;
    T_cam_lidar_gt: (4, 4) maps LiDAR points into the camera optical frame."""

    key: str
    image: np.ndarray
    camera: CameraModel
    xyz: np.ndarray
    intensity: np.ndarray | None
    T_cam_lidar_gt: np.ndarray
    group: str


@dataclass
class SampleRef:
    """A sample not loaded yet: ``load()`` reads it (the perturbation is drawn after loading, from the
    sample's own truth, so nothing heavy runs up front)."""

    key: str
    load: Callable[[], Sample]


def calibration_group(prefix: str, T: np.ndarray) -> str:
    """Group key of frames sharing one extrinsic: the prefix and a hash of T rounded to 1e-6."""
    flat = np.round(np.asarray(T, dtype=np.float64)[:3].ravel(), 6) + 0.0  # +0.0 folds -0.0 into 0.0
    digest = hashlib.sha1(",".join(f"{v:.6f}" for v in flat).encode()).hexdigest()[:8]
    return f"{prefix}#{digest}"


def read_image_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a PNG/JPEG."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"cannot read image {path}: missing or not an image; check the dataset path")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_points(path: Path, fmt: str) -> tuple[np.ndarray, np.ndarray | None]:
    """xyz (N, 3) float32 and intensity (N,) for ``kitti_bin_xyzi`` | ``nuscenes_bin_xyzir`` | ``pcd``."""
    if fmt in ("kitti_bin_xyzi", "nuscenes_bin_xyzir"):
        cols = 4 if fmt == "kitti_bin_xyzi" else 5
        try:
            a = np.fromfile(path, dtype="<f4")
        except OSError as err:
            raise InputError(f"cannot read point file {path}: {err}; check the dataset path") from err
        if a.size % cols:
            raise InputError(f"{path}: size is not a multiple of {cols} float32; is the format {fmt} right?")
        a = a.reshape(-1, cols)
        ok = finite_rows(a)
        return np.ascontiguousarray(a[ok, :3]), np.ascontiguousarray(a[ok, 3])
    if fmt == "pcd":
        return read_pcd_xyzi(path)
    raise InputError(f"unknown points_format {fmt!r}: use kitti_bin_xyzi, nuscenes_bin_xyzir or pcd")


def _camera(K, dist, width: int, height: int) -> CameraModel:
    D = np.asarray(dist if dist else [], dtype=np.float64)
    model = "plumb_bob" if D.size and np.any(D != 0) else "none"
    return CameraModel(np.asarray(K, dtype=np.float64), D, int(width), int(height), model)


def frames_index(index_path: str | Path) -> list[SampleRef]:
    """A frames.json list (as data/real/frames.json); paths are relative to the file's folder."""
    index_path = Path(index_path)
    try:
        entries = json.loads(index_path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(f"cannot read frames index {index_path}: {err}; pass frames:PATH/frames.json") from err
    root = index_path.parent
    refs = []
    for n, e in enumerate(entries):
        try:
            T = check_rigid(np.asarray(e["T_lidar_to_cam"], dtype=np.float64), f"frame {n} T_lidar_to_cam")
            key = f"{e.get('source', 'frames')}/{e.get('frame_id', n)}"
            w, h = e["image_size"]
            cam = _camera(e["K"], e.get("dist", []), w, h)
            pts, fmt, img = root / e["points"], e["points_format"], root / e["image"]
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"{index_path}: entry {n} lacks a field ({err}); see data/real/README.md") from err

        def load(key=key, cam=cam, pts=pts, fmt=fmt, img=img, T=T) -> Sample:
            image = read_image_rgb(img)
            if image.shape[:2] != (cam.height, cam.width):
                raise InputError(f"{img}: image is {image.shape[1]}x{image.shape[0]}, index says "
                                 f"{cam.width}x{cam.height}; fix image_size in the index")
            xyz, inten = read_points(pts, fmt)
            # group by the extrinsic alone: the KITTI frames of one drive come from several sources
            return Sample(key, image, cam, xyz, inten, T, calibration_group("frames", T))

        refs.append(SampleRef(key, load))
    return refs


def read_kitti_calib(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """KITTI odometry calib.txt -> (K of camera 2 (3, 3), T_cam2_velo (4, 4)).

    Tr maps Velodyne into the rectified camera-0 frame; P2 = K [I | K^-1 p] adds camera 2's baseline.
    """
    rows = {}
    try:
        for line in path.read_text().splitlines():
            if ":" in line:
                k, v = line.split(":", 1)
                rows[k.strip()] = np.array([float(x) for x in v.split()])
        P2 = rows["P2"].reshape(3, 4)
        Tr = np.vstack([rows["Tr"].reshape(3, 4), [0, 0, 0, 1]])
    except (OSError, KeyError, ValueError) as err:
        raise InputError(f"cannot read KITTI calibration {path} ({err}); expected P0..P3 and Tr lines") from err
    K = P2[:, :3]
    return K, make_T(np.eye(3), np.linalg.solve(K, P2[:, 3])) @ Tr


def kitti_odometry(root: str | Path, sequences: Sequence[str] | None = None) -> list[SampleRef]:
    """KITTI odometry: ``root/sequences/XX/{image_2/*.png, velodyne/*.bin, calib.txt}`` (root may be one
    sequence folder). Sorted by sequence then frame; one calibration group per sequence."""
    root = Path(root)
    if (root / "velodyne").is_dir():
        seq_dirs = [root]
    else:
        base = root / "sequences" if (root / "sequences").is_dir() else root
        seq_dirs = sorted(d for d in base.iterdir() if (d / "velodyne").is_dir()) if base.is_dir() else []
    if sequences:
        seq_dirs = [d for d in seq_dirs if d.name in set(sequences)]
    if not seq_dirs:
        raise InputError(f"no KITTI odometry sequences under {root}: expected sequences/XX/velodyne/*.bin")
    refs = []
    for d in seq_dirs:
        K, T = read_kitti_calib(d / "calib.txt")
        for bin_path in sorted((d / "velodyne").glob("*.bin")):
            img = d / "image_2" / (bin_path.stem + ".png")
            key = f"kitti/{d.name}/{bin_path.stem}"

            def load(key=key, img=img, bin_path=bin_path, K=K, T=T, seq=d.name) -> Sample:
                image = read_image_rgb(img)
                cam = _camera(K, [], image.shape[1], image.shape[0])
                xyz, inten = read_points(bin_path, "kitti_bin_xyzi")
                return Sample(key, image, cam, xyz, inten, T, f"kitti/{seq}")

            refs.append(SampleRef(key, load))
    return refs


def nuscenes(root: str | Path, version: str = "v1.0-mini", camera: str = "CAM_FRONT") -> list[SampleRef]:
    """nuScenes (needs nuscenes-devkit): every keyframe's LIDAR_TOP with one camera, extrinsic including the
    ego motion between the sweep and the exposure (what lines the points up with the image)."""
    try:
        from nuscenes.nuscenes import NuScenes  # optional, heavy
        from pyquaternion import Quaternion
    except ImportError as err:
        raise InputError("nuscenes:PATH needs nuscenes-devkit: pip install nuscenes-devkit, or convert the "
                         "frames to a frames.json and pass frames:PATH") from err
    nusc = NuScenes(version=version, dataroot=str(root), verbose=False)

    def pose(rec) -> np.ndarray:
        return make_T(Quaternion(rec["rotation"]).rotation_matrix, np.asarray(rec["translation"]))

    refs = []
    for s in sorted(nusc.sample, key=lambda r: (r["scene_token"], r["timestamp"])):
        lid = nusc.get("sample_data", s["data"]["LIDAR_TOP"])
        cam = nusc.get("sample_data", s["data"][camera])
        cs_l, cs_c = (nusc.get("calibrated_sensor", r["calibrated_sensor_token"]) for r in (lid, cam))
        ego_l, ego_c = (nusc.get("ego_pose", r["ego_pose_token"]) for r in (lid, cam))
        T = invert(pose(cs_c)) @ invert(pose(ego_c)) @ pose(ego_l) @ pose(cs_l)
        K = np.asarray(cs_c["camera_intrinsic"])
        key = f"nuscenes/{s['token']}/{camera}"
        lp, cp = Path(root) / lid["filename"], Path(root) / cam["filename"]

        def load(key=key, lp=lp, cp=cp, K=K, T=T, w=cam["width"], h=cam["height"]) -> Sample:
            xyz, inten = read_points(lp, "nuscenes_bin_xyzir")
            return Sample(key, read_image_rgb(cp), _camera(K, [], w, h), xyz, inten, T, key)

        refs.append(SampleRef(key, load))
    return refs
