"""Speed-up of `reconbench run --jobs 2` over `--jobs 1` (issue 27).

    .venv/bin/python benchmarks/bench_jobs.py                      # tiny profile, volumetric + mono_depth
    .venv/bin/python benchmarks/bench_jobs.py --families all       # tiny profile, every family
    .venv/bin/python benchmarks/bench_jobs.py --profile default    # the default profile (hours: 2 full runs)

In two temporary copies of this working tree (no data, like the tests' copy_repo), with ../shared linked beside
them: ingest and poses once in the first copy, which is then copied to the second (so both time only the
chains and what follows), then `reconbench run --jobs 1 TARGETS` in one and `--jobs 2 TARGETS` in the other,
one after the other. TARGETS: the chosen families' evaluate stages (and the report with `--families all`).
Prints both wall times, the speed-up, and the metrics that differ between the two (without timing fields),
as JSON on the last line. Run it on an idle machine: other processes on the cores skew both numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from conftest import copy_repo, repo_env, shrink_tiny, without_timings  # noqa: E402


def run(cmd: list[str], root: Path) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=root, env=repo_env(root), capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed in {root}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return dt


def commit() -> str:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                          text=True).stdout.strip()


def diff(a, b, path=""):
    """(path, a, b) of every leaf that differs."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            yield from diff(a.get(k), b.get(k), f"{path}.{k}" if path else str(k))
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            yield from diff(x, y, f"{path}[{i}]")
    elif a != b:
        yield path, a, b


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profile", default="tiny")
    ap.add_argument("--families", default="volumetric,mono_depth", help="comma list, or all (with the report)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copies")
    ap.add_argument("--out", type=Path, help="also write the JSON line here (e.g. benchmarks/results/jobs_tiny.json)")
    a = ap.parse_args()
    from reconbench.config import load_raw

    every = list(load_raw(REPO / "params.yaml")["families"])
    fams = every if a.families == "all" else a.families.split(",")
    targets = [] if a.families == "all" else [f"evaluate@{f}" for f in fams]
    tmp = Path(tempfile.mkdtemp(prefix="bench-jobs-"))
    try:
        one = copy_repo(tmp / "one", profile=a.profile)
        if a.profile == "tiny" and a.families != "all":
            shrink_tiny(one, fams)
            subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qam", "shrink"],
                           cwd=one, check=True)
        dvc = str(Path(sys.executable).with_name("dvc"))
        pre = run([dvc, "repro", "poses"], one)
        (tmp / "two").mkdir()
        two = tmp / "two" / "repo"
        shutil.copytree(one, two, symlinks=True, ignore=shutil.ignore_patterns("mlflow.db", "mlartifacts", "tmp"))
        if (tmp / "one" / "shared").is_symlink():
            (tmp / "two" / "shared").symlink_to((tmp / "one" / "shared").resolve())
        rc = [sys.executable, "-m", "reconbench.cli", "run"]
        t1 = run(rc + ["--jobs", "1", *targets], one)
        t2 = run(rc + ["--jobs", "2", *targets], two)
        diffs = {}
        for f in ["poses", *fams]:
            m1 = without_timings(json.loads((one / "reports" / "metrics" / f"{f}.json").read_text()))
            m2 = without_timings(json.loads((two / "reports" / "metrics" / f"{f}.json").read_text()))
            d = list(diff(m1, m2))
            rel = [(abs(x - y) / max(abs(x), abs(y), 1e-12), k) for k, x, y in d
                   if isinstance(x, (int, float)) and isinstance(y, (int, float))]
            worst = max(rel) if rel else (0.0, None)
            diffs[f] = {"n_differ": len(d), "max_rel": worst[0], "worst": worst[1], "first": d[:5]}
        print(f"profile {a.profile}, families {', '.join(fams)}: ingest+poses {pre:.0f} s (once); "
              f"--jobs 1 {t1:.0f} s, --jobs 2 {t2:.0f} s: speed-up {t1 / t2:.2f}x")
        for f, d in diffs.items():
            print(f"  {f}: {d['n_differ']} metric(s) differ" + (f", max relative {d['max_rel']:.2g} ({d['worst']})" if d["n_differ"] else ""))
        result = {"profile": a.profile, "families": fams, "pre_s": pre, "jobs1_s": t1, "jobs2_s": t2,
                  "speedup": t1 / t2, "diffs": diffs, "commit": commit(), "date": time.strftime("%Y-%m-%d"),
                  "load_avg_1min_end": round(os.getloadavg()[0], 2)}
        print(json.dumps(result, default=str))
        if a.out:
            a.out.write_text(json.dumps(result, indent=1, default=str) + "\n")
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            print(f"kept {tmp}")


if __name__ == "__main__":
    main()
