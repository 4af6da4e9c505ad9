"""What R-MVSNet's variational refinement (modules.variational_refine) does to a winner-take-all depth map.

Toy scenes with exact depth (tests/test_mvs_models.toy_samples: textured spheres on a textured ground,
3 views at the default profile's 96 x 128): the ground truth snapped to the nearest of D planes
uniform over the sample's range (the quantisation a plain WTA leaves; background at depth_max) is
refined, and the mean absolute error over pixels with ground truth is printed before and after,
with the energy, for several iteration counts and smoothness weights. No network is involved, so
this isolates the refinement from training.

    .venv/bin/python benchmarks/bench_mvs_variational.py
    .venv/bin/python benchmarks/bench_mvs_variational.py --iters 5,10,20 --smooth 1000 --lr 0.001 --num-depth 48
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(REPO / "tests"))
    from test_mvs_models import tensors, toy_samples

    from reconbench.families.mvs import modules as M

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--height", type=int, default=96)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--num-depth", type=int, default=48)
    ap.add_argument("--iters", default="5,10,20,50")
    ap.add_argument("--smooth", default="300,1000")
    ap.add_argument("--sigma", type=float, default=1.0)
    ap.add_argument("--lr", default="0.001,0.002", help="Adam step sizes, in units of the depth range")
    ap.add_argument("--seed", type=int, default=2)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    H, W = a.height, a.width
    s = toy_samples(a.samples, V=3, H=H, W=W, seed=a.seed)
    images, K, E, dmin, dmax = tensors(s)
    gt = torch.as_tensor(s["depth_gt"])
    planes = M.plane_hypotheses(dmin, dmax, a.num_depth, H, W)                      # (B,D,H,W)
    filled = torch.where(torch.isfinite(gt), gt, dmax[:, None, None])
    wta = torch.gather(planes, 1, (filled[:, None] - planes).abs().argmin(1, keepdim=True))[:, 0]
    ok = torch.isfinite(gt)
    mae = lambda d: float((d - gt)[ok].abs().mean()) * 1000
    print(f"{a.samples} toy samples {H}x{W}, D = {a.num_depth}, sigma {a.sigma}: WTA MAE {mae(wta):.2f} mm\n")
    print("| lr | iterations | smoothness | energy before -> after | MAE (mm) | CPU s / sample |")
    print("|---|---|---|---|---|---|")
    for lr in (float(x) for x in a.lr.split(",")):
        for sw in (float(x) for x in a.smooth.split(",")):
            for it in (int(x) for x in a.iters.split(",")):
                c0 = time.process_time()
                d, en = M.variational_refine(wta, images, K, E, dmin, dmax, iters=it, lr=lr, smooth_weight=sw,
                                             sigma_color=a.sigma)
                dt = (time.process_time() - c0) / a.samples
                print(f"| {lr:g} | {it} | {sw:g} | {en[0]:.3f} -> {en[-1]:.3f} | {mae(wta):.2f} -> {mae(d):.2f} | "
                      f"{dt:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
