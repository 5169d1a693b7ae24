"""The inference contract: any image size in, correspondences in original pixels out."""

import numpy as np
import pytest
import torch

from calib.model.api import CrossI2PEstimator
from calib.model.config import get_config
from calib.model.network import build_network
from calib.types import CameraModel


@pytest.fixture(scope="module")
def estimator():
    torch.manual_seed(0)
    return CrossI2PEstimator(build_network(get_config("tiny")))


def _cloud(n=5000, seed=0):
    rng = np.random.default_rng(seed)
    xyz = np.concatenate([rng.uniform([-20, -2, 2], [20, 2, 40], (n // 2, 3)),
                          rng.uniform([-40, -3, -40], [40, 3, 40], (n // 2, 3))]).astype(np.float32)
    return xyz, rng.uniform(0, 255, n).astype(np.float32)


@pytest.mark.parametrize("w,h", [(1242, 375), (1920, 1200), (1600, 900)])
def test_any_image_size_returns_original_pixels(estimator, w, h):
    cam = CameraModel(np.array([[0.7 * w, 0, w / 2], [0, 0.7 * w, h / 2], [0, 0, 1]]), np.zeros(5), w, h, "none")
    img = np.random.default_rng(1).integers(0, 255, (h, w, 3), dtype=np.uint8)
    xyz, inten = _cloud()
    c = estimator.correspondences(img, cam, xyz, inten)
    assert len(c) > 0 and c.uv.shape == (len(c), 2) and c.xyz.shape == (len(c), 3)
    # uv lies in the original image (the fine windows reach at most one coarse cell beyond the border)
    margin = 16 / (np.sqrt(64 * 192 / (w * h)))
    assert c.uv[:, 0].min() > -margin and c.uv[:, 0].max() < w + margin
    assert c.uv[:, 1].min() > -margin and c.uv[:, 1].max() < h + margin
    assert np.all((c.weight >= 0) & (c.weight <= 1))
    # returned points are input points (exact, in the frame passed in)
    d = np.min(np.linalg.norm(c.xyz[:20, None, :] - xyz[None, :, :], axis=2), axis=1)
    assert np.all(d == 0)
    c2 = estimator.correspondences(img, cam, xyz, inten)  # deterministic
    assert np.array_equal(c.uv, c2.uv)


def test_bad_inputs_raise_input_error(estimator):
    from calib.errors import InputError

    cam = CameraModel(np.eye(3), np.zeros(5), 100, 50, "none")
    with pytest.raises(InputError, match="uint8"):
        estimator.correspondences(np.zeros((50, 100, 3), np.float32), cam, _cloud()[0], None)
    with pytest.raises(InputError, match="camera is 100x50"):
        estimator.correspondences(np.zeros((60, 100, 3), np.uint8), cam, _cloud()[0], None)
    with pytest.raises(InputError, match="N >= 100"):
        estimator.correspondences(np.zeros((50, 100, 3), np.uint8), cam, np.zeros((10, 3), np.float32), None)


def test_paper_encoders_run_at_tiny_size():
    """The paper config's DGCNN and bottleneck ResNet, shrunk: same code path, seconds not minutes."""
    cfg = get_config("tiny", point_encoder="dgcnn", image_block="bottleneck", sa_k=8)
    net = build_network(cfg).eval()
    xyz, inten = _cloud(cfg.num_points)
    K = torch.tensor([[100.0, 0, 96], [0, 100.0, 32], [0, 0, 1]])
    idx, uv, w = net.predict(torch.randn(1, 3, 64, 192), K, torch.from_numpy(xyz), torch.from_numpy(inten / 255))
    assert idx.shape[0] == uv.shape[0] == w.shape[0] > 0
