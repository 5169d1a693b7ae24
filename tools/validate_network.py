"""Validate CrossI2P weights alone (network -> RANSAC PnP) on held-out synthetic scenes and the real frames.

    .venv/bin/python tools/validate_network.py --real /work/shared/data/real/frames.json --synthetic 20 \
        --out docs/network

Per frame 10 fixed seeded perturbations (calib.train.protocols.fixed_inits, seed = frame number) for each
protocol. Metrics are design.md's; a frame where PnP fails (or keeps fewer than calib eval's 12 inliers)
keeps the initial guess and counts as a failure at every threshold (never skipped). The prior's own error (no network) is reported beside it.
Writes OUT/validation.json (per sample and aggregated), OUT/validation.md (tables), OUT/overlay_*.jpg.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.evaluate.data import frames_index, synthetic  # noqa: E402
from calib.evaluate.harness import MIN_PNP_INLIERS  # noqa: E402  (same failure rule as calib eval)
from calib.geometry.camera import project_lidar, project_points  # noqa: E402
from calib.geometry.metrics import correspondence_rmse_px, inlier_ratio, pose_errors  # noqa: E402
from calib.geometry.pnp import solve_pnp_ransac  # noqa: E402
from calib.geometry.se3 import invert, transform_points  # noqa: E402
from calib.model.api import load_estimator  # noqa: E402
from calib.train.protocols import fixed_inits  # noqa: E402

TAUS = (1, 3, 5, 10)
SUCCESS = ((1.0, 0.025), (2.0, 0.05), (5.0, 0.5), (10.0, 5.0))
OVERLAY_FRAMES = (0, 5, 11)  # data/real: KITTI 000000, nuScenes CAM_FRONT, PJLab auto_calib (three rigs)


def run_sample(est, s, T_init: np.ndarray) -> tuple[dict, np.ndarray]:
    T_gt = s.T_cam_lidar_gt
    xyz_prior = transform_points(T_init, s.xyz)
    t0 = time.perf_counter()
    corr = est.correspondences(s.image, s.camera, xyz_prior, s.intensity)
    t_net = time.perf_counter() - t0
    uv_true, _ = project_points(transform_points(T_gt @ invert(T_init), corr.xyz), s.camera)
    uv_true = np.where(np.isfinite(uv_true), uv_true, 1e9)
    r = solve_pnp_ransac(corr.xyz, corr.uv, s.camera, corr.weight)
    ok = bool(r.success) and r.num_inliers >= MIN_PNP_INLIERS
    T = r.T_cam_lidar @ T_init if ok else T_init
    e, e0 = pose_errors(T_gt, T), pose_errors(T_gt, T_init)
    row = {"key": s.key, "pnp_ok": ok, "n_corr": len(corr), "num_inliers": int(r.num_inliers),
           "rot_deg": e["rot_deg"], "rre_euler_deg": e["rre_euler_sum_deg"], "trans_m": e["trans_m"],
           "init_rot_deg": e0["rot_deg"], "init_trans_m": e0["trans_m"],
           "rmse_px": correspondence_rmse_px(corr.uv, uv_true) if len(corr) else float("inf"),
           "net_s": t_net, **{f"ir_{t}": inlier_ratio(corr.uv, uv_true, t) if len(corr) else 0.0 for t in TAUS}}
    return row, T


def aggregate(rows: list[dict]) -> dict:
    rot = np.array([r["rot_deg"] for r in rows])
    tr = np.array([r["trans_m"] for r in rows])
    ok = np.array([r["pnp_ok"] for r in rows])
    stats = lambda x: {"mean": float(np.mean(x)), "median": float(np.median(x)), "p90": float(np.percentile(x, 90))} if len(x) else {}  # noqa: E731
    out = {"samples": len(rows), "pnp_success": float(ok.mean()),
           "rot_deg": stats(rot), "trans_m": stats(tr), "rot_deg_ok": stats(rot[ok]), "trans_m_ok": stats(tr[ok]),
           "rre_euler_deg": stats(np.array([r["rre_euler_deg"] for r in rows])),
           "init_rot_deg": stats(np.array([r["init_rot_deg"] for r in rows])),
           "init_trans_m": stats(np.array([r["init_trans_m"] for r in rows])),
           "net_s_median": float(np.median([r["net_s"] for r in rows]))}
    rmse = np.array([r["rmse_px"] for r in rows])
    for t in TAUS:
        out[f"ir_{t}"] = float(np.mean([r[f"ir_{t}"] for r in rows]))
        out[f"rr_{t}"] = float(np.mean(rmse < t))
    for a, m in SUCCESS:
        out[f"success_{a:g}deg_{m:g}m"] = float(np.mean(ok & (rot < a) & (tr < m)))
    return out


def overlay(s, T: np.ndarray, path: Path, title: str) -> None:
    """Points projected with the estimate (colour = depth) on the image; the truth in a thin strip below."""
    img = cv2.cvtColor(s.image, cv2.COLOR_RGB2BGR)
    panels = []
    for name, TT in (("estimate", T), ("ground truth", s.T_cam_lidar_gt)):
        p = img.copy()
        uv, depth, m = project_lidar(TT, s.xyz, s.camera)
        col = cv2.applyColorMap(np.clip(255 - depth[m] * 5, 0, 255).astype(np.uint8).reshape(-1, 1), cv2.COLORMAP_JET)
        for (u, v), c in zip(uv[m][::3].astype(int), col[::3, 0]):
            cv2.circle(p, (int(u), int(v)), 1, tuple(int(x) for x in c), -1)
        cv2.putText(p, f"{title} - {name}", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
        panels.append(p)
    out = np.concatenate(panels, 0)
    scale = min(1.0, 1280 / out.shape[1])
    cv2.imwrite(str(path), cv2.resize(out, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA),
                [cv2.IMWRITE_JPEG_QUALITY, 85])


def table(name: str, agg: dict) -> str:
    f = lambda d, k: f"{d[k]:.2f}" if d else "-"  # noqa: E731
    return (f"| {name} | {agg['samples']} | {agg['pnp_success']:.2f} | {f(agg['rot_deg'], 'median')} / "
            f"{f(agg['rot_deg'], 'mean')} / {f(agg['rot_deg'], 'p90')} | {f(agg['trans_m'], 'median')} / "
            f"{f(agg['trans_m'], 'mean')} / {f(agg['trans_m'], 'p90')} | {f(agg['init_rot_deg'], 'median')} / "
            f"{f(agg['init_trans_m'], 'median')} | "
            + " / ".join(f"{agg[f'ir_{t}']:.2f}" for t in TAUS) + " | "
            + " / ".join(f"{agg[k]:.2f}" for k in agg if k.startswith("success_")) + " |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", default=None, help="registry name or .pt path (default: shipped)")
    ap.add_argument("--real", default="/work/shared/data/real/frames.json")
    ap.add_argument("--synthetic", type=int, default=20, help="held-out synthetic samples (0: none)")
    ap.add_argument("--perturbations", type=int, default=10)
    ap.add_argument("--protocols", nargs="+", default=["calib-prior", "calib-global"])
    ap.add_argument("--out", default="docs/network")
    ap.add_argument("--overlays", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-frames", type=int, default=None, help="first N frames of each set (smoke runs)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    est = load_estimator(a.weights)
    sets = {}
    if a.real:
        sets["real"] = frames_index(a.real)
    if a.synthetic:
        sets["synthetic"] = synthetic(a.synthetic)
    result = {"weights": est.weights_name, "sha256": est.sha256, "sets": {}}
    md = [f"weights `{est.weights_name}` sha256 `{est.sha256[:16]}...`", "",
          "| set / protocol | samples | PnP ok | rot err deg med / mean / p90 | trans err m med / mean / p90 | "
          "prior err med deg / m | IR@1/3/5/10 px | success 1°2.5cm / 2°5cm / 5°0.5m / 10°5m |",
          "|---|---|---|---|---|---|---|---|"]
    n_overlay = 0
    for set_name, refs in sets.items():
        for proto in a.protocols:
            rows = []
            for fi, ref in enumerate(refs[: a.max_frames]):
                s = ref.load()
                inits = fixed_inits(s.T_cam_lidar_gt, proto, seed=fi, count=a.perturbations)
                frame_rows = []
                for pi, T_init in enumerate(inits):
                    row, T = run_sample(est, s, T_init)
                    row.update(protocol=proto, perturbation=pi, seed=fi)
                    frame_rows.append(row)
                    if set_name == "real" and proto == "calib-prior" and pi == 0 and n_overlay < a.overlays and fi in OVERLAY_FRAMES:
                        overlay(s, T, out / f"overlay_{n_overlay}.jpg",
                                f"{s.key} rot {row['rot_deg']:.1f} deg, t {row['trans_m']:.2f} m")
                        n_overlay += 1
                rows += frame_rows
                fa = aggregate(frame_rows)
                print(f"{set_name} {proto} {s.key}: rot med {fa['rot_deg']['median']:.2f} deg, "
                      f"t med {fa['trans_m']['median']:.2f} m (prior {fa['init_rot_deg']['median']:.1f} deg, "
                      f"{fa['init_trans_m']['median']:.2f} m), pnp ok {fa['pnp_success']:.2f}", flush=True)
            agg = aggregate(rows)
            per_frame = {}
            for r in rows:
                per_frame.setdefault(r["key"], []).append(r)
            result["sets"][f"{set_name}/{proto}"] = {"aggregate": agg, "per_frame": {k: aggregate(v) for k, v in per_frame.items()},
                                                     "rows": rows}
            md.append(table(f"{set_name} / {proto}", agg))
    (out / "validation.json").write_text(json.dumps(result, indent=1))
    (out / "validation.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
