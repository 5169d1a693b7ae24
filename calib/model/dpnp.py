"""D-PNP (paper Sec. 3.4, Eq. 15): differentiable weighted PnP.

    T* = argmin_T  1/2 sum_i w_i || pi(T P_i) - u_i ||^2                                   (Eq. 15)

Forward: EPnP initialisation (OpenCV) unless a start is given, then Levenberg-Marquardt on SE(3) in float64
without a graph. Backward by implicit differentiation: at the optimum the gradient g(delta=0; x) of the
cost in the tangent space vanishes, so one exact Newton step

    delta = -H^{-1} g(0; x),  H = d^2E/d delta^2 (exact, detached),  T = exp(delta) T*

has the value T* and, by the implicit function theorem, the exact derivative dT*/dx = -H^{-1} dg/dx for
every input x (points, pixels, weights, intrinsics). Tangent convention: calib.geometry.se3.perturb,
R <- exp(w) R, t <- t + v, delta = [w, v].
"""

from __future__ import annotations

import numpy as np
import torch

from calib.geometry.torch_ops import project_t, so3_exp_t


def _apply_delta(R: torch.Tensor, t: torch.Tensor, delta: torch.Tensor):
    return so3_exp_t(delta[:3]) @ R, t + delta[3:]


def _cost(delta, R, t, xyz, uv, w, K, D):
    Rn, tn = _apply_delta(R, t, delta)
    proj, _ = project_t(xyz @ Rn.T + tn, K, D)
    r = proj - uv
    return 0.5 * (w[:, None] * r * r).sum()


def _epnp_init(xyz: np.ndarray, uv: np.ndarray, w: np.ndarray, K: np.ndarray, D: np.ndarray | None) -> np.ndarray:
    import cv2  # local: only the no-start path needs OpenCV

    keep = np.argsort(-w)[: max(6, int(0.5 * len(w)))]  # the better half carries EPnP
    ok, rvec, tvec = cv2.solvePnP(
        xyz[keep].reshape(-1, 1, 3), uv[keep].reshape(-1, 1, 2), K, None if D is None else D, flags=cv2.SOLVEPNP_EPNP
    )
    T = np.eye(4)
    if ok:
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.reshape(3)
    return T


def _residuals(delta, R, t, xyz, uv, K, D):
    Rn, tn = _apply_delta(R, t, delta)
    proj, _ = project_t(xyz @ Rn.T + tn, K, D)
    return (proj - uv).reshape(-1)


def solve_lm(xyz, uv, w, K, D, T0: torch.Tensor, iters: int = 50, tol: float = 1e-14) -> torch.Tensor:
    """Levenberg-Marquardt (Gauss-Newton normal equations, Jacobian by vectorised autograd) on Eq. 15
    from T0 (4, 4); no graph; float64. Returns T (4, 4)."""
    R, t = T0[:3, :3].clone(), T0[:3, 3].clone()
    w2 = w.repeat_interleave(2)
    zero = torch.zeros(6, dtype=xyz.dtype, device=xyz.device)
    lam = 1e-3
    r = _residuals(zero, R, t, xyz, uv, K, D)
    E = float((w2 * r * r).sum())
    for _ in range(iters):
        J = torch.autograd.functional.jacobian(
            lambda d, R=R, t=t: _residuals(d, R, t, xyz, uv, K, D), zero, vectorize=True
        )
        H = J.T @ (w2[:, None] * J)
        g = J.T @ (w2 * r)
        step = None
        for _try in range(10):
            A = H + lam * torch.diag(torch.diagonal(H).clamp_min(1e-9))
            try:
                cand = -torch.linalg.solve(A, g)
            except RuntimeError:
                lam *= 10
                continue
            r_new = _residuals(cand, R, t, xyz, uv, K, D)
            E_new = float((w2 * r_new * r_new).sum())
            if np.isfinite(E_new) and E_new <= E:
                step = cand
                break
            lam *= 10
        if step is None:
            break
        R, t = _apply_delta(R, t, step)
        r = _residuals(zero, R, t, xyz, uv, K, D)
        E = float((w2 * r * r).sum())
        lam = max(lam / 10, 1e-9)
        if float(step.norm()) < tol:
            break
    T = torch.eye(4, dtype=xyz.dtype, device=xyz.device)
    T[:3, :3], T[:3, 3] = R, t
    return T


