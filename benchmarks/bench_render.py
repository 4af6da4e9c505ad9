"""Milliseconds per rendered view and peak memory of the pure-PyTorch rasterizer vs N and image size:
the fast path (`method="pairs"`, the default) and, at the reference points, the dense per-tile path it
replaced (`method="tiles"`), timed in the same process so their ratio is meaningful.

Each (N, size) point runs in a fresh subprocess so RSS high-water marks never mix between points: peak RSS
of the process after the pairs runs (and after the tiles runs, which come second), and what rendering
added over the process before the first render. Gaussians are random in a 2 m cube 3 m in front of one
camera (scales 0.5-2.5 % of the cube, opacity 0.1-0.9), so every Gaussian is in view; "fwd" renders
RGB + depth under no_grad, "fwd+bwd" also back-propagates a loss into all five parameter tensors.
Reported: the best and the median of `--runs` runs after one warm-up, as wall time and as the thread's
CPU time (`time.thread_time`, which a busy shared machine inflates much less than wall time), and at the
reference points the largest |pairs - tiles| over render, alpha, depth and every gradient.

    .venv/bin/python benchmarks/bench_render.py                     # N 1e3, 1e4, 1e5; 64, 128, 256 px
    .venv/bin/python benchmarks/bench_render.py --sizes 64 --counts 10000 --ref 64:10000
    .venv/bin/python benchmarks/bench_render.py --sizes 128 --counts 1000,100000 --threads 2 --ref none

Prints a Markdown table and writes benchmarks/results/render.json (--json to change). Timings on a
shared machine are noisy: compare figures from one invocation only.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, resource, sys, time, torch
from reconbench.render import RasterConfig, rasterize
n, size, runs, ref_runs, threads = map(int, sys.argv[1:6])
methods = sys.argv[6].split(",")
torch.set_num_threads(threads)
g = torch.Generator().manual_seed(0)
means = (torch.rand(n, 3, generator=g) - 0.5) * 2 + torch.tensor([0, 0, 3.0])
quats = torch.randn(n, 4, generator=g)
scales = (torch.rand(n, 3, generator=g) * 0.02 + 0.005) * 2
opac = torch.rand(n, generator=g) * 0.8 + 0.1
cols = torch.rand(n, 3, generator=g)
K = torch.tensor([[size * 1.0, 0, size / 2], [0, size * 1.0, size / 2], [0, 0, 1]])[None]
vm = torch.eye(4)[None]
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
rows, results = [], {}
for method in methods:
    cfg = RasterConfig(method=method)
    params = [p.clone().requires_grad_() for p in (means, quats, scales, opac, cols)]
    k = runs if method == "pairs" else ref_runs
    for backward in (False, True):
        wall, cpu = [], []
        for i in range(k + 1):
            t, c = time.perf_counter(), time.thread_time()
            with torch.set_grad_enabled(backward):
                r, a, d = rasterize(*params, vm, K, size, size, config=cfg)
                if backward:
                    (r.sum() + d.sum()).backward()
            wall.append(time.perf_counter() - t)
            cpu.append(time.thread_time() - c)
            if backward:
                grads = [p.grad.clone() for p in params]
                for p in params:
                    p.grad = None
        wall, cpu = sorted(wall[1:]), sorted(cpu[1:])  # the first run warms up allocator and caches
        rows.append({"method": method, "mode": "fwd+bwd" if backward else "fwd", "runs": k,
                     "ms": 1000 * wall[0], "ms_median": 1000 * wall[len(wall) // 2],
                     "cpu_ms": 1000 * cpu[0], "cpu_ms_median": 1000 * cpu[len(cpu) // 2],
                     "coverage": float((a > 0.5).float().mean())})
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for row in rows[-2:]:
        row.update(peak_rss_mb=peak / 1024, added_mb=(peak - before) / 1024)
    results[method] = [r.detach(), a.detach(), d.detach()] + grads
diff = None
if len(results) == 2:
    x, y = results.values()
    names = ["render", "alpha", "depth", "d_means", "d_quats", "d_scales", "d_opacities", "d_colours"]
    diff = {nm: float((u - v).abs().max()) for nm, u, v in zip(names, x, y)}
print(json.dumps({"rows": rows, "max_abs_diff": diff}))
"""


