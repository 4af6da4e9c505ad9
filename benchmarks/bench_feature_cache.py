"""Frozen ImageNet VGG16 on this CPU, and what the frozen-feature cache saves a family run.

Prints (and writes benchmarks/results/feature_cache.json):
- VGG16 feature extraction (all 13 convs, to relu5_3) in ms per image at 64x64 and 256x256;
- one training step of mono_depth's `pretrained_conv` and `pretrained_grid_lstm` runs (their default-profile
  options, 48x64, batch 8, SI-log loss, Adam) with the encoder run live in the step and with its maps read
  from the cache, the step speed-up, and the whole run's speed-up at its step budget once the one-off
  cost of filling the cache (every training frame and its mirror) is counted.

    python benchmarks/bench_feature_cache.py [--threads 1] [--steps 20] [--train-frames 560]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from reconbench import config, pretrained
from reconbench.families.base import jsonable
from reconbench.families.mono_depth.config import MonoDepthConfig
from reconbench.families.mono_depth.data import DepthArrays
from reconbench.families.mono_depth.losses import depth_loss
from reconbench.families.mono_depth.models import build_depth
from reconbench.families.mono_depth.registry import ENCODER_TAPS
from reconbench.families.mono_depth.train import cached_batch, depth_batch

OUT = Path(__file__).resolve().parent / "results" / "feature_cache.json"


def extraction_ms(size: int, batch: int, runs: int) -> float:
    net = pretrained.vgg16_features()
    x = torch.rand(batch, 3, size, size, generator=torch.Generator().manual_seed(0))
    times = []
    with torch.no_grad():
        for i in range(runs + 1):
            t = time.perf_counter()
            net(x, taps=("relu5_3",))
            if i:
                times.append((time.perf_counter() - t) / batch)
    return 1000 * statistics.median(times)


def step_ms(run_opts: dict, arrays: DepthArrays, feats: dict | None, steps: int, batch: int) -> float:
    torch.manual_seed(0)
    model = build_depth("pretrained", run_opts, arrays.rgb.shape[1], arrays.rgb.shape[2])
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    times = []
    for i in range(steps + 2):
        t = time.perf_counter()
        if feats is not None:
            x, depth = cached_batch(arrays, feats, rng, batch)
            pred = model.decode(*x)
        else:
            x, depth = depth_batch(arrays, rng, batch)
            pred = model(x)
        loss = depth_loss("si_log", pred, depth)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= 2:                      # two warm-up steps
            times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=20, help="timed training steps per variant")
    ap.add_argument("--train-frames", type=int, default=0,
                    help="training frames the cache holds (default: the default profile's train split size, "
                         "read from data/datasets/mono_depth when it exists, else 560)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    eff = config.resolve(config.load_raw(config.REPO_ROOT / "params.yaml"), "default")
    cfg = config.from_dict(MonoDepthConfig, eff["mono_depth"], "mono_depth")
    H, W = cfg.data.height, cfg.data.width
    n_train = a.train_frames
    if not n_train:
        p = config.REPO_ROOT / "data" / "datasets" / "mono_depth" / "train.npz"
        n_train = len(np.load(p)["depth"]) if p.is_file() else 560
    rng = np.random.default_rng(0)
    n = 64
    arrays = DepthArrays(rng.integers(0, 256, (n, H, W, 3), dtype=np.uint8),
                         rng.uniform(0.5, 5.0, (n, H, W)).astype(np.float32), np.array(["s"] * n), np.arange(n))
    t = time.perf_counter()
    feats = pretrained.extract_features(pretrained.vgg16_features(), arrays.rgb, ENCODER_TAPS)
    fill_ms_per_frame = 1000 * (time.perf_counter() - t) / n          # both the frame and its mirror
    result = {"threads": torch.get_num_threads(), "vgg16_ms_per_image": {}, "runs": {}, "train_frames": n_train,
              "cache_fill_ms_per_frame": fill_ms_per_frame}
    print(f"VGG16 to relu5_3, {result['threads']} thread(s):")
    for size, batch in ((64, 8), (256, 2)):
        ms = extraction_ms(size, batch, 3)
        result["vgg16_ms_per_image"][f"{size}x{size}"] = ms
        print(f"  {size}x{size}: {ms:8.1f} ms / image")
    print(f"cache fill at {W}x{H} (frame + mirror, to relu4_3): {fill_ms_per_frame:.1f} ms / frame; "
          f"{n_train} training frames: {fill_ms_per_frame * n_train / 1000:.1f} s once")
    for name in ("pretrained_conv", "pretrained_grid_lstm"):
        run = cfg.models[name]
        opts = jsonable(run.options)
        batch, steps = run.train.batch_size, run.train.steps
        live = step_ms(opts, arrays, None, a.steps, batch)
        cached = step_ms(opts, arrays, feats, a.steps, batch)
        fill_s = fill_ms_per_frame * n_train / 1000
        run_speedup = (steps * live / 1000) / (fill_s + steps * cached / 1000)
        result["runs"][name] = {"batch": batch, "steps": steps, "live_ms_per_step": live, "cached_ms_per_step": cached,
                                "step_speedup": live / cached, "run_speedup_with_fill": run_speedup}
        print(f"{name} ({W}x{H}, batch {batch}): live encoder {live:7.1f} ms / step, cached maps {cached:6.1f} "
              f"ms / step: x{live / cached:.1f} per step; a {steps}-step run x{run_speedup:.1f} with the fill counted")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {OUT.relative_to(config.REPO_ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
