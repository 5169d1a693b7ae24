"""Training losses of one sample: L_contrast (Eq. 7), L_match (coarse + fine, Sec. 3.3), L_proj (Eq. 18).

Labels come from calib.train.data.make_sample (ground-truth projection of every input point).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from calib.geometry.torch_ops import so3_exp_t
from calib.model.dpnp import dpnp, pose_loss, reproj_loss
from calib.model.network import COARSE_STRIDE, CrossI2PNet
from calib.model.sl import contrast_loss


def _random_rigid(rng: np.random.Generator, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    w = torch.tensor(rng.normal(0, 0.15, 3), dtype=like.dtype, device=like.device)  # ~9 deg per axis
    return so3_exp_t(w), torch.tensor(rng.normal(0, 0.5, 3), dtype=like.dtype, device=like.device)


def sample_losses(net: CrossI2PNet, b: dict, rng: np.random.Generator) -> tuple[dict, dict]:
    """Task losses {contrast, match, proj} (only the enabled ones) and scalar logs for one sample ``b``
    (torch tensors from make_sample)."""
    cfg = net.cfg
    xyz, inten, K = b["xyz"], b["inten"], b["K"]
    out = net(b["img"][None], K, xyz, inten)
    centre_pts = out["fine_idx"][out["centre"]]  # superpoint centres as input-point indices
    vis_c = b["vis"][centre_pts]
    uv_c = b["uv_gt"][centre_pts]
    Hc, Wc = out["coarse_hw"]
    cell = (uv_c[:, 1] // COARSE_STRIDE).long().clamp(0, Hc - 1) * Wc + (uv_c[:, 0] // COARSE_STRIDE).long().clamp(0, Wc - 1)
    logs: dict = {"n_vis": float(vis_c.sum())}
    losses: dict = {}

    # --- L_match: in-view score, coarse superpoint-superpixel, fine point-pixel ---------------------
    pos = vis_c.float()
    pw = ((1 - pos).sum() / pos.sum().clamp_min(1)).clamp(0.2, 5.0)
    l_inview = F.binary_cross_entropy_with_logits(out["inview_logit"], pos, pos_weight=pw)
    sel = torch.nonzero(vis_c).flatten()
    l_coarse = out["sim"].new_zeros(())
    l_fine = out["sim"].new_zeros(())
    corr = None
    if sel.numel() >= 4:
        l_coarse = -torch.log(out["prob"][sel, cell[sel]] + 1e-6).mean()
        logs["coarse_acc"] = float((out["prob"][sel].argmax(1) == cell[sel]).float().mean())
        if cfg.two_stage:
            fm = net.fine_match(out, sel, cell[sel])  # teacher forcing: windows at the true superpixels
            pidx = fm["point_idx"]
            gt = b["uv_gt"][pidx]  # (S, k, 2)
            ok = fm["valid"] & b["vis"][pidx]
            grid = fm["grid"]  # (S, L, 2)
            lo, hi = grid.min(1).values[:, None, :], grid.max(1).values[:, None, :]
            ok &= ((gt >= lo - 2) & (gt <= hi + 2)).all(-1)
            if ok.any():
                d2 = ((grid[:, None, :, :] - gt[:, :, None, :]) ** 2).sum(-1)  # (S, k, L)
                nearest = d2.argmin(-1)
                ce = F.cross_entropy(fm["logits"][ok], nearest[ok])
                err = (fm["uv"][ok] - gt[ok]).norm(dim=-1) / 4.0  # in fine pixels
                l_fine = ce + torch.where(err < 1, 0.5 * err**2, err - 0.5).mean()
                logs["fine_px"] = float(err.detach().mean() * 4.0)
                peak = torch.softmax(fm["logits"], -1).max(-1).values
                wgt = torch.sigmoid(out["inview_logit"][sel])[:, None] * peak
                corr = (xyz[pidx][ok], fm["uv"][ok], wgt[ok], b["uv_gt"][pidx][ok])
        else:
            uv = net.coarse_uv(out, sel)
            corr = (out["c_xyz"][sel], uv, torch.sigmoid(out["inview_logit"][sel]), uv_c[sel])
    losses["match"] = l_inview + l_coarse + l_fine
    logs.update(inview=float(l_inview.detach()), coarse=float(l_coarse.detach()), fine=float(l_fine.detach()))

    # --- L_contrast (Eq. 1-7): the cloud under t1 (as given) and t2 (another rigid motion) ----------
    if cfg.use_sl:
        R2, t2 = _random_rigid(rng, xyz)
        _, sp2 = net.encode_points(xyz @ R2.T + t2, inten, out)
        z1, z2 = net.proj_p(out["sp_enc"]), net.proj_p(sp2)
        order = torch.cat([sel, torch.nonzero(~vis_c).flatten()])  # in-view superpoints first
        h = z1.new_zeros(0, cfg.proj_dim)
        if sel.numel() >= 2:
            # image features at the GT projections of the in-view superpoint centres (bilinear)
            q = out["q_enc"].T.reshape(1, -1, Hc, Wc)
            g = torch.stack([(uv_c[sel, 0] + 0.5) / (Wc * COARSE_STRIDE) * 2 - 1,
                             (uv_c[sel, 1] + 0.5) / (Hc * COARSE_STRIDE) * 2 - 1], -1)
            hq = F.grid_sample(q, g[None, None], align_corners=False)[0, :, 0].T
            h = net.proj_i(hq)
        c = contrast_loss(z1[order], z2[order], h, cfg.tau)
        losses["contrast"] = c["contrast"]
        logs.update(imid=float(c["imid"].detach()), cmid=float(c["cmid"].detach()))

    # --- L_proj (Eq. 16-18) through D-PNP -----------------------------------------------------------
    if cfg.use_dpnp and corr is not None and corr[0].shape[0] >= 8:
        p3, uv, w, uv_true = corr
        T_gt = torch.as_tensor(b["T_gt"], dtype=torch.float64).to(xyz.device)
        D = b["D"] if b["D"].numel() else None
        try:
            # start at the truth: the implicit gradient depends only on the optimum reached, and this
            # finds the optimum of the basin the true pose sits in
            T = dpnp(p3, uv, w / w.sum().clamp_min(1e-9) * w.shape[0], K, D, T_init=T_gt, iters=cfg.dpnp_iters)
            if torch.isfinite(T).all():
                lp = pose_loss(T, T_gt, cfg.lambda_pose_t)
                lr = reproj_loss(T, T_gt, p3.detach(), K, D, scale_px=float(COARSE_STRIDE))
                losses["proj"] = (lp.clamp(max=10.0) + lr).float()
                logs.update(pose=float(lp.detach()), reproj=float(lr.detach()))
        except RuntimeError:  # singular Hessian (degenerate correspondences): skip this sample's L_proj
            pass
    return losses, logs