def measure(n: int, size: int, runs: int, ref_runs: int, threads: int, methods: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(size), str(runs), str(ref_runs), str(threads),
                          ",".join(methods)], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--counts", default="1000,10000,100000")
    ap.add_argument("--sizes", default="64,128,256")
    ap.add_argument("--runs", type=int, default=5, help="timed runs of the fast path per point (after a warm-up)")
    ap.add_argument("--ref", default="64:10000,256:100000",
                    help="size:N points where the tiles reference is timed too (same process), or 'none'")
    ap.add_argument("--ref-runs", type=int, default=2, help="timed runs of the (slow) tiles reference")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, default=Path(__file__).parent / "results" / "render.json")
    a = ap.parse_args(argv)
    try:
        ref = set() if a.ref == "none" else {tuple(int(v) for v in p.split(":")) for p in a.ref.split(",")}
        points = [(s, int(c)) for s in [int(s) for s in a.sizes.split(",")] for c in a.counts.split(",")]
        if any(len(p) != 2 for p in ref):
            raise ValueError
    except ValueError:
        ap.error(f"--ref {a.ref!r} / --sizes {a.sizes!r} / --counts {a.counts!r}: expected --ref as size:N pairs "
                 "separated by commas (e.g. 64:10000) or 'none', and integers separated by commas for the others")
    points += sorted(ref - set(points))
    rows, diffs = [], []
    for size, n in points:
        methods = ["pairs", "tiles"] if (size, n) in ref else ["pairs"]
        print(f"measuring N={n} {size}px {' + '.join(methods)} ...", file=sys.stderr, flush=True)
        got = measure(n, size, a.runs, a.ref_runs, a.threads, methods)
        rows += [{"n": n, "size": size, **r} for r in got["rows"]]
        if got["max_abs_diff"]:
            diffs.append({"n": n, "size": size, **got["max_abs_diff"]})
    print(f"\npure-PyTorch rasterizer, 1 view, CPU threads={a.threads}; best (median) of the timed runs\n")
    print("| image | N Gaussians | method | mode | runs | ms / view | CPU ms / view | peak RSS (MB) | "
          "rendering adds (MB) | pixels alpha>0.5 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['size']}x{r['size']} | {r['n']} | {r['method']} | {r['mode']} | {r['runs']} | "
              f"{r['ms']:.1f} ({r['ms_median']:.1f}) | {r['cpu_ms']:.1f} ({r['cpu_ms_median']:.1f}) | "
              f"{r['peak_rss_mb']:.0f} | {r['added_mb']:.0f} | {r['coverage']:.2f} |")
    speed = []
    for d in diffs:
        by = {(r["method"], r["mode"]): r for r in rows if r["n"] == d["n"] and r["size"] == d["size"]}
        for mode in ("fwd", "fwd+bwd"):
            new, old = by[("pairs", mode)], by[("tiles", mode)]
            speed.append(f"{d['size']}x{d['size']} N={d['n']} {mode}: tiles {old['ms']:.0f} ms -> pairs "
                         f"{new['ms']:.0f} ms (x{old['ms'] / new['ms']:.1f}); CPU {old['cpu_ms']:.0f} -> "
                         f"{new['cpu_ms']:.0f} ms (x{old['cpu_ms'] / new['cpu_ms']:.1f})")
        speed.append(f"  max |pairs - tiles|: " + ", ".join(f"{k} {v:.1e}" for k, v in d.items()
                                                           if k not in ("n", "size")))
    if speed:
        print("\nsame process, pairs (new) vs tiles (old):\n" + "\n".join(speed))
    from reconbench.atomic import write_json

    a.json.parent.mkdir(parents=True, exist_ok=True)
    write_json(a.json, {"threads": a.threads, "runs": a.runs, "ref_runs": a.ref_runs, "rows": rows,
                        "pairs_vs_tiles_max_abs_diff": diffs})
    print(f"\nwrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
