"""Peak memory (and time) against the number of depth hypotheses D for MVSNet, R-MVSNet and CasMVSNet.

Seed 002's claim: recurrent regularisation (R-MVSNet) scales better with D than a 3D CNN (MVSNet),
since it holds one cost slice at a time. Each (model, D) is measured in fresh subprocesses
(reconbench.families.mvs.bench.measure_in_subprocess: the RSS high-water mark with glibc's mmap
threshold fixed, so freed tensors leave the RSS); `forward_mem_mb` is what the forward pass added
above the process's mark before it, the figure the design changes. Fixed small image, one thread.

What D means per model: MVSNet and R-MVSNet sweep D fronto-parallel planes (the models' default
options otherwise, R-MVSNet with its default learned refinement); CasMVSNet spans the same depth
range at the same finest interval (`num_depth = D`) with hypotheses [D/4, D/8, D/16] (at least 2)
at interval ratios 4/2/1, the paper's proportions for the first stage (48 at ratio 4 for D = 192).

    .venv/bin/python benchmarks/bench_mvs_memory_d.py --json benchmarks/results/mvs_memory_d/96x128.json
    .venv/bin/python benchmarks/bench_mvs_memory_d.py --depths 32,64,128,256 --height 192 --width 256 \
        --json benchmarks/results/mvs_memory_d/192x256.json

Prints a Markdown table; --json PATH also writes the raw results (the report's MVS section reads
benchmarks/results/mvs_memory_d/*.json).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from reconbench.atomic import write_json
from reconbench.families.mvs.bench import measure_in_subprocess

MODELS = ("mvsnet", "rmvsnet", "casmvsnet")


def options_at(model: str, D: int) -> dict:
    """The benchmark options of `model` at D hypotheses (see the module docstring)."""
    if model == "casmvsnet":
        if D % 4:
            raise ValueError(f"CasMVSNet's D must be divisible by 4 (its first stage has D/4 hypotheses), got {D}")
        return {"num_depth": D, "hypotheses": [D // 4, max(2, D // 8), max(2, D // 16)],
                "interval_ratios": [4.0, 2.0, 1.0]}
    return {"num_depth": D}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--height", type=int, default=96)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--views", type=int, default=3, help="V = reference + sources")
    ap.add_argument("--depths", default="16,32,64,128")
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    depths = [int(x) for x in a.depths.split(",")]
    models = a.models.split(",")
    rows = []
    for model in models:
        for D in depths:
            print(f"measuring {model} at D={D} ...", file=sys.stderr, flush=True)
            r = measure_in_subprocess(model, options_at(model, D), a.height, a.width, a.views, runs=a.runs,
                                      threads=a.threads)
            rows.append({"D": D, **r})
    print(f"\n{a.height}x{a.width}, V={a.views}, threads={a.threads}, median of {a.runs} run(s)\n")
    print("| model | D | forward adds (MB) | peak RSS (MB) | sec / depth map | CPU sec / depth map |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['model']} | {r['D']} | {r['forward_mem_mb']:.1f} | {r['peak_mem_mb']:.1f} | "
              f"{r['sec_per_view']:.3f} | {r['cpu_sec_per_view']:.3f} |")
    # growth from the smallest to the largest D, per model
    print()
    for model in models:
        mine = [r for r in rows if r["model"] == model]
        lo, hi = mine[0], mine[-1]
        print(f"{model}: forward memory {lo['forward_mem_mb']:.1f} MB at D={lo['D']} -> {hi['forward_mem_mb']:.1f} MB "
              f"at D={hi['D']} (x{hi['forward_mem_mb'] / max(lo['forward_mem_mb'], 1e-9):.2f})")
    if a.json:
        write_json(a.json, {"height": a.height, "width": a.width, "views": a.views, "threads": a.threads,
                            "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
