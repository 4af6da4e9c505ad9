"""DTU's thinning (prediction only, greedy by radius) against grid thinning of both clouds, on a sphere.

A unit-radius ground-truth sphere of `--gt` uniform points and a prediction of `--pred` points on a
sphere of radius 1 + noise (Gaussian, `--noise` std) that covers only the upper `--cover` share of
heights (so completeness has something to find). Prints acc / comp / overall for both procedures at
several spacings (in units of the GT's mean point spacing) and the seconds each took; the relative
change is DTU's against the grid's.

    .venv/bin/python benchmarks/bench_point_thinning.py                  # 60k GT points, as in issue 12
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from reconbench.metrics import points as pm


def sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points uniform on the unit sphere."""
    p = rng.normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gt", type=int, default=60000)
    ap.add_argument("--pred", type=int, default=120000)
    ap.add_argument("--noise", type=float, default=0.005)
    ap.add_argument("--cover", type=float, default=0.8, help="share of the sphere's height range predicted")
    ap.add_argument("--spacings", default="0.5,1,2", help="in GT mean point spacings")
    ap.add_argument("--cut", type=float, default=0.2, help="outlier cut (sphere radius 1)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    gt = sphere(a.gt, rng)
    pred = sphere(a.pred, rng)
    pred = pred[pred[:, 2] > 1 - 2 * a.cover]
    pred *= (1 + a.noise * rng.normal(size=len(pred)))[:, None]
    spacing0 = np.sqrt(4 * np.pi / a.gt)                       # mean GT point spacing on the unit sphere
    print(f"GT {a.gt} points, prediction {len(pred)} points (noise {a.noise}, upper {a.cover:.0%}), "
          f"cut {a.cut}, GT spacing {spacing0:.4f}\n")
    print("| spacing (GT spacings) | procedure | acc | comp | overall | seconds |")
    print("|---|---|---|---|---|---|")
    for k in (float(x) for x in a.spacings.split(",")):
        res = {}
        for mode in ("radius", "grid"):
            t = time.perf_counter()
            res[mode] = pm.accuracy_completeness(pred, gt, spacing=k * spacing0, outlier_cut=a.cut, thinning=mode)
            dt = time.perf_counter() - t
            acc, comp, overall = res[mode]
            name = "DTU (radius, prediction only)" if mode == "radius" else "grid (both clouds)"
            print(f"| {k:g} | {name} | {acc:.5f} | {comp:.5f} | {overall:.5f} | {dt:.2f} |")
        rel = [(r / g - 1) * 100 for r, g in zip(res["radius"], res["grid"])]
        print(f"| {k:g} | DTU vs grid | {rel[0]:+.1f}% | {rel[1]:+.1f}% | {rel[2]:+.1f}% | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
