"""Stage 4's side of scans timed from their sweep: the camera's view centre taken again under the answer.

A scan published without per-point times has its points' times from their azimuths in the sweep; with a camera
triggered by the LiDAR's pass, the scan's stamp is placed in the sweep by the LiDAR facing the camera's view
centre at the image's stamp (calib.geometry.spin_timing.stamp_phase, ego_motion.deskew_frame). At stage 1b the
view centre is the run's start's (a prior, or the start sweep's pick), which may look elsewhere than the answer:
each degree of azimuth between them is 1/360 of a sweep (0.28 ms at 10 Hz, 2 mm at 8 m/s) by which every point's
time is off (a free-running camera's scans are taken as stamped at their last firing: nothing to take again).
Stage 4 takes the view centre again under a reference extrinsic (the one a rolling shutter's rows are taken under:
rolling_shutter.reference_extrinsic) and, where the answer looks elsewhere again, under the answer
(rolling_shutter.refine_at_rows): the whole scan moved by its twist over the change.
"""

from __future__ import annotations

import numpy as np

from calib.geometry.ego_motion import deskew
from calib.geometry.spin_timing import anchor_move_s


def anchor_scene(scene, T_ref: np.ndarray | None, notes: list[str]) -> int:
    """Every scene frame timed from its sweep (refine_scene.SceneFrame.sweep) moved, in place, to the camera's
    view centre under ``T_ref`` from stage 1b's; returns how many (noted where any moved more than a millimetre)."""
    if T_ref is None:
        return 0
    moved, most = 0, 0.0
    for i, f in enumerate(scene):
        if f.sweep is None or f.twist is None or not f.sweep[2]:  # (a free-running camera's: stamped at the end)
            continue
        timing, T_view = f.sweep[:2]
        dt = anchor_move_s(timing, T_view, T_ref)
        scene[i] = f.moved(lambda xyz, f=f, dt=dt: deskew(xyz, np.full(len(xyz), -dt), f.twist))
        moved += 1
        most = max(most, abs(dt) * float(np.linalg.norm(f.twist[3:])))
    if most > 1e-3:
        notes.append(f"{moved} scans timed from their sweep taken again with the camera's view centre where stage 4 "
                     f"starts it (moved up to {100 * most:.1f} cm from where the run's first start put them)")
    return moved


def anchor_change_m(scene, T_from: np.ndarray, T_to: np.ndarray) -> float:
    """How far (m, the most over the frames timed from their sweep) the scans move between the view centre under
    ``T_from`` and under ``T_to``: where it exceeds rolling_shutter.RESIDUAL_M it wants taking again."""
    return max((abs(anchor_move_s(f.sweep[0], T_from, T_to)) * float(np.linalg.norm(f.twist[3:]))
                for f in scene if f.sweep is not None and f.twist is not None and f.sweep[2]), default=0.0)


__all__ = ["anchor_change_m", "anchor_scene"]
