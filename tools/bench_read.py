"""Time reading a log: plan_sync and iter_frames, streaming (old) vs chunk-indexed MCAP reads (new).

    .venv/bin/python tools/bench_read.py /tmp/longlog/drive300.mcap --frames 50
    .venv/bin/python tools/bench_read.py calib_out/bench_logs/synthetic_kitti_77.mcap --frames 20 --repeat 3

The frames are chosen as ``calib run`` chooses candidates (``select_from_stamps``: evenly spread over the
drive) and read with neighbour scans (the deskew default; ``--no-neighbours`` to drop them). "read only"
is iter_frames with decoding stubbed out, i.e. what the log read costs. MB/s is the log's size over the
time; "frame chunks" / "MB inflated" are what iter_frames decompressed (of "N chunks" in the log).
Each path runs in a fresh ``open_log``; the best of ``--repeat`` runs is shown (the first run warms
the page cache). Both paths' plans and frames are compared, bit for bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import calib.io.sync as sync  # noqa: E402
from calib.io import iter_frames, open_log, plan_sync  # noqa: E402
from calib.select import select_from_stamps  # noqa: E402


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


def run(path: Path, indexed: bool, frames: int, neighbours: bool, read_only: bool, topics: tuple = (None, None)) -> dict:
    """One pass of plan_sync + iter_frames on a fresh log; times and what was read."""
    sync.INDEXED_READS = indexed
    decode = sync._decode_pair
    if read_only:  # the frame's parts are read, not decoded
        sync._decode_pair = lambda log, plan, pair, halves: (pair.index, {k: len(v[1]) for k, v in halves.items()})
    try:
        with open_log(path) as log:
            t0 = time.perf_counter()
            plan = plan_sync(log, *topics)
            t1 = time.perf_counter()
            index = log.mcap_index()
            before = dict(index.stats) if index is not None else {}
            picks = [int(i) for i in select_from_stamps([p.scan_stamp_ns for p in plan.pairs], frames)]
            got = list(iter_frames(log, plan=plan, frame_indices=picks, neighbour_scans=neighbours))
            t2 = time.perf_counter()
            stats = {k: v - before[k] for k, v in index.stats.items()} if index is not None and indexed else {}
            chunks = len(index.chunks) if index is not None else 0
    finally:
        sync._decode_pair = decode
        sync.INDEXED_READS = True
    return {"plan_s": t1 - t0, "frames_s": t2 - t1, "plan": plan, "frames": got, "stats": stats, "chunks": chunks}


def same(a: dict, b: dict) -> bool:
    """Plans and decoded frames equal, bit for bit."""
    for f in dataclasses.fields(a["plan"]):
        x, y = getattr(a["plan"], f.name), getattr(b["plan"], f.name)
        if f.name == "camera":
            if not (np.array_equal(x.K, y.K) and np.array_equal(x.D, y.D) and (x.width, x.height) == (y.width, y.height)):
                return False
        elif f.name not in ("indexed", "image_log_ns", "scan_log_ns") and x != y:
            return False
    if [f.index for f in a["frames"]] != [f.index for f in b["frames"]]:
        return False
    for x, y in zip(a["frames"], b["frames"]):
        clouds = [(x.cloud, y.cloud)]
        if "neighbour_cloud" in x.meta or "neighbour_cloud" in y.meta:
            clouds.append((x.meta.get("neighbour_cloud"), y.meta.get("neighbour_cloud")))
        for c, d in clouds:
            if c is None or d is None or not (np.array_equal(c.xyz, d.xyz) and np.array_equal(c.intensity, d.intensity)):
                return False
        if not np.array_equal(x.image.pixels, y.image.pixels):
            return False
        if {k: v for k, v in x.meta.items() if k != "neighbour_cloud"} != {k: v for k, v in y.meta.items() if k != "neighbour_cloud"}:
            return False
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--frames", type=int, default=50, help="frames read, spread over the drive (default 50)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per path; the best is shown (default 2)")
    ap.add_argument("--no-neighbours", action="store_true", help="do not read each frame's neighbour scan")
    ap.add_argument("--camera", help="camera topic (when the log has several)")
    ap.add_argument("--lidar", help="LiDAR topic (when the log has several)")
    args = ap.parse_args(argv)
    mb = _size(args.log) / 1e6
    neighbours = not args.no_neighbours
    rows = {}
    for name, indexed in (("old (stream)", False), ("new", True)):
        topics = (args.camera, args.lidar)
        full = [run(args.log, indexed, args.frames, neighbours, False, topics) for _ in range(args.repeat)]
        raw = [run(args.log, indexed, args.frames, neighbours, True, topics) for _ in range(args.repeat)]
        rows[name] = (min(full, key=lambda r: r["plan_s"] + r["frames_s"]), min(r["frames_s"] for r in raw),
                      min(r["plan_s"] for r in full + raw))
    old, new = rows["old (stream)"][0], rows["new"][0]
    chunks = f"{old['chunks']} MCAP chunks, " if old["chunks"] else ""
    print(f"{args.log}: {mb:.0f} MB, {chunks}{len(old['plan'].pairs)} pairs; "
          f"{len(new['frames'])} frames read{' with neighbour scans' if neighbours else ''}; "
          f"indexed plan: {new['plan'].indexed}")
    print(f"{'path':14s} {'plan_sync s':>11s} {'MB/s':>7s} {'iter_frames s':>13s} {'read only s':>11s} {'MB/s':>7s} "
          f"{'frame chunks':>12s} {'MB inflated':>11s}")
    for name, (best, read_s, plan_s) in rows.items():
        st = best["stats"]
        opened = str(st.get("chunks_opened", "all")) if st else "all"
        inflated = f"{st['bytes_inflated'] / 1e6:.0f}" if st else "all"
        print(f"{name:14s} {plan_s:11.3f} {mb / plan_s:7.0f} {best['frames_s']:13.3f} {read_s:11.3f} {mb / read_s:7.0f} "
              f"{opened:>12s} {inflated:>11s}")
    ok = same(old, new)
    print(f"identical plans and frames: {'yes' if ok else 'NO'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
