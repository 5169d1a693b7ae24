"""Aggregate per-sample rows into the paper's tables and write them as Markdown and CSV.

Statistics (design.md, "Protocols for measuring the network"): rotation error both geodesic and as the
paper's Euler sum, translation error; mean ± std (population), median and 90th percentile over all
samples and over the successful ones (10°/5 m, the paper's rejection threshold); inlier ratio IR at
τ = 1, 3, 5, 10 px; registration recall RR (RMSE < τ) at the same τ; success rates at 1°/2.5 cm, 2°/5 cm,
5°/0.5 m, 5°/2 m and 10°/5 m. A sample whose PnP failed is a failure at every threshold.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.geometry.metrics import registration_recall

TAUS_PX = (1, 3, 5, 10)
SUCCESS = ((1.0, 0.025), (2.0, 0.05), (5.0, 0.5), (5.0, 2.0), (10.0, 5.0))  # (deg, m)
STATS_SUCCESS = (10.0, 5.0)  # "over successful samples" uses the paper's 10°/5 m rejection threshold
ERRORS = (("rot_deg", "RRE geodesic (°)"), ("rre_euler_deg", "RRE Euler sum (°)"), ("trans_m", "RTE (m)"))


def success_mask(rows: list[dict], deg: float, m: float) -> np.ndarray:
    """(n,) True where PnP succeeded and the geodesic rotation and translation errors are under deg / m."""
    return np.array([bool(r["pnp_ok"]) and r["rot_deg"] < deg and r["trans_m"] < m for r in rows], bool)


def _dist(x: np.ndarray, prefix: str) -> dict:
    if x.size == 0:
        return {f"{prefix}_{k}": math.nan for k in ("mean", "std", "median", "p90")}
    return {f"{prefix}_mean": float(np.mean(x)), f"{prefix}_std": float(np.std(x)),
            f"{prefix}_median": float(np.median(x)), f"{prefix}_p90": float(np.percentile(x, 90))}


def aggregate(rows: list[dict]) -> dict:
    """Statistics of one (method, condition) cell from its per-sample rows (see the module docstring)."""
    n = len(rows)
    succ = success_mask(rows, *STATS_SUCCESS)
    out: dict = {"n": n, "pnp_fail": int(sum(not r["pnp_ok"] for r in rows)), "n_success": int(succ.sum())}
    for key, _ in ERRORS:
        x = np.array([r[key] for r in rows], np.float64)
        out.update(_dist(x, key))
        out.update(_dist(x[succ], f"{key}_succ"))
    has_corr = [r for r in rows if r.get("kind", "frame") == "frame" and not math.isnan(r.get("rmse_px", math.nan))]
    rmse = np.array([r["rmse_px"] for r in has_corr], np.float64)
    for tau in TAUS_PX:
        out[f"ir_{tau}_pct"] = 100 * float(np.mean([r[f"ir_{tau}"] for r in has_corr])) if has_corr else math.nan
        out[f"rr_{tau}_pct"] = 100 * registration_recall(rmse, tau) if has_corr else math.nan
    out["rmse_px_median"] = float(np.median(rmse)) if has_corr else math.nan
    for deg, m in SUCCESS:
        out[f"success_{deg:g}deg_{m:g}m_pct"] = 100 * float(np.mean(success_mask(rows, deg, m))) if n else math.nan
    return out


@dataclass
class Table:
    """A rendered table: Markdown columns/cells for people, flat ``records`` (all statistics) for CSV."""

    name: str
    title: str
    columns: list[str]
    cells: list[list[str]]
    records: list[dict]

    def to_markdown(self) -> str:
        lines = [f"### {self.title}", "", "| " + " | ".join(self.columns) + " |",
                 "|" + "|".join("---" for _ in self.columns) + "|"]
        lines += ["| " + " | ".join(c) + " |" for c in self.cells]
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        if not self.records:
            return ""
        buf = io.StringIO()
        keys = list(self.records[0])
        w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
        w.writeheader()
        for r in self.records:
            w.writerow({k: _csv_value(r[k]) for k in keys})
        return buf.getvalue()


def _csv_value(v):
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6f}"
    return v


def _pm(s: dict, key: str, digits: int) -> str:
    m, sd = s[f"{key}_mean"], s[f"{key}_std"]
    return "–" if math.isnan(m) else f"{m:.{digits}f}±{sd:.{digits}f}"


def _f(v: float, digits: int) -> str:
    return "–" if math.isnan(v) else f"{v:.{digits}f}"


def _taus(s: dict, what: str) -> str:
    vals = [s[f"{what}_{t}_pct"] for t in TAUS_PX]
    return "–" if all(math.isnan(v) for v in vals) else " / ".join(_f(v, 1) for v in vals)


def _cells_full(name: str, s: dict) -> list[str]:
    return [name, str(s["n"]), str(s["pnp_fail"]),
            _pm(s, "rot_deg", 2), _f(s["rot_deg_median"], 2), _f(s["rot_deg_p90"], 2),
            _pm(s, "rre_euler_deg", 2),
            _pm(s, "trans_m", 3), _f(s["trans_m_median"], 3), _f(s["trans_m_p90"], 3),
            f"{s['n_success']}: {_pm(s, 'rot_deg_succ', 2)} / {_pm(s, 'trans_m_succ', 3)}",
            _taus(s, "ir"), _taus(s, "rr")] + [_f(s[f"success_{d:g}deg_{m:g}m_pct"], 1) for d, m in SUCCESS]


FULL_COLUMNS = (["Method", "n", "PnP failed", "RRE geodesic (°) mean±std", "median", "p90",
                 "RRE Euler sum (°) mean±std", "RTE (m) mean±std", "median", "p90",
                 "successes (10°/5 m): RRE (°) / RTE (m)", "IR (%) @ 1/3/5/10 px", "RR (%) RMSE < 1/3/5/10 px"]
                + [f"success {d:g}°/{m * 100:g} cm" if m < 1 else f"success {d:g}°/{m:g} m" for d, m in SUCCESS])

SHORT_COLUMNS = ["RRE geodesic (°)", "RRE Euler sum (°)", "RTE (m)", "IR (%) @ 1/3/5/10 px",
                 "success 10°/5 m (%)"]


def _cells_short(s: dict) -> list[str]:
    return [_pm(s, "rot_deg", 2), _pm(s, "rre_euler_deg", 2), _pm(s, "trans_m", 3), _taus(s, "ir"),
            _f(s["success_10deg_5m_pct"], 1)]


def _group(rows: list[dict]) -> dict[tuple[str, str], list[dict]]:
    cells: dict[tuple[str, str], list[dict]] = {}
    for r in rows:  # insertion order = method order, then condition order: deterministic
        cells.setdefault((r["method"], r["condition"]), []).append(r)
    return cells


def make_tables(rows: list[dict], methods: list[str], conditions: list[str], ablation: list[str],
                title: str) -> dict[str, Table]:
    """table1 (methods at the first condition), table2 (methods x noise/occlusion, when several
    conditions), table3 (the named network weights, when several)."""
    cells = _group(rows)
    tables: dict[str, Table] = {}
    c0 = conditions[0]
    names = [m for m in methods if (m, c0) in cells]
    stats = {k: aggregate(v) for k, v in cells.items()}
    recs = [{"method": m, "condition": c0, **stats[(m, c0)]} for m in names]
    tables["table1"] = Table("table1", f"Table 1: {title}, {c0}", FULL_COLUMNS,
                             [_cells_full(m, stats[(m, c0)]) for m in names], recs)
    if len(conditions) > 1:
        keys = [(m, c) for m in methods for c in conditions if (m, c) in cells]
        tables["table2"] = Table("table2", f"Table 2: robustness to point noise and image occlusion, {title}",
                                 ["Method", "Noise setting", "n"] + SHORT_COLUMNS,
                                 [[m, c, str(stats[(m, c)]["n"])] + _cells_short(stats[(m, c)]) for m, c in keys],
                                 [{"method": m, "condition": c, **stats[(m, c)]} for m, c in keys])
    abl = [m for m in ablation if (m, c0) in cells]
    if len(abl) > 1:
        tables["table3"] = Table("table3", f"Table 3: ablation (one network per weights file), {title}, {c0}",
                                 ["Weights", "n"] + SHORT_COLUMNS,
                                 [[m, str(stats[(m, c0)]["n"])] + _cells_short(stats[(m, c0)]) for m in abl],
                                 [{"method": m, "condition": c0, **stats[(m, c0)]} for m in abl])
    return tables


SAMPLE_COLUMNS = ["method", "condition", "key", "group", "kind", "pnp_ok", "n_matches", "num_inliers",
                  "pnp_rmse_px", "rmse_px"] + [f"ir_{t}" for t in TAUS_PX] + [
                  "rot_deg", "rre_euler_deg", "trans_m", "init_rot_deg", "init_trans_m", "T_cam_lidar", "message"]


def samples_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SAMPLE_COLUMNS, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: _csv_value(r.get(k, "")) for k in SAMPLE_COLUMNS})
    return buf.getvalue()


def write_tables(tables: dict[str, Table], rows: list[dict], out_dir: str | Path, header: str = "") -> None:
    """tables.md (all tables), <name>.csv per table, samples.csv (one row per method, condition, sample)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = (header + "\n" if header else "") + "\n".join(t.to_markdown() for t in tables.values())
    (out / "tables.md").write_text(md)
    for t in tables.values():
        (out / f"{t.name}.csv").write_text(t.to_csv())
    (out / "samples.csv").write_text(samples_csv(rows))


def print_tables(tables: dict[str, Table]) -> None:
    """Print with rich on a terminal; Markdown otherwise (pipes, logs: wide tables stay readable)."""
    import sys

    if not sys.stdout.isatty():
        print("\n".join(t.to_markdown() for t in tables.values()))
        return
    try:
        from rich.console import Console
        from rich.table import Table as RichTable
    except ImportError:  # pragma: no cover - rich is a dependency
        print("\n".join(t.to_markdown() for t in tables.values()))
        return
    console = Console()
    for t in tables.values():
        rt = RichTable(title=t.title, show_lines=False)
        for c in t.columns:
            rt.add_column(c, overflow="fold")
        for row in t.cells:
            rt.add_row(*row)
        console.print(rt)
