"""Bias and accuracy of calib.refine on real KITTI frames (validation only) and on synthetic drives.

    .venv/bin/python tools/bench_refine.py                 # the 4 KITTI frames of /work/shared/data/real
    .venv/bin/python tools/bench_refine.py --synthetic 8   # 8 synthetic frames per scene seed (SimSampler)
    .venv/bin/python tools/bench_refine.py --log calib_out/bench_logs/pjlab_2frames.mcap   # any log with a .gt.yaml
    .venv/bin/python tools/bench_refine.py --log ... --no-intensity-steps   # depth edges alone (steps: RunConfig's default)

For each start (exactly the ground truth; planted 1 deg / 5 cm offsets in random directions) it prints
how far the refinement's optimum lies from the truth, whether cross-validation accepted it, and the time.
"optimum" is the pose the optimiser found (perturb(T_start, delta)); "answer" is what refine_extrinsic
returns (the start when the held-out check rejects the move). This is validation: constants in
calib/refine.py are never tuned on the real frames.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.geometry.metrics import pose_errors  # noqa: E402
from calib.geometry.se3 import make_T, nearest_rotation, perturb  # noqa: E402
from calib.pipeline import RunConfig  # noqa: E402
from calib.refine import prepare_frames, refine_extrinsic  # noqa: E402
from calib.types import CameraModel  # noqa: E402

KITTI_FRAMES = [("kitti_object_vis", "000001"), ("kitti_object_vis", "000002"), ("cvml_project_kitti", "000114"),
                ("mmdet3d_demo_kitti", "000008")]


def load_kitti(root: Path) -> tuple[list, np.ndarray]:
    """The four KITTI frames sharing one calibration: [(image, camera, xyz, intensity)], T_cam_lidar."""
    entries = json.loads((root / "frames.json").read_text())
    frames, Ts = [], []
    for source, fid in KITTI_FRAMES:
        e = next(x for x in entries if x["source"] == source and x["frame_id"] == fid)
        pts = np.fromfile(root / e["points"], dtype=np.float32).reshape(-1, 4)
        img = cv2.cvtColor(cv2.imread(str(root / e["image"]), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        w, h = e["image_size"]
        assert img.shape[:2] == (h, w), (img.shape, e["image_size"])
        cam = CameraModel(np.array(e["K"]), np.zeros(5), w, h, "none")
        frames.append((img, cam, pts[:, :3], pts[:, 3]))
        Ts.append(np.array(e["T_lidar_to_cam"]))
    for T in Ts[1:]:
        assert np.allclose(T, Ts[0], atol=1e-6), "the KITTI frames should share one calibration"
    # the published matrices are rigid to ~1e-8 only; snap so a zero move reads as exactly zero error
    return frames, make_T(nearest_rotation(Ts[0][:3, :3]), Ts[0][:3, 3])


def load_synthetic(seed: int, n: int) -> tuple[list, np.ndarray]:
    """n views of one procedural street through a fixed KITTI-like rig at half resolution."""
    from calib.geometry.camera import resize_camera
    from calib.sim.rig import Rig, kitti_like
    from calib.sim.sampler import SimSampler

    r = kitti_like()
    rig = Rig(r.lidar_model, r.T_vehicle_lidar, resize_camera(r.camera, 0.5, 0.5), r.T_vehicle_cam, "kitti_half")

    s = SimSampler(seed, views_per_scene=max(n // 2, 1), nthreads=2, fixed_rig=rig)  # one extrinsic, like a drive
    frames = []
    for i in range(n):
        d = s.sample(i)
        frames.append((d["image"], d["camera"], d["xyz"], d["intensity"]))
    return frames, rig.T_cam_lidar


def load_log(log: Path, max_frames: int = 50, intensity_steps: bool = False) -> tuple[list, np.ndarray]:
    """A log's frames as `calib run` hands them to refinement (stage 1's spread, deskewed where the scans
    carry point times, thinned), and the truth from its <log>.gt.yaml (first camera)."""
    from calib.frame_workers import frame_rng
    from calib.io import open_log, plan_sync
    from calib.pipeline import _deskew
    from calib.select import spread_frames, thin_frame
    from tools.bench_run import ground_truth

    config = RunConfig(max_frames=max_frames, intensity_steps=intensity_steps)
    topic, T_gt = next(iter(ground_truth(log.with_suffix("").with_suffix(".gt.yaml")).items()))
    frames = []
    with open_log(str(log)) as opened:
        plan = plan_sync(opened, camera_topic=topic, lidar_topic=None, intrinsics=None)
        for f in spread_frames(opened, plan, config.max_frames, config.candidate_factor, config.deskew, []):
            thin = thin_frame(_deskew(f, config)[0], config.refine_points, frame_rng(config.seed, f.index))
            c = thin.cloud
            frames.append((thin.image.pixels, thin.camera, c.xyz, c.intensity, c.ring,
                           thin.meta.get("depth_edges"), thin.meta.get("depth_edge_kinds"), thin.meta.get("depth_edge_spans")))
    # a published truth can be rigid to a few 1e-4 only (PJLab's: 0.07 deg): snap it, as refinement does
    return frames, make_T(nearest_rotation(T_gt[:3, :3]), T_gt[:3, 3])


def planted_offsets(rng: np.random.Generator, count: int, rot_deg: float = 1.0, trans_m: float = 0.05) -> list:
    out = []
    for _ in range(count):
        w, v = rng.normal(size=3), rng.normal(size=3)
        out.append(np.r_[w / np.linalg.norm(w) * np.deg2rad(rot_deg), v / np.linalg.norm(v) * trans_m])
    return out


def run(name: str, frames: list, T_gt: np.ndarray, offsets: int, objective: str, seed: int) -> list[dict]:
    rows = []
    starts = [("truth", np.zeros(6))] + [(f"1deg/5cm #{i}", d) for i, d in
                                         enumerate(planted_offsets(np.random.default_rng(seed), offsets))]
    for label, d0 in starts:
        T0 = perturb(T_gt, d0)
        t = time.perf_counter()
        res = refine_extrinsic(frames, T0, objective=objective)
        dt = time.perf_counter() - t
        e_opt = pose_errors(T_gt, perturb(T0, res.delta))
        e_ans = pose_errors(T_gt, res.T_cam_lidar)
        rows.append(dict(set=name, start=label, opt_deg=e_opt["rot_deg"], opt_cm=100 * e_opt["trans_m"],
                         accepted=res.accepted, ans_deg=e_ans["rot_deg"], ans_cm=100 * e_ans["trans_m"], s=dt,
                         axes_deg=np.round(e_opt["rot_axis_deg"], 2).tolist(),
                         axes_cm=np.round(np.array(e_opt["trans_axis_m"]) * 100, 1).tolist()))
        r = rows[-1]
        print(f"| {name} | {label} | {r['opt_deg']:.3f} | {r['opt_cm']:.2f} | {r['accepted']} | {r['ans_deg']:.3f} | "
              f"{r['ans_cm']:.2f} | {r['axes_deg']} | {r['axes_cm']} | {dt:.1f} |", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="/work/shared/data/real", help="folder with frames.json")
    ap.add_argument("--synthetic", type=int, default=0, help="frames per synthetic scene seed (0: real KITTI)")
    ap.add_argument("--seeds", type=int, default=3, help="synthetic scene seeds")
    ap.add_argument("--offsets", type=int, default=4, help="planted 1 deg / 5 cm starts per set")
    ap.add_argument("--objective", default="edges", choices=["edges", "nid", "edges+nid"])
    ap.add_argument("--log", type=Path, default=None, help="a log with <log>.gt.yaml beside it, instead")
    ap.add_argument("--max-frames", type=int, default=50, help="with --log: frames spread over it")
    ap.add_argument("--intensity-steps", action=argparse.BooleanOptionalAction, default=RunConfig().intensity_steps,
                    help="also match image edges by the steps of LiDAR intensity (RunConfig.intensity_steps, "
                         "whose default this follows)")
    args = ap.parse_args()
    steps = args.intensity_steps
    print(f"objective={args.objective}")
    print("| set | start | optimum err deg | optimum err cm | accepted | answer err deg | answer err cm | "
          "optimum rot axes deg (cam x,y,z) | optimum trans axes cm | s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    if args.log:
        frames, T = load_log(args.log, args.max_frames, steps)
        run(args.log.stem, prepare_frames(frames, steps), T, args.offsets, args.objective, 0)
    elif args.synthetic:
        for seed in range(args.seeds):
            frames, T = load_synthetic(seed, args.synthetic)
            run(f"synthetic seed {seed}", prepare_frames(frames, steps), T, args.offsets, args.objective, seed)
    else:
        frames, T = load_kitti(Path(args.data))
        run("KITTI x4", prepare_frames(frames, steps), T, args.offsets, args.objective, 0)


if __name__ == "__main__":
    main()
