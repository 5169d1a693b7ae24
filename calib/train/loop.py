"""The training loop behind ``calib train``: data -> losses -> GradNorm-weighted sum -> Adam.

Single process or ``torchrun --nproc_per_node N`` (DistributedDataParallel; gloo on CPU, nccl on GPU).
Every run folder gets config.yaml (the resolved config), train.log, metrics.jsonl, last.pt (resumable)
and best.pt (model weights only, best held-out synthetic median rotation error).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml
from torch import nn

from calib.model.config import NetConfig, config_from_dict, get_config
from calib.model.network import build_network
from calib.train.data import make_sample, make_source
from calib.train.gradnorm import GradNorm
from calib.train.losses import sample_losses

TASKS = ("contrast", "match", "proj")


class _LossModule(nn.Module):
    """Wraps the network so DistributedDataParallel sees the whole loss computation as one forward."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, b: dict, rng: np.random.Generator):
        return sample_losses(self.net, b, rng)


def to_torch(s: dict, device: str) -> dict:
    out = {}
    for k, v in s.items():
        if isinstance(v, np.ndarray):
            t = torch.from_numpy(v)
            out[k] = t.to(device) if k != "T_gt" else t
        else:
            out[k] = v
    return out


def _tasks(cfg: NetConfig) -> list[str]:
    return [t for t in TASKS if (t != "contrast" or cfg.use_sl) and (t != "proj" or cfg.use_dpnp)]


def _quick_val(net, val: list[dict], device: str = "cpu") -> dict:
    """Median rotation / translation error of RANSAC PnP on the network's correspondences."""
    from calib.geometry.camera import project_points  # noqa: F401  (geometry import check)
    from calib.geometry.metrics import pose_errors
    from calib.geometry.pnp import solve_pnp_ransac
    from calib.types import CameraModel

    net.eval()
    rot, tr = [], []
    for s in val:
        b = to_torch(s, device)
        idx, uv, w = (x.cpu() for x in net.predict(b["img"][None], b["K"], b["xyz"], b["inten"]))
        h, wd = s["img"].shape[1:]
        cam = CameraModel(s["K"], s["D"] if s["D"].size else np.zeros(5), wd, h, "plumb_bob" if s["D"].size else "none")
        r = solve_pnp_ransac(s["xyz"][idx.numpy()].astype(np.float64), uv.numpy().astype(np.float64), cam,
                             w.numpy().astype(np.float64), reproj_px=4.0, iterations=2000)
        if r.success:
            e = pose_errors(s["T_gt"], r.T_cam_lidar)
            rot.append(e["rot_deg"]), tr.append(e["trans_m"])
        else:
            rot.append(180.0), tr.append(100.0)
    net.train()
    return {"val_rot_med_deg": float(np.median(rot)), "val_t_med_m": float(np.median(tr))}


def _next_sample(source, index: int, cfg, rng, proto, device, attempts: int = 8):
    """The training sample at ``index``; a view with no usable points (a camera facing a wall the LiDAR
    cannot see, an empty scan) is replaced by a later one, so every process still takes one step."""
    for k in range(attempts):
        try:
            return to_torch(make_sample(source.get(index + k * 1_000_003), cfg, rng, proto), device)
        except ValueError:
            continue
    raise RuntimeError(f"{attempts} training samples in a row had no usable points (from index {index})")


