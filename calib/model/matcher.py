"""Two-stage registration matching (paper Sec. 3.3): transformer, in-view score, coarse and fine matching.

Positional encodings share one Fourier embedding of the *viewing direction* in the (prior) camera frame:
a superpoint's direction xyz/|xyz| and a superpixel's ray K^-1 [u, v, 1] live in the same space, so the
transformer can use the prior ("this point projects near there") from the first step; points add log range.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class DirectionEncoding(nn.Module):
    """Fourier features of a unit direction (N, 3) (+ optional extra scalars) -> (N, dim)."""

    def __init__(self, dim: int, num_freq: int = 6, extra: int = 0):
        super().__init__()
        self.register_buffer("freqs", (2.0 ** torch.arange(num_freq)) * math.pi, persistent=False)
        self.proj = nn.Sequential(nn.Linear(3 * 2 * num_freq + 3 + extra, dim), nn.GELU(), nn.Linear(dim, dim))

    def forward(self, d: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        x = d[..., None] * self.freqs  # (N, 3, F)
        feats = [d, torch.sin(x).flatten(1), torch.cos(x).flatten(1)]
        if extra is not None:
            feats.append(extra)
        return self.proj(torch.cat(feats, -1))


class AttnBlock(nn.Module):
    """Pre-norm multi-head attention + FFN (Eq. 9-12): self-attention when x is y, cross otherwise."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.nq, self.nk = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.ff = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, 2 * dim), nn.GELU(), nn.Linear(2 * dim, dim))

    def forward(self, x: torch.Tensor, y: torch.Tensor, pe_x: torch.Tensor, pe_y: torch.Tensor) -> torch.Tensor:
        q = self.nq(x) + pe_x
        k = self.nk(y) + pe_y
        x = x + self.attn(q[None], k[None], self.nk(y)[None], need_weights=False)[0][0]
        return x + self.ff(x)


class CrossTransformer(nn.Module):
    """layers x [self(points), self(pixels), cross(points <- pixels), cross(pixels <- points)]."""

    def __init__(self, dim: int, heads: int, layers: int):
        super().__init__()
        self.blocks = nn.ModuleList(
            nn.ModuleList([AttnBlock(dim, heads) for _ in range(4)]) for _ in range(layers)
        )

    def forward(self, p, q, pe_p, pe_q):
        for sp, sq, cp, cq in self.blocks:
            p = sp(p, p, pe_p, pe_p)
            q = sq(q, q, pe_q, pe_q)
            p, q = cp(p, q, pe_p, pe_q), cq(q, p, pe_q, pe_p)
        return p, q


def dual_softmax(sim: torch.Tensor, temp: float) -> torch.Tensor:
    """Matching probability (M, P) = softmax over pixels x softmax over points (LoFTR)."""
    return torch.softmax(sim / temp, 1) * torch.softmax(sim / temp, 0)


def cell_centres(h: int, w: int, stride: int, device=None) -> torch.Tensor:
    """(h*w, 2) network-pixel centres (u, v) of the stride-``stride`` cells, row-major."""
    ys, xs = torch.meshgrid(torch.arange(h, device=device), torch.arange(w, device=device), indexing="ij")
    return torch.stack([(xs.flatten() + 0.5) * stride - 0.5, (ys.flatten() + 0.5) * stride - 0.5], -1).float()


class FineMatcher(nn.Module):
    """Second stage: inside a matched (superpoint, superpixel) pair, each grouped fine point is matched to
    the fine (stride-4) pixels of a window of ``window`` x ``window`` cells around the superpixel; sub-pixel
    position by soft-argmax over the window."""

    def __init__(self, fine_dim: int, dim: int, window: int, ratio: int = 4):
        super().__init__()
        self.window, self.ratio = window, ratio
        self.q = nn.Sequential(nn.Linear(fine_dim + dim, fine_dim), nn.GELU(), nn.Linear(fine_dim, fine_dim))
        self.temp = nn.Parameter(torch.tensor(math.log(10.0)))

    def forward(self, fine_map, fine_feat_groups, sp_feat, cells_yx):
        """fine_map (1, C, H4, W4); fine_feat_groups (S, k, C); sp_feat (S, dim); cells_yx (S, 2) long.

        Returns uv_net (S, k, 2) network pixels, logits (S, k, L) over the window, window pixel centres
        (S, L, 2) in network pixels.
        """
        C, H4, W4 = fine_map.shape[1:]
        r, half = self.ratio, self.window // 2
        pad = half * r
        fm = F.pad(fine_map[0], (pad, pad, pad, pad))
        side = self.window * r
        ar = torch.arange(side, device=fine_map.device)
        top = cells_yx[:, 0] * r  # padded coordinates of the window's top-left
        left = cells_yx[:, 1] * r
        Y = (top[:, None] + ar)[:, :, None].expand(-1, side, side)
        X = (left[:, None] + ar)[:, None, :].expand(-1, side, side)
        win = fm[:, Y, X].permute(1, 2, 3, 0).reshape(cells_yx.shape[0], side * side, C)  # (S, L, C)
        k = fine_feat_groups.shape[1]
        q = self.q(torch.cat([fine_feat_groups, sp_feat[:, None, :].expand(-1, k, -1)], -1))
        logits = torch.einsum("skc,slc->skl", q, win) / math.sqrt(C) * self.temp.exp()
        prob = torch.softmax(logits, -1)
        # window fine-pixel centres in network pixels (pixel-centre aligned stride-4 grid)
        ux = ((left[:, None, None] + ar[None, None, :] - pad).float() + 0.5) * r - 0.5
        vy = ((top[:, None, None] + ar[None, :, None] - pad).float() + 0.5) * r - 0.5
        grid = torch.stack([ux.expand(-1, side, side), vy.expand(-1, side, side)], -1).reshape(-1, side * side, 2)
        uv = torch.einsum("skl,sld->skd", prob, grid)
        return uv, logits, grid
