"""Benchmark calib.sim: speed (training samples per second) and realism (against real KITTI frames).

    .venv/bin/python tools/bench_sim.py --samples 64 --views-per-scene 32 --threads 2 [--workers 2]
    .venv/bin/python tools/bench_sim.py --realism docs/img --real /work/shared/data/real

Speed: 160x512 image + 64-beam scan per sample, scene building included. Prints one JSON line: samples/s,
CPU seconds per sample, scene-build share, points per scan and the load average during the run (on a
shared machine a high load makes the wall-clock number a lower bound).
Realism: renders kitti_like frames and compares them with the real KITTI frames of frames.json (same
overlay rendering, histograms of points-in-view, depth, intensity, image gradients); writes PNGs and
prints the statistics as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing


def _worker(args: argparse.Namespace, indices: list[int], threads: int) -> dict:
    """Sample ``indices`` in a fresh process; timings start after a warm-up sample on another scene."""
    import cv2

    cv2.setNumThreads(1)
    from calib.sim.sampler import SimSampler

    s = SimSampler(args.seed, (args.height, args.width), args.lidar, views_per_scene=args.views_per_scene,
                   column_scale=args.column_scale, nthreads=threads)
    s.sample(10**6)  # warm up imports and the open3d runtime on a scene that is not measured
    s.scene_build_s = 0.0
    t0, c0 = time.time(), time.process_time()
    pts = [len(s.sample(i)["xyz"]) for i in indices]
    return {"t0": t0, "t1": time.time(), "cpu": time.process_time() - c0, "build": s.scene_build_s, "pts": pts}


def _frame_stats(image: np.ndarray, xyz: np.ndarray, inten: np.ndarray, T: np.ndarray, camera) -> dict:
    """Per-frame statistics compared between real and synthetic frames."""
    import cv2

    from calib.geometry.camera import project_lidar

    uv, depth, ok = project_lidar(T, xyz, camera)
    g = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    grad = np.hypot(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))
    return {"in_view": int(ok.sum()), "depth": depth[ok], "intensity": inten[ok], "grad": grad.ravel()[::7],
            "lum": g.ravel()[::7], "range_all": np.linalg.norm(xyz, axis=1)}


def realism(out_dir: Path, real_dir: Path, sim_frames: int, seed: int) -> dict:
    """Render kitti_like frames, load the real KITTI frames, write the overlay and histogram PNGs."""
    import json as _json

    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from calib.sim.overlay import depth_overlay
    from calib.sim.rig import kitti_like
    from calib.sim.sequence import simulate_drive
    from calib.types import CameraModel

    out_dir.mkdir(parents=True, exist_ok=True)
    real, real_imgs = [], []
    for e in _json.loads((real_dir / "frames.json").read_text()):
        if e["points_format"] != "kitti_bin_xyzi" or "kitti" not in e["source"]:
            continue
        xyzi = np.fromfile(real_dir / e["points"], dtype="<f4").reshape(-1, 4)
        img = cv2.imread(str(real_dir / e["image"]))[..., ::-1].copy()
        w, h = e["image_size"]
        cam = CameraModel(np.array(e["K"]), np.zeros(5), w, h, "plumb_bob")
        T = np.array(e["T_lidar_to_cam"])
        st = _frame_stats(img, xyzi[:, :3], xyzi[:, 3], T, cam)
        st["cropped"] = "cropped" in (e.get("notes") or "") or e["source"] == "mmdet3d_demo_kitti"
        real.append(st)
        real_imgs.append((img, xyzi[:, :3], T, cam, f"{e['source']}/{e['frame_id']}"))
    sim, sim_imgs = [], []
    per = max(1, sim_frames // 4)
    for k in range(4):  # four drives (seeds), frames spread along each
        for f in simulate_drive(seed + k, per * 5, kitti_like()):
            if f.index % 5:
                continue
            sim.append(_frame_stats(f.image.pixels, f.cloud.xyz, f.cloud.intensity, f.T_cam_lidar_gt, f.camera))
            sim_imgs.append((f.image.pixels, f.cloud.xyz, f.T_cam_lidar_gt, f.camera, f"sim seed {seed + k} frame {f.index}"))
    # overlay: the same rendering for one synthetic and one real frame
    rows = []
    # the synthetic frame shown: the most open view (largest 90th percentile of in-view depth), like KITTI's
    k = int(np.argmax([np.percentile(f["depth"], 90) for f in sim]))
    for img, xyz, T, cam, name in (sim_imgs[k], real_imgs[1]):
        o = depth_overlay(img, xyz, T, cam, max_depth=50.0, radius=1)
        o = cv2.resize(o, (1242, 375))
        cv2.putText(o, name, (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 5)
        cv2.putText(o, name, (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
        rows.append(o)
    cv2.imwrite(str(out_dir / "sim_vs_kitti_overlay.png"), np.concatenate(rows, 0)[..., ::-1])
    # histograms
    fig, ax = plt.subplots(1, 5, figsize=(22, 4))
    def cat(frames, key, full_only=False):
        return np.concatenate([f[key] for f in frames if not (full_only and f.get("cropped"))])
    specs = [("depth", "depth of in-view points (m)", np.linspace(0, 80, 41)),
             ("intensity", "intensity of in-view points", np.linspace(0, 1, 41)),
             ("range_all", "range of all points (m)", np.linspace(0, 100, 41)),
             ("grad", "image gradient magnitude (Sobel)", np.linspace(0, 400, 41)),
             ("lum", "image luminance", np.linspace(0, 255, 41))]
    stats = {}
    for a, (key, label, bins) in zip(ax[:5], specs):
        full = key == "range_all"
        r, s_ = cat(real, key, full), cat(sim, key)
        a.hist(r, bins, density=True, alpha=0.5, label=f"real KITTI ({len(real)})")
        a.hist(s_, bins, density=True, alpha=0.5, label=f"synthetic kitti_like ({len(sim)})")
        a.set_xlabel(label)
        a.legend(fontsize=8)
        stats[key] = {"real_median": float(np.median(r)), "sim_median": float(np.median(s_)),
                      "real_p90": float(np.percentile(r, 90)), "sim_p90": float(np.percentile(s_, 90))}
    fig.tight_layout()
    fig.savefig(out_dir / "sim_vs_kitti_hist.png", dpi=80)
    full_real = [f["in_view"] for f in real if not f.get("cropped")]
    stats["in_view"] = {"real": [f["in_view"] for f in real], "sim_mean": float(np.mean([f["in_view"] for f in sim])),
                        "sim_min": int(min(f["in_view"] for f in sim)), "sim_max": int(max(f["in_view"] for f in sim)),
                        "real_mean_uncropped": float(np.mean(full_real))}
    stats["points_total"] = {"sim_mean": float(np.mean([len(f["range_all"]) for f in sim])),
                             "real_mean_uncropped": float(np.mean([len(f["range_all"]) for f in real if not f.get("cropped")]))}
    return stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--views-per-scene", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2, help="ray-casting threads (the target is 2 cores)")
    ap.add_argument("--lidar", default="hdl64")
    ap.add_argument("--height", type=int, default=160)
    ap.add_argument("--width", type=int, default=512)
    ap.add_argument("--column-scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1,
                    help="processes sampling disjoint scenes (a DataLoader with num_workers); each casts with "
                         "threads/workers threads")
    ap.add_argument("--realism", metavar="DIR", help="write the realism comparison PNGs into DIR instead")
    ap.add_argument("--real", default="/work/shared/data/real", help="folder with frames.json (real frames)")
    ap.add_argument("--sim-frames", type=int, default=24, help="synthetic kitti_like frames for the realism stats")
    args = ap.parse_args()
    if args.realism:
        print(json.dumps(realism(Path(args.realism), Path(args.real), args.sim_frames, args.seed)))
        return
    n, w = args.samples, max(1, args.workers)
    load0 = os.getloadavg()[0]
    if w == 1:
        runs = [_worker(args, list(range(n)), args.threads)]
    else:  # split by whole scenes so each worker reuses its scenes like a DataLoader worker would
        import multiprocessing as mp

        per = -(-n // w)
        chunks = [list(range(k * per, min(n, (k + 1) * per))) for k in range(w)]
        with mp.get_context("spawn").Pool(w) as pool:
            runs = pool.starmap(_worker, [(args, c, max(1, args.threads // w)) for c in chunks])
    dt = max(r["t1"] for r in runs) - min(r["t0"] for r in runs)
    cpu = sum(r["cpu"] for r in runs)
    pts = [p for r in runs for p in r["pts"]]
    build = sum(r["build"] for r in runs)
    print(json.dumps({
        "samples": args.samples, "seconds": round(dt, 2), "samples_per_s": round(args.samples / dt, 2),
        "s_per_sample": round(dt / args.samples, 4), "cpu_s_per_sample": round(cpu / args.samples, 4),
        # CPU seconds of all threads: with the cores to itself a sample takes between cpu/threads and cpu
        "samples_per_s_free_cores_bounds": [round(n / cpu, 2), round(n * args.threads / cpu, 2)],
        "scene_build_share_cpu": round(build / cpu, 3), "workers": w,
        "scenes": -(-args.samples // args.views_per_scene), "points_per_scan_mean": int(np.mean(pts)),
        "image": [args.height, args.width], "lidar": args.lidar, "threads": args.threads,
        "loadavg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)], "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
    }))


if __name__ == "__main__":
    main()
