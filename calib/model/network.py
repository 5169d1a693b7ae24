"""CrossI2P network (paper Fig. 1): encoders -> superpoints/superpixels -> transformer -> in-view score,
coarse matching -> fine matching. Batch size 1; the cloud is in the prior camera frame (optical axes)."""

from __future__ import annotations

import torch
from torch import nn

from calib.model.config import NetConfig
from calib.model.encoders import (
    DGCNNEncoder,
    PointNet2Encoder,
    ResNetFPN,
    SuperpointGrouper,
    farthest_point_sample,
)
from calib.model.matcher import CrossTransformer, DirectionEncoding, FineMatcher, cell_centres, dual_softmax
from calib.model.sl import ProjectionHead

COARSE_STRIDE = 16
FINE_STRIDE = 4


class CrossI2PNet(nn.Module):
    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.cfg = cfg
        Enc = DGCNNEncoder if cfg.point_encoder == "dgcnn" else PointNet2Encoder
        self.point_encoder = Enc(cfg.num_fine, cfg.sa_k, cfg.fine_dim)
        self.grouper = SuperpointGrouper(cfg.num_superpoints, cfg.group_k, cfg.group_radius_m, cfg.fine_dim, cfg.dim)
        self.image_encoder = ResNetFPN(cfg.image_block, cfg.image_blocks, cfg.image_widths, cfg.stem_width,
                                       cfg.fine_dim, cfg.dim)
        self.pe = DirectionEncoding(cfg.dim, extra=1)  # shared by both modalities; extra = log range (0 for pixels)
        self.transformer = CrossTransformer(cfg.dim, cfg.heads, cfg.layers)
        self.inview = nn.Sequential(nn.Linear(cfg.dim, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, 1))
        if cfg.prior_inview:
            # where the prior puts the superpoint in this image (normalised, clipped): in view under the prior
            # is the best single cue of being in view, and the FOV differs per camera
            self.inview_prior = nn.Sequential(nn.Linear(4, 32), nn.GELU(), nn.Linear(32, 1))
        self.match_p = nn.Linear(cfg.dim, cfg.dim)
        self.match_q = nn.Linear(cfg.dim, cfg.dim)
        # learnable weight of the prior-direction term in the coarse similarity (0 when switched off)
        self.prior_gain = nn.Parameter(torch.tensor(10.0 if cfg.direction_prior else 0.0),
                                       requires_grad=cfg.direction_prior)
        self.fine = FineMatcher(cfg.fine_dim, cfg.dim, cfg.fine_window, COARSE_STRIDE // FINE_STRIDE)
        if cfg.use_sl:
            self.proj_p = ProjectionHead(cfg.dim, cfg.proj_dim)
            self.proj_i = ProjectionHead(cfg.dim, cfg.proj_dim)

    def shared_parameters(self) -> list[nn.Parameter]:
        """The last shared encoder layers: GradNorm balances the task gradients here."""
        return list(self.image_encoder.coarse_out.parameters()) + list(self.grouper.net[-3].parameters())

    # ------------------------------------------------------------------------------------------ pieces
    def structure(self, xyz: torch.Tensor) -> dict:
        """Fine points, superpoint centres and groups (no parameters; invariant to rigid motions of xyz)."""
        fine_idx = farthest_point_sample(xyz, self.cfg.num_fine)
        centre, g_idx, g_valid = self.grouper.group(xyz[fine_idx])
        return {"fine_idx": fine_idx, "centre": centre, "g_idx": g_idx, "g_valid": g_valid}

    def encode_points(self, xyz: torch.Tensor, inten: torch.Tensor, st: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (fine features (Nf, fine_dim), superpoint features (M, dim)) before the transformer."""
        fine_feat = self.point_encoder(xyz, inten, st["fine_idx"])
        sp = self.grouper(xyz[st["fine_idx"]], fine_feat, st["centre"], st["g_idx"], st["g_valid"])
        return fine_feat, sp

    def forward(self, img: torch.Tensor, K: torch.Tensor, xyz: torch.Tensor, inten: torch.Tensor,
                st: dict | None = None, image_maps: tuple | None = None) -> dict:
        """img (1, 3, H, W) normalised, H and W multiples of 16; K (3, 3) of that image; xyz (N, 3) metres in
        the prior camera frame; inten (N,) in [0, 1]."""
        st = st or self.structure(xyz)
        fine_feat, sp_enc = self.encode_points(xyz, inten, st)
        fine_map, coarse_map = image_maps if image_maps is not None else self.image_encoder(img)
        Hc, Wc = coarse_map.shape[-2:]
        q_enc = coarse_map[0].flatten(1).T  # (P, dim) superpixels, row-major
        pix = cell_centres(Hc, Wc, COARSE_STRIDE, img.device)
        rays = torch.stack([(pix[:, 0] - K[0, 2]) / K[0, 0], (pix[:, 1] - K[1, 2]) / K[1, 1], torch.ones_like(pix[:, 0])], -1)
        rays = rays / rays.norm(dim=-1, keepdim=True)
        c_xyz = xyz[st["fine_idx"]][st["centre"]]
        rng = c_xyz.norm(dim=-1, keepdim=True).clamp_min(1e-3)
        pe_p = self.pe(c_xyz / rng, torch.log(rng) / 4.0)
        pe_q = self.pe(rays.to(xyz.dtype), torch.zeros_like(rays[:, :1]))
        p, q = self.transformer(sp_enc, q_enc, pe_p, pe_q)
        sim = self.match_p(p) @ self.match_q(q).T / self.cfg.dim**0.5
        # the prior: a superpoint is likelier to match a superpixel whose ray is near its direction
        sim = sim + self.prior_gain * ((c_xyz / rng) @ rays.to(sim.dtype).T)
        return {
            **st, "fine_feat": fine_feat, "sp_enc": sp_enc, "q_enc": q_enc, "p": p, "q": q, "fine_map": fine_map,
            "coarse_hw": (Hc, Wc), "pix": pix, "inview_logit": self._inview(p, c_xyz, K, img.shape[-2:]), "sim": sim,
            "prob": dual_softmax(sim, self.cfg.coarse_temp), "c_xyz": c_xyz,
        }

    def _inview(self, p: torch.Tensor, c_xyz: torch.Tensor, K: torch.Tensor, hw) -> torch.Tensor:
        logit = self.inview(p)[:, 0]
        if not self.cfg.prior_inview:
            return logit
        z = c_xyz[:, 2]
        zc = z.abs().clamp_min(0.1)
        u = (K[0, 0] * c_xyz[:, 0] / zc + K[0, 2]) / hw[1] * 2 - 1
        v = (K[1, 1] * c_xyz[:, 1] / zc + K[1, 2]) / hw[0] * 2 - 1
        f = torch.stack([u.clamp(-4, 4), v.clamp(-4, 4), (z > 0).to(p.dtype), torch.log(zc) / 4], -1)
        return logit + self.inview_prior(f)[:, 0]

    def fine_match(self, out: dict, sel: torch.Tensor, cells: torch.Tensor) -> dict:
        """Fine matching for superpoints ``sel`` (S,) matched to superpixel indices ``cells`` (S,).

        Returns fine point indices into the *input points* (S, k), validity (S, k), uv_net (S, k, 2),
        logits (S, k, L), window grid (S, L, 2)."""
        Wc = out["coarse_hw"][1]
        g = out["g_idx"][sel]  # (S, k) into fine points
        cells_yx = torch.stack([cells // Wc, cells % Wc], -1)
        uv, logits, grid = self.fine(out["fine_map"], out["fine_feat"][g], out["p"][sel], cells_yx)
        return {"point_idx": out["fine_idx"][g], "fine_idx_g": g, "valid": out["g_valid"][sel], "uv": uv,
                "logits": logits, "grid": grid}

    def coarse_uv(self, out: dict, sel: torch.Tensor) -> torch.Tensor:
        """Single-stage ablation: expected superpixel centre under the row softmax, (S, 2) network px."""
        w = torch.softmax(out["sim"][sel] / self.cfg.coarse_temp, 1)
        return w @ out["pix"]

    @torch.no_grad()
    def predict(self, img, K, xyz, inten, top_k: int | None = None, image_maps: tuple | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Inference: (point index into xyz (M,), uv_net (M, 2), weight (M,) in [0, 1])."""
        out = self.forward(img, K, xyz, inten, image_maps=image_maps)
        top_k = top_k or self.cfg.top_k
        best, cell = out["prob"].max(dim=1)
        inview = torch.sigmoid(out["inview_logit"])
        score = inview * (best / best.max().clamp_min(1e-12)).sqrt()
        # superpoints the in-view head believes are in the image (a 360 deg scan is mostly outside it):
        # RANSAC samples uniformly, so out-of-view matches cost far more than their weight says
        n_in = int((inview >= self.cfg.inview_threshold).sum())
        n_sel = max(min(top_k, n_in), min(self.cfg.min_matches, score.shape[0]))
        sel = torch.argsort(score, descending=True)[:n_sel]
        if not self.cfg.two_stage:
            idx = out["fine_idx"][out["centre"][sel]]
            return idx, self.coarse_uv(out, sel), score[sel]
        fm = self.fine_match(out, sel, cell[sel])
        peak = torch.softmax(fm["logits"], -1).max(-1).values  # (S, k)
        conf = score[sel][:, None] * (peak / peak.max().clamp_min(1e-12)).sqrt()
        conf = conf * fm["valid"]
        idx, uv, w = fm["point_idx"].flatten(), fm["uv"].reshape(-1, 2), conf.flatten()
        keep = w > 0
        idx, uv, w = idx[keep], uv[keep], w[keep]
        # a fine point can sit in several groups: keep its most confident match
        order = torch.argsort(w, descending=True)
        idx, uv, w = idx[order], uv[order], w[order]
        uniq, first = _first_occurrence(idx)
        return idx[first], uv[first], w[first]


def _first_occurrence(idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    uniq, inv = torch.unique(idx, return_inverse=True)
    pos = torch.arange(idx.shape[0], device=idx.device)
    first = torch.full((uniq.shape[0],), idx.shape[0], dtype=torch.long, device=idx.device)
    first.scatter_reduce_(0, inv, pos, reduce="amin")
    return uniq, first


def build_network(cfg: NetConfig) -> CrossI2PNet:
    return CrossI2PNet(cfg)
