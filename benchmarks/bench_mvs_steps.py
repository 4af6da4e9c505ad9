"""Test overall error of a learned MVS model against training steps, and where it crosses the plane sweep.

Trains one learned run of the profile's `mvs.models` through the shared loop for --steps steps and
fuses + scores the synthetic test scenes every --every steps (reconbench.families.mvs.curve). Needs
the dataset@mvs outputs of that profile (`make repro` or `dvc repro dataset@mvs`). Writes
benchmarks/results/mvs_steps/<run>.json, which the report's MVS section plots; checkpoints go to
data/bench/mvs_steps/ (a rerun resumes). Runs of different models can go in parallel processes:

    .venv/bin/python benchmarks/bench_mvs_steps.py --run mvsnet --steps 3000 --every 250 &
    .venv/bin/python benchmarks/bench_mvs_steps.py --run casmvsnet --steps 2000 --every 200
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from reconbench.atomic import write_json
from reconbench.config import section
from reconbench.families.mvs.config import MVSConfig
from reconbench.families.mvs.curve import measure

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", required=True, help="a learned run of mvs.models (mvsnet, rmvsnet, casmvsnet)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--every", type=int, default=200, help="score the test scenes every this many steps")
    ap.add_argument("--lr-schedule", default="constant", choices=["constant", "cosine"])
    ap.add_argument("--lr", type=float, default=None, help="learning rate (default: the run's own)")
    ap.add_argument("--batch-size", type=int, default=None, help="batch size (default: the run's own)")
    ap.add_argument("--options", default="{}", help='JSON: run options replaced, e.g. \'{"label": "nearest"}\' '
                                                    "(an ablation; pair it with --tag)")
    ap.add_argument("--tag", default="", help="written as <run>_<tag>.json (a schedule study: leave the "
                                              "report's <run>.json curves alone)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--profile", default=None, help="params profile (default: params.yaml's `profile`)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "mvs_steps")
    ap.add_argument("--work", type=Path, default=ROOT / "data" / "bench" / "mvs_steps")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = section(MVSConfig, "mvs", ROOT / "params.yaml", a.profile)
    dataset, scenes = ROOT / "data" / "datasets" / "mvs", ROOT / "data" / "scenes"
    if not (dataset / "splits.json").is_file():
        print(f"{dataset}: no MVS dataset; run `dvc repro dataset@mvs` first", file=sys.stderr)
        return 2
    name = f"{a.run}_{a.tag}" if a.tag else a.run
    work = a.work / name if a.tag else a.work
    rec = measure(cfg, a.run, dataset, scenes, work, a.steps, a.every, a.lr_schedule, a.threads,
                  lr=a.lr, batch_size=a.batch_size, options=json.loads(a.options))
    rec["profile"] = a.profile or "params.yaml default"
    write_json(a.out / f"{name}.json", rec)
    base = rec["baseline"]["overall"] * 1000
    print(f"{a.run}: plane sweep overall {base:.2f} mm; crossing at step {rec['crossing_step']}")
    for p in rec["points"]:
        print(f"  step {p['step']:5d}  {p['train_seconds']:7.0f} s  overall {p['overall'] * 1000:.2f} mm  "
              f"fscore {p['fscore']:.3f}  depth MAE {p['mae'] * 1000:.1f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
