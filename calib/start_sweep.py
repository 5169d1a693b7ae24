"""Stage 2's start: which pose the network is asked from, chosen on the first few frames.

With no prior a camera may face any way: the start is one of ``yaw_hypotheses`` about the LiDAR's up
axis, the one whose PnP gathers most inliers. With a prior, the prior competes with the two hypotheses
that bracket its optical axis (docs/pipeline.md, stage 2). Each (frame, slice of the starts) is a task on
the stage's workers (pipeline.sweep_task).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calib.frame_workers import frame_rng
from calib.geometry.motion_heading import heading_error_deg, heading_yaw_start
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, deviation, make_T, optical_axis_yaw, so3_exp
from calib.types import Frame

FITTED_START = "yaw fitted to the direction of travel"  # start_candidates' label of that start
HEADING_KEEP_DEG = 30.0  # no prior: hypotheses whose camera would travel further than this from where the
# images say it went are not swept (the hypotheses are 22.5 deg apart: the two beside the truth stay)


@dataclass
class SweepOutcome:
    """What picked a run's start with no prior: the evidence for the camera's direction where nothing else
    (a prior, the direction of travel) gives it (quality.judge_direction)."""

    label: str  # the winning start
    inliers: int  # its PnP inliers summed over the sweep's frames
    frames: int  # how many frames the sweep ran on
    runner_up: int  # most inliers of a start more than one hypothesis step (22.5 deg) from the winner; 0 if none
    runner_up_label: str = ""
    candidates: int = 0  # how many starts competed


def yaw_hypotheses(count: int) -> list[np.ndarray]:
    """Starts for a run with no prior: the forward camera turned about the LiDAR's up axis (z)."""
    return [T_CAM_LIDAR_FORWARD @ make_T(so3_exp([0.0, 0.0, 2 * np.pi * k / count]), np.zeros(3)) for k in range(count)]


def start_candidates(prior_T: np.ndarray | None, count: int, heading: list = ()) -> list[tuple[str, np.ndarray]]:
    """(label, T) starts for the network: with no prior the yaw hypotheses (where the direction of travel
    was measured, ``heading``: the yaw that fits it and the hypotheses within HEADING_KEEP_DEG of it); with
    one, the prior first (it wins ties) and the two yaw hypotheses whose optical axes bracket the prior's."""
    hyps = yaw_hypotheses(count)
    labelled = [(f"yaw hypothesis {360.0 * k / count:.1f} deg", T) for k, T in enumerate(hyps)]
    if prior_T is None:
        if heading:
            T_fit, err = heading_yaw_start(heading)
            if err <= HEADING_KEEP_DEG:  # else the camera is no forward camera turned about up: sweep all
                return [(FITTED_START, T_fit)] + [
                    (label, T) for label, T in labelled if heading_error_deg(T, heading) <= HEADING_KEEP_DEG]
        return labelled

    yaw = optical_axis_yaw(prior_T)
    off = [abs((optical_axis_yaw(T) - yaw + np.pi) % (2 * np.pi) - np.pi) for T in hyps]
    return [("the --init prior", prior_T)] + [labelled[k] for k in np.argsort(off, kind="stable")[:2]]