def train_main(
    config_name: str = "cpu",
    data: str = "sim",
    protocol: str = "mix",
    out_dir: str = "runs/cpu",
    max_steps: int = 100_000,
    max_minutes: float = 60.0,
    resume: bool = False,
    seed: int = 0,
    no_sl: bool = False,
    single_stage: bool = False,
    no_dpnp: bool = False,
    no_dc: bool = False,
    ckpt_minutes: float = 5.0,
    log_every: int = 10,
    val_samples: int = 8,
    device: str | None = None,
    threads: int | None = None,
    overrides: dict | None = None,
    init_from: str | None = None,
) -> Path:
    """Train CrossI2P; returns the run folder. ``protocol``: mix | i2p | calib-global | calib-prior."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    if world > 1:
        torch.distributed.init_process_group("nccl" if device == "cuda" else "gloo")
        if device == "cuda":
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    if threads:
        torch.set_num_threads(threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "last.pt"
    state = torch.load(ckpt_path, map_location="cpu", weights_only=False) if resume and ckpt_path.is_file() else None
    if state is not None:
        cfg = config_from_dict(state["config"])
    else:
        cfg = get_config(config_name, use_sl=not no_sl, two_stage=not single_stage, use_dpnp=not no_dpnp,
                         use_dc=not no_dc, **(overrides or {}))
    torch.manual_seed(seed + rank)
    rng = np.random.default_rng([seed, rank])
    net = build_network(cfg).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=cfg.lr_decay_every * cfg.epoch_steps, gamma=cfg.lr_decay)
    tasks = _tasks(cfg)
    gn = GradNorm(tasks, cfg.gradnorm_alpha, cfg.gradnorm_lr) if cfg.use_dc else None
    step, best = 0, float("inf")
    if state is not None:
        net.load_state_dict(state["model"], strict=True)
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        if gn is not None and state.get("gradnorm"):
            gn.load_state_dict(state["gradnorm"])
        step, best = state["step"], state.get("best", best)
        rng = np.random.default_rng([seed, rank, step])
    if init_from and state is None:
        # warm start from another run's weights (e.g. after adding a module): tensors that fit are copied
        src = torch.load(init_from, map_location="cpu", weights_only=False)["model"]
        own = net.state_dict()
        fit = {k: v for k, v in src.items() if k in own and own[k].shape == v.shape}
        net.load_state_dict({**own, **fit}, strict=True)
        print(f"init from {init_from}: {len(fit)}/{len(own)} tensors", file=sys.stderr)
    lossmod = _LossModule(net)
    if world > 1:
        lossmod = torch.nn.parallel.DistributedDataParallel(lossmod, find_unused_parameters=True)

    def reduce(x: torch.Tensor) -> torch.Tensor:
        x = x.clone().to(device)  # nccl reduces device tensors only
        torch.distributed.all_reduce(x)
        return (x / world).cpu()

    if rank == 0:
        resolved = {"network": cfg.to_dict(), "train": dict(config=config_name, data=data, protocol=protocol,
                    max_steps=max_steps, max_minutes=max_minutes, seed=seed, world_size=world, device=device,
                    resumed_at_step=step if state is not None else None, init_from=init_from)}
        (out / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    source = make_source(data, seed)
    val = []
    if rank == 0 and val_samples > 0 and data.startswith("sim"):
        from calib.train.data import SimSource

        vsrc, vrng = SimSource(seed + 7919), np.random.default_rng(12345)  # held-out scenes (other seeds)
        val = [make_sample(vsrc.get(i), cfg, vrng, "calib-prior", augment=False) for i in range(val_samples)]
    log = open(out / "train.log", "a") if rank == 0 else None
    metrics = open(out / "metrics.jsonl", "a") if rank == 0 else None
    t_start = t_ckpt = time.time()
    t_rate, n_rate = time.time(), 0
    proto = None if protocol == "mix" else protocol
    use_amp = device == "cuda"
    net.train()

    def save(final: bool = False) -> None:
        nonlocal best
        if rank != 0:
            return
        v = _quick_val(net, val, device) if val else {}
        if v and v["val_rot_med_deg"] < best:
            best = v["val_rot_med_deg"]
            torch.save({"config": cfg.to_dict(), "model": net.state_dict(), "step": step, **v}, out / "best.pt")
        torch.save({"config": cfg.to_dict(), "model": net.state_dict(), "opt": opt.state_dict(),
                    "sched": sched.state_dict(), "gradnorm": gn.state_dict() if gn else None, "step": step,
                    "best": best}, ckpt_path)
        line = {"step": step, "checkpoint": str(ckpt_path), "final": final, **v}
        metrics.write(json.dumps(line) + "\n")
        metrics.flush()
        print(f"[ckpt] step {step} {v}", file=log, flush=True)

    def time_is_up() -> bool:
        """Rank 0's clock decides for everyone: a process that stopped on its own clock one step early
        would leave the others blocked in the next gradient all-reduce (and lose the final checkpoint)."""
        up = torch.tensor([float((time.time() - t_start) / 60 >= max_minutes)], device=device)
        if world > 1:
            torch.distributed.broadcast(up, src=0)
        return bool(up.item())

    while step < max_steps and not time_is_up():
        b = _next_sample(source, step * world + rank, cfg, rng, proto, device)
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=use_amp):
            losses, logs = lossmod(b, rng)
        losses = {k: v.float() for k, v in losses.items()}
        do_gn = gn is not None and step % cfg.gradnorm_every == 0
        if gn is not None:
            gnorms = gn.grad_norms(losses, net.shared_parameters()) if do_gn else None
            lam = dict(zip(tasks, gn.w.detach().tolist()))
        else:
            lam = dict(zip(TASKS, cfg.lambdas))
        total = sum(lam[t] * losses[t] for t in tasks if t in losses)
        opt.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        sched.step()
        if do_gn:
            gn.step(losses, gnorms, reduce if world > 1 else None)
        step += 1
        n_rate += 1
        if rank == 0 and step % log_every == 0:
            rate = n_rate / max(time.time() - t_rate, 1e-9)
            t_rate, n_rate = time.time(), 0
            rec = {"step": step, "total": float(total.detach()),
                   **{k: float(v.detach()) for k, v in losses.items()},
                   **{f"lambda_{k}": v for k, v in lam.items()}, **logs, "steps_per_s": rate,
                   "minutes": (time.time() - t_start) / 60}
            metrics.write(json.dumps(rec) + "\n")
            metrics.flush()
            print(f"step {step:6d} total {rec['total']:.3f} " + " ".join(f"{k} {rec[k]:.3f}" for k in losses)
                  + " lambda " + ",".join(f"{v:.2f}" for v in lam.values()) + f" {rate:.2f} it/s", file=log, flush=True)
        if (time.time() - t_ckpt) / 60 >= ckpt_minutes:
            save()
            t_ckpt = time.time()
    save(final=True)
    if world > 1:
        torch.distributed.destroy_process_group()
    return out


def main(argv: list[str] | None = None) -> None:
    """``python -m calib.train.loop`` / torchrun entry point (the CLI's ``calib train`` calls train_main)."""
    import argparse

    p = argparse.ArgumentParser(description="train CrossI2P")
    p.add_argument("--config", default="cpu")
    p.add_argument("--data", default="sim")
    p.add_argument("--protocol", default="mix")
    p.add_argument("--out", default="runs/cpu")
    p.add_argument("--max-steps", type=int, default=100_000)
    p.add_argument("--max-minutes", type=float, default=60.0)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-sl", action="store_true")
    p.add_argument("--single-stage", action="store_true")
    p.add_argument("--no-dpnp", action="store_true")
    p.add_argument("--no-dc", action="store_true")
    p.add_argument("--ckpt-minutes", type=float, default=5.0)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--val-samples", type=int, default=8)
    p.add_argument("--init-from", default=None, help="warm start: copy the fitting tensors of this checkpoint")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate (default: the config's)")
    a = p.parse_args(argv)
    train_main(a.config, a.data, a.protocol, a.out, a.max_steps, a.max_minutes, a.resume, a.seed, a.no_sl,
               a.single_stage, a.no_dpnp, a.no_dc, a.ckpt_minutes, threads=a.threads, val_samples=a.val_samples,
               init_from=a.init_from, overrides=None if a.lr is None else {"lr": a.lr})


if __name__ == "__main__":
    main()
