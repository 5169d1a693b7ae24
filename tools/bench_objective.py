"""Time one evaluation of the refinement objective (calib.refine._objective), edges alone and edges + NID.

    .venv/bin/python tools/bench_objective.py                 # 16 synthetic KITTI-like frames
    .venv/bin/python tools/bench_objective.py --frames 50 --repeat 200

Powell calls the objective ~2000 times per solve, so its cost sets stage 4's and the joint answer's time.
Prints a table: objective, points scored, milliseconds per evaluation (median of --repeat calls).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.intensity_check import JOINT_NID_WEIGHT  # noqa: E402
from calib.refine import Refinement, _objective, prepare_frames  # noqa: E402
from calib.refine_scene import SCALES  # noqa: E402
from tools.bench_refine import load_synthetic  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=100)
    args = ap.parse_args()
    frames, T = load_synthetic(args.seed, args.frames)
    scene = prepare_frames(frames)
    print(f"{args.frames} synthetic frames (seed {args.seed}, KITTI-like rig at half resolution)")
    print("| objective | edge points | intensity points | ms per evaluation |")
    print("|---|---|---|---|")
    for objective in ("edges", "edges+nid"):  # the second as the joint answer weighs it
        run = Refinement(scene, T, objective=objective, nid_weight=JOINT_NID_WEIGHT)
        groups, w = run.groups, run.nid_weight  # 0 for edges alone
        _objective(T, groups, len(SCALES) - 1, w)  # compile and warm up
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            _objective(T, groups, len(SCALES) - 1, w)
            times.append(time.perf_counter() - t)
        n_edge, n_nid = sum(len(g.edge_xyz) for g in groups), sum(len(g.nid_xyz) for g in groups)
        print(f"| {objective} | {n_edge} | {n_nid} | {1000 * float(np.median(times)):.2f} |")


if __name__ == "__main__":
    main()
