"""D-PNP recovers a known pose and its implicit gradient matches finite differences (float64)."""

import numpy as np
import torch

from calib.geometry.se3 import R_from_rpy
from calib.model.dpnp import dpnp, pose_loss


def _scene(n=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    xyz = torch.randn(n, 3, generator=g, dtype=torch.float64) * 3 + torch.tensor([0.0, 0.0, 12.0], dtype=torch.float64)
    K = torch.tensor([[600.0, 0, 320], [0, 610.0, 200], [0, 0, 1]], dtype=torch.float64)
    R = torch.from_numpy(R_from_rpy(0.1, -0.25, 0.3))
    t = torch.tensor([0.4, -0.2, 1.0], dtype=torch.float64)
    pc = xyz @ R.T + t
    uv = torch.stack([600 * pc[:, 0] / pc[:, 2] + 320, 610 * pc[:, 1] / pc[:, 2] + 200], 1)
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3], T[:3, 3] = R, t
    return xyz, uv, K, T


def test_recovers_pose_from_exact_correspondences_without_a_start():
    xyz, uv, K, T = _scene()
    w = torch.rand(xyz.shape[0], dtype=torch.float64) + 0.5
    T_est = dpnp(xyz, uv, w, K)  # EPnP start, LM
    assert torch.allclose(T_est, T, atol=1e-8)
    assert float(pose_loss(T_est, T, 1.0).detach()) < 1e-12


def test_plumb_bob_distortion():
    xyz, _, K, T = _scene()
    from calib.geometry.torch_ops import project_t

    D = torch.tensor([-0.1, 0.02, 0.001, -0.001, 0.0], dtype=torch.float64)
    uv, _ = project_t(xyz @ T[:3, :3].T + T[:3, 3], K, D)
    T_est = dpnp(xyz, uv, torch.ones(xyz.shape[0], dtype=torch.float64), K, D, T_init=torch.eye(4, dtype=torch.float64))
    assert torch.allclose(T_est, T, atol=1e-7)


def test_gradient_matches_finite_differences():
    xyz, uv, K, T = _scene(n=7, seed=1)
    g = torch.Generator().manual_seed(2)
    uv = (uv + torch.randn(uv.shape, generator=g, dtype=torch.float64)).requires_grad_(True)  # non-zero residuals
    w = (torch.rand(7, generator=g, dtype=torch.float64) + 0.5).requires_grad_(True)
    p = xyz.clone().requires_grad_(True)
    f = lambda u, ww, pp: dpnp(pp, u, ww, K, T_init=T)  # noqa: E731  (start near the optimum: few LM steps)
    assert torch.autograd.gradcheck(f, (uv, w, p), eps=1e-6, atol=1e-5, fast_mode=True)
    assert torch.autograd.gradcheck(f, (uv, w, p.detach()), eps=1e-6, atol=1e-5)  # full Jacobian, pixels and weights


def test_gradient_points_towards_the_truth():
    xyz, uv, K, T = _scene(seed=3)
    uv_bad = uv.clone()
    uv_bad[0] += torch.tensor([25.0, -15.0], dtype=torch.float64)  # one wrong correspondence
    w = torch.ones(xyz.shape[0], dtype=torch.float64, requires_grad=True)
    loss = pose_loss(dpnp(xyz, uv_bad, w, K, T_init=T), T, 1.0)
    loss.backward()
    assert w.grad[0] > 0 and w.grad[0] == w.grad.max()  # lowering the wrong one's weight helps most
    assert np.isfinite(w.grad.numpy()).all()
