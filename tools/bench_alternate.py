"""Time `calib run` from launch to exit under several checkouts, taken in turn, so they share the machine's mood.

    git worktree add /tmp/base <commit>
    .venv/bin/python tools/bench_alternate.py --trees /tmp/base . --logs sample_logs/synthetic_drive.mcap --repeat 3
    .venv/bin/python tools/bench_alternate.py --trees /tmp/base . --logs LOG --init "0.27 0.06 -0.08 -90 0 -90"

The machine's speed drifts by ~20 % within an hour (docs/results.md, session 9): timings taken an hour apart do
not compare, runs taken in turn do. Each run is `python -m calib.cli run LOG --out TMP [--max-frames N]` with
this interpreter, started in the tree's folder (so that tree's `calib` is imported), timed launch to exit, with
its main process's max RSS (`os.wait4`; the forked workers are not counted). One run of
each tree first compiles numba's cache for that tree and is not counted (--warm 0 to count it). Prints a table:
log, tree, each run's seconds, seconds per frame (frames as calibration.yaml counts them), max RSS.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml


def one_run(tree: Path, log: Path, max_frames: int | None, extra: list[str]) -> tuple[float, int, float]:
    """(seconds, frames, max RSS MB of the run's main process)."""
    with tempfile.TemporaryDirectory() as out, tempfile.TemporaryFile() as console:
        cmd = [sys.executable, "-m", "calib.cli", "run", str(log.resolve()), "--out", out]
        cmd += (["--max-frames", str(max_frames)] if max_frames else []) + extra
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=tree, stdout=console, stderr=console)
        _, status, usage = os.wait4(proc.pid, 0)  # this run's own rusage (its peak RSS), not every child's
        dt = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode not in (0, 2):
            console.seek(0)
            tail = console.read().decode(errors="replace").strip()[-300:]
            raise SystemExit(f"{tree}: calib run {log.name} exited {proc.returncode}: {tail}")
        frames = yaml.safe_load((Path(out) / "calibration.yaml").read_text())["quality"]["frames_total"]
    return dt, int(frames), usage.ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trees", nargs="+", type=Path, required=True, help="checkouts to compare (folders)")
    ap.add_argument("--logs", nargs="+", type=Path, required=True)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--warm", type=int, default=1, help="uncounted runs per tree first (numba's cache)")
    ap.add_argument("--init", default=None, help="calib run's --init, for every run (a prior)")
    ap.add_argument("--run-args", default="", help="more of calib run's flags, for every run (e.g. '--readout-ms 30')")
    args = ap.parse_args()
    extra = (["--init", args.init] if args.init else []) + shlex.split(args.run_args)
    for tree in args.trees:
        for _ in range(args.warm):
            one_run(tree, args.logs[0], args.max_frames, extra)
    print("| log | tree | runs (s, launch to exit) | s per frame | main process max RSS (MB) |")
    print("|---|---|---|---|---|")
    for log in args.logs:
        got: dict[Path, list[tuple[float, int, float]]] = {t: [] for t in args.trees}
        for _ in range(args.repeat):
            for tree in args.trees:  # in turn: each repeat sees every tree once
                got[tree].append(one_run(tree, log, args.max_frames, extra))
        for tree, runs in got.items():
            per = [dt / max(n, 1) for dt, n, _ in runs]
            print(f"| {log.name} | {tree} | {' / '.join(f'{dt:.1f}' for dt, _, _ in runs)} | "
                  f"{min(per):.2f}-{max(per):.2f} | {max(m for _, _, m in runs):.0f} |", flush=True)


if __name__ == "__main__":
    main()
