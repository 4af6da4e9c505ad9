"""Seconds per depth map and peak process memory of every MVS model at one resolution and D.

Each model runs in a fresh subprocess (reconbench.families.mvs.bench.measure_in_subprocess), so
the RSS high-water marks of different models never mix. The defaults follow the seed's Table 1
setting: D = 192 hypotheses for MVSNet and R-MVSNet, CasMVSNet with 48/32/8 hypotheses at interval
ratios 4/2/1 (the same depth range and finest interval D = 192), plane sweep with D planes. All
produce a full-resolution depth map; `mvsnet_full` is MVSNet with its cost volume at full resolution
(feature_scale 1), the other reading of "equal final resolution".

    .venv/bin/python benchmarks/bench_mvs.py                       # 256x320, V=3, D=192
    .venv/bin/python benchmarks/bench_mvs.py --height 128 --width 160 --num-depth 96 --threads 2

Prints a Markdown table; --json PATH also writes the raw results. Timings on a shared machine are
noisy: compare figures from one invocation only.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from reconbench.atomic import write_json
from reconbench.families.mvs.bench import measure_in_subprocess


def model_options(name: str, D: int, cas_hypotheses: list[int], cas_ratios: list[float]) -> tuple[str, dict]:
    """(registered model, options) of a benchmark row at D hypotheses."""
    if name == "casmvsnet":
        return "casmvsnet", {"num_depth": D, "hypotheses": cas_hypotheses, "interval_ratios": cas_ratios}
    if name == "mvsnet_full":
        return "mvsnet", {"num_depth": D, "feature_scale": 1}
    return name, {"num_depth": D}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--height", type=int, default=256)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--views", type=int, default=3, help="V = reference + sources")
    ap.add_argument("--num-depth", type=int, default=192)
    ap.add_argument("--cas-hypotheses", default="48,32,8")
    ap.add_argument("--cas-ratios", default="4,2,1")
    ap.add_argument("--models", default="plane_sweep,mvsnet,rmvsnet,casmvsnet")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    hyps = [int(x) for x in a.cas_hypotheses.split(",")]
    ratios = [float(x) for x in a.cas_ratios.split(",")]
    rows = []
    for name in a.models.split(","):
        model, opts = model_options(name, a.num_depth, hyps, ratios)
        print(f"measuring {name} ...", file=sys.stderr, flush=True)
        r = measure_in_subprocess(model, opts, a.height, a.width, a.views, runs=a.runs, threads=a.threads)
        rows.append({"name": name, **r})
    print(f"\n{a.height}x{a.width}, V={a.views}, D={a.num_depth} (CasMVSNet {hyps} x {ratios}), "
          f"threads={a.threads}, median of {a.runs} runs\n")
    print("| model | sec / depth map (wall) | CPU sec / depth map | peak RSS (MB) | forward adds (MB) | parameters |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['name']} | {r['sec_per_view']:.3f} | {r['cpu_sec_per_view']:.3f} | {r['peak_mem_mb']:.0f} "
              f"| {r['forward_mem_mb']:.0f} | {r['parameters']} |")
    if a.json:
        write_json(a.json, {"height": a.height, "width": a.width, "views": a.views, "num_depth": a.num_depth,
                            "threads": a.threads, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
