"""Where scan-to-scan registration (calib.geometry.ego_motion.register, the deskew's cost) spends its time.

    .venv/bin/python tools/bench_register.py [LOG] [--frames 3 7 11] [--repeats 3]

Each chosen frame's scan is registered against its neighbouring scan step by step, as register() does it
(clouds, target normals, the ICP stages, the translation condition from ICP's last pairs), and the CPU time
of each step is printed per registration (one thread, as on a worker). The k-d tree condition that
register() used before session 13 is timed beside it, with both values, for the record.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.geometry import ego_motion as em  # noqa: E402


def _kd_tree_condition(src, tgt, T: np.ndarray) -> float:
    """The condition as register() measured it before: a k-d tree query at the final pose."""
    from scipy.spatial import cKDTree

    p = np.asarray(src.points) @ T[:3, :3].T + T[:3, 3]
    dist, j = cKDTree(np.asarray(tgt.points)).query(p, distance_upper_bound=em.ICP_STAGES_M[-1])
    n = np.asarray(tgt.normals)[j[np.isfinite(dist)]]
    eig = np.linalg.eigvalsh(n.T @ n)
    return float(eig[0] / eig[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", nargs="?", default=str(ROOT / "sample_logs" / "synthetic_drive.mcap"))
    ap.add_argument("--frames", type=int, nargs="*", default=[3, 7, 11])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    from calib._open3d import open3d
    from calib._threads import one_thread_libraries
    from calib.io import iter_frames, open_log, plan_sync

    one_thread_libraries()
    reg = open3d().pipelines.registration
    with open_log(args.log) as log:
        frames = list(iter_frames(log, plan=plan_sync(log), frame_indices=args.frames, neighbour_scans=True))
    steps: dict[str, float] = {}
    points, conditions = [], []

    def timed(name: str, fn, *fn_args):
        t = time.process_time()
        out = fn(*fn_args)
        steps[name] = steps.get(name, 0.0) + time.process_time() - t
        return out

    for _ in range(args.repeats):
        for f in frames:
            src = timed("source cloud", em._o3d_cloud, np.asarray(f.meta["neighbour_cloud"].xyz, np.float64), False)
            tgt = timed("target cloud + normals", em._o3d_cloud, np.asarray(f.cloud.xyz, np.float64), True)
            T, res = np.eye(4), None
            for dist in em.ICP_STAGES_M:
                res = timed(f"ICP stage {dist} m", reg.registration_icp, src, tgt, dist, T,
                            reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=dist)),
                            reg.ICPConvergenceCriteria(max_iteration=30))
                T = np.asarray(res.transformation)
            new = timed("condition (ICP's pairs)", em._translation_condition, np.asarray(tgt.normals),
                        np.asarray(res.correspondence_set))
            old = timed("condition (k-d tree, before)", _kd_tree_condition, src, tgt, T)
            points.append(len(src.points))
            conditions.append((new, old))
    n = args.repeats * len(frames)
    print(f"{args.log}: frames {args.frames}, {args.repeats} repeats, {np.mean(points):.0f} source points "
          "after the voxel filter\n")
    print("| step | CPU ms per registration |\n|---|---|")
    for name, s in steps.items():
        print(f"| {name} | {s / n * 1e3:.1f} |")
    total = sum(s for k, s in steps.items() if "before" not in k)
    print(f"| register() now | {total / n * 1e3:.1f} |\n")
    worst = max(abs(a - b) for a, b in conditions)
    print(f"condition, ICP's pairs vs k-d tree: largest difference {worst:.1e} (values {min(conditions)[0]:.4f}"
          f"-{max(conditions)[0]:.4f})")


if __name__ == "__main__":
    main()
