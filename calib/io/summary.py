"""``calib topics LOG``: what is in a log and what calib would use from it.

``summarize_log`` makes one pass over the stamps of every camera and LiDAR topic (no pixel decoding),
reads the first CameraInfo of each camera and the static transforms, and plans the sync of every
camera/LiDAR pair. Problems (ambiguous topics, missing intrinsics, nothing pairs) are reported in the
summary rather than raised, except for a log that cannot be opened.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import CalibError
from calib.geometry.se3 import quat_xyzw_from_R
from calib.io.log import COMPRESSED_IMAGE, IMAGE, POINTCLOUD2, open_log
from calib.io.sync import (
    _check_plan,
    _median_period,
    _resolve_intrinsics,
    choose_topics,
    collect_stamps,
    find_camera_info_topic,
    plan_from_stamps,
)
from calib.io.tf import chain_transforms, read_static_edges
from calib.types import CameraModel


def _camera_dict(camera: CameraModel, source: str) -> dict[str, Any]:
    return {"source": source, "width": camera.width, "height": camera.height, "distortion_model": camera.distortion_model,
            "K": camera.K.tolist(), "D": camera.D.tolist()}


def summarize_log(path: str | Path, intrinsics: CameraModel | str | Path | None = None) -> dict[str, Any]:
    """JSON-able summary: format, duration, topics (type, count, rate), cameras with intrinsics, LiDARs,
    static transforms, one sync plan per camera/LiDAR pair, the pair calib would use (or why none), errors.
    """
    with open_log(path) as log:
        lidars = log.topics_of_type(POINTCLOUD2)
        cameras = log.topics_of_type(IMAGE, COMPRESSED_IMAGE)
        given, given_source = _resolve_intrinsics(intrinsics)
        info_topics = {c: find_camera_info_topic(log, c) for c in cameras}
        wanted_infos = sorted({t for t in info_topics.values() if t}) if given is None else []
        all_infos = sorted({t for t in info_topics.values() if t})
        stamps, infos, frame_ids = collect_stamps(log, cameras + lidars + all_infos, wanted_infos)
        edges = read_static_edges(log)
        chained = chain_transforms(edges)
        duration_s = max(log.end_ns - log.start_ns, 0) / 1e9
        topics = []
        for name, info in sorted(log.topics.items()):
            period = _median_period(stamps[name]) if name in stamps else None
            rate = 1e9 / period if period else ((info.count - 1) / duration_s if duration_s > 0 and info.count > 1 else None)
            topics.append({"name": name, "type": info.msgtype, "count": info.count,
                           "rate_hz": None if rate is None else round(rate, 3)})
        cam_out = []
        for c in cameras:
            entry: dict[str, Any] = {"topic": c, "camera_info_topic": info_topics[c], "intrinsics": None, "error": None}
            model = given or infos.get(info_topics[c] or "")
            if isinstance(model, CameraModel):
                entry["intrinsics"] = _camera_dict(model, given_source if given else str(info_topics[c]))
            elif isinstance(model, CalibError):
                entry["error"] = str(model)
            else:
                entry["error"] = f"no CameraInfo for {c}: pass --intrinsics cam.yaml"
            cam_out.append(entry)
        pairs = []
        for c, entry in zip(cameras, cam_out):
            for lidar in lidars:
                model = given or infos.get(info_topics[c] or "")
                plan = plan_from_stamps(stamps[c], stamps[lidar], c, lidar, info_topics[c],
                                        model if isinstance(model, CameraModel) else None,
                                        entry["intrinsics"]["source"] if entry["intrinsics"] else "", False, None)
                error = None
                try:
                    _check_plan(plan)
                except CalibError as err:
                    error = str(err)
                frames = (frame_ids.get(c, ""), frame_ids.get(lidar, ""))
                prior = chained.get(frames)
                pairs.append({"camera": c, "lidar": lidar, "camera_frame_id": frames[0], "lidar_frame_id": frames[1],
                              "tf_prior_T_cam_lidar": None if prior is None else prior.round(9).tolist(),
                              "pairs": len(plan.pairs), "scans": plan.num_scans,
                              "images": plan.num_images, "dropped": plan.dropped, "tolerance_ms": plan.tolerance_ns / 1e6,
                              "lidar_period_ms": None if plan.lidar_period_ns is None else plan.lidar_period_ns / 1e6,
                              "gap_ms": plan.gap_stats_ms, "error": error})
        chosen: dict[str, Any] = {"camera": None, "lidar": None, "error": None}
        try:
            chosen["camera"], chosen["lidar"] = choose_topics(log, None, None)
        except CalibError as err:
            chosen["error"] = str(err)
        points = [_lidar_points(log, lidar, _median_period(stamps[lidar])) for lidar in lidars]
        tfs = []
        for (parent, child), T in sorted(edges.items()):
            tfs.append({"parent": parent, "child": child, "translation_m": T[:3, 3].round(6).tolist(),
                        "quat_xyzw": np.round(quat_xyzw_from_R(T[:3, :3]), 6).tolist()})
        return {"log": str(path), "format": log.fmt, "duration_s": round(duration_s, 3),
                "topics": topics, "cameras": cam_out, "lidars": lidars, "lidar_points": points, "sync": pairs,
                "would_use": chosen, "static_transforms": tfs}


def _lidar_points(log, topic: str, period_ns: float | None) -> dict[str, Any]:
    """What the first scan on ``topic`` holds: its fields, points, and where its points' times come from (its time
    field; its sweep, calib.geometry.spin_timing; or neither, with why)."""
    from calib.geometry.spin_timing import sweep_timing
    from calib.io.pointcloud import decode_pointcloud2

    entry: dict[str, Any] = {"topic": topic, "fields": [], "points": 0, "point_times": None, "error": None}
    first = next(iter(log.raw_messages([topic])), None)
    if first is None:
        entry["error"] = "no messages"
        return entry
    try:
        msg = log.decode(topic, first[2])
        cloud = decode_pointcloud2(msg)
    except CalibError as err:
        entry["error"] = str(err)
        return entry
    entry["fields"], entry["points"] = [str(f.name) for f in msg.fields], len(cloud)
    if cloud.time_s is not None:
        entry["point_times"] = "field"
    else:
        timing, _, why = sweep_timing(cloud.xyz, cloud.ring, (period_ns or 1e8) * 1e-9)
        entry["point_times"] = (f"none: each taken from its sweep ({timing.describe()})" if timing
                                else f"none, nor from its sweep: {why}")
    return entry


def format_summary(summary: dict[str, Any]) -> str:
    """Readable tables (rich, rendered to plain text) of a ``summarize_log`` result."""
    from rich.console import Console
    from rich.table import Table

    out = io.StringIO()
    con = Console(file=out, width=120, no_color=True, highlight=False)
    con.print(f"{summary['log']}  ({summary['format']}, {summary['duration_s']:.1f} s)")
    t = Table("topic", "type", "messages", "rate Hz", title="topics")
    for row in summary["topics"]:
        t.add_row(row["name"], row["type"], str(row["count"]), "-" if row["rate_hz"] is None else f"{row['rate_hz']:.2f}")
    con.print(t)
    t = Table("camera", "intrinsics", "size", "model", "fx fy cx cy", title="cameras")
    for cam in summary["cameras"]:
        k = cam["intrinsics"]
        if k:
            K = k["K"]
            t.add_row(cam["topic"], k["source"], f"{k['width']}x{k['height']}", k["distortion_model"],
                      f"{K[0][0]:.1f} {K[1][1]:.1f} {K[0][2]:.1f} {K[1][2]:.1f}")
        else:
            t.add_row(cam["topic"], cam["error"] or "-", "-", "-", "-")
    con.print(t)
    t = Table("lidar", "fields", "points", "point times", title="lidars")
    for p in summary["lidar_points"]:
        t.add_row(p["topic"], " ".join(p["fields"]) or "-", str(p["points"]), p["point_times"] or p["error"] or "-")
    con.print(t)
    t = Table("camera", "lidar", "pairs", "dropped", "tol ms", "gap ms min/med/p90/max", "tf prior", "problem", title="sync")
    for p in summary["sync"]:
        g = p["gap_ms"]
        gaps = f"{g['min']:.1f}/{g['median']:.1f}/{g['p90']:.1f}/{g['max']:.1f}" if g else "-"
        t.add_row(p["camera"], p["lidar"], f"{p['pairs']}/{p['scans']}", str(p["dropped"]), f"{p['tolerance_ms']:.1f}",
                  gaps, "yes" if p["tf_prior_T_cam_lidar"] else "no", p["error"] or "")
    con.print(t)
    if summary["static_transforms"]:
        t = Table("parent", "child", "translation m", "quat xyzw", title="tf_static")
        for tf in summary["static_transforms"]:
            t.add_row(tf["parent"], tf["child"], " ".join(f"{v:.3f}" for v in tf["translation_m"]),
                      " ".join(f"{v:.4f}" for v in tf["quat_xyzw"]))
        con.print(t)
    w = summary["would_use"]
    con.print(f"would use: camera {w['camera']}, lidar {w['lidar']}" if w["camera"] else f"would use: nothing ({w['error']})")
    return out.getvalue()
