"""Time one evaluation of the refinement objective (calib.refine._objective), edges alone and edges + NID,
and one step of Powell's (refine._step_objective: the pose from the step, then the objective; for edges
alone one compiled call) beside the same step through numpy (geometry.se3.perturb, then _objective).

    .venv/bin/python tools/bench_objective.py                 # 16 synthetic KITTI-like frames
    .venv/bin/python tools/bench_objective.py --frames 50 --repeat 200
    .venv/bin/python tools/bench_objective.py --frames 50 --solves 8 --tolerances 0.1,0.1:1e-5,1e-5 shipped
    .venv/bin/python tools/bench_objective.py --frames 50 --solves 8 --offset 2.5 0.15 --tolerances 0.1,0.1:1e-5,1e-5 shipped

Powell calls the objective ~2000 times per solve, so its cost sets stage 4's and the joint answer's time.
Prints a table: objective, points scored, milliseconds per evaluation, per step and per numpy step (medians of
--repeat calls, taken in turn). With --solves N, a second table: refine._optimise on image edges from N starts
--offset DEG M off the truth (1 deg / 5 cm; random directions, the same for each setting), under each of --tolerances (Powell's xtol per scale:ftol per scale, or
"shipped": refine.POWELL_XTOL / POWELL_FTOL): evaluations per solve at each scale, seconds per solve, and
how far the optima lie from the truth (the same starts for each).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import calib.refine as refine  # noqa: E402
from calib.geometry.metrics import rotation_error_deg  # noqa: E402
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


def _counting(step_objective, counts: dict):
    """``step_objective`` (refine._step_objective) that also counts each scale's evaluations into ``counts``."""

    def wrapped(groups, T0, unit, lim, scale, nid_weight):
        fn = step_objective(groups, T0, unit, lim, scale, nid_weight)

        def counted(z):
            counts[scale] = counts.get(scale, 0) + 1
            return fn(z)

        return counted

    return wrapped


def solve_table(scene, T: np.ndarray, solves: int, tolerances: list[str], offset: tuple[float, float]) -> None:
    """_optimise on image edges from ``solves`` starts ``offset`` (deg, m) off T under each tolerance setting."""
    rng = np.random.default_rng(0)
    starts = [perturb(T, refine._jitter(rng, *offset)) for _ in range(solves)]
    groups = [Refinement(scene, T0).groups for T0 in starts]  # each start's points, culled there (as a run's)
    shipped, step_objective = (refine.POWELL_XTOL, refine.POWELL_FTOL), refine._step_objective
    print(f"\nstarts {offset[0]:g} deg / {100 * offset[1]:g} cm off the truth")
    print("| Powell xtol : ftol per scale | evaluations per solve, per scale | s per solve | optimum from the "
          "truth, median / worst (deg / cm) |")
    print("|---|---|---|---|")
    for spec in tolerances:
        xtol, ftol = shipped if spec == "shipped" else [tuple(float(v) for v in part.split(",")) for part in spec.split(":")]
        refine.POWELL_XTOL, refine.POWELL_FTOL = xtol, ftol
        counts: dict = {}
        refine._step_objective = _counting(step_objective, counts)
        errors, t = [], time.perf_counter()
        try:
            for T0, g in zip(starts, groups):
                T_opt = perturb(T0, refine._optimise(g, T0, np.deg2rad(3.0), 0.2, 0.0))
                errors.append((rotation_error_deg(T[:3, :3], T_opt[:3, :3]), 100 * np.linalg.norm(T[:3, 3] - T_opt[:3, 3])))
        finally:
            refine._step_objective = step_objective
        seconds = (time.perf_counter() - t) / solves
        e = np.array(errors)
        per_scale = " / ".join(f"{counts.get(k, 0) / solves:.0f}" for k in range(len(SCALES)))
        print(f"| {xtol} : {ftol}{' (shipped)' if (xtol, ftol) == shipped else ''} | {per_scale} | {seconds:.2f} | "
              f"{np.median(e[:, 0]):.3f} / {np.median(e[:, 1]):.2f}; {e[:, 0].max():.3f} / {e[:, 1].max():.2f} |")
    refine.POWELL_XTOL, refine.POWELL_FTOL = shipped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=100)
    ap.add_argument("--solves", type=int, default=0, help="also time this many Powell solves per tolerance setting")
    ap.add_argument("--offset", type=float, nargs=2, default=(1.0, 0.05), metavar=("DEG", "M"))
    ap.add_argument("--tolerances", nargs="*", default=["shipped"], help='"XTOL0,XTOL1:FTOL0,FTOL1" or shipped')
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
    if args.solves:
        solve_table(scene, T, args.solves, args.tolerances, tuple(args.offset))

if __name__ == "__main__":
    main()
