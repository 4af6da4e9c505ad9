"""Refinement ablation of the trained MVS runs: each run's test scenes scored with and without its
refinement, on the same trained weights (no training).

- `rmvsnet` (learned residual refinement) and `rmvsnet_paper` (variational refinement at test time):
  exact ablations. The variant's refinement net learns from a detached input, so its backbone trains
  the same without it; the paper's refinement runs at test time only.
- `mvsnet`: approximate. Its refinement's loss reaches the backbone, which a run trained without it
  would not see; the row says so.

Scored as bench_mvs_steps scores (reconbench.families.mvs.curve.test_scorer: fused per scene against
the visible mesh points). Needs `dvc repro evaluate@mvs` (or train@mvs) first. Writes
benchmarks/results/mvs_schedule/refine_ablation.json and prints it.

    PYTHONPATH=lib .venv/bin/python benchmarks/mvs_refine_ablation.py
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import torch

from reconbench.atomic import write_json
from reconbench.config import section
from reconbench.families.base import load_model
from reconbench.families.mvs.config import MVSConfig
from reconbench.families.mvs.curve import test_scorer

ROOT = Path(__file__).resolve().parents[1]


def without_refinement(model: torch.nn.Module) -> torch.nn.Module:
    """The same weights with the refinement switched off (learned net dropped, variational steps 0)."""
    if getattr(model, "refiner", None) is not None:
        model.refiner = None
    elif getattr(model.opt, "refine", None) == "variational":
        model.opt = dataclasses.replace(model.opt, variational_iters=0)
    else:
        raise ValueError(f"{type(model).__name__} has no refinement to switch off")
    return model


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", default="mvsnet,rmvsnet,rmvsnet_paper")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--profile", default=None, help="params profile (default: params.yaml's `profile`)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "mvs_schedule")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    cfg = section(MVSConfig, "mvs", ROOT / "params.yaml", a.profile)
    data = ROOT / "data"
    missing = [r for r in a.runs.split(",") if not (data / "models" / "mvs" / r / "model.pt").is_file()]
    if missing:
        print(f"no trained model for {missing} under {data / 'models' / 'mvs'}; run `dvc repro train@mvs` first",
              file=sys.stderr)
        return 2
    score = test_scorer(cfg, data / "datasets" / "mvs", data / "scenes")
    rows = {}
    for run in a.runs.split(","):
        with_ref = score(load_model(data / "models" / "mvs" / run))
        without = score(without_refinement(load_model(data / "models" / "mvs" / run)))
        # exact for R-MVSNet (its refinement never reaches the backbone), approximate for MVSNet
        rows[run] = {"refine": cfg.models[run].options.refine, "exact": cfg.models[run].model == "rmvsnet",
                     "steps": cfg.models[run].train.steps, "with": with_ref, "without": without}
        print(f"{run}: overall {with_ref['overall'] * 1000:.2f} mm with its refinement, "
              f"{without['overall'] * 1000:.2f} mm without; depth MAE {with_ref['mae'] * 1000:.1f} vs "
              f"{without['mae'] * 1000:.1f} mm")
    write_json(a.out / "refine_ablation.json", {"profile": a.profile or "params.yaml default", "runs": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
