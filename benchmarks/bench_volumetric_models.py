"""Throughput and memory of the volumetric networks (prints figures; asserts nothing).

For each model: training samples/s (forward, loss, backward, Adam step), inference ms/sample,
peak resident memory of a fresh process doing each, forward GFLOP/sample of the convolution /
linear layers (counted from the layer shapes), and the training FLOP rate as a share of this
machine's conv3d fp32 peak (--peak-gflops, ~220 measured with torch here; the script also times
one large conv3d now, since other jobs on the machine change what is reachable). Times are the
median over --iters steps; "best" is the fastest step, the least disturbed by other jobs.

    .venv/bin/python benchmarks/bench_volumetric_models.py                 # default CPU sizes
    .venv/bin/python benchmarks/bench_volumetric_models.py --grid 64 --models m3d_s --threads 2

Inputs are random arrays of the dataset's shapes: speed does not depend on their content.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import time

import numpy as np
import torch
from torch import nn


def forward_flops(model: nn.Module, x: torch.Tensor) -> float:
    """Multiply-adds x 2 of every Conv/ConvTranspose/Linear layer in one forward pass of batch x, per sample."""
    total = 0.0

    def hook(mod, inp, out):
        nonlocal total
        if isinstance(mod, (nn.Conv3d, nn.Conv2d)):
            k = int(np.prod(mod.kernel_size))
            total += 2.0 * mod.in_channels // mod.groups * k * out.numel()
        elif isinstance(mod, (nn.ConvTranspose3d, nn.ConvTranspose2d)):
            k = int(np.prod(mod.kernel_size))
            total += 2.0 * mod.out_channels * k * inp[0].numel()
        elif isinstance(mod, nn.Linear):
            total += 2.0 * mod.in_features * out.numel()

    handles = [m.register_forward_hook(hook) for m in model.modules()]
    with torch.no_grad():
        model(x)
    for h in handles:
        h.remove()
    return total / x.shape[0]


def _inputs(model: nn.Module, batch: int, grid: int, channels: int, size: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    if model.input_kind == "partial":
        return (torch.randint(0, 3, (batch, grid, grid, grid), generator=g).float() / 2)
    return torch.rand(batch, channels, size, size, generator=g)


def _worker(job: dict, queue: mp.Queue) -> None:
    """One measurement in a fresh process, so its peak memory is its own."""
    from reconbench.families.volumetric.losses import wbce, chamfer
    from reconbench.families.base import build_model, count_parameters as count_params
    from reconbench.families.volumetric.registry import Dims, ModelRunConfig

    torch.set_num_threads(job["threads"])
    torch.manual_seed(0)
    dims = Dims(grid=job["grid"], image_channels=job["channels"], image_size=job["size"], n_points=job["points"])
    from reconbench.families.volumetric.registry import MODELS

    loss = MODELS[job["model"]].losses[0]          # any valid loss: the benchmark times the network
    model = build_model(ModelRunConfig(model=job["model"], loss=loss, options=job.get("options", {})), dims)
    base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    bs = job["batch"]
    x = _inputs(model, bs, job["grid"], job["channels"], job["size"])
    out = {"model": job["model"], "phase": job["phase"], "params": count_params(model), "batch": bs}
    if job["phase"] == "train":
        model.train()
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        target = (torch.rand(bs, job["grid"], job["grid"], job["grid"]) > 0.99).float()
        pts = torch.rand(bs, job["points"], 3)
        times = []
        for i in range(job["warmup"] + job["iters"]):
            t = time.perf_counter()
            y = model(x)
            loss = wbce(y, target, 5.0) if model.output_kind == "voxel" else chamfer(y, pts)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if i >= job["warmup"]:
                times.append(time.perf_counter() - t)
        out["samples_per_s"] = bs / float(np.median(times))
        out["samples_per_s_best"] = bs / float(np.min(times))  # least disturbed by other jobs
    else:
        model.eval()
        times = []
        with torch.no_grad():
            for i in range(job["warmup"] + job["iters"]):
                t = time.perf_counter()
                y = torch.sigmoid(model(x)) if model.output_kind == "voxel" else model(x)
                if i >= job["warmup"]:
                    times.append(time.perf_counter() - t)
        out["ms_per_sample"] = 1000 * float(np.median(times)) / bs
        out["ms_per_sample_best"] = 1000 * float(np.min(times)) / bs
        out["gflop_fwd_per_sample"] = forward_flops(model, x) / 1e9
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["peak_rss_above_model_mb"] = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base_rss) / 1024
    queue.put(out)


def run_job(job: dict) -> dict:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_worker, args=(job, q))
    p.start()
    res = q.get()
    p.join()
    return res


def conv3d_gflops_now(threads: int) -> float:
    """fp32 GFLOP/s of one large conv3d forward (64 -> 64 channels, 3^3 kernel, 4 x 32^3) right now."""
    torch.set_num_threads(threads)
    conv = nn.Conv3d(64, 64, 3, padding=1)
    x = torch.rand(4, 64, 32, 32, 32)
    flops = 2.0 * 64 * 27 * 64 * 4 * 32 ** 3
    with torch.no_grad():
        conv(x)
        times = []
        for _ in range(3):
            t = time.perf_counter()
            conv(x)
            times.append(time.perf_counter() - t)
    return flops / min(times) / 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default="m3d_s,m3d_ns,m3d_d,m2d_voxel,m2d_points")
    ap.add_argument("--grid", type=int, default=32)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--channels", type=int, default=3)
    ap.add_argument("--points", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--peak-gflops", type=float, default=220.0)
    ap.add_argument("--options", default="{}", help='JSON model options for every model, e.g. {"widths":[16,32,64]}')
    ap.add_argument("--json", help="also write the rows to this file")
    args = ap.parse_args()

    now = conv3d_gflops_now(args.threads)
    print(f"conv3d fp32 forward now: {now:.1f} GFLOP/s with {args.threads} threads "
          f"(reference peak {args.peak_gflops:.0f})")
    rows = []
    for name in args.models.split(","):
        common = dict(model=name, grid=args.grid, channels=args.channels, size=args.image_size, points=args.points,
                      batch=args.batch, threads=args.threads, iters=args.iters, warmup=args.warmup,
                      options=json.loads(args.options))
        inf = run_job({**common, "phase": "infer"})
        tr = run_job({**common, "phase": "train"})
        train_gflops = 3 * inf["gflop_fwd_per_sample"] * tr["samples_per_s"]  # backward ~ 2 forwards
        row = {"model": name, "params": inf["params"], "gflop_fwd_per_sample": inf["gflop_fwd_per_sample"],
               "train_samples_per_s": tr["samples_per_s"], "train_samples_per_s_best": tr["samples_per_s_best"],
               "train_gflop_per_s": train_gflops,
               "share_of_peak": train_gflops / args.peak_gflops, "share_of_conv3d_now": train_gflops / now,
               "infer_ms_per_sample": inf["ms_per_sample"], "infer_ms_per_sample_best": inf["ms_per_sample_best"],
               "train_peak_rss_mb": tr["peak_rss_mb"],
               "infer_peak_rss_mb": inf["peak_rss_mb"]}
        rows.append(row)
        print(f"{name:11s} params {row['params']/1e6:7.2f}M  fwd {row['gflop_fwd_per_sample']:6.2f} GFLOP/sample  "
              f"train {row['train_samples_per_s']:6.2f} samples/s ({train_gflops:5.1f} GFLOP/s, "
              f"{100*row['share_of_peak']:4.1f}% of {args.peak_gflops:.0f}, "
              f"{100*row['share_of_conv3d_now']:4.1f}% of now; best step {row['train_samples_per_s_best']:6.2f})  "
              f"infer {row['infer_ms_per_sample']:7.1f} ms/sample (best {row['infer_ms_per_sample_best']:6.1f})  "
              f"peak RSS train {row['train_peak_rss_mb']:6.0f} MB "
              f"infer {row['infer_peak_rss_mb']:6.0f} MB", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "conv3d_gflops_now": now, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
