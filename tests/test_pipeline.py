"""`calib run` end to end on small synthetic logs with a known extrinsic.

The per-frame estimator is injected: ``GroundTruthMatcher`` (a test double, never shipped) returns noisy
true correspondences with planted outliers, so these tests check the stages around the network: selection,
RANSAC PnP, fusion, refinement, judging and the outputs. tests/model checks the network itself.
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.errors import OutputError, PipelineError
from calib.export.canonical import read_calibration
from calib.geometry.camera import project_points
from calib.geometry.metrics import pose_errors
from calib.geometry.se3 import invert, make_T, so3_exp, transform_points
from calib.model.api import Correspondences
from calib.pipeline import RunConfig, run_camera
from calib.runner import build_calibration, write_outputs
from calib.travel_check import HEADING_FAIL_DEG


class GroundTruthMatcher:
    """Test double for the network: true projections + noise, and a share of random wrong matches.

    It answers as if started at T_init whatever start it is given, so runs with a prior use it with
    ``sweep_with_prior=False`` (the prior is then the only start); StartAwareMatcher tests the contest."""

    def __init__(self, T_cam_lidar_gt, T_init, noise_px=0.7, outliers=0.3, seed=0, broken_frames=()):
        self.T_cam_prior = T_cam_lidar_gt @ invert(T_init)
        self.rng = np.random.default_rng(seed)
        self.noise_px, self.outliers, self.calls, self.broken = noise_px, outliers, 0, set(broken_frames)

    def correspondences(self, image, camera, xyz, intensity):
        self.calls += 1
        T = self.T_cam_prior
        if self.calls in self.broken:  # a frame where the "network" is confidently wrong
            T = make_T(so3_exp([0.0, 0.3, 0.0]) @ T[:3, :3], T[:3, 3] + [0.5, 0, 0])
        uv, depth = project_points(transform_points(T, xyz), camera)
        ok = np.isfinite(uv).all(1) & (depth > 1) & (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) \
            & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
        idx = self.rng.permutation(np.flatnonzero(ok))[:600]
        uv_m = uv[idx] + self.rng.normal(scale=self.noise_px, size=(len(idx), 2))
        bad = self.rng.random(len(idx)) < self.outliers
        uv_m[bad] = self.rng.uniform([0, 0], [camera.width, camera.height], size=(int(bad.sum()), 2))
        return Correspondences(xyz[idx].astype(np.float64), uv_m, np.ones(len(idx)))


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    from calib.sim.writers import make_log

    out = tmp_path_factory.mktemp("logs") / "small.mcap"
    paths = make_log(out, seed=1, frames=8, camera="small", image_encoding="jpeg")
    gt = yaml.safe_load(Path(paths["ground_truth"]).read_text())
    return out, np.array(gt["T_cam_lidar"]["matrix"])


def _prior(T_gt, deg=8.0, m=0.25):
    return make_T(so3_exp(np.radians(deg) * np.array([0.6, 0.0, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [m, 0, 0])


def test_run_recovers_the_extrinsic_and_writes_every_output(small_log, tmp_path):
    log, T_gt = small_log
    prior = _prior(T_gt)
    config = RunConfig(max_frames=6, refine=False, bootstrap=10, sweep_with_prior=False)
    run = run_camera(str(log), None, None, None, prior, GroundTruthMatcher(T_gt, prior), config, lambda *a: None)
    e = pose_errors(T_gt, run.T_final)
    assert e["rot_deg"] < 0.15 and e["trans_m"] < 0.03, e
    assert len(run.fusion.used) >= 5 and run.verdict.verdict in ("PASS", "WARN")
    # the direction of travel was measured on consecutive pairs and the answer checked against it
    assert any(n.startswith("direction of travel measured on 4 of 4") for n in run.notes), run.notes
    assert any(n.startswith("direction of travel: the answer sends") for n in run.notes), run.notes
    assert 0.0 <= run.heading_err_deg < HEADING_FAIL_DEG, run.heading_err_deg
    # a drive that hardly turns (the seed's gentle weave) gives no turn pairs and no rotation from them
    assert run.motion is None and not any("turned fastest" in n for n in run.notes), run.notes
    cal = build_calibration(run, log.name, {"weights": "ground-truth-matcher", "sha256": "", "stages": []})
    write_outputs(tmp_path, run, cal, config, True, "camera", log.name)
    back = read_calibration(tmp_path / "calibration.yaml")
    assert np.allclose(back.T_cam_lidar, run.T_final, atol=1e-9)
    assert back.frames_used == len(run.fusion.used) and back.verdict == run.verdict.verdict
    rows = list(csv.DictReader((tmp_path / "frames.csv").open()))
    assert len(rows) == len(run.records) and {r["status"] for r in rows} <= {"used", "rejected", "skipped"}
    # the simulated drive is at 8 m/s with per-point times: every estimated scan was deskewed
    speeds = [float(r["speed_mps"]) for r in rows if r["status"] != "skipped"]
    assert speeds and all(abs(v - 8.0) < 0.5 for v in speeds), speeds
    assert any("deskewed" in n for n in run.notes)
    report = (tmp_path / "report.md").read_text()
    assert "Verdict" in report and (tmp_path / "plots" / "frame_spread.png").stat().st_size > 1000
    assert (tmp_path / "run.rrd").stat().st_size > 1000
    assert yaml.safe_load((tmp_path / "config.yaml").read_text())["pipeline"]["max_frames"] == 6


def test_planted_outlier_frames_are_rejected_with_reasons(small_log):
    log, T_gt = small_log
    prior = _prior(T_gt)
    matcher = GroundTruthMatcher(T_gt, prior, broken_frames={2, 5})
    run = run_camera(str(log), None, None, None, prior, matcher,
                     RunConfig(max_frames=8, refine=False, bootstrap=5, sweep_with_prior=False), lambda *a: None)
    rejected = {r.index: r.reason for r in run.records if r.status == "rejected"}
    assert len(rejected) == 2 and all("consensus" in why for why in rejected.values()), rejected
    assert pose_errors(T_gt, run.T_final)["rot_deg"] < 0.2


def test_no_frames_left_is_one_clear_error(small_log):
    log, T_gt = small_log

    class Blind:
        def correspondences(self, image, camera, xyz, intensity):
            return Correspondences(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0))

    with pytest.raises(PipelineError, match="PnP failed on every"):
        run_camera(str(log), None, None, None, T_gt, Blind(), RunConfig(max_frames=3, refine=False), lambda *a: None)


def test_crash_while_writing_leaves_no_calibration_yaml(small_log, tmp_path, monkeypatch):
    log, T_gt = small_log
    config = RunConfig(max_frames=4, refine=False, bootstrap=5, sweep_with_prior=False)
    run = run_camera(str(log), None, None, None, T_gt, GroundTruthMatcher(T_gt, T_gt), config, lambda *a: None)
    cal = build_calibration(run, log.name, {})

    def boom(*a, **k):
        raise OutputError("disk full")

    monkeypatch.setattr("calib.report.write_report", boom)
    with pytest.raises(OutputError):
        write_outputs(tmp_path, run, cal, config, False, "camera", log.name)
    assert not (tmp_path / "calibration.yaml").exists()
    assert not list(tmp_path.glob(".*.tmp"))


class _Blind:
    """An estimator that finds nothing (the network failing on every frame)."""

    def correspondences(self, image, camera, xyz, intensity):
        return Correspondences(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0))


def _near(T_gt, deg=0.8, m=0.04):
    return make_T(so3_exp(np.radians(deg) * np.array([0.0, 0.6, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [0, m, 0])


def test_a_good_prior_refined_on_edges_beats_a_confidently_wrong_network(small_log):
    log, T_gt = small_log
    prior = _near(T_gt)
    wrong = _prior(T_gt, deg=8.0, m=0.4)  # every frame agrees on this wrong answer (low spread)
    matcher = GroundTruthMatcher(wrong, prior, outliers=0.0)
    seen = []  # the progress bar's notes: one per frame, then what runs after the frames
    run = run_camera(str(log), None, None, None, prior, matcher, RunConfig(max_frames=8, bootstrap=5, sweep_with_prior=False),
                     lambda done, total, note: seen.append(note))
    assert run.refine_start == "prior", run.notes
    assert seen[-4:] == ["refining on image edges over 8 frames", "looking for other optima of image edges around "
                         "the answer", "checking the answer against LiDAR intensity (NID)", "solving for the camera's latency"]
    assert run.basin is not None and run.basin.starts == 4  # the edge answer's restarts ran
    # the network's answer is 8 deg off; the answer is the prior (0.8 deg / 4 cm) refined: closer in
    # translation, and in rotation within a third of a pixel of it (320x240 images with a 160 px focal: one
    # pixel is 0.36 deg; 8 frames of a 16-beam LiDAR pin rotation no better than that)
    e, e0 = pose_errors(T_gt, run.T_final), pose_errors(T_gt, prior)
    assert e["rot_deg"] < e0["rot_deg"] + 0.12 and e["trans_m"] < e0["trans_m"], (e, e0)
    # the network's answer is named as not used: in the WARN's reasons, or in what a PASS rests on (the
    # intensity steps pin this drive well enough that NID and the direction of travel confirm it)
    said = run.verdict.reasons if run.verdict.verdict == "WARN" else [run.verdict.confirmation]
    assert run.verdict.verdict in ("PASS", "WARN") and any("not used" in r for r in said), run.verdict
    assert run.verdict.verdict == "WARN" or "NID" in run.verdict.confirmation, run.verdict
    assert np.all(np.isfinite(run.covariance))


def test_network_failing_everywhere_falls_back_to_the_prior_refined(small_log, tmp_path):
    log, T_gt = small_log
    config = RunConfig(max_frames=8)
    run = run_camera(str(log), None, None, None, _near(T_gt), _Blind(), config, lambda *a: None)
    assert run.refine_start == "prior" and run.fusion is None
    assert any("PnP failed on every" in r for r in run.verdict.reasons)
    e, e0 = pose_errors(T_gt, run.T_final), pose_errors(T_gt, _near(T_gt))
    assert e["rot_deg"] < e0["rot_deg"] + 0.12 and e["trans_m"] < e0["trans_m"], (e, e0)  # see the test above
    cal = build_calibration(run, log.name, {"weights": "blind", "sha256": "", "stages": ["network", "fuse", "refine"]})
    write_outputs(tmp_path, run, cal, config, True, "camera", log.name)
    back = read_calibration(tmp_path / "calibration.yaml")
    assert back.method["stages"][0] == "network (not used)" and back.verdict == "WARN"
    assert (tmp_path / "run.rrd").stat().st_size > 1000
    assert "not part of this answer" in (tmp_path / "report.md").read_text()
    # a second start's answer confirmed by independent evidence (quality.confirm_second_start): a PASS with
    # no reasons in calibration.yaml, and the report's verdict block says what agreed
    confirmed = replace(run.verdict, verdict="PASS", reasons=[], confirmation="NID and the direction of travel agree")
    passed = replace(run, verdict=confirmed)
    cal = build_calibration(passed, log.name, {"weights": "blind", "sha256": "", "stages": ["network", "fuse", "refine"]})
    write_outputs(tmp_path / "pass", passed, cal, config, False, "camera", log.name)
    back = read_calibration(tmp_path / "pass" / "calibration.yaml")
    assert back.verdict == "PASS" and back.reasons == []
    assert "- every check passed: NID and the direction of travel agree" in (tmp_path / "pass" / "report.md").read_text()
    assert not any("a longer drive" in r for r in run.verdict.reasons)  # all of --max-frames went in


def test_a_spread_from_a_drive_shorter_than_max_frames_asks_for_a_longer_one(small_log, tmp_path):
    """The same run with room for 12 frames: its 8 leave a 1-sigma beyond the advised spread, and the last
    reason, written to calibration.yaml, says a longer drive is the remedy (quality.advise_longer_drive).
    Depth edges alone: with the intensity steps too these 8 frames pin the answer within the advised spread."""
    log, T_gt = small_log
    config = RunConfig(max_frames=12, intensity_steps=False)
    run = run_camera(str(log), None, None, None, _near(T_gt), _Blind(), config, lambda *a: None)
    spread = np.max(run.verdict.sigma_rot_deg) > 0.3 or np.max(run.verdict.sigma_trans_m) > 0.05
    assert len(run.all_frames) == 8 and run.verdict.verdict != "PASS" and spread, run.verdict
    assert run.verdict.reasons[-1].startswith("only 8 frames went in (up to 12 are used"), run.verdict.reasons
    cal = build_calibration(run, log.name, {"weights": "blind", "sha256": "", "stages": ["network", "fuse", "refine"]})
    write_outputs(tmp_path, run, cal, config, False, "camera", log.name)
    assert "a longer drive" in read_calibration(tmp_path / "calibration.yaml").reasons[-1]


class _Sparse(GroundTruthMatcher):
    """True matches, but too few on every frame for a pose to be trusted (fuse.MIN_FRAME_INLIERS)."""

    def correspondences(self, image, camera, xyz, intensity):
        c = super().correspondences(image, camera, xyz, intensity)
        return Correspondences(c.xyz[:9], c.uv[:9], c.weight[:9])


def test_too_few_inliers_on_every_frame_falls_back_to_the_prior_as_pnp_failing_does(small_log):
    log, T_gt = small_log
    sparse = _Sparse(T_gt, _near(T_gt), outliers=0.0)
    with pytest.raises(PipelineError, match="fewer than 12 PnP inliers"):  # no prior: nothing to refine
        run_camera(str(log), None, None, None, None, sparse, RunConfig(max_frames=4), lambda *a: None)
    run = run_camera(str(log), None, None, None, _near(T_gt), sparse, RunConfig(max_frames=8, sweep_with_prior=False),
                     lambda *a: None)
    assert run.refine_start == "prior" and run.fusion is None and not run.estimates
    assert all(r.status == "rejected" and "PnP inliers (need 12)" in r.reason for r in run.records), run.records
    e, e0 = pose_errors(T_gt, run.T_final), pose_errors(T_gt, _near(T_gt))
    assert e["rot_deg"] < e0["rot_deg"] + 0.12 and e["trans_m"] < e0["trans_m"], (e, e0)


def test_a_prior_too_far_to_refine_is_one_clear_error_when_the_network_fails(small_log):
    log, T_gt = small_log
    far = _prior(T_gt, deg=12.0, m=0.5)
    # Whether edges alone reach an optimum inside the 3 deg bound from 12 deg off is decided by the last bits of
    # the floating point: on one CPU they ran to the bound (no answer: the error), on another (AMD EPYC, session
    # 13) they stopped 2.05 deg out with 2/2 folds better. Either outcome is honest; a verdict short of FAIL is not.
    try:
        run = run_camera(str(log), None, None, None, far, _Blind(), RunConfig(max_frames=4), lambda *a: None)
    except PipelineError as e:
        assert "did not converge" in str(e), e
        return
    assert run.verdict.verdict == "FAIL", run.verdict
    assert any("PnP failed on every one of 4 frames" in r for r in run.verdict.reasons), run.verdict.reasons
    assert pose_errors(run.T_final, T_gt)["rot_deg"] > 5  # it is wrong, and the verdict says so


def test_a_prior_the_refinement_cannot_reach_fails_rather_than_passing_the_network_answer(small_log):
    log, T_gt = small_log
    prior = _prior(T_gt, deg=6.0, m=0.1)  # twice the 3 deg refinement bound from the truth
    matcher = GroundTruthMatcher(_prior(T_gt, deg=20.0, m=0.8), prior, outliers=0.0)  # consistent and wrong
    run = run_camera(str(log), None, None, None, prior, matcher, RunConfig(max_frames=8, bootstrap=5, sweep_with_prior=False),
                     lambda *a: None)
    assert run.verdict.verdict == "FAIL", run.verdict
    if run.refine_start == "prior":  # the prior side fit edges better: it is written, and the reasons say why
        # (its refinement ran to the bounds, was not kept, or its folds disagree or NID runs to the bound)
        why = ("bounds", "not kept", "folds disagree", "at the bound")
        assert any(w in r for r in run.verdict.reasons for w in why), "\n".join(run.verdict.reasons)


def test_edges_pulling_to_the_bound_fail_a_self_consistent_answer():
    from calib.quality import Verdict, judge_edge_pull
    from calib.refine import RefineResult

    v = Verdict("PASS", [])
    res = RefineResult(np.eye(4), False, "ran to its bounds", 0.3, 0.2, 0.3, 0.2, np.r_[0.05, 0, 0, 0, 0, 0],
                       at_bound=True)
    folds = np.diag(np.full(6, 1e-8))
    cov = judge_edge_pull(v, res, folds)
    assert v.verdict == "FAIL" and "refinement bound" in v.reasons[0]
    # the stated 1-sigma is at least the pull the reason names (the spread over frames said 0.006 deg)
    assert np.isclose(cov[0, 0], 1e-8 + 0.05 ** 2) and np.isclose(v.sigma_rot_deg[0], np.degrees(0.05), rtol=1e-3)
    ok = Verdict("PASS", [])
    same = judge_edge_pull(ok, RefineResult(np.eye(4), True, "", 0.3, 0.2, 0.3, 0.2, np.zeros(6), at_bound=False), folds)
    assert ok.verdict == "PASS" and not ok.reasons and same is folds


@pytest.fixture(scope="module")
def small_frames(small_log):
    """The small log's frames decoded and deskewed, as refine_stage takes them."""
    from calib.geometry.ego_motion import deskew_frame
    from calib.io import iter_frames

    log, T_gt = small_log
    frames = [deskew_frame(f)[0] for f in iter_frames(str(log), neighbour_scans=True)]
    return [(f.image.pixels, f.camera, f.cloud.xyz, f.cloud.intensity, f.cloud.ring) for f in frames], T_gt


