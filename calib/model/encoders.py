"""Encoders: image ResNet + feature pyramid, point encoders (set abstraction or DGCNN), superpoints.

Batch size is 1 throughout (the paper trains at batch size 1); point tensors are (N, C), images (1, C, H, W).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from calib._jit import compiled


# ----------------------------------------------------------------------------------------------- points
@compiled
def _farthest_point_sample(x, y, z, m, start):  # pragma: no cover (compiled)
    n = x.shape[0]
    idx = np.empty(m, np.int64)
    dist = np.full(n, np.inf, np.float32)
    cur = start
    for i in range(m):
        idx[i] = cur
        cx, cy, cz = x[cur], y[cur], z[cur]
        for j in range(n):  # (a loop of its own, vectorised)
            dx, dy, dz = x[j] - cx, y[j] - cy, z[j] - cz
            d = dx * dx + dy * dy + dz * dz  # float32, summed left to right (no fused multiply-add)
            dist[j] = min(dist[j], d)
        best, arg = dist[0], 0
        for j in range(1, n):
            if dist[j] > best:  # the first index of the largest, as np.argmax
                best, arg = dist[j], j
        cur = arg
    return idx


def farthest_point_sample(xyz: torch.Tensor, m: int, start: int = 0) -> torch.Tensor:
    """Indices (m,) of farthest point sampling over (N, 3); deterministic from ``start``.

    Compiled, in float32 on one contiguous array per coordinate: each step updates every point's distance
    to the chosen set and finds the farthest in one pass (the numpy version, a few in-place ufuncs and an
    argmax per step, took ~6 ms for a scan's 4096 points; the same indices: tests/geometry/test_point_kernels.py)."""
    p = xyz.detach().cpu().numpy().astype(np.float32, copy=False)
    m = min(m, p.shape[0])
    x, y, z = (np.ascontiguousarray(p[:, k]) for k in range(3))
    return torch.from_numpy(_farthest_point_sample(x, y, z, m, start)).to(xyz.device)


def knn(query: torch.Tensor, ref: torch.Tensor, k: int, chunk: int = 2048) -> tuple[torch.Tensor, torch.Tensor]:
    """k nearest ``ref`` (N, 3) points of each ``query`` (M, 3): (idx (M, k), dist (M, k)), nearest first.

    On the CPU a k-d tree (5x faster than the dense distance matrix at 768 x 4096); elsewhere cdist +
    topk, chunked in M."""
    k = min(k, ref.shape[0])
    if query.device.type == "cpu" and ref.device.type == "cpu":
        from scipy.spatial import cKDTree

        r = ref.detach().numpy().astype(np.float64)
        dd, ii = cKDTree(r).query(query.detach().numpy().astype(np.float64), k=k)
        dd, ii = dd.reshape(len(dd), k), ii.reshape(len(ii), k)
        return torch.from_numpy(ii.astype(np.int64)), torch.from_numpy(dd.astype(np.float32))
    out_i, out_d = [], []
    with torch.no_grad():
        for s in range(0, query.shape[0], chunk):
            d = torch.cdist(query[s : s + chunk], ref)
            dd, ii = torch.topk(d, k, dim=1, largest=False)
            out_i.append(ii)
            out_d.append(dd)
    return torch.cat(out_i), torch.cat(out_d)


def mlp(dims: list[int], last_act: bool = True, norm: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2 or last_act:
            if norm:
                layers.append(nn.LayerNorm(dims[i + 1]))
            layers.append(nn.GELU())
    return nn.Sequential(*layers)


class PointNet2Encoder(nn.Module):
    """PointNet++-style set abstraction (Qi et al. 2017): fine points = FPS centres, each described by a
    PointNet over its k nearest raw points (relative xyz in metres, normalised intensity). Cheap: the
    CPU config's point encoder."""

    def __init__(self, num_fine: int, k: int, out_dim: int):
        super().__init__()
        self.num_fine, self.k = num_fine, k
        self.local = mlp([4 + 1, out_dim // 2, out_dim], norm=False)  # per neighbour: cheap, no norm
        self.post = mlp([out_dim + 4, out_dim, out_dim])

    def forward(self, xyz: torch.Tensor, inten: torch.Tensor, fine_idx: torch.Tensor) -> torch.Tensor:
        """xyz (N, 3), inten (N,), fine_idx (Nf,) -> fine features (Nf, out_dim)."""
        centres = xyz[fine_idx]
        nn_idx, _ = knn(centres, xyz, self.k)
        rel = xyz[nn_idx] - centres[:, None, :]  # (Nf, k, 3), metres
        feat = torch.cat([rel, rel.norm(dim=-1, keepdim=True), inten[nn_idx][..., None]], -1)
        f = self.local(feat).max(dim=1).values
        # the centre's direction and log-range: coarse absolute context (height above ground etc.)
        r = centres.norm(dim=-1, keepdim=True).clamp_min(1e-3)
        return self.post(torch.cat([f, centres / r, torch.log(r) / 4.0], -1))


class EdgeConv(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.net = mlp([2 * cin, cout])

    def forward(self, f: torch.Tensor, nn_idx: torch.Tensor) -> torch.Tensor:
        nb = f[nn_idx]  # (N, k, C)
        x = torch.cat([f[:, None, :].expand_as(nb), nb - f[:, None, :]], -1)
        return self.net(x).max(dim=1).values


class DGCNNEncoder(nn.Module):
    """DGCNN (Wang et al. 2019), the paper's point encoder: EdgeConv on a kNN graph over all points (the
    first in xyz, later ones in feature space), features read out at the fine points. Expensive on CPU."""

    def __init__(self, num_fine: int, k: int, out_dim: int, widths: tuple = (64, 64, 128)):
        super().__init__()
        self.k = k
        dims = [4, *widths]
        self.convs = nn.ModuleList(EdgeConv(dims[i], dims[i + 1]) for i in range(len(widths)))
        self.out = mlp([sum(widths), out_dim])

    def forward(self, xyz: torch.Tensor, inten: torch.Tensor, fine_idx: torch.Tensor) -> torch.Tensor:
        f = torch.cat([xyz - xyz.mean(0, keepdim=True), inten[:, None]], -1)
        outs = []
        for i, conv in enumerate(self.convs):
            space = xyz if i == 0 else f.detach()
            nn_idx, _ = knn(space, space, self.k)
            f = conv(f, nn_idx)
            outs.append(f)
        return self.out(torch.cat(outs, -1))[fine_idx]


class SuperpointGrouper(nn.Module):
    """Superpoints (Eq. 8): FPS centres over the fine points, each the max-pool of its radius-limited kNN
    group (relative xyz normalised by r)."""

    def __init__(self, num_superpoints: int, k: int, radius_m: float, in_dim: int, out_dim: int):
        super().__init__()
        self.m, self.k, self.r = num_superpoints, k, radius_m
        self.net = mlp([in_dim + 3, out_dim, out_dim])

    def group(self, fine_xyz: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """-> (centre index into fine points (M,), group index (M, k), group valid mask (M, k))."""
        centre = farthest_point_sample(fine_xyz, self.m)
        g_idx, g_d = knn(fine_xyz[centre], fine_xyz, self.k)
        valid = g_d < self.r
        valid[:, 0] = True  # the centre itself
        return centre, g_idx, valid

    def forward(self, fine_xyz, fine_feat, centre, g_idx, valid) -> torch.Tensor:
        rel = (fine_xyz[g_idx] - fine_xyz[centre][:, None, :]) / self.r
        x = self.net(torch.cat([fine_feat[g_idx], rel], -1))
        x = x.masked_fill(~valid[..., None], -1e4)
        return x.max(dim=1).values


# ----------------------------------------------------------------------------------------------- image
class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin: int, c: int, stride: int):
        super().__init__()
        self.c1 = nn.Conv2d(cin, c, 3, stride, 1, bias=False)
        self.b1 = nn.BatchNorm2d(c)
        self.c2 = nn.Conv2d(c, c, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(c)
        self.down = None
        if stride != 1 or cin != c:
            self.down = nn.Sequential(nn.Conv2d(cin, c, 1, stride, bias=False), nn.BatchNorm2d(c))

    def forward(self, x):
        y = F.relu(self.b1(self.c1(x)))
        y = self.b2(self.c2(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, c: int, stride: int):
        super().__init__()
        co = c * 4
        self.net = nn.Sequential(
            nn.Conv2d(cin, c, 1, bias=False), nn.BatchNorm2d(c), nn.ReLU(),
            nn.Conv2d(c, c, 3, stride, 1, bias=False), nn.BatchNorm2d(c), nn.ReLU(),
            nn.Conv2d(c, co, 1, bias=False), nn.BatchNorm2d(co),
        )
        self.down = None
        if stride != 1 or cin != co:
            self.down = nn.Sequential(nn.Conv2d(cin, co, 1, stride, bias=False), nn.BatchNorm2d(co))

    def forward(self, x):
        return F.relu(self.net(x) + (x if self.down is None else self.down(x)))


class ResNetFPN(nn.Module):
    """ResNet (He et al. 2016) to stride 16 with a top-down feature pyramid.

    Returns the fine map (1, fine_dim, H/4, W/4) and the superpixel map (1, dim, H/16, W/16): the coarse
    level fused with the pooled stride-8 and stride-4 levels by learned softmax weights (the paper's
    cross-layer weighted fusion of the pyramid)."""

    def __init__(self, block: str, blocks: tuple, widths: tuple, stem: int, fine_dim: int, dim: int):
        super().__init__()
        B = Bottleneck if block == "bottleneck" else BasicBlock
        self.stem = nn.Sequential(
            nn.Conv2d(3, stem, 5, 2, 2, bias=False), nn.BatchNorm2d(stem), nn.ReLU(),
            nn.Conv2d(stem, stem, 3, 2, 1, bias=False), nn.BatchNorm2d(stem), nn.ReLU(),
        )
        stages, cin = [], stem
        for i, (n, c) in enumerate(zip(blocks, widths)):
            layers = []
            for j in range(n):
                layers.append(B(cin, c, 2 if (j == 0 and i > 0) else 1))
                cin = c * B.expansion
            stages.append(nn.Sequential(*layers))
        self.stages = nn.ModuleList(stages)
        outs = [c * B.expansion for c in widths]
        self.lat = nn.ModuleList(nn.Conv2d(c, dim, 1) for c in outs)
        self.smooth4 = nn.Conv2d(dim, fine_dim, 3, 1, 1)
        self.fuse_w = nn.Parameter(torch.zeros(3))
        self.coarse_out = nn.Conv2d(dim, dim, 1)  # the last shared image layer (GradNorm's W)

    def forward(self, img: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.stem(img)
        feats = []
        for st in self.stages:
            x = st(x)
            feats.append(x)
        p16 = self.lat[2](feats[2])
        p8 = self.lat[1](feats[1]) + F.interpolate(p16, size=feats[1].shape[-2:], mode="nearest")
        p4 = self.lat[0](feats[0]) + F.interpolate(p8, size=feats[0].shape[-2:], mode="nearest")
        w = torch.softmax(self.fuse_w, 0)
        hw = p16.shape[-2:]
        coarse = w[0] * p16 + w[1] * F.adaptive_avg_pool2d(p8, hw) + w[2] * F.adaptive_avg_pool2d(p4, hw)
        return self.smooth4(p4), self.coarse_out(coarse)
