"""End-to-end harness: oracle scores 100 %, random ~0 %, runs reproduce, saved inits are reused, the
classical baseline recovers the truth where its images agree, fusion rows appear for shared calibrations."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from calib.errors import InputError
from calib.evaluate.classical import SiftPnP
from calib.evaluate.harness import eval_main
from calib.evaluate.perturb import OCCLUSION_PATCHES
from calib.geometry.se3 import R_from_rpy, make_T, transform_points
from calib.train.protocols import fixed_inits
from tests.evaluate.conftest import Oracle, RandomMatcher


def _t1(tables) -> dict:
    return {r["method"]: r for r in csv.DictReader(io.StringIO(tables["table1"].to_csv()))}


def test_oracle_scores_full_recall_random_scores_zero(scenes):
    tables = eval_main(scenes, "calib-global", methods=[Oracle(), RandomMatcher()], progress=False, quiet=True)
    t = _t1(tables)
    o, r = t["oracle"], t["random"]
    for tau in (3, 5, 10):
        assert float(o[f"rr_{tau}_pct"]) == 100.0 and float(o[f"ir_{tau}_pct"]) > 99.0
        assert float(r[f"rr_{tau}_pct"]) == 0.0 and float(r[f"ir_{tau}_pct"]) < 5.0
    assert float(o["success_1deg_0.025m_pct"]) == 100.0 and float(o["rot_deg_p90"]) < 0.2
    assert float(r["success_10deg_5m_pct"]) == 0.0 and float(r["success_5deg_2m_pct"]) == 0.0
    # four frames share one calibration: one fusion row per method, one group each
    assert int(t["oracle + fusion"]["n"]) == 1 and float(t["oracle + fusion"]["success_1deg_0.025m_pct"]) == 100.0
    assert float(t["random + fusion"]["success_10deg_5m_pct"]) == 0.0


def test_runs_reproduce_and_saved_inits_are_reused(scenes, tmp_path):
    kw = dict(methods=[Oracle(), SiftPnP()], noise=[0.0, 0.1], occlusion=[0, 16], progress=False, quiet=True)
    scenes = scenes[:2]
    eval_main(scenes, "calib-prior", out_dir=tmp_path / "a", seed=7, **kw)
    eval_main(scenes, "calib-prior", out_dir=tmp_path / "b", seed=7, **kw)
    for f in ("tables.md", "table1.csv", "table2.csv", "samples.csv", "inits.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    saved = json.loads((tmp_path / "a" / "inits.json").read_text())
    assert saved["protocol"] == "calib-prior" and saved["seed"] == 7
    # the saved init of sample i is the protocol's fixed_inits(T_gt, protocol, seed)[i]
    for i, s in enumerate(scenes):
        entry = saved["samples"][s.key]
        assert np.allclose(entry["T_init"], fixed_inits(s.T_cam_lidar_gt, "calib-prior", 7, i + 1)[i], atol=0)
        assert len(entry["conditions"]["noise_0.1_occlusion_16x16"]["boxes"]) == OCCLUSION_PATCHES
    # another seed draws another test set ...
    eval_main(scenes, "calib-prior", out_dir=tmp_path / "c", seed=8, **kw)
    assert (tmp_path / "c" / "inits.json").read_bytes() != (tmp_path / "a" / "inits.json").read_bytes()
    # ... unless the saved inits are given: then the run is the first one again
    eval_main(scenes, "calib-prior", out_dir=tmp_path / "d", inits=tmp_path / "a" / "inits.json", **kw)
    assert (tmp_path / "d" / "samples.csv").read_bytes() == (tmp_path / "a" / "samples.csv").read_bytes()
    with pytest.raises(InputError, match="protocol"):
        eval_main(scenes, "i2p", inits=tmp_path / "a" / "inits.json", **kw)


def test_classical_baseline_recovers_truth_when_images_agree(scenes):
    """The render of the LiDAR intensity IS the image here, so SIFT matches are right and PnP exact."""
    s = scenes[0]
    T_init = s.T_cam_lidar_gt @ make_T(R_from_rpy(0, 0, np.deg2rad(2.0)), np.array([0.1, 0.05, 0.0]))
    m = SiftPnP().estimate(s.image, s.camera, transform_points(T_init, s.xyz), s.intensity)
    assert len(m.xyz) >= 50
    from calib.geometry.metrics import pose_errors
    from calib.geometry.pnp import solve_pnp_ransac

    pnp = solve_pnp_ransac(m.xyz, m.uv, s.camera)
    e = pose_errors(s.T_cam_lidar_gt, pnp.T_cam_lidar @ T_init)
    assert pnp.success and e["rot_deg"] < 0.5 and e["trans_m"] < 0.1


def test_classical_baseline_fails_on_unrelated_image(scenes):
    s, other = scenes[0], scenes[1]
    tables = eval_main([type(s)(s.key, other.image, s.camera, s.xyz, s.intensity, s.T_cam_lidar_gt, s.group)],
                       "calib-prior", methods=[SiftPnP()], progress=False, quiet=True, fusion=False)
    assert float(_t1(tables)["SIFT+PnP (classical)"]["success_5deg_0.5m_pct"]) == 0.0


def test_synthetic_adapter_end_to_end(tmp_path):
    """synthetic:N goes through the real simulator; the oracle recovers every held-out sample."""
    tables = eval_main("synthetic:2", "calib-global", methods=[Oracle()], out_dir=tmp_path, progress=False,
                       quiet=True)
    t = _t1(tables)["oracle"]
    assert int(t["n"]) == 2 and float(t["success_2deg_0.05m_pct"]) == 100.0
    assert "synthetic/10050/1" in (tmp_path / "samples.csv").read_text()


class _Refuser:
    name = "refuser"

    def estimate(self, image, camera, xyz_prior, intensity):
        raise InputError("xyz must be (N, 3) with N >= 100 points")


def test_a_method_that_refuses_is_scored_as_failure_not_skipped(scenes):
    t = _t1(eval_main(scenes[:2], "calib-prior", methods=[_Refuser()], progress=False, quiet=True, fusion=False))
    r = t["refuser"]
    assert int(r["n"]) == 2 and int(r["pnp_fail"]) == 2
    assert float(r["ir_10_pct"]) == 0.0 and float(r["rr_10_pct"]) == 0.0 and float(r["success_10deg_5m_pct"]) == 0.0
