"""GradNorm moves the task weights towards balanced gradient norms on the shared layer."""

import torch

from calib.train.gradnorm import GradNorm


def test_weights_balance_gradient_norms():
    torch.manual_seed(0)
    W = torch.nn.Parameter(torch.randn(8, 8) * 0.1)
    x = torch.randn(32, 8)
    gn = GradNorm(["a", "b"], alpha=0.0, lr=0.05)  # alpha 0: pure gradient-norm balancing

    def losses():
        y = x @ W
        return {"a": 10.0 * (y**2).mean(), "b": 0.1 * ((y - 1) ** 2).mean()}

    def ratio():
        g = gn.grad_norms(losses(), [W]) * gn.w.detach()
        return float(g[0] / g[1])

    r0 = ratio()
    for _ in range(200):
        L = losses()
        gn.step(L, gn.grad_norms(L, [W]))
    r1 = ratio()
    assert r0 > 20  # task a starts with a far larger gradient
    assert abs(torch.log(torch.tensor(r1))) < 0.3 * abs(torch.log(torch.tensor(r0)))
    w = gn.weights()
    assert w["a"] < w["b"] and abs(sum(w.values()) - 2.0) < 1e-5  # renormalised to the task count
    assert len(gn.history) == 200


def test_slower_task_gets_more_weight_with_alpha():
    """Equal gradients, but task b's loss has not dropped: with alpha > 0 it is weighted up."""
    W = torch.nn.Parameter(torch.ones(3))
    gn = GradNorm(["a", "b"], alpha=1.5, lr=0.05)
    gn.step({"a": torch.tensor(1.0), "b": torch.tensor(1.0)}, torch.tensor([1.0, 1.0]))  # L(0)
    for _ in range(50):
        gn.step({"a": torch.tensor(0.2), "b": torch.tensor(1.0)}, torch.tensor([1.0, 1.0]))
    assert gn.weights()["b"] > gn.weights()["a"]
    del W
