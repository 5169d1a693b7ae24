"""The sweep's timing read from a real cloud's storage order, against the camera exposures its dataset records.

    .venv/bin/python tools/bench_sweep_timing.py [--real ../shared/data/real]

nuScenes' LiDAR sweep (HDL-32E at 20 Hz) has no per-point times. calib/geometry/spin_timing.py reads its seam and
direction from the order its returns are stored in; calib then takes each point's time from its azimuth, with the
LiDAR facing each camera's view centre at that camera's exposure (a camera triggered by the LiDAR's pass). The
dataset's file names carry each sensor's stamp. This prints, per camera, its exposure before the LiDAR's stamp as
logged beside the one the inferred sweep predicts (the camera exposed as the LiDAR faced its view centre, under
the dataset's extrinsic; the LiDAR's stamp a constant from the sweep's end, the mean over the six), and where in
the sweep calib places the scans' stamp from that camera's images (spin_timing.stamp_phase: one value for all six
if the model holds). Validation only: nothing in calib is fitted to it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.geometry.spin_timing import stamp_phase, sweep_timing, view_azimuth_deg  # noqa: E402

SWEEP_S = 0.05  # nuScenes' LiDAR turns at 20 Hz


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", default=str(ROOT.parent / "shared" / "data" / "real"))
    args = ap.parse_args()
    real = Path(args.real)
    if not (real / "frames.json").exists():
        sys.exit(f"no {real / 'frames.json'}: pass --real with the folder of the real frames")
    frames = [f for f in json.loads((real / "frames.json").read_text()) if "T_lidar_to_cam_static" in f]
    if not frames:
        sys.exit(f"{real / 'frames.json'} has no nuScenes frames (T_lidar_to_cam_static)")
    points = np.fromfile(real / frames[0]["points"], np.float32).reshape(-1, 5)
    timing, _, why = sweep_timing(points[:, :3], points[:, 4].astype(int), SWEEP_S)
    if timing is None:
        sys.exit(f"the sweep could not be read: {why}")
    plain = sweep_timing(points[:, :3], None, SWEEP_S)[0]  # from the firing order alone, as calib reads a log's
    print(f"sweep: seam at {timing.seam_deg:.1f} deg, turning {'counter-clockwise' if timing.direction > 0 else 'clockwise'}, "
          f"{1e3 * SWEEP_S:.0f} ms ({len(points)} returns, by nuScenes' ring field; by the firing order alone: "
          + (f"seam at {plain.seam_deg:.1f} deg, direction {plain.direction:+d})" if plain else "not read)"))
    lidar_us = _stamp_us(frames[0]["points"])
    rows = []
    for f in frames:
        T_static = np.array(f["T_lidar_to_cam_static"])
        predicted = (1.0 - timing.phase(view_azimuth_deg(T_static))) * SWEEP_S  # before a stamp at the sweep's end
        logged = (lidar_us - _stamp_us(f["image"])) * 1e-6
        stamp = stamp_phase(timing, T_static, -logged, 1.0)[0]  # calib's, from this camera's images (all there)
        rows.append((f["frame_id"], predicted, logged, stamp))
    offset = float(np.mean([r[2] - r[1] for r in rows]))
    print(f"the LiDAR's stamp {1e3 * offset:+.2f} ms from the sweep's end (the mean over the six)\n")
    print("| camera | exposure before the LiDAR's stamp: logged (ms) | from the sweep (ms) | difference, less the mean "
          "(ms) | the scans' stamp calib places from it (of a turn) |")
    print("|---|---|---|---|---|")
    for name, p, m, stamp in rows:
        print(f"| {name} | {1e3 * m:.2f} | {1e3 * (p + offset):.2f} | {1e3 * (m - p - offset):+.2f} | {stamp:.3f} |")


def _stamp_us(path: str) -> int:
    """nuScenes' file names end in their sensor's stamp (microseconds): ``..__CAM_FRONT__1532402927612460.jpg``."""
    return int(Path(path).name.split("__")[-1].split(".")[0])


if __name__ == "__main__":
    main()