def dpnp(
    xyz: torch.Tensor,
    uv: torch.Tensor,
    w: torch.Tensor,
    K: torch.Tensor,
    D: torch.Tensor | None = None,
    T_init: torch.Tensor | None = None,
    iters: int = 50,
) -> torch.Tensor:
    """Differentiable weighted PnP: T_cam_pts (4, 4) float64 with gradients to xyz, uv, w and K.

    xyz: (N, 3) points in their frame; uv: (N, 2) pixels of the (distorted, plumb_bob D) image;
    w: (N,) >= 0 weights; K: (3, 3). T_init: (4, 4) start (else EPnP on the higher-weighted half). N >= 4
    non-degenerate correspondences; with fewer the result is meaningless (the caller checks).
    """
    dt = torch.float64
    xyz, uv, w, K = xyz.to(dt), uv.to(dt), w.to(dt), K.to(dt)
    D = None if D is None else D.to(dt)
    with torch.no_grad():
        if T_init is None:
            T0 = torch.from_numpy(
                _epnp_init(xyz.detach().cpu().numpy(), uv.detach().cpu().numpy(), w.detach().cpu().numpy(), K.detach().cpu().numpy(),
                           None if D is None else D.detach().cpu().numpy())
            ).to(xyz.device)
        else:
            T0 = T_init.detach().to(dt).to(xyz.device)
        T_star = solve_lm(xyz.detach(), uv.detach(), w.detach(), K.detach(), None if D is None else D.detach(), T0,
                          iters)
    R, t = T_star[:3, :3], T_star[:3, 3]
    zero = torch.zeros(6, dtype=dt, device=xyz.device, requires_grad=True)
    with torch.enable_grad():
        g = torch.autograd.grad(_cost(zero, R, t, xyz, uv, w, K, D), zero, create_graph=True)[0]
    H = torch.autograd.functional.hessian(
        lambda d: _cost(d, R, t, xyz.detach(), uv.detach(), w.detach(), K.detach(), None if D is None else D.detach()),
        torch.zeros(6, dtype=dt, device=xyz.device),
    )
    delta = -torch.linalg.solve(H, g)  # value ~0 at the optimum; carries the implicit gradient
    Rn, tn = _apply_delta(R, t, delta)
    top = torch.cat([Rn, tn[:, None]], 1)
    return torch.cat([top, torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=dt, device=xyz.device)], 0)


def pose_loss(T: torch.Tensor, T_gt: torch.Tensor, lam_t: float) -> torch.Tensor:
    """L_pose = ||R - R_gt||_F^2 + lambda ||t - t_gt||^2 (Eq. 16)."""
    return ((T[:3, :3] - T_gt[:3, :3]) ** 2).sum() + lam_t * ((T[:3, 3] - T_gt[:3, 3]) ** 2).sum()


def reproj_loss(T: torch.Tensor, T_gt: torch.Tensor, xyz: torch.Tensor, K: torch.Tensor, D, scale_px: float) -> torch.Tensor:
    """L_reproj (Eq. 17): mean squared distance, in units of ``scale_px``, between the points projected with
    the estimate and with the truth (Huber beyond one unit so a bad early solve cannot blow up)."""
    xyz = xyz.to(T.dtype)
    uv_p, z_p = project_t(xyz @ T[:3, :3].T + T[:3, 3], K.to(T.dtype), D)
    uv_g, z_g = project_t(xyz @ T_gt[:3, :3].T + T_gt[:3, 3], K.to(T.dtype), D)
    ok = (z_p > 0.5) & (z_g > 0.5)
    if not bool(ok.any()):
        return T.new_zeros(())
    d = ((uv_p[ok] - uv_g[ok]) / scale_px).norm(dim=-1)
    return torch.where(d < 1, 0.5 * d * d, d - 0.5).mean()
