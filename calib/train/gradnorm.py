"""GradNorm (Chen et al., ICML 2018): per-step task weights for L_total = sum_i lambda_i L_i (Eq. 19).

G_i = || d(lambda_i L_i) / dW || on the shared weights W; the target of G_i is mean(G) * r_i^alpha with
r_i = (L_i / L_i(0)) / mean_j (L_j / L_j(0)), the relative inverse training rate. The weights follow
d/d lambda sum_i |G_i - target_i| and are renormalised to sum to the number of tasks.
"""

from __future__ import annotations

import torch


class GradNorm:
    def __init__(self, tasks: list[str], alpha: float = 1.5, lr: float = 0.025, init: list[float] | None = None):
        self.tasks = list(tasks)
        n = len(self.tasks)
        w0 = torch.tensor(init if init is not None else [1.0] * n, dtype=torch.float32)
        self.w = (w0 / w0.sum() * n).requires_grad_(True)
        self.opt = torch.optim.Adam([self.w], lr=lr)
        self.alpha = alpha
        self.L0: torch.Tensor | None = None
        self.history: list[list[float]] = []

    def weights(self) -> dict[str, float]:
        return {t: float(v) for t, v in zip(self.tasks, self.w.detach())}

    def grad_norms(self, losses: dict[str, torch.Tensor], shared: list[torch.nn.Parameter]) -> torch.Tensor:
        """||dL_i/dW|| for every task (detached), with the graph kept for the main backward."""
        norms = []
        for t in self.tasks:
            if t not in losses or not losses[t].requires_grad:
                norms.append(torch.tensor(0.0))  # CPU scalars: the weights live on the CPU
                continue
            g = torch.autograd.grad(losses[t], shared, retain_graph=True, allow_unused=True)
            norms.append(torch.sqrt(sum((x.detach().float() ** 2).sum() for x in g if x is not None) + 1e-20).cpu())
        return torch.stack(norms)

    def step(self, losses: dict[str, torch.Tensor], gnorms: torch.Tensor, reduce=None) -> None:
        """Update the weights from this step's loss values and gradient norms (``reduce``: an all-reduce
        mean for multi-process training, so every process takes the same step)."""
        L = torch.stack([losses[t].detach().float().cpu() if t in losses else torch.tensor(float("nan")) for t in self.tasks])
        present = torch.isfinite(L) & (gnorms > 0)
        if reduce is not None:
            L, gnorms = reduce(torch.nan_to_num(L, nan=0.0)), reduce(gnorms)
            present = (L > 0) & (gnorms > 0)
        if self.L0 is None:
            self.L0 = torch.zeros_like(L)
        new = present & (self.L0 <= 0)  # a task's L(0) is its first present value
        self.L0 = torch.where(new, torch.nan_to_num(L, nan=1.0).clamp_min(1e-6), self.L0)
        present &= self.L0 > 0
        if present.sum() >= 2:
            G = self.w * gnorms
            ratio = (L / self.L0)
            r = ratio / ratio[present].mean()
            target = (G[present].mean() * r ** self.alpha).detach()
            loss = (G - target).abs()[present].sum()
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            with torch.no_grad():
                self.w.clamp_(min=0.05)
                self.w.mul_(len(self.tasks) / self.w.sum())
        self.history.append([float(v) for v in self.w.detach()])

    def state_dict(self) -> dict:
        return {"w": self.w.detach().clone(), "L0": self.L0, "opt": self.opt.state_dict(), "tasks": self.tasks}

    def load_state_dict(self, d: dict) -> None:
        with torch.no_grad():
            self.w.copy_(d["w"])
        self.L0 = d["L0"]
        self.opt.load_state_dict(d["opt"])
