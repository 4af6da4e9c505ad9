"""Cost of the mono-depth models (prints figures; asserts nothing).

1. Equal input size (default 64x48 RGB, batch 16, 1 thread): ms per sample for inference and for a
   training pass (forward + backward), peak memory and parameters, for the Grid LSTM with the
   cell-by-cell kernel, with the wavefront kernel, and the Eigen et al. multi-scale CNN; the
   wavefront / CNN time ratio (the issue asks for <= 3; the seed measured 10x on a GPU).
2. Time vs patch count: inference ms per sample over image sizes at a fixed patch (the seed: linear
   in the number of patches).
3. Memory vs image size: peak memory of a training pass (the seed: grows with the unrolled clones).

Every measurement runs in a fresh process (`reconbench.families.mono_depth.bench`), one thread by
default. Times are process CPU milliseconds per sample (the best of --runs passes): on a shared,
overloaded machine wall time measures the other jobs, CPU time of a one-thread process does not;
the median wall time is printed beside it. Inputs are random: speed does not depend on their content.

    PYTHONPATH=lib .venv/bin/python benchmarks/bench_mono_depth.py
    PYTHONPATH=lib .venv/bin/python benchmarks/bench_mono_depth.py --quick     # fewer sizes
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from reconbench.atomic import atomic_path
from reconbench.families.mono_depth.bench import measure_in_subprocess

GRID = {"grid": {"hidden": 32, "layers": 4, "directions": 4}, "patch": 4, "refine_channels": 8}


def variants() -> dict[str, tuple[str, dict]]:
    cell = json.loads(json.dumps(GRID))
    cell["grid"]["kernel"] = "cell"
    return {"grid_lstm_cell": ("grid_lstm", cell), "grid_lstm_wavefront": ("grid_lstm", GRID), "eigen_cnn": ("eigen", {})}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=int, default=48)
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="two sizes in the scaling sections, 2 runs there")
    ap.add_argument("--out", default="benchmarks/results/mono_depth.json")
    a = ap.parse_args()
    results: dict = {"settings": vars(a), "equal_size": {}, "time_vs_patches": [], "memory_vs_size": []}

    print(f"== equal input size {a.width}x{a.height}, batch {a.batch}, {a.threads} thread(s), {a.runs} runs")
    print(f"{'model':22s} {'params':>8s} {'infer cpu':>9s} {'wall':>7s} {'train cpu':>9s} {'wall':>7s} "
          f"{'peak MB (train)':>15s}")
    for name, (model, opts) in variants().items():
        inf = measure_in_subprocess(model, opts, a.height, a.width, a.batch, False, a.runs, a.threads)
        tr = measure_in_subprocess(model, opts, a.height, a.width, a.batch, True, a.runs, a.threads)
        results["equal_size"][name] = {"inference": inf, "train": tr}
        print(f"{name:22s} {inf['parameters']:8d} {inf['cpu_ms_per_sample_best']:9.2f} {inf['ms_per_sample']:7.2f} "
              f"{tr['cpu_ms_per_sample_best']:9.2f} {tr['ms_per_sample']:7.2f} {tr['peak_mem_mb']:15.0f}")
    eq = results["equal_size"]
    for mode in ("inference", "train"):
        cnn = eq["eigen_cnn"][mode]["cpu_ms_per_sample_best"]
        wf = eq["grid_lstm_wavefront"][mode]["cpu_ms_per_sample_best"]
        cell = eq["grid_lstm_cell"][mode]["cpu_ms_per_sample_best"]
        results[f"ratio_{mode}"] = {"wavefront_over_cnn": wf / cnn, "cell_over_cnn": cell / cnn,
                                    "cell_over_wavefront": cell / wf}
        print(f"{mode}: wavefront / CNN = {wf / cnn:.2f}x ({'<=' if wf / cnn <= 3 else '>'} 3x), "
              f"cell-by-cell / CNN = {cell / cnn:.2f}x, cell / wavefront = {cell / wf:.2f}x")

    sizes = [(24, 32), (48, 64), (96, 128)] if a.quick else [(24, 32), (48, 64), (72, 96), (96, 128)]
    runs = 2 if a.quick else 3
    p = GRID["patch"]
    print(f"\n== time vs patch count (patch {p}x{p}, inference CPU ms per sample, batch {a.batch})")
    print(f"{'size':>8s} {'patches':>8s} {'steps':>6s} {'cell ms':>8s} {'wave ms':>8s} {'cnn ms':>8s}")
    for h, w in sizes:
        row = {"height": h, "width": w, "patches": (h // p) * (w // p), "wavefront_steps": h // p + w // p - 1}
        for name, (model, opts) in variants().items():
            row[name] = measure_in_subprocess(model, opts, h, w, a.batch, False, runs, a.threads)["cpu_ms_per_sample_best"]
        results["time_vs_patches"].append(row)
        print(f"{w:4d}x{h:<3d} {row['patches']:8d} {row['wavefront_steps']:6d} {row['grid_lstm_cell']:8.2f} "
              f"{row['grid_lstm_wavefront']:8.2f} {row['eigen_cnn']:8.2f}")
    first, last = results["time_vs_patches"][0], results["time_vs_patches"][-1]
    k = last["patches"] / first["patches"]
    print(f"patches x{k:.0f}: cell-by-cell time x{last['grid_lstm_cell'] / first['grid_lstm_cell']:.1f}, "
          f"wavefront x{last['grid_lstm_wavefront'] / first['grid_lstm_wavefront']:.1f}, "
          f"CNN x{last['eigen_cnn'] / first['eigen_cnn']:.1f}")

    print(f"\n== peak memory of a training pass vs image size (batch {a.batch})")
    print(f"{'size':>8s} {'wave MB':>8s} {'(pass)':>7s} {'cnn MB':>8s} {'(pass)':>7s}")
    for h, w in sizes:
        row = {"height": h, "width": w}
        for name in ("grid_lstm_wavefront", "eigen_cnn"):
            model, opts = variants()[name]
            r = measure_in_subprocess(model, opts, h, w, a.batch, True, 1, a.threads, timing=False)
            row[name] = {"peak_mem_mb": r["peak_mem_mb"], "pass_mem_mb": r["pass_mem_mb"]}
        results["memory_vs_size"].append(row)
        print(f"{w:4d}x{h:<3d} {row['grid_lstm_wavefront']['peak_mem_mb']:8.0f} "
              f"{row['grid_lstm_wavefront']['pass_mem_mb']:7.0f} {row['eigen_cnn']['peak_mem_mb']:8.0f} "
              f"{row['eigen_cnn']['pass_mem_mb']:7.0f}")
    with atomic_path(Path(a.out)) as tmp:
        tmp.write_text(json.dumps(results, indent=2) + "\n")
    print(f"\nwrote {a.out}")


if __name__ == "__main__":
    main()
