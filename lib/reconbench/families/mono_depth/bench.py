"""Time and peak memory of one mono-depth model at one input size, in a fresh process.

`measure(...)` times `runs` passes (after one warm-up) in this process and reports the median and
the best (least disturbed by other jobs on a shared machine) milliseconds per sample, wall clock and
process CPU time (with one thread, CPU time is what the pass costs whatever else the machine runs),
and the process's peak resident memory. `measure_in_subprocess(...)` times in one fresh Python process with
the normal allocator, and takes the memory from a second one (so the peak is this model's alone)
with glibc's mmap threshold fixed at 64 KiB, so that freed tensors go back to the OS and the
high-water mark follows the live tensors (that setting slows large allocations, so it is not timed).

    python -m reconbench.families.mono_depth.bench --model grid_lstm --options '{}' --height 48 --width 64
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

import torch

from reconbench.procs import LOW_MMAP_THRESHOLD, rss_peak_mb, run_json_child, timed_and_memory


def measure(model: str, options: dict | None, height: int, width: int, batch: int = 16, train: bool = False,
            runs: int = 3, threads: int = 1) -> dict[str, Any]:
    """ms per sample (median and best of `runs`) and peak RSS of forward (train: + backward) passes."""
    from reconbench.families.base import count_parameters
    from reconbench.families.mono_depth.models import build_depth

    if runs < 1 or batch < 1:
        raise ValueError(f"runs and batch must be >= 1, got {runs}, {batch}")
    if threads > 0:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    net = build_depth(model, options, height, width)
    x = torch.rand(batch, 3, height, width, generator=torch.Generator().manual_seed(0))
    net.train(train)
    before = rss_peak_mb()
    times, cpu = [], []
    for i in range(runs + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        if train:
            out = net(x)
            out.mean().backward()
        else:
            with torch.no_grad():
                out = net(x)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        if not torch.isfinite(out).all():
            raise RuntimeError(f"{model}: non-finite output on the benchmark input")
        del out
        if i:
            times.append(dt)
            cpu.append(dc)
    ms = [1000.0 * t / batch for t in times]
    cpu_ms = [1000.0 * t / batch for t in cpu]
    return {"model": model, "options": options or {}, "height": height, "width": width, "batch": batch,
            "train": train, "threads": torch.get_num_threads(), "ms_per_sample": statistics.median(ms),
            "ms_per_sample_best": min(ms), "cpu_ms_per_sample": statistics.median(cpu_ms),
            "cpu_ms_per_sample_best": min(cpu_ms), "peak_mem_mb": rss_peak_mb(), "pass_mem_mb": rss_peak_mb() - before,
            "parameters": count_parameters(net)}


def measure_in_subprocess(model: str, options: dict | None, height: int, width: int, batch: int = 16,
                          train: bool = False, runs: int = 3, threads: int = 1, timeout: float = 900.0,
                          timing: bool = True) -> dict[str, Any]:
    """`measure` in fresh Python processes (see the module docstring); the same result dict.
    timing=False: only the memory process (its times are then not meaningful and are dropped)."""
    if not timing:
        memory = _subprocess(model, options, height, width, batch, train, 1, threads, timeout, LOW_MMAP_THRESHOLD)
        return {k: v for k, v in memory.items() if not k.startswith("ms_")}
    return timed_and_memory(
        lambda n, env: _subprocess(model, options, height, width, batch, train, n, threads, timeout, env), runs,
        ("peak_mem_mb", "pass_mem_mb"))


def _subprocess(model: str, options: dict | None, height: int, width: int, batch: int, train: bool, runs: int,
                threads: int, timeout: float, extra_env: dict[str, str]) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "reconbench.families.mono_depth.bench", "--model", model, "--options",
           json.dumps(options or {}), "--height", str(height), "--width", str(width), "--batch", str(batch),
           "--runs", str(runs), "--threads", str(threads)] + (["--train"] if train else [])
    return run_json_child(cmd, f"{model} at {width}x{height}", threads, timeout, extra_env)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="time and peak memory of one mono-depth model (one JSON line)")
    ap.add_argument("--model", required=True)
    ap.add_argument("--options", default="{}", help="the model's options as JSON")
    ap.add_argument("--height", type=int, required=True)
    ap.add_argument("--width", type=int, required=True)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--train", action="store_true", help="forward + backward (training memory)")
    a = ap.parse_args(argv)
    print(json.dumps(measure(a.model, json.loads(a.options), a.height, a.width, a.batch, a.train, a.runs,
                             a.threads)))


if __name__ == "__main__":
    main()