def choose_start(frames: list[Frame], pool, config, prior_T: np.ndarray | None = None, heading: list = ()
                 ) -> tuple[np.ndarray, list[str], SweepOutcome | None]:
    """The network's start, chosen on a few frames among start_candidates (every pair on ``pool``): (start,
    notes, the sweep's SweepOutcome with no prior, else None).

    No prior: the start whose PnP gathers most inliers, among the yaw hypotheses the direction of travel
    allows (``heading``, motion_heading.HeadingPair list) and the yaw fitted to it; all 16 without one. With a prior, the prior competes with the
    two yaw hypotheses beside it (the network corrects a start ~5 deg off but not ~10, and a rough prior
    would otherwise hold every frame beyond its reach), by how far the network's answers move from each
    start (median rotation over the frames): near the truth they move by the network's noise alone, from a
    start 10 deg off by ~5-10 deg, while inlier counts hardly differ (docs/results.md, session 4). The
    prior stays the start unless a hypothesis' answers move ``sweep_prior_margin_deg`` less; of those that
    do, the one with most PnP inliers wins (answers that echo a start far beyond the network's reach move
    little too, but gather fewer inliers).
    """
    light = [sweep_frame(f, config) for f in frames]
    candidates = start_candidates(prior_T, config.yaw_hypotheses, heading)
    # one task per frame and slice of the starts: enough tasks for every worker twice over
    slices = max(1, min(len(candidates), -(-2 * pool.workers // len(light))))
    cut = np.array_split(np.arange(len(candidates)), slices)
    tasks = [(f, [candidates[k][1] for k in ks]) for f in light for ks in cut]
    answers = [a for got in pool.map("sweep", tasks) for a in got]  # frame-major, then candidate order
    scored = []
    for k, (label, T0) in enumerate(candidates):
        got = [a for a in answers[k::len(candidates)] if a is not None]
        inliers = sum(a[0] for a in got)
        moves = float(np.median([a[1] for a in got])) if 2 * len(got) > len(frames) else np.inf  # most frames
        scored.append((inliers, moves, label, T0))
    if prior_T is None:
        best = max(scored, key=lambda x: x[0])
        among = (f"among {len(candidates)} starts the direction of travel allows (of {config.yaw_hypotheses} yaw "
                 "hypotheses and the yaw fitted to it)" if candidates[0][0] == FITTED_START else
                 f"among {config.yaw_hypotheses} yaw hypotheses")
        step = 360.0 / config.yaw_hypotheses
        rivals = [x for x in scored if deviation(best[3], x[3])[0] > 1.5 * step]  # not the winner's neighbours
        rival = max(rivals, key=lambda x: x[0], default=(0, np.inf, "", None))
        outcome = SweepOutcome(best[2], int(best[0]), len(frames), int(rival[0]), rival[2], len(candidates))
        second = f"; the best start more than {step:g} deg from it, the {rival[2]}, {rival[0]}" if rivals else ""
        return best[3], [f"no prior: picked the {best[2]}, with {best[0]} PnP inliers over {len(frames)} frames, "
                         f"{among}{second}"], outcome
    prior_moves = scored[0][1]
    # moves decide whether to leave the prior; among the hypotheses that beat it, PnP inliers pick (as with
    # no prior): answers that echo a start beyond the network's reach move little too (77-frame drive: a
    # hypothesis 22.7 deg off moved 3.3 deg, the one 0.4 deg off 3.7, the 10 deg prior 5.8), with fewer
    # inliers (61 against 77)
    eligible = [x for x in scored[1:] if x[1] < prior_moves - config.sweep_prior_margin_deg]
    best = max(eligible, key=lambda x: x[0], default=None)
    if best is None:
        return prior_T, [], None
    return best[3], [f"the network started from the {best[2]}, not the --init prior: from the prior its answers "
                     f"moved {prior_moves:.1f} deg (median over {len(frames)} frames), from the hypothesis "
                     f"{best[1]:.1f} deg; the prior's rotation is further off than the network corrects"], None


def sweep_frame(frame: Frame, config) -> Frame:
    """What the sweep's workers need of a raw frame: its image and the points the network would take."""
    cloud = frame.cloud
    if len(cloud) > config.max_points:
        keep = frame_rng(config.seed, frame.index).choice(len(cloud), config.max_points, replace=False)
        cloud = replace(cloud, xyz=cloud.xyz[keep], **{name: None if getattr(cloud, name) is None else
                                                       getattr(cloud, name)[keep] for name in ("intensity", "time_s", "ring")})
    return replace(frame, cloud=cloud, meta={})


__all__ = ["SweepOutcome", "choose_start", "start_candidates", "sweep_frame", "yaw_hypotheses"]
