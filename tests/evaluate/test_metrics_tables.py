"""Per-sample scoring and table statistics against hand-computed cases; the writers' output parses."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest

from calib.evaluate.harness import score_frame
from calib.evaluate.tables import aggregate, make_tables
from calib.geometry.pnp import PnPResult
from calib.geometry.se3 import R_from_rpy, make_T
from tests.evaluate.conftest import T_gt, textured_scene


def _row(rot, trans, ok=True, rmse=0.5, ir=1.0, method="m", cond="c"):
    return {"method": method, "condition": cond, "kind": "frame", "pnp_ok": ok, "rot_deg": rot,
            "rre_euler_deg": 1.5 * rot, "trans_m": trans, "rmse_px": rmse,
            **{f"ir_{t}": ir for t in (1, 3, 5, 10)}}


def test_euler_sum_differs_from_geodesic_by_hand():
    """R = Ry(40°) Rx(30°): Euler xyz angles (30, 40, 0) sum to 70°; the geodesic angle is
    acos((cos40 + cos30 + cos30 cos40 - 1) / 2) = 49.63°."""
    sample = textured_scene(0, T_gt())
    R = R_from_rpy(np.deg2rad(30), np.deg2rad(40), 0.0)  # URDF: Rz(0) Ry(40) Rx(30)
    T_init = np.eye(4)
    # the method "solves" T_cam_lidar with R_gt^T R_est = R and t off by (0.3, 0, 0.4) m
    T_est = make_T(T_gt()[:3, :3] @ R, T_gt()[:3, 3] + np.array([0.3, 0.0, 0.4]))
    pnp = PnPResult(T_est, np.ones(20, bool), 20, 0.5, True)
    row, _ = score_frame(pnp, sample, T_init, sample.xyz, sample.xyz, None)
    c30, c40 = math.cos(math.radians(30)), math.cos(math.radians(40))
    assert row["rot_deg"] == pytest.approx(math.degrees(math.acos((c40 + c30 + c30 * c40 - 1) / 2)), abs=1e-6)
    assert row["rot_deg"] == pytest.approx(49.63, abs=0.01)
    assert row["rre_euler_deg"] == pytest.approx(70.0, abs=1e-6)
    assert row["trans_m"] == pytest.approx(0.5, abs=1e-9)  # |(0.3, 0, 0.4)|
    assert row["pnp_ok"]


def test_failed_or_underdetermined_pnp_is_a_failure_at_the_initial_guess():
    sample = textured_scene(0, T_gt())
    T_init = T_gt() @ make_T(R_from_rpy(0, 0, np.deg2rad(5)), np.zeros(3))
    for pnp in (PnPResult(np.eye(4), np.zeros(0, bool), 0, math.inf, False, "no consensus"),
                PnPResult(T_gt() @ np.linalg.inv(T_init), np.ones(6, bool), 6, 0.1, True)):  # exact but 6 inliers
        row, est = score_frame(pnp, sample, T_init, sample.xyz, sample.xyz, None)
        assert not row["pnp_ok"] and est is None
        assert row["rot_deg"] == pytest.approx(5.0, abs=1e-6)  # the error of the initial guess
        s = aggregate([row])
        assert s["pnp_fail"] == 1 and s["success_10deg_5m_pct"] == 0.0


def test_aggregate_by_hand():
    rows = [_row(0.5, 0.01), _row(1.5, 0.04), _row(4.0, 0.3), _row(8.0, 3.0), _row(20.0, 1.0),
            _row(0.1, 0.001, ok=False, rmse=math.inf, ir=0.0)]
    s = aggregate(rows)
    assert s["n"] == 6 and s["pnp_fail"] == 1
    # success: 1°/2.5 cm -> row 0; 2°/5 cm -> 0, 1; 5°/0.5 m -> 0-2; 5°/2 m -> 0-2; 10°/5 m -> 0-3
    assert s["success_1deg_0.025m_pct"] == pytest.approx(100 / 6)
    assert s["success_2deg_0.05m_pct"] == pytest.approx(200 / 6)
    assert s["success_5deg_0.5m_pct"] == pytest.approx(300 / 6)
    assert s["success_5deg_2m_pct"] == pytest.approx(300 / 6)
    assert s["success_10deg_5m_pct"] == pytest.approx(400 / 6)
    rot = np.array([0.5, 1.5, 4.0, 8.0, 20.0, 0.1])
    assert s["rot_deg_mean"] == pytest.approx(rot.mean())
    assert s["rot_deg_std"] == pytest.approx(rot.std())
    assert s["rot_deg_median"] == pytest.approx(2.75)
    assert s["rot_deg_p90"] == pytest.approx(14.0)  # numpy linear: 8 + 0.5 * (20 - 8)
    assert s["n_success"] == 4 and s["rot_deg_succ_mean"] == pytest.approx(14.0 / 4)
    assert s["rre_euler_deg_mean"] == pytest.approx(1.5 * rot.mean())
    assert s["ir_3_pct"] == pytest.approx(500 / 6)
    assert s["rr_1_pct"] == pytest.approx(500 / 6)  # five RMSE 0.5 px, one inf


def test_table_writers_parse():
    rows = [_row(0.5, 0.01, method=m, cond=c) for m in ("a", "b") for c in ("c0", "c1") for _ in range(3)]
    rows += [_row(3.0, 0.2, method="b", cond="c0")]
    tables = make_tables(rows, ["a", "b"], ["c0", "c1"], ["a", "b"], "test")
    assert set(tables) == {"table1", "table2", "table3"}
    for t in tables.values():
        md = t.to_markdown().strip().splitlines()
        body = [ln for ln in md if ln.startswith("|")]
        widths = {len(ln.strip("|").split("|")) for ln in body}
        assert widths == {len(t.columns)}
        assert len(body) == 2 + len(t.cells)
        recs = list(csv.DictReader(io.StringIO(t.to_csv())))
        assert len(recs) == len(t.records)
        for r in recs:
            float(r["rot_deg_mean"]), int(r["n"])
    t1 = list(csv.DictReader(io.StringIO(tables["table1"].to_csv())))
    assert [r["method"] for r in t1] == ["a", "b"]
    assert int(t1[1]["n"]) == 4 and float(t1[1]["rot_deg_mean"]) == pytest.approx((1.5 + 3.0) / 4)
    assert "0.50±0.00" in tables["table1"].to_markdown()
