"""CPU cost of one training step and of one prediction for MVS runs of a params profile, and what a
run's budget costs: the figure that decides whether a configuration fits the family's time share.

Each run is built from params.yaml (`mvs.models.<run>`, the chosen profile), with extra option
overrides per label (`--variant label=run:{json options}`), and trained for a few steps on toy
samples of the profile's size (tests/test_mvs_models.toy_samples: V = n_src + 1, batch = the run's
batch size), one thread. Reports the median wall and process-CPU seconds per step (CPU seconds are
the figure to compare on a busy machine), seconds per predicted sample (eval mode: R-MVSNet's
variational refinement included), and steps x CPU s/step for the run's configured steps.

    .venv/bin/python benchmarks/bench_mvs_step_cost.py --runs rmvsnet,rmvsnet_paper,casmvsnet \\
        --variant 'casmvsnet_paper=casmvsnet:{"num_depth": 192, "hypotheses": [48, 32, 8], "interval_ratios": [4, 2, 1], "loss_resolution": "stage"}'
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(REPO / "tests"))
    from test_mvs_models import tensors, toy_samples

    from reconbench.config import from_dict, load_raw, resolve
    from reconbench.families.mvs import losses as L
    from reconbench.families.mvs.config import MVSConfig
    from reconbench.families.mvs.registry import ModelRunConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--profile", default="default")
    ap.add_argument("--runs", default="rmvsnet,rmvsnet_paper")
    ap.add_argument("--variant", action="append", default=[], help="label=run:{json option overrides}")
    ap.add_argument("--steps", type=int, default=4, help="timed steps per run (after one warm-up step)")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    raw = resolve(load_raw(REPO / "params.yaml"), a.profile)
    cfg = from_dict(MVSConfig, raw["mvs"], "mvs")
    jobs = {r: cfg.models[r] for r in a.runs.split(",") if r}
    for v in a.variant:
        label, rest = v.split("=", 1)
        base, opts = rest.split(":", 1)
        run = cfg.models[base]
        jobs[label] = dataclasses.replace(run, options={**dataclasses.asdict(run.options), **json.loads(opts)})
    H, W, V = cfg.data.height, cfg.data.width, cfg.data.n_src + 1
    rows = []
    for label, run in jobs.items():
        if not isinstance(run, ModelRunConfig) or not run.learned:
            continue
        s = toy_samples(run.train.batch_size, V=V, H=H, W=W, seed=1)
        batch = {k: torch.as_tensor(s[k]) for k in ("depth_gt", "depth_min", "depth_max")}
        torch.manual_seed(0)
        model = run.spec.create(run.options)
        opt = torch.optim.Adam(model.parameters(), 1e-3)
        loss_fn = L.loss_for(run.model, run.options)
        wall, cpu = [], []
        for i in range(a.steps + 1):
            t0, c0 = time.perf_counter(), time.process_time()
            out = model(*tensors(s))
            loss, _ = loss_fn(out, batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if i:
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
        model.eval()
        one = [x[:1] for x in tensors(s)]
        c0 = time.process_time()
        with torch.no_grad():
            model(*one)
        pred_cpu = time.process_time() - c0
        step_cpu = statistics.median(cpu)
        rows.append((label, run.train.steps, statistics.median(wall), step_cpu, pred_cpu, run.train.steps * step_cpu))
        print(f"{label} done", file=sys.stderr, flush=True)
    print(f"\nprofile {a.profile}: {H}x{W}, V={V}, one thread, median of {a.steps} steps\n")
    print("| run | steps | wall s / step | CPU s / step | CPU s / predicted sample | steps x CPU s / step (min) |")
    print("|---|---|---|---|---|---|")
    for label, steps, w, c, p, total in rows:
        print(f"| {label} | {steps} | {w:.2f} | {c:.2f} | {p:.2f} | {total / 60:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
