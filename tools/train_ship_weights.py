"""Ship a training run's weights in the package: calib/model/weights/<name>.pt + the registry entry.

    .venv/bin/python tools/train_ship_weights.py runs/cpu-v1/best.pt --name crossi2p-cpu-v1

Keeps only the config and the model tensors (no optimiser state), checks the file loads strict into its
config on CPU, writes its sha256 into calib/model/registry.py.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.model.config import config_from_dict  # noqa: E402
from calib.model.network import build_network  # noqa: E402
from calib.model.registry import WEIGHTS_DIR, sha256_of  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--name", default="crossi2p-cpu-v1")
    ap.add_argument("--version", type=int, default=1)
    a = ap.parse_args()
    state = torch.load(a.checkpoint, map_location="cpu", weights_only=False)
    cfg = config_from_dict(state["config"])
    net = build_network(cfg)
    net.load_state_dict(state["model"], strict=True)
    meta = {k: v for k, v in state.items() if k in ("step", "val_rot_med_deg", "val_t_med_m")}
    WEIGHTS_DIR.mkdir(parents=True, exist_ok=True)
    out = WEIGHTS_DIR / f"{a.name}.pt"
    torch.save({"config": cfg.to_dict(), "model": net.state_dict(), "name": a.name, "version": a.version, **meta}, out)
    torch.load(out, map_location="cpu", weights_only=True)  # loadable the way load_estimator loads it
    digest = sha256_of(out)
    reg = ROOT / "calib" / "model" / "registry.py"
    text = reg.read_text()
    entry = (f'"{a.name}": {{"file": "{a.name}.pt", "version": {a.version}, "config": "{cfg.name}", '
             f'"sha256": "{digest}"}},')
    pat = re.compile(rf'"{re.escape(a.name)}": \{{[^}}]*\}},')
    text = pat.sub(entry, text) if pat.search(text) else text.replace("REGISTRY: dict[str, dict] = {", "REGISTRY: dict[str, dict] = {\n    " + entry)
    reg.write_text(text)
    print(f"{out} {out.stat().st_size / 1e6:.1f} MB sha256 {digest} (step {meta.get('step')})")


if __name__ == "__main__":
    main()
