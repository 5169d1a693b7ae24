"""Inference contract (docs/internal_api.md): ``load_estimator`` and ``CrossI2PEstimator.correspondences``.

The cloud comes in the *prior camera frame* (xyz_prior = T_init @ xyz_lidar); PnP on the returned
(xyz, uv) gives T_cam_prior and the answer is T_cam_prior @ T_init. Images of any size: the network runs
on a copy resized to its pixel budget (aspect kept, intrinsics rescaled) and uv is returned in the
original image's pixels.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from calib.errors import InputError, WeightsError
from calib.model.config import NetConfig, config_from_dict, get_config
from calib.model.network import CrossI2PNet, build_network
from calib.model.preprocess import image_to_tensor_array, resize_image, sample_points, uv_net_to_original
from calib.model.registry import DEFAULT_WEIGHTS, REGISTRY, WEIGHTS_DIR, sha256_of
from calib.types import CameraModel


@dataclass
class Correspondences:
    xyz: np.ndarray  # (M, 3) points in the frame of the cloud that was passed in
    uv: np.ndarray  # (M, 2) pixels in the ORIGINAL image
    weight: np.ndarray  # (M,) confidence in [0, 1]

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


class CrossI2PEstimator:
    """Weighted 2D-3D correspondences from one image and one cloud (batch size 1, deterministic)."""

    parallel_safe = True  # answers depend on the inputs alone: calib.frame_workers may run it on workers

    def __init__(self, net: CrossI2PNet, device: str = "cpu", weights_name: str = "", sha256: str = "",
                 seed: int = 0):
        self.net = net.to(device).eval()
        self.cfg: NetConfig = net.cfg
        self.device = device
        self.weights_name, self.sha256, self.seed = weights_name, sha256, seed
        self._image_memo: dict | None = None  # see one_image()

    @contextmanager
    def one_image(self):
        """Within this context the image side of the network (resize, encoder) is computed once per image
        array and reused: the start sweep asks about one frame from many starts. Same answers."""
        self._image_memo = {}
        try:
            yield self
        finally:
            self._image_memo = None

    def correspondences(self, image: np.ndarray, camera: CameraModel, xyz: np.ndarray,
                        intensity: np.ndarray | None) -> Correspondences:
        """image (H, W, 3) uint8 RGB; camera of that image; xyz (N, 3) metres in the prior camera frame;
        intensity (N,) in the sensor's units or None (normalised per scan here)."""
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(f"image must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}: convert it first")
        if (camera.width, camera.height) != (image.shape[1], image.shape[0]):
            raise InputError(
                f"camera is {camera.width}x{camera.height} but the image is {image.shape[1]}x{image.shape[0]}: "
                "pass the intrinsics of this image"
            )
        xyz = np.asarray(xyz, np.float32)
        if xyz.ndim != 2 or xyz.shape[1] != 3 or xyz.shape[0] < 100:
            raise InputError(f"xyz must be (N, 3) with N >= 100 points, got {xyz.shape}: check the scan")
        rng = np.random.default_rng(self.seed)  # same input -> same correspondences
        try:
            pts, inten, src = sample_points(xyz, intensity, self.cfg.num_points, self.cfg.voxel_m,
                                            self.cfg.max_range_m, rng)
        except ValueError as err:
            raise InputError(f"{err}: check the scan's units (metres) and contents") from err
        dev = self.device
        memo, key = self._image_memo, (id(image), camera.K.tobytes())
        with torch.no_grad():
            seen = None if memo is None else memo.get(key)
            if seen is None:
                img_net, cam_net, scale = resize_image(image, camera, self.cfg.image_area, self.cfg.image_multiple)
                img_t = torch.from_numpy(image_to_tensor_array(img_net))[None].to(dev)
                seen = (img_t, cam_net, scale, None if memo is None else self.net.image_encoder(img_t))
                if memo is not None:
                    memo[key] = seen
            img_t, cam_net, scale, maps = seen
            idx, uv_net, w = self.net.predict(
                img_t, torch.from_numpy(cam_net.K.astype(np.float32)).to(dev),
                torch.from_numpy(pts).to(dev), torch.from_numpy(inten).to(dev), image_maps=maps,
            )
        idx = idx.cpu().numpy()
        uv = uv_net_to_original(uv_net.cpu().numpy(), scale)
        return Correspondences(xyz[src[idx]].astype(np.float64), uv, np.clip(w.cpu().numpy(), 0, 1).astype(np.float64))

    def refine(self, corr: Correspondences, camera: CameraModel, T_cam_prior: np.ndarray,
               inliers: np.ndarray | None = None) -> np.ndarray:
        """D-PNP (the training solver) from a RANSAC pose: weighted LM on (a subset of) the correspondences.
        Only plumb_bob / undistorted cameras. Returns T_cam_prior (4, 4)."""
        from calib.model.dpnp import dpnp

        m = np.ones(len(corr), bool) if inliers is None else np.asarray(inliers, bool)
        if m.sum() < 6 or camera.distortion_model not in ("none", "plumb_bob"):
            return np.asarray(T_cam_prior, np.float64)
        D = torch.from_numpy(camera.D) if camera.is_distorted else None
        T = dpnp(torch.from_numpy(corr.xyz[m]), torch.from_numpy(corr.uv[m]), torch.from_numpy(corr.weight[m]),
                 torch.from_numpy(camera.K), D, T_init=torch.from_numpy(np.asarray(T_cam_prior, np.float64)))
        return T.detach().numpy()


def load_state(path: Path, expected_sha256: str | None) -> dict:
    if not path.is_file():
        raise WeightsError(f"weights file {path} not found: reinstall calib or pass --weights PATH")
    digest = sha256_of(path)
    if expected_sha256 and digest != expected_sha256:
        raise WeightsError(f"weights {path.name} sha256 {digest[:12]}... != registry {expected_sha256[:12]}...: "
                           "the file is corrupt or replaced; reinstall calib")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # pickle/zip errors: a corrupt or foreign file
        raise WeightsError(f"cannot read weights {path}: {err}; pass a file written by calib train") from err
    if not isinstance(state, dict) or "model" not in state:
        raise WeightsError(f"{path} is not a calib weights file (no 'model' entry): use best.pt of a calib train run")
    state["sha256"] = digest
    return state


def load_estimator(weights: str | None = None, device: str = "cpu", config: str | None = None) -> CrossI2PEstimator:
    """The shipped estimator (registry default), a registry name, or a local weights file (path overrides).

    ``config``: network config name for files that do not record theirs (calib's do); a mismatch with the
    file's recorded config raises WeightsError. Loading is strict (every tensor must fit)."""
    name = weights or DEFAULT_WEIGHTS
    if name in REGISTRY:
        entry = REGISTRY[name]
        state = load_state(WEIGHTS_DIR / entry["file"], entry["sha256"])
    else:
        state = load_state(Path(name), None)
        name = Path(name).name
    if "config" in state:
        cfg = config_from_dict(state["config"])
        if config is not None and config != cfg.name:
            raise WeightsError(f"weights {name} were trained with config {cfg.name!r}, not {config!r}: drop --config")
    else:
        cfg = get_config(config or "cpu")
    net = build_network(cfg)
    try:
        net.load_state_dict(state["model"], strict=True)
    except RuntimeError as err:
        raise WeightsError(f"weights {name} do not fit network config {cfg.name!r}: {str(err).splitlines()[0]}") from err
    return CrossI2PEstimator(net, device, name, state["sha256"])
