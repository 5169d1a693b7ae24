"""Time one evaluation of the refinement objective (calib.refine._objective), edges alone and edges + NID,
and one step of Powell's (refine._step_objective: the pose from the step, then the objective; for edges
alone one compiled call) beside the same step through numpy (geometry.se3.perturb, then _objective).

    .venv/bin/python tools/bench_objective.py                 # 16 synthetic KITTI-like frames
    .venv/bin/python tools/bench_objective.py --frames 50 --repeat 200

Powell calls the objective ~2000 times per solve, so its cost sets stage 4's and the joint answer's time.
Prints a table: objective, points scored, milliseconds per evaluation, per step and per numpy step (medians of
--repeat calls, taken in turn).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.geometry.se3 import perturb  # noqa: E402
from calib.intensity_check import JOINT_NID_WEIGHT  # noqa: E402
from calib.refine import Refinement, _objective, _step_objective, prepare_frames  # noqa: E402
from calib.refine_scene import SCALES  # noqa: E402
from tools.bench_refine import load_synthetic  # noqa: E402

UNIT = np.r_[[np.deg2rad(0.1)] * 3, [0.01] * 3]  # as refine._optimise: steps of 0.1 deg and 1 cm ...
LIM = np.r_[[3.0] * 3, [0.2] * 3] / UNIT  # ... within 3 deg and 0.2 m
STEP = np.array([1.5, -0.7, 0.3, 2.0, -1.0, 0.5])


def _calls(groups: list, T: np.ndarray, w: float) -> dict:
    """The three things timed: the objective at T, Powell's step from T, and that step through numpy."""
    scale = len(SCALES) - 1
    step = _step_objective(groups, T, UNIT, LIM, scale, w)
    return {"evaluation": lambda: _objective(T, groups, scale, w), "step": lambda: step(STEP),
            "numpy step": lambda: _objective(perturb(T, np.clip(STEP, -LIM, LIM) * UNIT), groups, scale, w)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=100)
    args = ap.parse_args()
    frames, T = load_synthetic(args.seed, args.frames)
    scene = prepare_frames(frames)
    print(f"{args.frames} synthetic frames (seed {args.seed}, KITTI-like rig at half resolution)")
    print("| objective | edge points | intensity points | ms per evaluation | ms per Powell step | ms per numpy step |")
    print("|---|---|---|---|---|---|")
    for objective in ("edges", "edges+nid"):  # the second as the joint answer weighs it
        run = Refinement(scene, T, objective=objective, nid_weight=JOINT_NID_WEIGHT)
        groups = run.groups
        calls = _calls(groups, T, run.nid_weight)  # nid_weight 0 for edges alone
        times = {name: [] for name in calls}
        for call in calls.values():
            call()  # compile and warm up
        for _ in range(args.repeat):
            for name, call in calls.items():
                t = time.perf_counter()
                call()
                times[name].append(time.perf_counter() - t)
        ms = " | ".join(f"{1000 * float(np.median(v)):.3f}" for v in times.values())
        n_edge, n_nid = sum(len(g.edge_xyz) for g in groups), sum(len(g.nid_xyz) for g in groups)
        print(f"| {objective} | {n_edge} | {n_nid} | {ms} |")

if __name__ == "__main__":
    main()
