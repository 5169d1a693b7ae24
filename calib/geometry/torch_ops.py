"""Torch versions of the geometry the network needs, differentiable, matching calib.geometry in numpy.

Imported only by calib/model and calib/train (io/export/fuse stay torch-free).
"""

from __future__ import annotations

import torch


def hat_t(w: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) skew-symmetric matrices."""
    zero = torch.zeros_like(w[..., 0])
    return torch.stack(
        [
            torch.stack([zero, -w[..., 2], w[..., 1]], -1),
            torch.stack([w[..., 2], zero, -w[..., 0]], -1),
            torch.stack([-w[..., 1], w[..., 0], zero], -1),
        ],
        -2,
    )


def so3_exp_t(w: torch.Tensor) -> torch.Tensor:
    """Rodrigues for (..., 3) rotation vectors -> (..., 3, 3); smooth at 0 (Taylor branch)."""
    theta2 = (w * w).sum(-1, keepdim=True).unsqueeze(-1)
    theta = torch.sqrt(theta2.clamp_min(1e-20))
    small = theta2 < 1e-8
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2.clamp_min(1e-20))
    W = hat_t(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(W.shape)
    return eye + a * W + b * (W @ W)


def se3_apply_t(R: torch.Tensor, t: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
    """Apply (R (3,3), t (3,)) to points (N, 3)."""
    return xyz @ R.transpose(-1, -2) + t


def project_t(xyz_cam: torch.Tensor, K: torch.Tensor, D: torch.Tensor | None = None, min_z: float = 1e-3):
    """Pinhole + plumb_bob (k1 k2 p1 p2 [k3]) projection of (N, 3) optical-frame points.

    Returns (uv (N, 2), z (N,)). z is clamped below at ``min_z`` for the division only, so gradients stay
    finite for points behind the camera; callers mask them with z.
    """
    z = xyz_cam[:, 2]
    zc = z.clamp_min(min_z)
    x = xyz_cam[:, 0] / zc
    y = xyz_cam[:, 1] / zc
    if D is not None and D.numel() > 0:
        d = torch.zeros(5, dtype=xyz_cam.dtype, device=xyz_cam.device)
        d[: min(5, D.numel())] = D.reshape(-1)[:5]
        k1, k2, p1, p2, k3 = d
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        x, y = (
            x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
        )
    u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
    v = K[1, 1] * y + K[1, 2]
    return torch.stack([u, v], -1), z
