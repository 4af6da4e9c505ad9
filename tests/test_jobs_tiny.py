"""`reconbench run --jobs 2` on the real tiny profile (volumetric + mono_depth, `shrink_tiny`) against
`--jobs 1`: the same metrics (timings aside) when both run their stages on one thread, and a `dvc status` /
`dvc repro` after it that has nothing to do. Ingest and poses run once; the second checkout is a copy.

About 10 minutes on 2 busy cores (3 on idle ones), so it runs only with RECONBENCH_JOBS_TINY=1; the toy
pipeline of tests/test_jobs.py covers the same mechanics in the default suite."""

import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from conftest import copy_repo, repo_env, shrink_tiny, without_timings

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(os.environ.get("RECONBENCH_JOBS_TINY") != "1",
                                 reason="set RECONBENCH_JOBS_TINY=1 (about 10 min on 2 cores)")]
FAMILIES = ["volumetric", "mono_depth"]
TARGETS = [f"evaluate@{f}" for f in FAMILIES]
TIMING = re.compile(r"ms_|_ms$|per_sample|mem|_mb$|bench")


def cli_run(root, *args, **env):
    proc = subprocess.run([sys.executable, "-m", "reconbench.cli", "--root", str(root), "run", *args], cwd=root,
                          env=repo_env(root) | env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return proc.stdout


def strip(m):
    m = without_timings(m)
    if isinstance(m, dict):
        return {k: strip(v) for k, v in m.items() if not TIMING.search(k)}
    return m


def test_jobs_2_gives_the_metrics_of_jobs_1_and_leaves_nothing_to_do(tmp_path):
    one = copy_repo(tmp_path / "one")
    shrink_tiny(one, FAMILIES)
    subprocess.run(["dvc", "repro", "poses"], cwd=one, env=repo_env(one), check=True, capture_output=True)
    (tmp_path / "two").mkdir()
    two = tmp_path / "two" / "repo"
    shutil.copytree(one, two, symlinks=True, ignore=shutil.ignore_patterns("mlflow.db", "mlartifacts", "tmp"))
    if (tmp_path / "one" / "shared").exists():
        (tmp_path / "two" / "shared").symlink_to((tmp_path / "one" / "shared").resolve())
    cli_run(one, "--jobs", "1", *TARGETS, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    out = cli_run(two, "--jobs", "2", *TARGETS)
    assert "family chains volumetric, mono_depth: 2 at a time" in out, out[-3000:]
    for f in ["poses", *FAMILIES]:
        m1 = json.loads((one / "reports" / "metrics" / f"{f}.json").read_text())
        m2 = json.loads((two / "reports" / "metrics" / f"{f}.json").read_text())
        assert strip(m1) == strip(m2), f
    st = subprocess.run(["dvc", "status", *TARGETS], cwd=two, env=repo_env(two), capture_output=True, text=True)
    assert "up to date" in st.stdout.lower(), st.stdout
    rp = subprocess.run(["dvc", "repro", *TARGETS], cwd=two, env=repo_env(two), capture_output=True, text=True)
    assert rp.returncode == 0 and "Running stage" not in rp.stdout, rp.stdout[-3000:]
