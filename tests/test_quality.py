"""Quality: covariance from the spread over frames, held-out reprojection, verdict reasons."""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.fuse import fuse_estimates
from calib.geometry.se3 import make_T, perturb
from calib.quality import (
    bootstrap_covariance,
    heldout_rmse_px,
    hessian_covariance,
    jackknife_covariance,
    judge,
    judge_prior_refinement,
)
from calib.refine import RefineResult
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


def test_prior_refinement_is_never_a_pass_and_fails_at_its_bound():
    small = np.diag([1e-6] * 3 + [1e-5] * 3)
    ok = judge_prior_refinement(_refined(), small, 8, "PnP failed on every one of 8 frames")
    assert ok.verdict == "WARN" and "PnP failed" in ok.reasons[0]
    assert judge_prior_refinement(_refined(at_bound=True), small, 8, "x").verdict == "FAIL"
    assert judge_prior_refinement(_refined(accepted=False), small, 8, "x").verdict == "FAIL"
    spread = np.diag([np.radians(2.0) ** 2] * 3 + [1e-5] * 3)
    assert judge_prior_refinement(_refined(), spread, 8, "x").verdict == "FAIL"


def test_a_lever_arm_no_rig_has_fails():
    ests = planted_set(seed=6, n_bad=0, n_good=10)
    fus = fuse_estimates(ests)
    cov = np.diag([1e-8] * 3 + [1e-6] * 3)
    assert judge(fus, None, cov).verdict == "PASS"
    far = dataclasses.replace(fus, T_cam_lidar=make_T(fus.T_cam_lidar[:3, :3], [14.6, -3.3, 48.9]))  # KITTI's
    v = judge(far, None, cov)
    assert v.verdict == "FAIL" and any("51.1 m from the LiDAR" in r for r in v.reasons), v.reasons
