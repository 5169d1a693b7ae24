"""SL losses against hand-computed values (paper Eq. 1, 2, 4, 5, 6)."""

import math

import torch

from calib.model.sl import contrast_loss, nt_xent_terms, symmetric_nt_xent


def _cos(a, b):
    return sum(x * y for x, y in zip(a, b)) / math.sqrt(sum(x * x for x in a) * sum(y * y for y in b))


def _l(i, A, B, tau):
    """Eq. 1 written out: -log exp(s(a_i,b_i)/tau) / (sum_{k!=i} exp(s(a_i,a_k)/tau) + sum_k exp(s(a_i,b_k)/tau))."""
    num = math.exp(_cos(A[i], B[i]) / tau)
    den = sum(math.exp(_cos(A[i], A[k]) / tau) for k in range(len(A)) if k != i)
    den += sum(math.exp(_cos(A[i], B[k]) / tau) for k in range(len(B)))
    return -math.log(num / den)


A = [[1.0, 0.0], [0.6, 0.8], [-1.0, 0.5]]
B = [[0.9, 0.1], [0.5, 0.9], [-0.8, 0.7]]


def test_eq1_terms_match_hand_computation():
    tau = 0.5
    got = nt_xent_terms(torch.tensor(A), torch.tensor(B), tau)
    want = [_l(i, A, B, tau) for i in range(3)]
    assert torch.allclose(got, torch.tensor(want), atol=1e-5)


def test_eq2_imid_is_symmetric_mean():
    tau = 0.2
    want = sum(_l(i, A, B, tau) + _l(i, B, A, tau) for i in range(3)) / 6
    assert abs(float(symmetric_nt_xent(torch.tensor(A), torch.tensor(B), tau)) - want) < 1e-5


def test_eq5_cmid_uses_the_prototype():
    tau = 0.3
    z1, z2 = torch.tensor(A), torch.tensor(B)
    H = [[0.2, 1.0], [1.0, 0.3]]  # image features of the two in-view superpoints (the first two)
    Z = [[(a + b) / 2 for a, b in zip(A[i], B[i])] for i in range(2)]  # Eq. 4
    want_cmid = sum(_l(i, Z, H, tau) + _l(i, H, Z, tau) for i in range(2)) / 4  # Eq. 5, 6
    out = contrast_loss(z1, z2, torch.tensor(H), tau, lam_imid=0.5, lam_cmid=0.5)
    assert abs(float(out["cmid"]) - want_cmid) < 1e-5
    assert abs(float(out["contrast"]) - 0.5 * (float(out["imid"]) + want_cmid)) < 1e-5  # Eq. 7


def test_loss_prefers_aligned_pairs():
    a = torch.randn(16, 8)
    assert symmetric_nt_xent(a, a + 0.01 * torch.randn(16, 8), 0.1) < symmetric_nt_xent(a, torch.randn(16, 8), 0.1)