def _fusion(T_fused, R_median=None):
    """What refine_stage reads of a FusionResult."""
    from types import SimpleNamespace

    return SimpleNamespace(T_cam_lidar=T_fused, rotation_median=R_median)


def test_no_prior_the_median_rotation_is_a_start_where_the_fused_one_is_out_of_reach(small_frames):
    """The consensus held one frame whose rotation is 5 deg off (beyond the refinement's 3 deg), while the
    median of all frames' rotations is 0.5 deg off: refined with the camera at the LiDAR's origin, it wins."""
    from calib.refine_starts import refine_stage

    frames, T_gt = small_frames
    fused = make_T(so3_exp(np.radians(5.0) * np.array([0.0, 0.6, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [2.0, -1.0, 0.5])
    R_median = so3_exp(np.radians(0.5) * np.array([0.6, 0.0, 0.8])) @ T_gt[:3, :3]
    notes: list[str] = []
    refine, T_final, start, why = refine_stage(frames, _fusion(fused, R_median), None, RunConfig(), notes)
    assert start == "colocated_median" and refine.accepted and not refine.at_bound, (start, why, notes)
    assert pose_errors(T_gt, T_final)["rot_deg"] < 1.0
    # the same, without the median: the fused rotation alone cannot be refined to an answer
    _, T_alone, start_alone, _ = refine_stage(frames, _fusion(fused), None, RunConfig(), [])
    assert start_alone != "colocated_median" and pose_errors(T_gt, T_alone)["rot_deg"] > 2.0


def test_no_prior_a_network_translation_metres_off_loses_to_the_colocated_start(small_frames):
    """The network's rotation 1 deg off but its translation 2.3 m off (its weakest output): the fused
    rotation with the camera at the LiDAR's origin (the small rig's camera sits 0.36 m from it), refined,
    fits image edges better and is the answer, with a 1-sigma that covers its sideways and vertical error.
    Known limitation, asserted as such: 8 frames of a 16-beam LiDAR and 320x240 images pin the camera's
    forward axis poorly, and the refinement's minimum sits ~0.27 m along it, consistently enough that the
    jittered folds agree (resampling shows spread, not bias). The KITTI-like 77-frame drive reaches
    0.1 deg / 1 cm this way (tools/bench_run.py, docs/results.md)."""

    from calib.quality import jackknife_covariance, sigmas
    from calib.refine_starts import refine_stage

    frames, T_gt = small_frames
    fused = make_T(so3_exp(np.radians(1.0) * np.array([0.0, 0.6, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [2.0, -1.0, 0.5])
    notes: list[str] = []
    refine, T_final, start, why = refine_stage(frames, _fusion(fused), None, RunConfig(), notes)
    assert start == "colocated" and "camera 2.33 m" in why and refine.accepted and not refine.at_bound, (why, notes)
    e = pose_errors(T_gt, T_final)
    assert e["trans_m"] < 0.36 and e["rot_deg"] < 1.0, e  # better than the start in translation
    _, sigma_t = sigmas(jackknife_covariance(refine.fold_deltas))
    err = np.abs(e["trans_axis_m"])  # camera axes: x right, y down, z forward
    assert np.all(err[:2] < 3 * sigma_t[:2] + 0.01) and err[2] < 0.36, (e["trans_axis_m"], sigma_t)


def test_no_prior_a_colocated_start_that_cannot_reach_keeps_the_network_answer(small_frames):

    from calib.refine_starts import refine_stage

    frames, T_gt = small_frames
    fused = make_T(T_gt[:3, :3], T_gt[:3, 3] + [2.0, -1.0, 0.5])
    notes: list[str] = []
    # the camera is 0.36 m from the LiDAR: out of reach. (0.1 m until session 17: with this 16-beam rig's
    # contours read along their spans, the co-located start finds a shallow optimum 8 cm out, inside that bound)
    config = RunConfig(colocated_max_trans_m=0.05)
    _, T_final, start, why = refine_stage(frames, _fusion(fused), None, config, notes)
    assert start == "fused" and why == "" and any("co-located start" in n for n in notes), notes


class StartAwareMatcher:
    """A network whose matches degrade with its start's rotation error, as CrossI2P's do: it recovers the
    start from the points it is handed (Kabsch against the LiDAR scans of the log) and answers the truth
    with 10 % more random matches per degree of that error."""

    def __init__(self, T_gt, scans):
        self.T_gt, self.scans, self.rng = T_gt, scans, np.random.default_rng(0)

    def _start(self, xyz_prior):
        fits = []
        for xyz in (s for s in self.scans if len(s) == len(xyz_prior)):
            a, b = xyz - xyz.mean(0), xyz_prior - xyz_prior.mean(0)
            U, _, Vt = np.linalg.svd(b.T @ a)
            R = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
            T = make_T(R, xyz_prior.mean(0) - R @ xyz.mean(0))
            fits.append((np.abs(transform_points(T, xyz) - xyz_prior).max(), T))
        return min(fits, key=lambda f: f[0])[1]

    echo_beyond_deg = np.inf  # from a start further off than this, answer the start itself (see below)

    def correspondences(self, image, camera, xyz, intensity):
        T0 = self._start(np.asarray(xyz, np.float64))
        off = pose_errors(self.T_gt, T0)["rot_deg"]
        if off > self.echo_beyond_deg:  # far beyond its reach, a network may echo its start: few moves
            return GroundTruthMatcher(T0, T0, outliers=0.6, seed=int(self.rng.integers(1 << 30))
                                      ).correspondences(image, camera, xyz, intensity)
        return GroundTruthMatcher(self.T_gt, T0, outliers=min(0.1 * off, 0.95),
                                  seed=int(self.rng.integers(1 << 30))).correspondences(image, camera, xyz, intensity)


class EchoingMatcher(StartAwareMatcher):
    """As StartAwareMatcher, but from a start over 15 deg off it answers that start with many wrong matches."""

    echo_beyond_deg = 15.0


@pytest.mark.parametrize("deg, prior_wins", [(10.0, False), (1.0, True)])
def test_a_rough_prior_loses_the_start_to_a_yaw_hypothesis_a_good_one_keeps_it(small_log, deg, prior_wins):
    from calib.io import iter_frames
    from calib.start_sweep import start_candidates

    log, T_gt = small_log
    # the small rig's camera is within a few degrees of one of the 16 yaw hypotheses
    assert min(pose_errors(T_gt, T)["rot_deg"] for _, T in start_candidates(None, 16)) < 4.0
    prior = make_T(so3_exp(np.radians(deg) * np.array([0.6, 0.0, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [0.1, 0, 0])
    matcher = StartAwareMatcher(T_gt, [np.asarray(f.cloud.xyz, np.float64) for f in iter_frames(str(log))])
    config = RunConfig(max_frames=6, refine=False, bootstrap=5, deskew=False, max_points=10**7)
    run = run_camera(str(log), None, None, None, prior, matcher, config, lambda *a: None)
    picked_prior = run.T_init is not None and np.allclose(run.T_init, prior)
    assert picked_prior == prior_wins, run.notes
    assert any("not the --init prior" in n for n in run.notes) != prior_wins
    assert pose_errors(T_gt, run.T_final)["rot_deg"] < 0.3


def test_a_hypothesis_whose_answers_echo_it_does_not_win_the_start(small_log):
    """Answers from a start far beyond the network's reach can stay near that start (they move less than
    from a 10 deg prior); its PnP gathers fewer inliers, so the hypothesis near the truth wins."""
    from calib.io import iter_frames
    from calib.start_sweep import start_candidates

    log, T_gt = small_log
    prior = make_T(so3_exp(np.radians(10.0) * np.array([0.6, 0.0, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [0.1, 0, 0])
    offs = sorted(pose_errors(T_gt, T)["rot_deg"] for _, T in start_candidates(prior, 16)[1:])
    assert offs[0] < 4.0 and offs[1] > 15.0  # one hypothesis near the truth, one far enough to echo
    matcher = EchoingMatcher(T_gt, [np.asarray(f.cloud.xyz, np.float64) for f in iter_frames(str(log))])
    config = RunConfig(max_frames=6, refine=False, bootstrap=5, deskew=False, max_points=10**7)
    run = run_camera(str(log), None, None, None, prior, matcher, config, lambda *a: None)
    assert pose_errors(T_gt, run.T_init)["rot_deg"] < 4.0, run.notes
    assert pose_errors(T_gt, run.T_final)["rot_deg"] < 0.3


class EchoEverywhereMatcher(StartAwareMatcher):
    """A network that cannot tell directions apart: from every start it answers that start, as well."""

    echo_beyond_deg = -1.0


@pytest.mark.parametrize("matcher_class, decided", [(StartAwareMatcher, True), (EchoEverywhereMatcher, False)])
def test_with_no_prior_and_no_direction_of_travel_an_undecided_sweep_fails(small_log, matcher_class, decided):
    """No prior and motion_heading off: only the start sweep says which way the camera faces. A network whose
    matches degrade away from the truth decides it; one that echoes every start leaves 16 equal counts."""
    from calib.io import iter_frames

    log, T_gt = small_log
    matcher = matcher_class(T_gt, [np.asarray(f.cloud.xyz, np.float64) for f in iter_frames(str(log))])
    config = RunConfig(max_frames=6, refine=False, bootstrap=5, deskew=False, max_points=10**7, motion_heading=False)
    run = run_camera(str(log), None, None, None, None, matcher, config, lambda *a: None)
    assert run.sweep is not None and run.sweep.candidates == 16 and run.sweep.frames == 3
    undecided = [r for r in run.verdict.reasons if "direction is not determined" in r]
    assert bool(undecided) != decided, (run.sweep, run.verdict.reasons)
    if decided:
        assert run.sweep.inliers > 3 * run.sweep.runner_up and pose_errors(T_gt, run.T_final)["rot_deg"] < 0.3
    else:
        assert run.verdict.verdict == "FAIL" and "--init" in undecided[0] and np.isinf(run.covariance).all()


def test_a_rough_prior_lends_its_translation_to_the_network_rotation(small_frames):
    """Prior 10 deg off (beyond the refinement's 3 deg reach) with a fair translation, network rotation
    1 deg off with its translation metres off: the fused rotation with the prior's translation, refined,
    is the answer, and the reasons say how far it is from the prior."""

    from calib.refine_starts import refine_stage

    frames, T_gt = small_frames
    prior = make_T(so3_exp(np.radians(10.0) * np.array([0.6, 0.0, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [0.08, 0, 0])
    fused = make_T(so3_exp(np.radians(1.0) * np.array([0.0, 0.6, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [2.0, -1.0, 0.5])
    notes: list[str] = []
    refine, T_final, start, why = refine_stage(frames, _fusion(fused), prior, RunConfig(), notes)
    assert start == "prior_translation" and "from the --init prior: check the prior" in why, (start, why, notes)
    assert refine.accepted and not refine.at_bound
    e = pose_errors(T_gt, T_final)
    assert e["rot_deg"] < 1.0 and e["trans_m"] < 0.36, e


def test_a_rough_prior_lends_its_translation_to_the_median_rotation_too(small_frames):
    """As above, but the fused rotation is one frame's, 5 deg off, and the median of the frames' rotations
    0.5 deg off: the median with the prior's translation is the answer."""
    from calib.refine_starts import refine_stage

    frames, T_gt = small_frames
    prior = make_T(so3_exp(np.radians(10.0) * np.array([0.6, 0.0, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [0.08, 0, 0])
    fused = make_T(so3_exp(np.radians(5.0) * np.array([0.0, 0.6, 0.8])) @ T_gt[:3, :3], T_gt[:3, 3] + [2.0, -1.0, 0.5])
    R_median = so3_exp(np.radians(0.5) * np.array([0.6, 0.0, 0.8])) @ T_gt[:3, :3]
    notes: list[str] = []
    refine, T_final, start, why = refine_stage(frames, _fusion(fused, R_median), prior, RunConfig(), notes)
    assert start == "prior_translation_median" and "check the prior" in why, (start, why, notes)
    assert refine.accepted and not refine.at_bound
    assert pose_errors(T_gt, T_final)["rot_deg"] < 1.0


def test_a_prior_whose_edge_refinement_ran_to_its_bounds_is_solved_again_on_edges_and_nid(small_frames):
    """Where edges alone ran to the bounds from the prior (a degree of freedom they hold weakly), refine_stage
    refines the prior again on edges + NID (_joint_retry) and keeps that answer when it stays inside them.
    Not with the joint refinement switched off, nor where the scans carry no intensity."""
    from calib.refine_starts import _joint_retry

    frames, T_gt = small_frames
    prior = _prior(T_gt, deg=1.0, m=0.05)
    got = _joint_retry(frames, prior, RunConfig(), [])
    assert got.accepted and not got.at_bound and got.objective == "edges+nid", got.reason
    e = pose_errors(T_gt, got.T_cam_lidar)
    assert e["rot_deg"] < 0.6 and e["trans_m"] < 0.1, e  # from 1 deg / 5 cm (0.34 deg / 6.6 cm measured)
    assert np.asarray(got.fold_deltas).shape == (3, 6)  # its own jittered folds (3 from 6 frames): its covariance
    assert _joint_retry(frames, prior, RunConfig(joint_refine=False), []) is None
    no_intensity = [(*f[:3], None, *f[4:]) for f in frames]  # a LiDAR that writes no intensity: nothing to add
    assert _joint_retry(no_intensity, prior, RunConfig(), []) is None


def test_stage_two_on_worker_processes_answers_as_in_one_process(small_log):
    """The network (a tiny untrained one: its answers are poor, but they are answers) run frame by frame
    on two forked workers gives what one process gives, bit for bit, the sweep included."""
    import torch

    from calib.model.api import CrossI2PEstimator
    from calib.model.config import get_config
    from calib.model.network import build_network

    log, _ = small_log
    torch.manual_seed(0)
    estimator = CrossI2PEstimator(build_network(get_config("tiny")))
    runs = []
    for workers in (1, 2):
        config = RunConfig(max_frames=5, refine=False, bootstrap=5, yaw_hypotheses=4, sweep_frames=2, workers=workers)
        runs.append(run_camera(str(log), None, None, None, None, estimator, config, lambda *a: None))
    one, two = runs
    assert [r.index for r in one.records] == [r.index for r in two.records]
    assert [(r.status, r.num_matches, r.num_inliers) for r in one.records] == \
        [(r.status, r.num_matches, r.num_inliers) for r in two.records]
    assert sum(r.num_matches for r in one.records) > 0  # the network answered on some frames
    np.testing.assert_array_equal(one.T_init, two.T_init)
    for a, b in zip(one.all_frames, two.all_frames):
        np.testing.assert_array_equal(a.cloud.xyz, b.cloud.xyz)
    for a, b in zip(one.estimates, two.estimates):
        np.testing.assert_array_equal(a.T_cam_lidar, b.T_cam_lidar)


def test_frames_spread_over_the_whole_drive_and_skipped_ones_are_replaced_nearby(small_log):
    """max_frames of 8: the first pass spreads over all of it (not the first max_frames of the 1.6x
    candidates, which left the drive's end unused); a frame the gates skip gets the spare nearest it."""
    from calib.io import open_log, plan_sync
    from calib.select import spread_frames

    path, _ = small_log
    config = RunConfig(max_frames=4, deskew=False)
    with open_log(path) as log:
        plan = plan_sync(log)
        skipped: list[int] = []
        seen = []
        for frame in spread_frames(log, plan, config.max_frames, config.candidate_factor, config.deskew, skipped):
            seen.append(frame.index)
            if len(seen) == 2:
                skipped.append(frame.index)  # as collect_estimates records a gate's skip
    first, more = seen[:4], seen[4:]
    assert first[0] == 0 and first[-1] == len(plan.pairs) - 1, seen
    assert len(more) == 1 and more[0] not in first and abs(more[0] - first[1]) <= 1, seen


def test_a_network_answer_metres_away_never_beats_the_prior_on_edges(small_log):
    """A network consistently 50 m off (seen from there the scan shrinks into a patch of texture, which
    on real KITTI frames scored better on image edges than a rough prior): a start with the prior's
    translation wins (here the network's exact rotation with it)."""
    log, T_gt = small_log
    prior = _prior(T_gt, deg=8.0, m=0.25)  # rough: the refinement from it may or may not be kept
    wrong = make_T(T_gt[:3, :3], T_gt[:3, 3] + [14.0, -3.0, 48.0])
    matcher = GroundTruthMatcher(wrong, prior, outliers=0.0)
    run = run_camera(str(log), None, None, None, prior, matcher,
                     RunConfig(max_frames=8, bootstrap=5, sweep_with_prior=False), lambda *a: None)
    assert run.refine_start in ("prior", "prior_translation"), run.notes
    # within the second start's translation bound of the prior (the truth is 0.25 m from it; since session 7
    # the refined start, 0.3 deg / 12 cm from the truth, wins here, where the prior had stayed unrefined)
    assert np.linalg.norm(run.T_final[:3, 3] - prior[:3, 3]) <= RunConfig().colocated_max_trans_m
    assert any("m from the LiDAR (no rig is wider" in r for r in run.verdict.reasons), run.verdict.reasons


def test_the_direction_of_travel_can_be_switched_off(small_log):
    log, T_gt = small_log
    prior = _prior(T_gt)
    config = RunConfig(max_frames=3, refine=False, bootstrap=5, sweep_with_prior=False, motion_heading=False)
    run = run_camera(str(log), None, None, None, prior, GroundTruthMatcher(T_gt, prior), config, lambda *a: None)
    assert not any("direction of travel" in n for n in run.notes), run.notes
    assert np.isnan(run.heading_err_deg)
