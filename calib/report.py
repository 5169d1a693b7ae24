"""The human-facing outputs of a run: frames.csv, report.md and its PNG plots (matplotlib, Agg).

Every file goes through calib.export.atomic so a crash leaves no half-written output.
"""

from __future__ import annotations

import csv
import io

import cv2
import numpy as np

from calib.export.atomic import atomic_write_bytes, atomic_write_text
from calib.geometry.camera import project_lidar
from calib.geometry.se3 import delta_between, deviation, quat_xyzw_from_R, rpy_from_R
from calib.geometry.visibility import zbuffer_visible


def _fig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def frames_csv(run) -> str:
    """frames.csv: one row per frame looked at: pose, inliers, RMSE, status and why."""
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(["frame", "stamp_ns", "status", "reason", "matches", "inliers", "rmse_px", "points_in_view", "texture",
                "seconds", "speed_mps", "turn_dps", "point_times", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw", "dev_rot_deg", "dev_trans_m"])
    for r in run.records:
        row = [r.index, r.stamp_ns, r.status, r.reason, r.num_matches, r.num_inliers, f"{r.rmse_px:.3f}",
               r.points_in_view, f"{r.texture:.3e}", f"{r.seconds:.3f}", f"{r.speed_mps:.2f}",
               f"{r.turn_dps:.2f}", r.point_times]
        if r.T_cam_lidar is not None:
            d = delta_between(run.T_final, r.T_cam_lidar)
            row += [f"{v:.5f}" for v in r.T_cam_lidar[:3, 3]]
            row += [f"{v:.6f}" for v in quat_xyzw_from_R(r.T_cam_lidar[:3, :3])]
            row += [f"{np.degrees(np.linalg.norm(d[:3])):.4f}", f"{np.linalg.norm(d[3:]):.4f}"]
        else:
            row += [""] * 9
        w.writerow(row)
    return out.getvalue()


def overlay_image(image_rgb: np.ndarray, camera, xyz_lidar: np.ndarray, T_cam_lidar: np.ndarray,
                  max_depth: float = 60.0) -> np.ndarray:
    """RGB image with the visible LiDAR points drawn coloured by depth (OpenCV projection, z-buffer)."""
    uv, depth, mask = project_lidar(T_cam_lidar, xyz_lidar, camera)
    vis = np.zeros(len(uv), bool)
    vis[mask] = zbuffer_visible(uv[mask], depth[mask], camera.width, camera.height)
    img = image_rgb.copy()
    d = np.clip(depth[vis] / max_depth, 0, 1)
    colours = cv2.applyColorMap((255 * (1 - d)).astype(np.uint8).reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)
    radius = max(1, round(camera.width / 900))
    for (u, v), c in zip(uv[vis].astype(int), colours[:, ::-1]):
        cv2.circle(img, (int(u), int(v)), radius, tuple(int(x) for x in c), -1)
    return img


def _spread_plot(run) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    used = [r for r in run.records if r.T_cam_lidar is not None]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
    d = np.array([delta_between(run.T_final, r.T_cam_lidar) for r in used]).reshape(-1, 6)
    index = np.array([r.index for r in used])
    colour = ["tab:blue" if r.status == "used" else "tab:red" for r in used]  # one scatter each: 50 calls took 1.5 s
    axes[0].scatter(index, np.degrees(np.linalg.norm(d[:, :3], axis=1)), c=colour, s=14)
    axes[1].scatter(index, 100 * np.linalg.norm(d[:, 3:], axis=1), c=colour, s=14)
    for ax, label in zip(axes, ("rotation from final (deg)", "translation from final (cm)")):
        ax.set(xlabel="frame", ylabel=label)
        ax.set_yscale("symlog", linthresh=0.1)
        # ticks at 1, 2, 5 x each decade: with powers of ten alone a spread within one decade had no label
        ax.yaxis.set_major_locator(matplotlib.ticker.SymmetricalLogLocator(base=10, linthresh=0.1, subs=[1, 2, 5]))
        ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.grid(alpha=0.3)
    fig.tight_layout()
    axes[0].set_title("per-frame estimates (blue used, red rejected)", fontsize=9)
    return _fig_png(fig)


def _stage_plot(stages: dict[str, np.ndarray], T_final: np.ndarray) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(stages)
    devs = [deviation(T_final, stages[n]) for n in names]
    rot, tr = [d[0] for d in devs], [100 * d[1] for d in devs]
    # horizontal bars: the stages' names ("refined from the co-located start") overlapped as x labels
    fig, axes = plt.subplots(1, 2, figsize=(9, 0.45 * len(names) + 1.2), sharey=True)
    y = np.arange(len(names))[::-1]  # the first stage on top
    for ax, values, colour, label, fmt in ((axes[0], rot, "tab:blue", "deg from final", "{:.2f}"),
                                           (axes[1], tr, "tab:orange", "cm from final", "{:.1f}")):
        ax.barh(y, values, color=colour)
        ax.set(xlabel=label)
        ax.set_xlim(0, 1.25 * max([*values, 1e-9]))
        for yi, v in zip(y, values):
            ax.text(v, yi, " " + fmt.format(v), va="center", fontsize=8)
    axes[0].set_yticks(y, names)
    fig.suptitle("how far each stage's answer is from the final one", fontsize=9)
    fig.tight_layout()
    return _fig_png(fig)


def _profile_plot(profile: np.ndarray, cost: np.ndarray, applied: float, estimate: float, what: str, none: str,
                  title: str, unit: str = "ms") -> bytes:
    """The frames' mean edge cost against a timing of the camera (calib.latency_check's profiles: its latency,
    its rolling shutter's readout) or its intrinsics (calib.intrinsics_check): the minimum is what the frames point
    at; a flat curve, frames that cannot tell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot(profile, cost, "-o", ms=3, color="tab:blue")
    ax.axvline(0.0, color="tab:red", ls="--", lw=1, label=f"{none} (0 {unit})")
    if applied:
        ax.axvline(applied, color="tab:green", lw=1, label=f"this run's ({applied:.1f} {unit})")
    ax.axvline(estimate, color="black", lw=1, ls=":", label=f"estimate ({estimate:.1f} {unit})")
    ax.set(xlabel=what, ylabel="mean edge cost (lower fits better)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=8)
    fig.tight_layout()
    return _fig_png(fig)


def _check_plots(out, run) -> list[str]:
    """plots/latency.png and plots/readout.png where the latency check drew them, plots/<axis>.png (focal,
    distortion, cx, cy) where the intrinsics check found the intrinsics off; their report.md lines."""
    found = getattr(run, "latency", None)
    lines = []
    for check in getattr(run, "intrinsics", {}).values():
        if check.off:
            what, label, unit, scale = check.profile_axis()
            atomic_write_bytes(out / "plots" / f"{check.axis}.png", _profile_plot(
                np.array(check.tried) * scale, np.array(check.scores), 0.0, check.offset * scale, label,
                "the intrinsics given", f"image edges against the camera's {what} (the extrinsic solved again at each)",
                unit=unit))
            lines.append(f"![{what}](plots/{check.axis}.png)")
    if found is not None and found.profile_ms is not None:
        atomic_write_bytes(out / "plots" / "latency.png", _profile_plot(
            found.profile_ms, found.profile_cost, run.camera_latency_ms, run.camera_latency_ms + found.latency_ms,
            "camera latency: stamp minus exposure (ms)", "stamps as they are",
            "image edges against the camera's latency (the translation following the mean motion)"))
        lines.append("![camera latency](plots/latency.png)")
    if found is not None and found.readout_profile_ms is not None:
        atomic_write_bytes(out / "plots" / "readout.png", _profile_plot(
            found.readout_profile_ms, found.readout_profile_cost, run.readout_ms, run.readout_ms + found.readout_ms,
            "rolling shutter readout, first row to last (ms)", "a global shutter",
            "image edges against the camera's readout time (at the answer)"))
        lines.append("![rolling shutter readout](plots/readout.png)")
    return lines


def write_report(out_dir, run, calibration, log_name: str, extra_notes: list[str]) -> None:
    """report.md with plots: summary, verdict and reasons, per-stage answers, per-frame spread, overlays."""
    from pathlib import Path

    out = Path(out_dir)
    atomic_write_bytes(out / "plots" / "frame_spread.png", _spread_plot(run))
    stages = {"start": run.T_init}
    if run.fusion is not None:
        stages["consensus"] = run.fusion.consensus_T
        stages["fused"] = run.fusion.T_cam_lidar
    if run.refine is not None:
        from calib.refine_starts import START_NAMES

        label = "refined" + ("" if run.refine_start == "fused" else f" from the {START_NAMES[run.refine_start]}")
        stages[label if run.refine.accepted else f"{label} (not kept)"] = run.refine.T_cam_lidar
    atomic_write_bytes(out / "plots" / "stages.png", _stage_plot(stages, run.T_final))
    check_plots = _check_plots(out, run)
    overlays = []
    for k, fr in enumerate(run.review_frames):
        img = overlay_image(fr.image.pixels, fr.camera, fr.cloud.xyz, run.T_final)
        ok, png = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 85])
        name = f"plots/overlay_{k}_frame{fr.index}.jpg"
        atomic_write_bytes(out / name, png.tobytes())
        overlays.append((fr.index, name))

    T = run.T_final
    sig_r, sig_t = calibration.rotation_sigma_deg, calibration.translation_sigma_m
    T_lc = np.linalg.inv(T)
    rpy = np.degrees(rpy_from_R(T_lc[:3, :3]))
    v = run.verdict
    lines = [
        f"# calib run: {log_name} ({run.camera_topic})",
        "",
        f"**Verdict: {v.verdict}**",
        "",
        *[f"- {r}" for r in v.reasons],
        *([] if v.reasons else ["- every check passed" + (f": {v.confirmation}" if v.confirmation else "")]),
        "",
        "## Result: T_cam_lidar (LiDAR -> camera optical frame)",
        "",
        "| | x | y | z |",
        "|---|---|---|---|",
        f"| translation (m) | {T[0, 3]:.4f} | {T[1, 3]:.4f} | {T[2, 3]:.4f} |",
        f"| 1-sigma (m) | {sig_t[0]:.4f} | {sig_t[1]:.4f} | {sig_t[2]:.4f} |",
        f"| 1-sigma about camera axes (deg) | {sig_r[0]:.3f} | {sig_r[1]:.3f} | {sig_r[2]:.3f} |",
        "",
        f"quat_xyzw: {np.round(quat_xyzw_from_R(T[:3, :3]), 6).tolist()}",
        "",
        "Camera optical frame in the LiDAR frame (a URDF joint, parent LiDAR, child optical frame): "
        f"xyz {np.round(T_lc[:3, 3], 4).tolist()} m, rpy {np.round(rpy, 3).tolist()} deg.",
        "",
        "## Quality",
        "",
        f"- frames: {v.frames_used} used of {v.frames_total} estimated "
        f"({sum(r.status == 'skipped' for r in run.records)} skipped by selection)",
        (f"- pooled inlier ratio: {v.inlier_ratio:.2f}; joint reprojection RMSE: {v.reprojection_rmse_px:.2f} px; "
         f"held-out RMSE: {v.heldout_rmse_px:.2f} px") if run.refine_start == "fused" else
        "- the network's matches are not part of this answer (see the verdict); the 1-sigma above is the "
        + ("jackknife spread of the joint refinement's folds (edges and NID) plus the move to it from the edge "
           "answer" if run.joint else "jackknife spread of the refinement's held-out folds")
        + (" plus the bias check's disagreement" if run.intensity_check is not None else ""),
    ]
    if getattr(run, "basin", None) is not None and run.basin.delta is not None:
        lines[-1] += ("; the 1-sigma includes the distance to another optimum image edges fit as well "
                      f"({run.basin.rot_deg:.2f} deg, {run.basin.trans_m:.3f} m: the basin check)")
    if run.refine is not None:
        r = run.refine
        from calib.refine_starts import START_LABELS

        start = START_LABELS[run.refine_start]
        lines.append(f"- refinement from {start}: {'kept' if r.accepted else 'not kept'} ({r.reason})")
    if getattr(run, "camera_latency_ms", 0.0):
        lines.append(f"- camera latency: images paired and scans deskewed {run.camera_latency_ms:.1f} ms before each "
                     "image's stamp (`--camera-latency-ms`, or measured: calib/latency_check.py)")
    if getattr(run, "readout_ms", 0.0):
        lines.append(f"- rolling shutter: each scan point moved to its image row's instant over a {run.readout_ms:.1f} ms "
                     "readout (`--readout-ms`, or measured: calib/rolling_shutter.py, calib/latency_check.py)")
    lines += [f"- {n}" for n in extra_notes]
    lines += [
        f"- time: {run.timings.get('total_s', 0):.1f} s for {run.timings.get('frames', 0)} frames "
        f"(network+PnP {run.timings.get('network_s', 0):.1f} s, fuse {run.timings.get('fuse_s', 0):.1f} s, "
        f"refine {run.timings.get('refine_s', 0):.1f} s, judge with the bias check "
        f"{run.timings.get('judge_s', 0):.1f} s)",
        *[line for plot in check_plots for line in ("", plot)],
        "",
        "## Stages",
        "",
        "| stage | deg from final | cm from final |",
        "|---|---|---|",
        *[f"| {n} | {dr:.3f} | {100 * dt:.2f} |" for n, (dr, dt) in
          ((n, deviation(T, S)) for n, S in stages.items())],
        "",
        "![stages](plots/stages.png)",
        "",
        "## Per-frame estimates",
        "",
        "![spread](plots/frame_spread.png)",
        "",
        "See frames.csv for every frame, with the reason for each rejection.",
        "",
        "## Overlays with the final result",
        "",
        "LiDAR points coloured by depth (near red, far blue), projected with the full distortion model and",
        "hidden points culled. Points should sit on the edges of poles, cars and facades.",
        "",
        *[f"![frame {i}]({name})" for i, name in overlays],
        "",
        "Open run.rrd (`calib view <this folder>`) to step through every frame and toggle the stages.",
        "",
    ]
    atomic_write_text(out / "report.md", "\n".join(lines))
