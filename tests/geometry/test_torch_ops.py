import numpy as np
import torch

from calib.geometry.camera import project_points
from calib.geometry.se3 import so3_exp
from calib.geometry.torch_ops import project_t, so3_exp_t
from calib.types import CameraModel


def test_so3_exp_t_matches_numpy_and_has_gradient_at_zero():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(10, 3))
    R = so3_exp_t(torch.tensor(w))
    for i in range(10):
        assert np.allclose(R[i].numpy(), so3_exp(w[i]), atol=1e-12)
    w0 = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    so3_exp_t(w0)[0, 1].backward()
    assert torch.isfinite(w0.grad).all() and abs(w0.grad[2].item() + 1.0) < 1e-9


def test_project_t_matches_numpy():
    K = np.array([[700.0, 0, 600], [0, 700, 180], [0, 0, 1]])
    D = np.array([-0.3, 0.1, 0.001, -0.002, 0.01])
    cam = CameraModel(K, D, 1200, 360)
    rng = np.random.default_rng(1)
    xyz = np.stack([rng.uniform(-5, 5, 50), rng.uniform(-1, 1, 50), rng.uniform(4, 30, 50)], 1)
    uv_t, z = project_t(torch.tensor(xyz), torch.tensor(K), torch.tensor(D))
    uv, _ = project_points(xyz, cam)
    assert np.allclose(uv_t.numpy(), uv, atol=1e-8)
