"""Run every evaluation behind docs/results.md and paste the tables into it.

    .venv/bin/python tools/eval_tables.py --real /work/shared/data/real/frames.json --synthetic 200 \
        --methods network,sift --weights W --out runs/eval --write-docs

Each run writes its folder (tables.md, table*.csv, samples.csv, inits.json, run.json, timing.json) under
--out; with --write-docs the tables replace the generated block of docs/results.md, each under the command
that reproduces it. Saved inits are reused when present (--out/<run>/inits.json), so a rerun with new
weights scores the same test set. Ablation weights: --weights "full=a.pt,no-SL=b.pt,..." adds Table 3.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BEGIN, END = "<!-- BEGIN GENERATED: tools/eval_tables.py -->", "<!-- END GENERATED -->"
PROTOCOLS = ("calib-prior", "calib-global", "i2p")
NOISE, OCCLUSION = "0,0.1,0.2", "0,16,32"


def runs(args) -> list[dict]:
    """(name, data, protocol, noise, occlusion) of every table in docs/results.md."""
    out = []
    for label, data in (("real", f"frames:{args.real}" if args.real else None),
                        ("synthetic", f"synthetic:{args.synthetic}" if args.synthetic else None)):
        if data is None:
            continue
        for p in PROTOCOLS:
            out.append(dict(name=f"{label}-{p}", data=data, protocol=p, noise="0", occlusion="0"))
        out.append(dict(name=f"{label}-calib-prior-robustness", data=data, protocol="calib-prior",
                        noise=NOISE, occlusion=OCCLUSION))
    return out


def command(r: dict, args) -> str:
    parts = [f"calib eval --data {r['data']} --protocol {r['protocol']}"]
    if r["noise"] != "0" or r["occlusion"] != "0":
        parts.append(f"--noise {r['noise']} --occlusion {r['occlusion']}")
    parts.append(f"--methods {args.methods}")
    if args.weights:
        parts.append(f"--weights {args.weights}")
    if args.max_samples:
        parts.append(f"--max-samples {args.max_samples}")
    parts.append(f"--seed {args.seed} --out {args.out}/{r['name']}")
    return " ".join(parts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", help="frames.json of the real frames (data/real/frames.json)")
    ap.add_argument("--synthetic", type=int, default=0, help="number of held-out simulator samples")
    ap.add_argument("--methods", default="network,sift")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--max-samples", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/eval")
    ap.add_argument("--only", default=None, help="comma-separated run names to (re)run")
    ap.add_argument("--write-docs", action="store_true", help="replace the generated block of docs/results.md")
    args = ap.parse_args()

    import cv2

    cv2.setNumThreads(1)  # reproducible to the digit, and fair to a shared machine
    from calib.evaluate.harness import eval_main

    blocks = []
    for r in runs(args):
        d = Path(args.out) / r["name"]
        if args.only is None or r["name"] in args.only.split(","):
            inits = d / "inits.json"
            t0 = time.time()
            eval_main(r["data"], r["protocol"], weights=args.weights, noise=r["noise"], occlusion=r["occlusion"],
                      out_dir=d, max_samples=args.max_samples, methods=args.methods.split(","), seed=args.seed,
                      inits=inits if inits.exists() else None, quiet=True)
            print(f"{r['name']}: {time.time() - t0:.0f} s", flush=True)
        if (d / "tables.md").exists():
            md = (d / "tables.md").read_text().split("\n", 1)[1]  # drop the per-run "# calib eval" title
            timing = json.loads((d / "timing.json").read_text())
            secs = ", ".join(f"{k} {v['per_sample']:.2f} s/sample" for k, v in timing.items())
            blocks.append(f"## {r['name']}\n\n```\n{command(r, args)}\n```\n{md}\n_time: {secs}_\n")
    if args.write_docs:
        doc = ROOT / "docs" / "results.md"
        text = doc.read_text()
        head, _, rest = text.partition(BEGIN)
        _, _, tail = rest.partition(END)
        machine = f"{platform.machine()}, {platform.system()}, Python {platform.python_version()}"
        gen = (f"{BEGIN}\n\n_Generated {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {machine} by "
               f"`tools/eval_tables.py {' '.join(sys.argv[1:])}`._\n\n" + "\n".join(blocks) + f"\n{END}")
        doc.write_text(head + gen + tail)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
