"""Stages 1c and 2b: the consecutive frame pairs the rig's own motion is measured on (no network involved).

Stage 1c measures the direction of travel on ``heading_pairs`` pairs spread over the drive
(calib.geometry.motion_heading: it picks the network's start and checks the answer). Stage 2b, once stage 2
has registered each frame's scan to its neighbour (its twist), measures ``turn_pairs`` more where the rig
turned fastest: their turns, seen by both sensors, pin the rotation about the direction of travel the
directions alone leave free (calib.geometry.hand_eye, a start of stage 4's).
"""

from __future__ import annotations

import numpy as np

from calib.geometry.hand_eye import turning_pair_indices
from calib.geometry.motion_heading import heading_frame_indices, heading_pair, usable_pairs
from calib.types import Frame


def heading_frames(log, plan, config) -> list[tuple[Frame, Frame]]:
    """Stage 1c: ``heading_pairs`` consecutive frame pairs spread over the drive, decoded (raw scans)."""
    if not config.motion_heading:
        return []
    return decode_pairs(log, plan, heading_frame_indices(len(plan.pairs), config.heading_pairs))


def turn_pairs(log, plan, records: list, config, taken: list, notes: list[str], progress=None) -> list:
    """Stage 2b: motion_heading.HeadingPair of up to ``turn_pairs`` consecutive pairs at the frames (stage 2's
    ``records``, their turn_dps) turning fastest, other than those in ``taken`` (stage 1c's pairs); a note where
    any were measured (``progress(note)`` is told first). Stage 4 reads the rotation their turns give (hand_eye), stages 4-5 their directions of
    travel with stage 1c's (on a weaving drive 4 pairs had put a side camera's truth 5.1 deg from them, 20
    pairs 1.3 deg: docs/results.md, session 28)."""
    from calib.frame_workers import TaskPool, process_count

    if not (config.motion_heading and config.turn_pairs > 0):
        return []
    measured = [r for r in records if np.isfinite(r.turn_dps)]
    done = {p.index for p in taken}
    wanted = [ij for ij in turning_pair_indices(np.array([r.index for r in measured], int),
                                                np.array([r.turn_dps for r in measured]), len(plan.pairs),
                                                config.turn_pairs + len(done)) if ij[0] not in done][:config.turn_pairs]
    if not wanted:
        return []
    if progress is not None:
        progress(f"measuring {len(wanted)} frame pairs where the rig turned fastest")
    results, workers = [], min(len(wanted), process_count(config.workers))
    with TaskPool({"pair": heading_pair}, workers) as pool:
        for k in range(0, len(wanted), 2 * workers):  # a few pairs decoded at a time: a 4K camera's 32 images
            results += pool.map("pair", decode_pairs(log, plan, wanted[k:k + 2 * workers]))  # would be ~0.8 GB
    if not results:
        return []
    pairs = usable_pairs(results)[0]
    fastest = max(r.turn_dps for r in measured)
    notes.append(f"{len(results)} more consecutive frame pairs measured where the rig turned fastest (up to {fastest:.0f} "
                 f"deg/s), {len(pairs)} of them usable: their turns and directions of travel join the checks")
    return pairs


def decode_pairs(log, plan, pairs: list[tuple[int, int]]) -> list[tuple[Frame, Frame]]:
    """The frames of each (i, j) index pair, decoded (raw scans); pairs the log cannot give are left out."""
    from calib.io import iter_frames

    if not pairs:
        return []
    got = {f.index: f for f in iter_frames(log, plan=plan, frame_indices=sorted({i for p in pairs for i in p}))}
    return [(got[a], got[b]) for a, b in pairs if a in got and b in got]


__all__ = ["heading_frames", "turn_pairs", "decode_pairs"]
