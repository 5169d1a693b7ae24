"""`calib eval`: run methods on a test set under one protocol and make the paper's tables.

Per sample: draw (or reuse) the saved initial guess T_init; per condition add the saved point noise and
occlusion; hand every method the cloud in the prior frame, ``xyz_prior = T_init @ xyz``; run one shared
robust PnP on its matches, ``T_cam_lidar = T_cam_prior @ T_init``; score the pose against the truth and the
matches against the true projections. Frames sharing one calibration are then fused per method
(calib.fuse.fuse_estimates) into "+ fusion" rows, one row per group. Everything is seeded and iterated in
a fixed order, so two runs on one machine give identical files.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from calib.errors import GeometryError, InputError, PipelineError
from calib.evaluate.data import Sample, SampleRef, parse_data
from calib.evaluate.methods import Matches, build_methods
from calib.evaluate.perturb import Condition, InitStore, add_point_noise, load_inits, new_inits, occlude
from calib.evaluate.tables import TAUS_PX, Table, make_tables, print_tables, write_tables
from calib.fuse import MIN_FRAME_INLIERS, FrameEstimate, fuse_estimates
from calib.geometry.camera import project_points
from calib.geometry.metrics import correspondence_rmse_px, inlier_ratio, pose_errors
from calib.geometry.pnp import PnPResult, solve_pnp_ransac
from calib.geometry.se3 import invert, transform_points

FUSION_SUFFIX = " + fusion"
# A pose held up by fewer inliers than fusion accepts (12) is not determined: RANSAC on wrong matches finds
# 6-point "consensus" poses kilometres away. Such a PnP counts as failed.
MIN_PNP_INLIERS = MIN_FRAME_INLIERS


def select(refs: list[SampleRef], max_samples: int | None) -> list[tuple[int, SampleRef]]:
    """(index, ref) pairs: all, or ``max_samples`` spread evenly over the set (indices keep their seeds)."""
    idx = list(range(len(refs)))
    if max_samples is not None and 0 <= max_samples < len(refs):
        idx = sorted(set(np.linspace(0, len(refs) - 1, max_samples).round().astype(int).tolist())) if max_samples else []
    return [(i, refs[i]) for i in idx]


def true_pixels(xyz_match: np.ndarray, xyz_prior: np.ndarray, xyz_prior_clean: np.ndarray,
                T_cam_prior_gt: np.ndarray, camera, tree: cKDTree | None) -> np.ndarray:
    """Γ(P): where each matched point truly projects (paper IR/RMSE). With point noise, the clean point
    behind the nearest input point is projected: a match to the surface the noisy point came from is right.
    Points behind the camera get +inf pixels (never inliers)."""
    xyz_match = np.asarray(xyz_match, np.float64)
    if tree is not None and len(xyz_match):
        _, nn = tree.query(xyz_match, k=1)
        xyz_match = xyz_prior_clean[nn]
    uv, _ = project_points(transform_points(T_cam_prior_gt, xyz_match), camera)
    return np.where(np.isfinite(uv), uv, np.inf)


def _pose_fields(T_gt: np.ndarray, T: np.ndarray) -> dict:
    e = pose_errors(T_gt, T)
    return {"rot_deg": e["rot_deg"], "rre_euler_deg": e["rre_euler_sum_deg"], "trans_m": e["trans_m"]}


def score_frame(out, sample: Sample, T_init: np.ndarray, xyz_prior: np.ndarray, xyz_prior_clean: np.ndarray,
                tree: cKDTree | None) -> tuple[dict, object]:
    """One per-sample row and, for fusion, the FrameEstimate (None when PnP failed)."""
    T_gt = sample.T_cam_lidar_gt
    T_cam_prior_gt = T_gt @ invert(T_init)
    row: dict = {"rmse_px": math.nan, **{f"ir_{t}": math.nan for t in TAUS_PX}}
    est = None
    if isinstance(out, PnPResult):  # the method solved the pose itself
        pnp, n_matches = out, out.num_inliers
    else:
        if not isinstance(out, Matches):
            out = Matches(np.asarray(out.xyz), np.asarray(out.uv), np.asarray(out.weight))
        n_matches = len(out.xyz)
        uv_true = true_pixels(out.xyz, xyz_prior, xyz_prior_clean, T_cam_prior_gt, sample.camera, tree)
        row["rmse_px"] = correspondence_rmse_px(out.uv, uv_true)
        for t in TAUS_PX:
            row[f"ir_{t}"] = inlier_ratio(out.uv, uv_true, t)
        pnp = solve_pnp_ransac(out.xyz, out.uv, sample.camera, weights=out.weight)
        if pnp.success:
            inl = pnp.inliers
            est = FrameEstimate(0, pnp.T_cam_lidar @ T_init, transform_points(invert(T_init), out.xyz[inl]),
                                np.asarray(out.uv)[inl], np.asarray(out.weight)[inl], pnp.num_inliers,
                                pnp.rmse_px, sample.camera)
    ok = bool(pnp.success) and pnp.num_inliers >= MIN_PNP_INLIERS
    if pnp.success and not ok:
        pnp.message = f"only {pnp.num_inliers} PnP inliers (need {MIN_PNP_INLIERS})"
        est = None
    # a failed PnP leaves the answer at the initial guess; it is a failure at every threshold regardless
    T = pnp.T_cam_lidar @ T_init if ok else T_init
    row.update(pnp_ok=ok, n_matches=int(n_matches), num_inliers=int(pnp.num_inliers), pnp_rmse_px=float(pnp.rmse_px),
               message=pnp.message, T_cam_lidar=" ".join(f"{v:.9g}" for v in T[:3].ravel()),
               **_pose_fields(T_gt, T))
    return row, est


def fuse_rows(method: str, cond: Condition, group: str, frames: list[tuple[np.ndarray, np.ndarray, object]]
              ) -> dict:
    """One '+ fusion' row for a group of frames that share one calibration: frames are (T_gt, T_init, est)."""
    T_gt = frames[0][0]
    ests = []
    for i, (_, _, est) in enumerate(frames):
        if est is not None:
            est.index = i
            ests.append(est)
    try:
        res = fuse_estimates(ests)
        ok, T, msg = True, res.T_cam_lidar, f"used {len(res.used)}/{len(frames)} frames"
    except PipelineError as err:
        ok, T, msg = False, frames[0][1], str(err)  # no answer: stays at the first frame's initial guess
    return {"method": method + FUSION_SUFFIX, "condition": cond.label, "key": group, "group": group, "kind": "group", "pnp_ok": ok, "n_matches": sum(len(e.uv) for e in ests),
            "num_inliers": sum(e.num_inliers for e in ests), "pnp_rmse_px": math.nan, "rmse_px": math.nan,
            **{f"ir_{t}": math.nan for t in TAUS_PX}, "message": msg,
            "T_cam_lidar": " ".join(f"{v:.9g}" for v in T[:3].ravel()), **_pose_fields(T_gt, T)}


def _floats(v, cast) -> list:
    if v is None:
        return [cast(0)]
    if isinstance(v, str):
        try:
            return [cast(x) for x in v.split(",") if x.strip()]
        except ValueError as err:
            raise InputError(f"cannot read {v!r} as a comma-separated list of numbers") from err
    return [cast(x) for x in v]


def run_eval(refs: list[SampleRef] | Sequence[Sample], methods: list, store: InitStore,
             conditions: list[Condition], max_samples: int | None = None, fusion: bool = True,
             progress: bool = True) -> tuple[list[dict], dict[str, float]]:
    """Per-sample rows (methods x conditions x samples, then the fusion rows) and seconds per method."""
    refs = [r if isinstance(r, SampleRef) else SampleRef(r.key, (lambda r=r: r)) for r in refs]
    chosen = select(refs, max_samples)
    if not chosen:
        raise InputError("the test set is empty: check --data and --max-samples")
    rows: dict[tuple[str, str], list[dict]] = {(m.name, c.label): [] for m in methods for c in conditions}
    groups: dict[tuple[str, str, str], list] = {}
    seconds = {m.name: 0.0 for m in methods}
    bar = _progress(progress, len(chosen) * len(conditions))
    for index, ref in chosen:
        sample = ref.load()
        T_init = store.init_for(sample.key, index, sample.T_cam_lidar_gt)
        xyz_clean = np.asarray(sample.xyz, np.float64)
        for cond in conditions:
            c = store.condition_for(sample.key, cond, sample.image.shape[:2])
            xyz = add_point_noise(xyz_clean, cond.noise_m, int(c["noise_seed"]))
            image = occlude(sample.image, c["boxes"])
            xyz_prior = transform_points(T_init, xyz)
            xyz_prior_clean = transform_points(T_init, xyz_clean) if cond.noise_m > 0 else xyz_prior
            tree = cKDTree(xyz_prior) if cond.noise_m > 0 else None
            for m in methods:
                if hasattr(m, "set_truth"):  # test oracles only: real methods never see the truth
                    m.set_truth(sample.T_cam_lidar_gt @ invert(T_init))
                t0 = time.perf_counter()
                refused = ""
                try:
                    out = m.estimate(image, sample.camera, xyz_prior, sample.intensity)
                except (InputError, GeometryError) as err:  # the method refused this input: no matches, a failure
                    out, refused = Matches(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0)), f"{type(err).__name__}: {err}"
                seconds[m.name] += time.perf_counter() - t0
                row, est = score_frame(out, sample, T_init, xyz_prior, xyz_prior_clean, tree)
                if refused:
                    row["message"] = refused
                row.update(method=m.name, condition=cond.label, key=sample.key, group=sample.group, kind="frame")
                rows[(m.name, cond.label)].append(row)
                groups.setdefault((m.name, cond.label, sample.group), []).append(
                    (sample.T_cam_lidar_gt, T_init, est))  # not the sample: its arrays would pile up
            bar.advance()
    bar.close()
    flat = [r for v in rows.values() for r in v]
    if fusion and any(len(v) > 1 for v in groups.values()):
        for m in methods:
            for cond in conditions:
                for (name, label, group), frames in groups.items():
                    if name == m.name and label == cond.label:
                        flat.append(fuse_rows(m.name, cond, group, frames))
    return flat, seconds


class _progress:
    """rich progress bar, or nothing."""

    def __init__(self, on: bool, total: int) -> None:
        self._p = None
        if on:
            from rich.progress import Progress

            self._p = Progress(transient=True)
            self._p.start()
            self._task = self._p.add_task("evaluating", total=total)

    def advance(self) -> None:
        if self._p is not None:
            self._p.advance(self._task)

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()


def eval_main(data: str | Sequence[Sample], protocol: str, weights: str | None = None,
              noise: str | Sequence[float] | None = (0.0,), occlusion: str | Sequence[int] | None = (0,),
              out_dir: str | Path | None = None, max_samples: int | None = None, methods: list | str | None = None,
              seed: int = 0, inits: str | Path | None = None, fusion: bool = True, progress: bool = True,
              quiet: bool = False) -> dict[str, Table]:
    """Evaluate, print and (with out_dir) write the tables; returns ``{"table1": Table, ...}``.

    data: ``frames:INDEX`` | ``kitti:PATH[@SEQ,..]`` | ``nuscenes:PATH[@CAMERA]`` | ``synthetic:N``, or a list
    of Samples. protocol: ``i2p`` | ``calib-global`` | ``calib-prior``. weights: ``W`` or ``name=path,...``
    (one network row each; several make Table 3). noise (m) / occlusion (px): lists or "0,0.1,0.2".
    methods: names (``network``, ``sift``; default both) or method objects. seed: the test set's seed;
    inits: a saved inits.json to reuse (then seed comes from it). Writes tables.md, table*.csv,
    samples.csv, inits.json, run.json and timing.json into out_dir.
    """
    noise_l, occ_l = _floats(noise, float), _floats(occlusion, int)
    conditions = [Condition(s, o) for s in noise_l for o in occ_l]
    if any(c.noise_m < 0 or c.occlusion_px < 0 for c in conditions):
        raise InputError("--noise and --occlusion must be >= 0")
    store = load_inits(inits, protocol) if inits else new_inits(protocol, seed)
    refs = parse_data(data) if isinstance(data, str) else list(data)
    objs = build_methods(methods.split(",") if isinstance(methods, str) else methods, weights)
    rows, seconds = run_eval(refs, objs, store, conditions, max_samples, fusion, progress)
    names = [m.name for m in objs]
    names += [n + FUSION_SUFFIX for n in names if any(r["method"] == n + FUSION_SUFFIX for r in rows)]
    ablation = [m.name for m in objs if hasattr(m, "weights")]
    label = data if isinstance(data, str) else f"{len(refs)} given samples"
    title = f"{label}, protocol {protocol}, seed {store.seed}"
    tables = make_tables(rows, names, [c.label for c in conditions], ablation, title)
    if not quiet:
        print_tables(tables)
    if out_dir is not None:
        out = Path(out_dir)
        header = (f"# calib eval: {title}\n\nFusion rows have one sample per group of frames sharing a "
                  "calibration. Failed PnP counts as failure (its error is that of the initial guess).\n")
        write_tables(tables, rows, out, header)
        store.save(out / "inits.json")
        (out / "run.json").write_text(json.dumps({
            "data": label, "protocol": protocol, "seed": store.seed, "weights": weights,
            "noise": noise_l, "occlusion": occ_l,
            "max_samples": max_samples, "methods": names, "inits": str(inits) if inits else None}, indent=1))
        (out / "timing.json").write_text(json.dumps(  # kept apart: wall time is the one thing not reproducible
            {n: {"seconds": s, "per_sample": s / max(1, sum(r["method"] == n for r in rows))}
             for n, s in seconds.items()}, indent=1))
    return tables
