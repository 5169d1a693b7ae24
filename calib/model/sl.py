"""Self-supervised contrastive learning module (paper Sec. 3.2, Eq. 1-7).

Superpoint-level: the i-th row of every tensor is the i-th superpoint, so one scan gives a batch of
negatives even at batch size 1.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ProjectionHead(nn.Module):
    """g_phi: the two-layer MLP into the invariant space R^d (paper: d = 256)."""

    def __init__(self, cin: int, d: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(cin, cin), nn.ReLU(), nn.Linear(cin, d))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def nt_xent_terms(a: torch.Tensor, b: torch.Tensor, tau: float) -> torch.Tensor:
    """l(i, a, b) of Eq. 1 (and c(i, z, h) of Eq. 5) for every i: (N,).

    l(i) = -log exp(s(a_i, b_i)/tau) / [sum_{k != i} exp(s(a_i, a_k)/tau) + sum_k exp(s(a_i, b_k)/tau)],
    s = cosine similarity. a, b: (N, d).
    """
    a = F.normalize(a, dim=-1)
    b = F.normalize(b, dim=-1)
    s_aa = a @ a.T / tau
    s_ab = a @ b.T / tau
    eye = torch.eye(a.shape[0], dtype=torch.bool, device=a.device)
    s_aa = s_aa.masked_fill(eye, float("-inf"))  # k != i
    denom = torch.logsumexp(torch.cat([s_aa, s_ab], dim=1), dim=1)
    return denom - s_ab.diagonal()


def symmetric_nt_xent(a: torch.Tensor, b: torch.Tensor, tau: float) -> torch.Tensor:
    """1/(2N) sum_i [l(i, a, b) + l(i, b, a)]: L_imid (Eq. 2) with a, b = Z^t1, Z^t2; L_cmid (Eq. 6) with
    a, b = Z, h."""
    return 0.5 * (nt_xent_terms(a, b, tau).mean() + nt_xent_terms(b, a, tau).mean())


def contrast_loss(z_t1, z_t2, h, tau: float, lam_imid: float = 1.0, lam_cmid: float = 1.0) -> dict:
    """L_contrast = lambda1 L_imid + lambda2 L_cmid (Eq. 7).

    z_t1, z_t2: (M, d) projected superpoint features of the cloud under transforms t1, t2.
    h: (M', d) projected image features at the GT projections of the first M' superpoints (those in view),
    i.e. the caller orders in-view superpoints first; M' may be 0 (then L_cmid = 0).
    """
    imid = symmetric_nt_xent(z_t1, z_t2, tau)
    m = h.shape[0]
    if m >= 2:
        proto = 0.5 * (z_t1[:m] + z_t2[:m])  # Eq. 4, the prototype Z_i
        cmid = symmetric_nt_xent(proto, h, tau)
    else:
        cmid = imid.new_zeros(())
    return {"imid": imid, "cmid": cmid, "contrast": lam_imid * imid + lam_cmid * cmid}
