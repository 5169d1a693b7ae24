"""Train the Table 3 ablation models: one run per switch, same start, same data, same number of steps.

    .venv/bin/python tools/train_ablation.py --steps 1200 --out runs/ablation --parallel 2

Every run warm-starts from the same weights (default: the shipped crossi2p-cpu-v1), sees the same
seeded synthetic stream (--seed), and stops after exactly --steps optimiser steps, so the rows differ
only by the switch. Rows: full (all four modules, GradNorm on), no-SL, single-stage (no RM second
stage), no-DPNP, no-DC (fixed lambda = 0.5: the shipped recipe). The weights land in
OUT/<row>/last.pt; then

    calib eval --data synthetic:100 --protocol calib-prior --methods network \
        --weights "full=runs/ablation/full/last.pt,no-SL=runs/ablation/no-SL/last.pt,..." --out runs/eval/table3

makes the table. Progress: one line per finished run (steps/s, minutes), plus each run's train.log.
This is a continuation ablation (every row fine-tuned from one trained model), not the paper's
from-scratch one: on two CPU cores a from-scratch run per row does not get past chance (docs/network.md).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROWS = {"full": [], "no-SL": ["--no-sl"], "single-stage": ["--single-stage"], "no-DPNP": ["--no-dpnp"],
        "no-DC": ["--no-dc"]}


def command(row: str, args) -> list[str]:
    return [sys.executable, "-m", "calib.train.loop", "--config", "cpu", "--data", "sim", "--protocol", "mix",
            "--out", str(Path(args.out) / row), "--max-steps", str(args.steps), "--max-minutes", "1000",
            "--threads", "1", "--val-samples", "0", "--ckpt-minutes", "1000", "--seed", str(args.seed),
            "--init-from", args.init, *ROWS[row]]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1200)
    ap.add_argument("--out", default="runs/ablation")
    ap.add_argument("--parallel", type=int, default=2, help="runs at once (one CPU thread each)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--init", default=str(ROOT / "calib/model/weights/crossi2p-cpu-v1.pt"))
    ap.add_argument("--rows", default=",".join(ROWS), help="comma list of " + ", ".join(ROWS))
    args = ap.parse_args()
    todo = [r for r in args.rows.split(",") if r]
    bad = [r for r in todo if r not in ROWS]
    if bad:
        print(f"unknown ablation row(s) {bad}: use {', '.join(ROWS)}", file=sys.stderr)
        return 2
    Path(args.out).mkdir(parents=True, exist_ok=True)
    running: dict[str, tuple[subprocess.Popen, float]] = {}
    done, t0, rc = [], time.time(), 0
    while todo or running:
        while todo and len(running) < args.parallel:
            row = todo.pop(0)
            cmd = command(row, args)
            (Path(args.out) / f"{row}.cmd").write_text(" ".join(cmd) + "\n")
            log = open(Path(args.out) / f"{row}.out", "w")
            running[row] = (subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT), time.time())
        time.sleep(5)
        for row, (p, ts) in list(running.items()):
            if p.poll() is None:
                continue
            del running[row]
            mins = (time.time() - ts) / 60
            rc |= p.returncode
            done.append({"row": row, "rc": p.returncode, "minutes": round(mins, 1),
                         "steps_per_s": round(args.steps / max(mins * 60, 1e-9), 2)})
            left = len(todo) + len(running)
            print(f"[{len(done)}/{len(done) + left}] {row}: rc {p.returncode}, {mins:.1f} min "
                  f"({done[-1]['steps_per_s']} steps/s); elapsed {(time.time() - t0) / 60:.1f} min", flush=True)
    (Path(args.out) / "runs.json").write_text(json.dumps({"steps": args.steps, "seed": args.seed, "init": args.init,
                                                          "runs": done}, indent=1))
    return 1 if rc else 0


if __name__ == "__main__":
    sys.exit(main())
