"""Milliseconds per rendered view and peak memory of the pure-PyTorch rasterizer vs N and image size.

Each (N, size) point runs in a fresh subprocess so RSS high-water marks never mix: peak RSS of the
process, and what rendering added over the process before the first render. Gaussians are random
in a 2 m cube 3 m in front of one camera (scales 0.5-2.5 % of the cube, opacity 0.1-0.9), so
every Gaussian is in view; "fwd" renders RGB + depth, "fwd+bwd" also back-propagates a loss.

    .venv/bin/python benchmarks/bench_render.py                          # N 1e3, 1e4, 1e5; 64, 128, 256 px
    .venv/bin/python benchmarks/bench_render.py --sizes 128 --counts 1000,100000 --threads 2

Prints a Markdown table and writes benchmarks/results/render.json (--json to change). Timings on
a shared machine are noisy: compare figures from one invocation only.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, resource, sys, time, torch
from reconbench.render import rasterize
n, size, runs, threads, backward = map(int, sys.argv[1:6])
torch.set_num_threads(threads)
g = torch.Generator().manual_seed(0)
means = (torch.rand(n, 3, generator=g) - 0.5) * 2 + torch.tensor([0, 0, 3.0])
quats = torch.randn(n, 4, generator=g)
scales = (torch.rand(n, 3, generator=g) * 0.02 + 0.005) * 2
opac = torch.rand(n, generator=g) * 0.8 + 0.1
cols = torch.rand(n, 3, generator=g)
K = torch.tensor([[size * 1.0, 0, size / 2], [0, size * 1.0, size / 2], [0, 0, 1]])[None]
vm = torch.eye(4)[None]
params = [means, quats, scales, opac, cols]
if backward:
    params = [p.requires_grad_() for p in params]
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
times = []
for i in range(runs + 1):
    t = time.perf_counter()
    r, a, d = rasterize(*params, vm, K, size, size)
    if backward:
        (r.sum() + d.sum()).backward()
    times.append(time.perf_counter() - t)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
times = sorted(times[1:])  # first run warms up allocator and caches
print(json.dumps({"ms": 1000 * times[len(times) // 2], "peak_rss_mb": peak / 1024,
                  "added_mb": (peak - before) / 1024, "coverage": float((a > 0.5).float().mean())}))
"""


def measure(n: int, size: int, runs: int, threads: int, backward: bool) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(size), str(runs), str(threads), str(int(backward))],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--counts", default="1000,10000,100000")
    ap.add_argument("--sizes", default="64,128,256")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, default=Path(__file__).parent / "results" / "render.json")
    a = ap.parse_args(argv)
    rows = []
    for size in [int(s) for s in a.sizes.split(",")]:
        for n in [int(c) for c in a.counts.split(",")]:
            for bwd in (False, True):
                print(f"measuring N={n} {size}px {'fwd+bwd' if bwd else 'fwd'} ...", file=sys.stderr, flush=True)
                rows.append({"n": n, "size": size, "mode": "fwd+bwd" if bwd else "fwd",
                             **measure(n, size, a.runs, a.threads, bwd)})
    print(f"\npure-PyTorch rasterizer, 1 view, CPU threads={a.threads}, median of {a.runs} runs\n")
    print("| image | N Gaussians | mode | ms / view | peak RSS (MB) | rendering adds (MB) | pixels alpha>0.5 |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['size']}x{r['size']} | {r['n']} | {r['mode']} | {r['ms']:.1f} | {r['peak_rss_mb']:.0f} | "
              f"{r['added_mb']:.0f} | {r['coverage']:.2f} |")
    from reconbench.atomic import write_json

    a.json.parent.mkdir(parents=True, exist_ok=True)
    write_json(a.json, {"threads": a.threads, "runs": a.runs, "rows": rows})
    print(f"\nwrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
