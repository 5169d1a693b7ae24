"""A rolling shutter: each image row exposed at its own instant, and the scans moved to match.

A rolling-shutter camera (most automotive ones) reads its rows out one after another: with a readout of
``R`` ms the top row is exposed R/2 before the middle one and the bottom row R/2 after. At 8 m/s a 30 ms
readout moves the car 24 cm between the first row and the last, so a scan deskewed to one instant fits the
middle row only. Convention: the image's stamp (less any latency) is its middle row's exposure; a driver
that stamps the first row is a latency of -R/2 (calib.latency_check measures that). The readout comes from
the user (``--readout-ms``: the sensor's datasheet, or its line time times its rows) or, where the car moves
fast enough to tell it, from calib.latency_check's solve (the camera then calibrated again over it).

Each scan point lies on the row it projects to under a reference extrinsic, and is moved by the frame's
deskew twist from the middle row's instant to its row's: ``exp(-tau xi) p`` with
``tau = R (row / (H - 1) - 1/2)`` (ego_motion.deskew's convention), twice, the second time with the rows of
the moved points. The rows depend on the extrinsic only through where points land in the image: a reference
1 deg off moves KITTI's rows by ~12 px of 375, a 3 % error in tau (under a centimetre at 8 m/s and 30 ms).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from calib.geometry.camera import project_points
from calib.geometry.ego_motion import deskew
from calib.geometry.se3 import transform_points
from calib.sweep_anchor import anchor_change_m, anchor_scene

MAX_READOUT_MS = 100.0  # a camera reads its rows out within a frame; 100 ms is a 10 Hz camera's whole frame
ROW_PASSES = 2  # rows taken again at the moved points (the second pass moved them < 1 mm on the bench's drives)
RESIDUAL_M = 0.01  # rows taken at an extrinsic this far (in the points' moves) from the answer: taken again there


def row_times_s(xyz: np.ndarray, T_cam_lidar: np.ndarray, camera, readout_s: float) -> np.ndarray:
    """(N,) each LiDAR point's row exposure minus the middle row's (s), by the row it projects to under
    ``T_cam_lidar``: rows clipped to the image, 0 for points behind the camera (they are never seen)."""
    uv, z = project_points(transform_points(T_cam_lidar, xyz), camera)
    row = np.clip(np.nan_to_num(uv[:, 1], nan=(camera.height - 1) / 2), 0.0, camera.height - 1)
    row = np.where(z > 0, row, (camera.height - 1) / 2)
    return readout_s * (row / max(camera.height - 1, 1) - 0.5)


def shutter_moved(xyz: np.ndarray, twist: np.ndarray, T_cam_lidar: np.ndarray, camera, readout_s: float
                  ) -> np.ndarray:
    """LiDAR points at the middle row's instant (a deskewed scan) -> each at its own row's instant, float64."""
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    moved = xyz
    for _ in range(ROW_PASSES):
        moved = deskew(xyz, -row_times_s(moved, T_cam_lidar, camera, readout_s), twist, 0.0)
    return moved


def correct_scene(scene, T_cam_lidar: np.ndarray, readout_ms: float) -> int:
    """Move every scene frame with a deskew twist (refine_scene.SceneFrame) to its rows' instants, in place:
    its points, depth edges and their spans. Returns how many frames were moved (the rest had no twist)."""
    readout_s = float(readout_ms) * 1e-3
    moved = 0
    for i, f in enumerate(scene):
        if f.twist is None or readout_s == 0.0:
            continue
        scene[i] = f.moved(lambda xyz, f=f: shutter_moved(xyz, f.twist, T_cam_lidar, f.camera, readout_s))
        moved += 1
    return moved


def row_time_change_m(scene, T_from: np.ndarray, T_to: np.ndarray, readout_ms: float) -> float:
    """How far (m, the 95th percentile over the frames' depth edges) the points' row-time moves change between
    rows taken under ``T_from`` and under ``T_to``: where it exceeds RESIDUAL_M the rows want taking again."""
    readout_s = float(readout_ms) * 1e-3
    out = []
    for f in scene:
        if f.twist is None or readout_s == 0.0 or not len(f.edge_xyz):
            continue
        dtau = row_times_s(f.edge_xyz, T_to, f.camera, readout_s) - row_times_s(f.edge_xyz, T_from, f.camera, readout_s)
        vel = np.cross(f.twist[:3], f.edge_xyz) + f.twist[3:]  # each point's speed in the LiDAR frame
        out.append(np.abs(dtau) * np.linalg.norm(vel, axis=1))
    return float(np.percentile(np.concatenate(out), 95)) if out else 0.0


def reference_extrinsic(fusion, prior_T: np.ndarray | None, given: np.ndarray | None) -> np.ndarray | None:
    """The extrinsic the rows are taken under: ``given`` (an earlier run's answer), else the fused answer (its
    rotation alone, the camera at the LiDAR, where it is no plausible mount: refine_starts starts there too),
    else the prior; None without any."""
    from calib.quality import plausible_mount

    if given is not None:
        return given
    if fusion is None:
        return prior_T
    T = np.array(fusion.T_cam_lidar, np.float64)
    if not plausible_mount(T):
        T[:3, 3] = 0.0
    return T


def correct_for_readout(scene, readout_ms: float, T_ref: np.ndarray | None, notes: list[str]) -> np.ndarray | None:
    """Stage 4's start: the scene moved to its rows' instants under ``T_ref`` (correct_scene), noted; returns
    the extrinsic used (None where there is no readout, or no extrinsic to take rows under)."""
    if not readout_ms:
        return None
    if T_ref is None:
        notes.append(f"the {readout_ms:.1f} ms rolling shutter was not corrected: no extrinsic to take the rows under")
        return None
    n = correct_scene(scene, T_ref, readout_ms)
    notes.append(f"rolling shutter: {n} of {len(scene)} scans moved to their rows' instants over a {readout_ms:.1f} ms "
                 "readout" + ("" if n == len(scene) else " (the rest were not deskewed: no motion to move them by)"))
    return T_ref


def scene_points(scene) -> list[tuple]:
    """Each scene frame's (xyz, edge_xyz, edge_span), as restore_points takes them: references, not copies
    (correct_scene replaces a frame's arrays, it never writes into them)."""
    return [(f.xyz, f.edge_xyz, f.edge_span) for f in scene]


def restore_points(scene, points: list[tuple]) -> None:
    """Put scene_points' arrays back into the scene's frames (in place): the scene as it was before a correction."""
    for i, (xyz, edge_xyz, edge_span) in enumerate(points):
        scene[i] = replace(scene[i], xyz=xyz, edge_xyz=edge_xyz, edge_span=edge_span)


def refine_at_rows(scene, readout_ms: float, T_ref: np.ndarray | None, notes: list[str], refine):
    """Stage 4 under a rolling shutter: the scene moved to its rows' instants under ``T_ref``
    (correct_for_readout) and ``refine()`` (returning a tuple whose second item is the answer) run on it; where
    that answer would move the points beyond RESIDUAL_M from where T_ref's rows put them (row_time_change_m), the
    scene is moved again from where it was, with the rows under the answer, and refine() run once more (its first
    notes dropped). Scans timed from their sweep have the camera's view centre taken under the same extrinsic
    first, and again likewise (calib.sweep_anchor). Returns (refine()'s result, the extrinsic the rows were taken
    under or None)."""
    kept = scene_points(scene)
    mark = len(notes)
    anchored = anchor_scene(scene, T_ref, notes)
    T_rows = correct_for_readout(scene, readout_ms, T_ref, notes)
    out = refine()
    change = 0.0 if T_rows is None else row_time_change_m(scene, T_rows, out[1], readout_ms)
    moved = anchor_change_m(scene, T_ref, out[1]) if anchored else 0.0
    if max(change, moved) <= RESIDUAL_M:
        return out, T_rows
    restore_points(scene, kept)
    del notes[mark:]
    anchor_scene(scene, out[1], notes)
    T_rows = correct_for_readout(scene, readout_ms, out[1], notes)
    if change > RESIDUAL_M:
        notes.append(f"the rows were taken again under the refined answer (under the first start they would have moved "
                     f"the points {100 * change:.1f} cm more; {100 * RESIDUAL_M:g} cm allowed), and refined again")
    if moved > RESIDUAL_M:
        notes.append(f"the camera's view centre in the scans' sweeps was taken again under the refined answer (it "
                     f"moves the scans {100 * moved:.1f} cm; {100 * RESIDUAL_M:g} cm allowed), and refined again")
    return refine(), T_rows


__all__ = ["correct_for_readout", "reference_extrinsic", "refine_at_rows", "restore_points", "scene_points",
           "MAX_READOUT_MS", "RESIDUAL_M", "correct_scene", "row_time_change_m", "row_times_s", "shutter_moved"]
