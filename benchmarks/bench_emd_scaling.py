"""The volumetric EMD loss (geomloss Sinkhorn) at several epsilon-scaling ratios: seconds per forward +
backward pass on a batch shaped like the default M2D point run's (8 x 1000 points), and the loss value
against the exact transport cost (POT's network simplex, cost |x - y|^2 / 2) on the batch's first sample.

    PYTHONPATH=lib .venv/bin/python benchmarks/bench_emd_scaling.py [--runs 3]

Prints one line per scaling; the numbers behind `families/volumetric/losses.emd`'s default (0.5).
"""

import argparse
import time

import numpy as np
import ot
import torch

from reconbench.families.volumetric.losses import emd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="timed passes per scaling (best is printed)")
    ap.add_argument("--points", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=8)
    args = ap.parse_args()
    g = torch.Generator().manual_seed(0)
    x = torch.rand(args.batch, args.points, 3, generator=g) * 0.5
    y = torch.rand(args.batch, args.points, 3, generator=g) * 0.5 + 0.05
    w = np.full(args.points, 1.0 / args.points)
    exact = ot.emd2(w, w, ot.dist(x[0].double().numpy(), y[0].double().numpy()) / 2)
    print(f"exact transport cost (sample 0): {exact:.6f}; torch threads {torch.get_num_threads()}")
    for scaling in (0.8, 0.5, 0.3):
        best, grad = float("inf"), None
        for _ in range(args.runs):
            xr = x.clone().requires_grad_(True)
            t0 = time.perf_counter()
            emd(xr, y, scaling=scaling).backward()
            best = min(best, time.perf_counter() - t0)
            grad = float(xr.grad.norm())
        value = float(emd(x[:1], y[:1], scaling=scaling))
        print(f"scaling {scaling}: {best:.2f} s forward + backward (best of {args.runs}), value {value:.6f} "
              f"({value / exact - 1:+.1%} vs exact), grad norm {grad:.5f}")


if __name__ == "__main__":
    main()
