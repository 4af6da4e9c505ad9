"""Throughput of the volumetric family at the default (CPU) size; prints figures, asserts nothing.

- dataset build: trees per second (generate + render + voxelise + carve, all views_per_tree views)
- M3D-S training: samples per second, achieved GFLOP/s (conv FLOPs counted with hooks, backward
  taken as 2x forward) and its share of this machine's conv3d peak (measured here, and the
  ~220 GFLOP/s fp32 reference measured with torch on this machine when idle)
- M3D-S inference: ms per sample
- peak resident memory of the process

    .venv/bin/python benchmarks/bench_volumetric_data.py [--trees 8] [--steps 10] [--threads 2]

Timings are noisy when other jobs share the cores; run it on an idle machine for numbers to quote.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import time

import numpy as np
import torch

REFERENCE_PEAK_GFLOPS = 220.0


def conv_flops(model: torch.nn.Module, x: torch.Tensor) -> float:
    """Forward multiply-add FLOPs (x2) of every Conv3d / ConvTranspose3d for input `x`."""
    total = [0.0]

    def hook(mod, inp, out):
        k = float(np.prod(mod.kernel_size))
        if isinstance(mod, torch.nn.ConvTranspose3d):
            total[0] += 2 * inp[0].numel() * mod.out_channels / mod.groups * k
        else:
            total[0] += 2 * out.numel() * mod.in_channels / mod.groups * k

    hs = [m.register_forward_hook(hook) for m in model.modules()
          if isinstance(m, (torch.nn.Conv3d, torch.nn.ConvTranspose3d))]
    with torch.no_grad():
        model(x)
    for h in hs:
        h.remove()
    return total[0]


def conv3d_peak(threads: int) -> float:
    """GFLOP/s of one large fp32 3x3x3 conv3d forward (64 -> 64 channels, 32^3, batch 4)."""
    torch.set_num_threads(threads)
    conv = torch.nn.Conv3d(64, 64, 3, padding=1)
    x = torch.randn(4, 64, 32, 32, 32)
    with torch.no_grad():
        conv(x)
        t0 = time.perf_counter()
        n = 3
        for _ in range(n):
            conv(x)
        dt = (time.perf_counter() - t0) / n
    flops = 2 * 4 * 64 * 32 ** 3 * 64 * 27
    return flops / dt / 1e9


def bench_dataset(cfg, n_trees: int) -> dict:
    from reconbench.families.volumetric import dataset as D
    from reconbench.synthetic import trees as T

    plan = T.tree_plan(n_trees, cfg.trees.species, tuple(cfg.trees.flushes), 0)
    cams = T.ring_cameras(cfg.render.n_views, cfg.render.view_step_deg, cfg.render.distance, cfg.render.fov_deg,
                          cfg.render.image_size)
    t0 = time.perf_counter()
    n_samples = 0
    for i, (species, flushes) in enumerate(plan):
        tree = T.make_tree(i, species, flushes, 0, cfg.trees.prune_height, cfg.trees.scale, cfg.trees.bark_sides,
                           cfg.trees.leaf_density, cfg.trees.max_segments)
        sampler = D.TreeSampler(tree, cams, cfg, 0, i)
        for v in D.view_indices(len(cams), cfg.data.views_per_tree, i):
            sampler.sample(v)
            n_samples += 1
    dt = time.perf_counter() - t0
    return {"trees_per_s": n_trees / dt, "samples_per_s": n_samples / dt}


def bench_m3d(cfg, steps: int, threads: int, widths: list[int] | None = None) -> dict:
    from reconbench.families.volumetric.losses import wbce
    from reconbench.families.base import build_model
    from reconbench.families.volumetric.registry import Dims

    torch.set_num_threads(threads)
    run = cfg.models["m3d_s_wbce"]
    if widths:
        run = dataclasses.replace(run, options=dataclasses.replace(run.options, widths=widths))
    G = cfg.data.grid
    model = build_model(run, Dims(grid=G, image_channels=cfg.data.image_channels, image_size=cfg.data.image_size,
                                  n_points=cfg.data.n_points))
    bs = run.train.batch_size
    rng = np.random.default_rng(0)
    x = torch.from_numpy(rng.choice([0.0, 0.5, 1.0], size=(bs, G, G, G), p=[0.8, 0.18, 0.02]).astype(np.float32))
    y = torch.from_numpy((rng.random((bs, G, G, G)) < 0.01).astype(np.float32))
    opt = torch.optim.Adam(model.parameters(), lr=run.train.lr)
    fwd_flops = conv_flops(model.eval(), x) / bs
    model.train()
    for i in range(steps + 2):           # two warm-up steps
        if i == 2:
            t0 = time.perf_counter()
        loss = wbce(model(x), y, 10.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    dt = time.perf_counter() - t0
    train_sps = steps * bs / dt
    model.eval()
    with torch.no_grad():
        model(x)
        t0 = time.perf_counter()
        for _ in range(steps):
            model(x)
        inf_ms = (time.perf_counter() - t0) / (steps * bs) * 1e3
    achieved = train_sps * 3 * fwd_flops / 1e9
    return {"train_samples_per_s": train_sps, "inference_ms_per_sample": inf_ms,
            "forward_gflop_per_sample": fwd_flops / 1e9, "train_gflops": achieved, "batch_size": bs}


def main() -> None:
    from reconbench.families.volumetric.config import VolumetricConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trees", type=int, default=8)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--widths", type=str, default="", help="override M3D-S widths, e.g. 8,16,32")
    args = ap.parse_args()
    cfg = VolumetricConfig()
    print(f"volumetric default profile: grid {cfg.data.grid}^3, {cfg.data.views_per_tree} views/tree, "
          f"depth {cfg.data.depth_size}px, threads {args.threads}")
    d = bench_dataset(cfg, args.trees)
    print(f"dataset build: {d['trees_per_s']:.2f} trees/s ({d['samples_per_s']:.1f} samples/s) over {args.trees} trees")
    peak = conv3d_peak(args.threads)
    widths = [int(w) for w in args.widths.split(",")] if args.widths else None
    m = bench_m3d(cfg, args.steps, args.threads, widths)
    print(f"M3D-S widths {widths or cfg.models['m3d_s_wbce'].options.widths}")
    print(f"M3D-S training: {m['train_samples_per_s']:.1f} samples/s (batch {m['batch_size']}), "
          f"{m['forward_gflop_per_sample']:.2f} GFLOP forward per sample, {m['train_gflops']:.1f} GFLOP/s achieved")
    print(f"  = {100 * m['train_gflops'] / peak:.1f}% of the conv3d peak measured now ({peak:.0f} GFLOP/s), "
          f"{100 * m['train_gflops'] / REFERENCE_PEAK_GFLOPS:.1f}% of the {REFERENCE_PEAK_GFLOPS:.0f} GFLOP/s reference")
    print(f"M3D-S inference: {m['inference_ms_per_sample']:.2f} ms/sample")
    print(f"peak memory (max RSS): {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
