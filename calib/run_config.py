"""The pipeline's settings (RunConfig): every default `calib run` uses with no --config, each with why."""

from __future__ import annotations

from dataclasses import dataclass

from calib.errors import InputError


@dataclass
class RunConfig:
    """Pipeline settings; every default is what `calib run` uses with no --config."""

    max_frames: int = 50  # frames estimated, spread over the drive
    candidate_factor: float = 1.6  # decode up to this many x max_frames: skipped frames get replacements
    max_points: int = 60000  # random subset of each scan handed to the network (bounds time and memory)
    ransac_px: float = 8.0  # RANSAC threshold, CoFiI2P's setting (anchors.md trap 5)
    ransac_iterations: int = 1000  # 3000 gave the same final answers on the 77-frame drive at +0.1 s per frame
    yaw_hypotheses: int = 16  # no prior: starts at 22.5 deg steps of yaw about the LiDAR's up axis. The
    # network corrects a start ~10 deg off but not ~20: with 8 (45 deg) a camera turned 20 deg FAILed (14.7 deg
    # fused), with 16 it reached 0.07 deg / 1.5 cm (tools/bench_run.py, oblique_40), for +0.17 s per frame
    sweep_frames: int = 3  # frames used to pick the yaw hypothesis
    motion_heading: bool = True  # the direction of travel seen by both sensors (calib/geometry/motion_heading.py):
    # with no prior only yaw hypotheses it allows are swept (a camera facing back scores as many PnP inliers
    # on a street as one facing ahead: 3 of 6 synthetic drives started 178 deg off), and it checks the answer
    heading_pairs: int = 4  # consecutive frame pairs it is measured on, spread over the drive
    turn_pairs: int = 16  # ... and more where the rig turned fastest (4 deg/s or more; calib/motion_pairs.py):
    # their turns pin the rotation about the direction of travel too (calib/geometry/hand_eye.py)
    motion_start: bool = True  # stage 4: also refine from the rotation those pairs give (with the camera at the
    # LiDAR's origin, or with the prior's translation), where it is beyond reach of the other rotation starts
    sweep_with_prior: bool = True  # with --init, the prior competes with the two yaw hypotheses beside it as the
    # network's start (a prior 10 deg off is beyond what the network corrects: every frame stayed ~5 deg off)
    sweep_prior_margin_deg: float = 1.5  # ... and keeps it unless the network's answers move this much less from
    # a hypothesis than from the prior (synthetic drives: from a prior 10 deg off they moved 6-12 deg, from a
    # hypothesis 0.4-5 deg off 3-5 deg, from a prior 1 deg off 2-4 deg)
    refine: bool = True  # stage 4 on/off
    refine_max_rot_deg: float = 3.0  # refinement bounds around the fused answer
    refine_max_trans_m: float = 0.2
    refine_points: int = 200000  # per frame for refinement; random thinning splits the scan lines edges need
    refine_from_prior: bool = True  # with --init: also refine from the prior (and, when the fused rotation is
    # beyond its reach, from the fused rotation with the prior's translation); keep one if edges prefer it
    refine_colocated: bool = True  # no prior: also refine from the fused rotation with the sensors co-located
    heading_starts: bool = False  # ... and from those rotations turned to the direction of travel (2 of 3 DOF);
    # off: on 38 synthetic drives it rescued one FAIL and cost ~1 s, PASS count unchanged (results.md, session 13)
    heading_starts_beyond_reach: bool = False  # ... each such twin where its turn exceeds refine_max_rot_deg (the
    # network's rotation beyond reach): off: on the no-prior sweep it turned a FAIL 73 cm off into a WARN 64 cm off
    # stating 16 cm, though a fisheye it began 27-30 deg off ended 0.02 deg / 0.4 cm (results.md, session 27)
    prior_heading_start: bool = True  # with --init: also refine from the prior's rotation turned to the direction
    # of travel, with its translation, where that turn is beyond refine_max_rot_deg (a rough prior)
    colocated_max_trans_m: float = 0.5  # ... bounded this far from the LiDAR's origin (lever arms up to ~0.45 m)
    fold_jitter_deg: float = 0.5  # second starts: each refinement fold starts this far off the start, so the
    fold_jitter_m: float = 0.1  # ... jackknife spread (their covariance) shows an answer the frames do not hold
    colocated_restarts: int = 3  # the co-located start is a guess: also refine from this many starts 0.5 deg /
    # half its translation bound off it, keep the best (oblique_40: from it alone, one run in two ended 0.34 m off)
    workers: int = 0  # processes for stage 2's frames and the refinement's independent solves (0: one per
    # core, up to 8); answers do not depend on it
    deskew: bool = True  # move each scan to its image's time with scan-to-scan ego-motion (its points' times, or the sweep's)
    intensity_steps: bool = True  # stage 4: image edges also matched by the steps of LiDAR intensity along a ring
    # (lane paint, signs, windows: calib/geometry/lidar_edges.py). With range_image's bins on each ring's firings
    # (session 21), of 39 bench runs each within 0.2 deg / 3 cm: no prior 27 (24 with neither change), 1 deg prior
    # 37 (31), 10 deg prior 27 (23); session 20, with up to a third of a simulated range image empty, 67 of 96
    # against 69 without the steps (docs/results.md, sessions 20 and 21)
    bootstrap: int = 40  # bootstrap replicates of the joint solve for the covariance
    intensity_check: bool = True  # stage 5: NID (LiDAR intensity vs image grey) refined from the answer; its
    # disagreement with image edges widens the covariance and, beyond 0.3 deg / 5 cm, warns (calib/intensity_check.py)
    joint_refine: bool = True  # ... and then the answer is the joint optimum of edges + 4 x NID (the move counted
    # in the covariance): sample log 1.02 deg / 25 cm -> 0.4 deg / 8-10 cm (calib/intensity_check.py)
    basin_starts: int = 4  # stage 4, after refine_stage: image edges restarted this many times around the answer; an optimum
    basin_jitter_deg: float = 1.0  # ... the frames fit as well widens the 1-sigma and warns (calib/basin_check.py);
    basin_jitter_m: float = 0.05  # ... the starts lie a good prior's error off (the bench's 1 deg / 5 cm prior)
    basin_move: bool = True  # ... and an optimum among them the frames clearly prefer becomes the answer (108 bench
    # runs: 72 within 0.2 deg / 3 cm against 69 without, 3 PASS beyond it against 4; docs/results.md, session 16)
    focal_check: bool = True  # stage 5: image edges solved again at a focal length 1.5 % shorter and longer; intrinsics
    # the frames clearly do not fit are named (intrinsics 2 % long: a PASS 19 cm off; calib/intrinsics_check.py)
    distortion_check: bool = True  # ... and at a radial distortion k1 moving the image's edge 1.5 % in and out (raw
    # images given D all zero, rectified ones the raw camera's D)
    principal_point_check: bool = True  # ... and at the principal point moved 1.5 % of the focal length either way
    # along x and y (cx 10 px off: a PASS 0.9 deg off, the turn taking it up; docs/results.md, session 32)
    camera_latency_ms: float = 0.0  # the camera's stamps minus its exposures, on the LiDAR's clock
    # (--camera-latency-ms): images are paired with scans, and scans deskewed, at stamp - latency
    latency_check: bool = True  # stage 5: the latency solved with the extrinsic where the frames move differently;
    # where it matters the camera is calibrated again at it (calib/latency_check.py: a simulated 30 ms at ~9 m/s
    # gave a PASS 32 cm off without; docs/results.md, session 25)
    readout_ms: float = 0.0  # a rolling shutter's readout, first row to last (--readout-ms; 0: a global shutter):
    # each scan point moved to its row's instant under the fused answer before refinement (calib/rolling_shutter.py)
    readout_check: bool = True  # stage 5: the readout solved with the latency where the car moves; where it matters
    # the camera is calibrated again at it (calib/latency_check.py: a 30 ms readout at 15 m/s left 7 cm)
    seed: int = 0

    @classmethod
    def from_dict(cls, values: dict) -> RunConfig:
        unknown = sorted(set(values) - set(cls.__dataclass_fields__))
        if unknown:
            raise InputError(f"unknown pipeline setting(s) {', '.join(unknown)}; known: {', '.join(cls.__dataclass_fields__)}")
        return cls(**values)


__all__ = ["RunConfig"]
