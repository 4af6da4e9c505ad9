"""Runtime and peak memory of one MVS model: seconds per depth map and the process's peak RSS.

The seed's Table 1 reports GPU memory and run time; on the CPU the memory column becomes the
process's resident-set high-water mark (`resource.getrusage(...).ru_maxrss`). A high-water mark
cannot be reset, so each model is measured in a fresh subprocess (`measure_in_subprocess`) and
peaks of different models never mix. `peak_mem_mb` is the whole process (Python + torch + model +
forward); `forward_mem_mb` is the part the forward pass added above the high-water mark reached
before it (model built, input made), which is what the model's design changes. The memory pass
fixes glibc's mmap threshold so that freed tensors leave the RSS (see measure_in_subprocess);
`cpu_sec_per_view` (process CPU time, one thread) is the figure to compare on a busy machine.

The input is a synthetic sample of the requested shape (random texture, a reference and sources
translated sideways so that they overlap), so the figures do not depend on any dataset. Weights are
freshly initialised: run time and memory do not depend on their values.

    python -m reconbench.families.mvs.bench --model mvsnet --options '{"num_depth": 192}' \
        --height 256 --width 320 --views 3 --runs 3            # prints one JSON line
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

import numpy as np
import torch

from reconbench.families.base import jsonable
from reconbench.procs import rss_peak_mb, run_json_child, timed_and_memory


def bench_inputs(H: int, W: int, V: int, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """One sample (B=1) of the MVS forward's inputs: images (1,V,3,H,W), intrinsics (1,V,3,3),
    extrinsics (1,V,4,4) (sources translated +-5 % of the mid depth along x), depth range [1, 2]."""
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(1, V, 3, H, W, generator=g)
    f = 0.8 * W
    K = torch.tensor([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1]]).expand(1, V, 3, 3).clone()
    E = torch.eye(4).expand(1, V, 4, 4).clone()
    for j in range(1, V):
        E[0, j, 0, 3] = 0.075 * ((j + 1) // 2) * (1 if j % 2 else -1)
    return images, K, E, torch.tensor([1.0]), torch.tensor([2.0])


def measure(model_name: str, options: dict | None, H: int, W: int, V: int, runs: int = 3, warmup: int = 1,
            threads: int = 1) -> dict[str, Any]:
    """Time `runs` forward passes (after `warmup`) of a freshly built model on one (H, W) sample with V
    views, in this process. Returns sec_per_view (median over runs), sec_all, peak_mem_mb,
    forward_mem_mb, threads and the shapes. Call it in a fresh process for meaningful memory."""
    from reconbench.families.base import count_parameters
    from reconbench.families.mvs.registry import MODELS

    if model_name not in MODELS:
        raise ValueError(f"unknown model {model_name!r}; registered: {sorted(MODELS)}")
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    if threads > 0:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    spec = MODELS[model_name]
    model = spec.build(spec.parse_options(options or {}, f"options of model {model_name!r}"), None)
    model.eval()
    inputs = bench_inputs(H, W, V)
    before = rss_peak_mb()
    times, cpu = [], []
    with torch.no_grad():
        for i in range(warmup + runs):
            t0, c0 = time.perf_counter(), time.process_time()
            out = model(*inputs)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            if i >= warmup:
                times.append(dt)
                cpu.append(dc)
            if not torch.isfinite(out["depth"]).all():
                raise RuntimeError(f"{model_name}: non-finite depth on the benchmark input")
            del out
    peak = rss_peak_mb()
    return {"model": model_name, "options": options or {}, "height": H, "width": W, "views": V,
            "runs": runs, "threads": torch.get_num_threads(),
            "sec_per_view": statistics.median(times), "sec_all": times, "cpu_sec_per_view": statistics.median(cpu),
            "peak_mem_mb": peak, "forward_mem_mb": peak - before,
            "parameters": count_parameters(model) if isinstance(model, torch.nn.Module) else 0}


def measure_in_subprocess(model_name: str, options: dict | None, H: int, W: int, V: int, runs: int = 3,
                          threads: int = 1, timeout: float = 1800.0) -> dict[str, Any]:
    """`measure` in fresh Python processes; same result dict.

    Two processes: one times `runs` passes with the normal allocator; a second makes one pass with
    glibc's mmap threshold fixed at 64 KiB (MALLOC_MMAP_THRESHOLD_), so every large tensor is
    returned to the OS when freed and the RSS high-water mark follows the live tensors instead of
    heap fragmentation; its peak_mem_mb and forward_mem_mb are reported.
    """
    return timed_and_memory(
        lambda n, env: _subprocess(model_name, options, H, W, V, n, threads, timeout, env), runs,
        ("peak_mem_mb", "forward_mem_mb"))


def _subprocess(model_name: str, options: dict | None, H: int, W: int, V: int, runs: int, threads: int,
                timeout: float, extra_env: dict[str, str]) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "reconbench.families.mvs.bench", "--model", model_name,
           "--options", json.dumps(options or {}), "--height", str(H), "--width", str(W), "--views", str(V),
           "--runs", str(runs), "--threads", str(threads)]
    return run_json_child(cmd, f"{model_name} at {H}x{W}, V={V}", threads, timeout, extra_env)


def measure_run(run, H: int, W: int, V: int, runs: int = 3, threads: int = 1) -> dict[str, Any]:
    """`measure_in_subprocess` for a ModelRunConfig (the evaluate stage's sec_per_view, peak_mem_mb)."""
    return measure_in_subprocess(run.model, jsonable(run.options), H, W, V, runs=runs, threads=threads)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="time and peak memory of one MVS model (one JSON line)")
    ap.add_argument("--model", required=True)
    ap.add_argument("--options", default="{}", help="the model's options as JSON")
    ap.add_argument("--height", type=int, default=256)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (0 = torch's default)")
    a = ap.parse_args(argv)
    res = measure(a.model, json.loads(a.options), a.height, a.width, a.views, a.runs, threads=a.threads)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
