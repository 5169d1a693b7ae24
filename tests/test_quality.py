"""Quality: covariance from the spread over frames, held-out reprojection, verdict reasons."""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.fuse import fuse_estimates
from calib.geometry.se3 import make_T, perturb
from calib.intensity_check import IntensityCheck, apply_check, widen
from calib.quality import (
    Verdict,
    advise_longer_drive,
    bootstrap_covariance,
    confirm_second_start,
    heldout_rmse_px,
    hessian_covariance,
    jackknife_covariance,
    judge,
    judge_direction,
    judge_prior_refinement,
    judge_stated_sigma,
)
from calib.refine import RefineResult
from calib.start_sweep import SweepOutcome
from tests.test_fuse import T_GT, make_frame, planted_set


def _frames_with_bias(seed: int, n: int, bias_deg: float = 0.3, bias_m: float = 0.03) -> list:
    """Frames whose PnP answers scatter around the truth by a per-frame bias (like timing / network errors)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        d = np.r_[rng.normal(0, np.deg2rad(bias_deg), 3), rng.normal(0, bias_m, 3)]
        out.append(make_frame(rng, i, perturb(T_GT, d), n=80)[0])
    return out


def test_covariance_shrinks_with_more_frames():
    few = _frames_with_bias(0, 5)
    many = _frames_with_bias(1, 30)
    c_few = bootstrap_covariance(few, fuse_estimates(few), n_boot=30)
    c_many = bootstrap_covariance(many, fuse_estimates(many), n_boot=30)
    assert c_few.shape == (6, 6) and np.allclose(c_few, c_few.T)
    # the spread of the mean goes as 1/N: 6x the frames, ~1/6 the variance
    assert np.trace(c_many[:3, :3]) < 0.5 * np.trace(c_few[:3, :3])
    assert np.trace(c_many[3:, 3:]) < 0.5 * np.trace(c_few[3:, 3:])
    # and the bootstrap sees the planted 0.3 deg / 3 cm per-frame scatter: sigma of the mean ~ 0.3/sqrt(30) deg
    s_rot = np.rad2deg(np.sqrt(np.diag(c_many)[:3]))
    assert np.all(s_rot > 0.02) and np.all(s_rot < 0.15), s_rot


def test_hessian_covariance_is_positive_definite():
    ests = planted_set(seed=5, n_bad=0, n_good=4)
    fus = fuse_estimates(ests)
    c = hessian_covariance(fus)
    assert np.all(np.linalg.eigvalsh(c) > 0)
    assert bootstrap_covariance(ests[:2], fuse_estimates(ests[:2])).shape == (6, 6)  # <3 frames: Hessian path


def test_clean_run_passes_and_heldout_is_small():
    ests = planted_set(seed=6, n_bad=0, n_good=10)
    fus = fuse_estimates(ests)
    cov = bootstrap_covariance(ests, fus, n_boot=20)
    ho = heldout_rmse_px(ests, fus)
    assert 1.0 < ho < 3.5  # 2 px noise per axis -> ~2.8 px radial
    v = judge(fus, None, cov, prior_T=T_GT, heldout_rmse=ho)
    assert v.verdict == "PASS", v.reasons
    assert v.frames_used == 10 and v.reasons == []


def test_verdict_reasons_fire():
    ests = planted_set(seed=7, n_bad=0, n_good=3)
    fus = fuse_estimates(ests)
    cov = np.diag([np.deg2rad(2.0) ** 2] * 3 + [0.01**2] * 3)  # 2 deg rotation spread
    far_prior = perturb(T_GT, np.r_[np.deg2rad(20), 0, 0, 0, 0, 0])
    v = judge(fus, None, cov, prior_T=far_prior, heldout_rmse=12.0)
    text = " | ".join(v.reasons)
    assert v.verdict == "FAIL"
    assert "few frames" in text and "rotation spread" in text and "held-out" in text and "prior" in text

    one = dataclasses.replace(fus, used=fus.used[:1], joint_inliers=fus.pooled_count // 20)
    v = judge(one, None, np.diag([1e-8] * 3 + [1e-6] * 3))
    assert v.verdict == "FAIL"
    assert any("too few frames" in r for r in v.reasons) and any("inlier ratio" in r for r in v.reasons)

    v = judge(fus, None, np.diag([1e-8] * 3 + [0.08**2] * 3))
    assert v.verdict == "WARN" and any("translation spread" in r for r in v.reasons)


def test_rejected_majority_warns():
    ests = planted_set(seed=8, n_bad=0, n_good=6)
    fus = fuse_estimates(ests)
    fus = dataclasses.replace(fus, rejected={100 + i: "planted" for i in range(8)})
    v = judge(fus, None, np.diag([1e-8] * 3 + [1e-6] * 3))
    assert v.verdict == "WARN" and any("disagree" in r for r in v.reasons)


def test_jackknife_covariance_matches_the_hand_formula():
    d = np.array([[0.0, 0, 0, 0.01, 0, 0], [0.0, 0, 0, 0.03, 0, 0], [0.0, 0, 0, 0.02, 0, 0]])
    cov = jackknife_covariance(d)
    # (k - 1) / k * sum (x - mean)^2 = 2/3 * (1e-4 + 1e-4 + 0)
    assert np.isclose(cov[3, 3], 2 / 3 * 2e-4) and np.count_nonzero(cov) == 1
    assert np.all(np.isinf(jackknife_covariance(d[:1])))


def _refined(accepted=True, at_bound=False):
    return RefineResult(np.eye(4), accepted, "held-out score 0.3 -> 0.2", 0.3, 0.2, 0.3, 0.2, np.zeros(6),
                        fold_deltas=np.zeros((3, 6)), at_bound=at_bound)


def test_prior_refinement_alone_is_no_pass_and_fails_at_its_bound():
    small = np.diag([1e-6] * 3 + [1e-5] * 3)
    ok = judge_prior_refinement(_refined(), small, 8, "PnP failed on every one of 8 frames")
    assert ok.verdict == "WARN" and "PnP failed" in ok.reasons[0] and ok.single_source == ok.reasons
    assert judge_prior_refinement(_refined(at_bound=True), small, 8, "x").verdict == "FAIL"
    assert judge_prior_refinement(_refined(accepted=False), small, 8, "x").verdict == "FAIL"
    spread = np.diag([np.radians(2.0) ** 2] * 3 + [1e-5] * 3)
    assert judge_prior_refinement(_refined(), spread, 8, "x").verdict == "FAIL"


def _second_start(cov=None, frames=8):
    cov = np.diag([1e-6] * 3 + [1e-5] * 3) if cov is None else cov
    return judge_prior_refinement(_refined(), cov, frames, "its answer fits image edges worse")


def _agreeing(rot_deg=0.05, trans_m=0.01, at_bound=False):
    return IntensityCheck(np.zeros(6), rot_deg, trans_m, at_bound, 5000)


def test_a_second_start_is_a_pass_where_nid_and_the_direction_of_travel_agree():
    v, notes = _second_start(), []
    assert confirm_second_start(v, _refined(), _agreeing(), 1.2, None, np.eye(4), True, notes)
    assert v.verdict == "PASS" and not v.reasons and "not used" in v.confirmation and "1.2 deg" in v.confirmation
    assert any("fits image edges worse" in n for n in notes)  # the network's loss is still told
    # with a prior instead of a measured heading: the answer must lie within judge()'s distance of it
    v = _second_start()
    assert confirm_second_start(v, _refined(), _agreeing(), float("nan"), np.eye(4), np.eye(4), True, [])
    far = make_T(np.eye(3), [0.5, 0.0, 0.0])
    v = _second_start()
    assert not confirm_second_start(v, _refined(), _agreeing(), 1.0, far, np.eye(4), True, [])
    assert v.verdict == "WARN" and "far from the prior" in v.reasons[-1]


_AGREEING, _EDGES_ALONE = _agreeing(), _refined()


def test_a_second_start_stays_a_warn_without_independent_evidence():
    def stays(why, *args, check=_AGREEING, refine=_EDGES_ALONE, cov=None):
        v = _second_start(cov)
        assert not confirm_second_start(v, refine, check, *args, [])
        assert v.verdict == "WARN" and why in v.reasons[-1], v.reasons

    stays("no LiDAR intensity check", 1.0, None, np.eye(4), True, check=None)
    stays("direction of travel could not be measured", float("nan"), None, np.eye(4), True)
    stays("found no matches", 1.0, None, np.eye(4), False)
    stays("NID together", 1.0, None, np.eye(4), True, refine=dataclasses.replace(_refined(), objective="edges+nid"))
    v = _second_start()  # the check's own offset widened the 1-sigma beyond the advised spread
    v.sigma_trans_m = np.array([0.0, 0.0, 0.08])
    assert not confirm_second_start(v, _refined(), _agreeing(), 1.0, None, np.eye(4), True, [])
    assert "1-sigma" in v.reasons[-1]
    # anything said against the answer since (a spread, a disagreeing check, a joint answer): no change at all
    for v in (_second_start(np.diag([np.radians(0.5) ** 2] * 3 + [1e-5] * 3)), _second_start(frames=3)):
        before = list(v.reasons)
        assert not confirm_second_start(v, _refined(), _agreeing(), 1.0, None, np.eye(4), True, [])
        assert v.verdict == "WARN" and v.reasons == before and not v.single_source
    v = _second_start()
    v.reasons.append("LiDAR intensity against image grey (NID) puts the optimum 0.46 deg, 0.043 m from the answer")
    assert not confirm_second_start(v, _refined(), _agreeing(0.46, 0.043), 1.0, None, np.eye(4), True, [])
    assert v.verdict == "WARN" and len(v.reasons) == 3


def test_a_lever_arm_no_rig_has_fails():
    ests = planted_set(seed=6, n_bad=0, n_good=10)
    fus = fuse_estimates(ests)
    cov = np.diag([1e-8] * 3 + [1e-6] * 3)
    assert judge(fus, None, cov).verdict == "PASS"
    far = dataclasses.replace(fus, T_cam_lidar=make_T(fus.T_cam_lidar[:3, :3], [14.6, -3.3, 48.9]))  # KITTI's
    v = judge(far, None, cov)
    assert v.verdict == "FAIL" and any("51.1 m from the LiDAR" in r for r in v.reasons), v.reasons


def test_an_undecided_start_sweep_fails_where_nothing_else_gives_the_camera_direction():
    nan = float("nan")
    tie = SweepOutcome("yaw hypothesis 180.0 deg", 37, 3, 36, "yaw hypothesis 0.0 deg", 16)  # the real KITTI log's
    v = _second_start()
    assert judge_direction(v, tie, nan, prior_given=False)
    assert v.verdict == "FAIL" and "direction is not determined" in v.reasons[0] and "36" in v.reasons[0], v.reasons
    assert "--init" in v.reasons[0] and not v.single_source and np.isinf(v.sigma_rot_deg).all()
    assert not confirm_second_start(v, _refined(), _agreeing(), nan, None, np.eye(4), True, [])  # stays a FAIL
    few = SweepOutcome("yaw hypothesis 0.0 deg", 30, 3, 0, "", 16)  # no rival, but 10 inliers a frame fix nothing
    v = _second_start()
    assert judge_direction(v, few, nan, False) and "fewer than 12 a frame" in v.reasons[0]
    # a clear lead (400 against 60: 340 > 2 x sqrt(460)), a measured direction of travel or a prior: no say
    clear = SweepOutcome("yaw hypothesis 0.0 deg", 400, 3, 60, "yaw hypothesis 180.0 deg", 16)
    for args in ((clear, nan, False), (tie, 3.0, False), (tie, nan, True), (None, nan, False)):
        v = _second_start()
        before = list(v.reasons)
        assert not judge_direction(v, *args) and v.verdict == "WARN" and v.reasons == before
    # the lead's bar scales with the counts' noise: 130 against 100 leads by 30 < 2 x sqrt(230) ~ 30.3
    assert judge_direction(_second_start(), SweepOutcome("a", 130, 3, 100, "b", 16), nan, False)
    assert not judge_direction(_second_start(), SweepOutcome("a", 132, 3, 100, "b", 16), nan, False)


def test_a_stated_one_sigma_beyond_the_spread_limits_fails_whatever_widened_it():
    """The bias check widens the 1-sigma by NID's disagreement without judging it again: a second start's
    WARN with a tight fold spread and NID 1.5 deg away states ~1.5 deg, which judge() calls undetermined."""
    def checked(rot_deg: float, trans_m: float):
        v, folds = _second_start(), np.diag([1e-6] * 3 + [1e-5] * 3)
        delta = np.r_[np.radians(rot_deg), 0.0, 0.0, trans_m, 0.0, 0.0]
        apply_check(v, widen(folds, delta), IntensityCheck(delta, rot_deg, trans_m, False, 5000), [])
        return v

    far = checked(1.5, 0.02)
    assert far.verdict == "WARN" and np.max(far.sigma_rot_deg) > 1.0  # what a run wrote before
    assert judge_stated_sigma(far)
    assert far.verdict == "FAIL" and "not determined" in far.reasons[0] and "1.50 deg" in far.reasons[0], far.reasons
    assert not far.single_source  # confirm_second_start cannot lift it
    assert not confirm_second_start(far, _refined(), _agreeing(), 1.0, None, np.eye(4), True, [])
    wide = checked(0.2, 0.25)  # translation alone
    assert judge_stated_sigma(wide) and wide.verdict == "FAIL" and "0.250 m" in wide.reasons[0], wide.reasons
    near = checked(0.6, 0.04)  # beyond the advised spread, within the limits: the WARN stands
    before = list(near.reasons)
    assert not judge_stated_sigma(near) and near.verdict == "WARN" and near.reasons == before
    failed = judge_prior_refinement(_refined(at_bound=True), np.diag([np.radians(2.0) ** 2] * 3 + [1e-5] * 3), 8, "x")
    before = list(failed.reasons)
    assert not judge_stated_sigma(failed) and failed.reasons == before  # a FAIL already says why


def test_a_spread_short_of_a_pass_on_a_short_drive_advises_a_longer_one():
    """A WARN or FAIL whose 1-sigma is beyond the advised spread, from fewer frames than --max-frames uses,
    ends with the remedy (a 16-beam drive of 16 frames FAILs where 50 frames of it land within 0.03 deg);
    not on a PASS, not within the advised spread, not where the cap was reached, not under 5 frames (judge()
    says "few frames" there)."""
    def advised(verdict: str, rot_deg: float, trans_m: float, frames: int, max_frames: int = 50) -> Verdict:
        v = Verdict(verdict, ["x"], sigma_rot_deg=np.array([rot_deg, 0, 0]), sigma_trans_m=np.array([0, 0, trans_m]))
        assert advise_longer_drive(v, frames, max_frames) == (len(v.reasons) == 2)
        return v

    for v in (advised("FAIL", 2.3, 0.17, 16), advised("WARN", 0.1, 0.09, 16), advised("WARN", 0.4, 0.01, 49)):
        assert "only" in v.reasons[-1] and "a longer drive" in v.reasons[-1] and "--max-frames" in v.reasons[-1]
        assert v.verdict in ("WARN", "FAIL")
    assert "only 16 frames went in (up to 50 are used" in advised("FAIL", 2.3, 0.17, 16).reasons[-1]
    for args in (("PASS", 0.4, 0.01, 16), ("WARN", 0.2, 0.04, 16), ("FAIL", 2.3, 0.17, 50), ("FAIL", 2.3, 0.17, 4)):
        assert advised(*args).reasons == ["x"], args
