"""Training really trains: the loss of a fixed synthetic sample falls; runs resume; torchrun works."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from calib.model.config import get_config
from calib.model.network import build_network
from calib.train.data import make_sample
from calib.train.loop import to_torch, train_main
from calib.train.losses import sample_losses

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sim_raw():
    from calib.sim.sampler import SimSampler

    s = SimSampler(3, image_size=(64, 192), distortion=("none",), nthreads=1)
    return [s.sample(i) for i in range(2)]


def test_short_run_lowers_the_loss(sim_raw):
    torch.manual_seed(0)
    cfg = get_config("tiny")
    net = build_network(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    batches = [to_torch(make_sample(r, cfg, np.random.default_rng(i), "calib-prior", augment=False), "cpu")
               for i, r in enumerate(sim_raw)]

    def total():
        with torch.no_grad():
            return float(sum(sum(sample_losses(net, b, np.random.default_rng(9))[0].values()) for b in batches))

    before = total()
    for step in range(40):
        losses, _ = sample_losses(net, batches[step % 2], rng)
        opt.zero_grad()
        sum(losses.values()).backward()
        opt.step()
    after = total()
    assert after < 0.8 * before, (before, after)


def test_train_main_checkpoints_config_and_resume(tmp_path):
    out = tmp_path / "run"
    train_main("tiny", "sim:64x192", "calib-prior", str(out), max_steps=2, max_minutes=5, seed=1, val_samples=1,
               ckpt_minutes=100, log_every=1)
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["network"]["name"] == "tiny" and cfg["train"]["seed"] == 1
    assert (out / "best.pt").is_file() and (out / "last.pt").is_file()
    assert torch.load(out / "last.pt", weights_only=False)["step"] == 2
    train_main("tiny", "sim:64x192", "calib-prior", str(out), max_steps=4, max_minutes=5, resume=True, seed=1,
               val_samples=0, ckpt_minutes=100, log_every=1)
    state = torch.load(out / "last.pt", weights_only=False)
    assert state["step"] == 4
    assert "lambda_match" in (out / "metrics.jsonl").read_text()  # the GradNorm weights are logged


def test_ablation_switches_drop_their_losses(sim_raw):
    cfg = get_config("tiny", use_sl=False, use_dpnp=False, two_stage=False)
    b = to_torch(make_sample(sim_raw[0], cfg, np.random.default_rng(0), "calib-prior", augment=False), "cpu")
    losses, logs = sample_losses(build_network(cfg), b, np.random.default_rng(0))
    assert set(losses) == {"match"} and logs["fine"] == 0.0


def _torchrun_tiny(out: Path, port: int, *stop: str) -> None:
    """Two CPU processes of the tiny config on synthetic data, stopping by ``stop`` (--max-steps / --max-minutes)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", str(port),
           "-m", "calib.train.loop", "--config", "tiny", "--data", "sim:64x192", "--protocol", "calib-prior",
           "--out", str(out), *stop, "--val-samples", "0", "--threads", "1"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]


def test_torchrun_two_cpu_processes(tmp_path):
    _torchrun_tiny(tmp_path / "ddp", 29517, "--max-steps", "4")
    state = torch.load(tmp_path / "ddp" / "last.pt", weights_only=False)
    assert state["step"] == 4
    assert yaml.safe_load((tmp_path / "ddp" / "config.yaml").read_text())["train"]["world_size"] == 2


def test_torchrun_stops_on_time_together_and_saves(tmp_path):
    # each process used to stop on its own clock: the one that ran a step longer then hung in the gradient
    # all-reduce with a peer that had exited, and the final checkpoint was lost
    _torchrun_tiny(tmp_path / "ddp", 29518, "--max-minutes", "0.1")
    lines = (tmp_path / "ddp" / "metrics.jsonl").read_text().splitlines()
    assert '"final": true' in lines[-1]
    assert torch.load(tmp_path / "ddp" / "last.pt", weights_only=False)["step"] > 0
