import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

# The thread count of every in-process test, set once here and not per test file: a `-k` subset, a
# single file and the whole suite then run each test with the same count and so the same floats (a
# file that set it at import changed it for every file collected after it). Subprocesses the tests start
# (dvc repro, the reload check of test_every_model) set their own.
TEST_THREADS = 1
torch.set_num_threads(TEST_THREADS)


@pytest.fixture(autouse=True)
def _pinned_threads():
    """Every test starts at TEST_THREADS, whatever code an earlier test ran (a training loop or a bench
    may set its own count)."""
    if torch.get_num_threads() != TEST_THREADS:
        torch.set_num_threads(TEST_THREADS)
    yield

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
VENV_BIN = Path(sys.executable).parent

# Keep Prefect offline and out of the user's home in every test.
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "INFO")
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data; real-data tests FAIL (not skip) when it is missing, as DESIGN.md requires."""
    data = SHARED / "data"
    assert data.is_dir(), f"{data} is missing: real-data tests need ../shared/data beside the repo"
    return data


IGNORE = shutil.ignore_patterns(".venv", ".cache", "data", "mlflow.db", "mlartifacts", "mlruns", "cache", "tmp",
                                ".pytest_cache", "__pycache__", ".git", "index.html", "report.md", "figures",
                                ".setup-stamp", "*.egg-info")


def copy_repo(dst_parent: Path, profile: str = "tiny") -> Path:
    """A temporary copy of the working tree (no data, no caches), with ../shared linked beside it,
    git-initialised (DVC wants an SCM) and switched to `profile`."""
    dst = dst_parent / "repo"
    shutil.copytree(REPO, dst, ignore=IGNORE)
    if SHARED.exists() and not (dst_parent / "shared").exists():
        (dst_parent / "shared").symlink_to(SHARED)
    text = (dst / "params.yaml").read_text()
    (dst / "params.yaml").write_text(re.sub(r"(?m)^profile:\s*\S+", f"profile: {profile}", text, count=1))
    # the committed dvc.lock records the default profile's run: under another profile every stage differs from
    # it anyway, and DVC re-reads and rewrites the whole lock after each stage (~3.5 s for its 195 kB here)
    if profile != "default":
        (dst / "dvc.lock").unlink(missing_ok=True)
    env = repo_env(dst)
    subprocess.run(["git", "init", "-q"], cwd=dst, check=True)
    subprocess.run(["git", "add", "-A"], cwd=dst, check=True)
    subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "copy"], cwd=dst,
                   check=True, env=env)
    return dst


def repo_env(root: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    env["MLFLOW_TRACKING_URI"] = f"sqlite:///{root / 'mlflow.db'}"
    env["PREFECT_HOME"] = str(root / ".prefect")
    env["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
    env.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    env["PYTHONPATH"] = str(root / "lib")  # the copy's own code, not the editable install's
    # the pretrained weights of this checkout (scripts/setup.sh), not copied into each temporary repo
    env.setdefault("RECONBENCH_PRETRAINED_DIR", str(REPO / ".cache" / "pretrained"))
    return env


def shrink_tiny(root: Path, families: list[str]) -> None:
    """In the copy at `root`: run only `families`, and SfM on one thread, which makes the tiny poses
    bit-identical between runs (with all threads, two runs differ by ~1e-4 relative: issue 9 item 12)."""
    from reconbench.config import load_raw, write_raw

    p = root / "params.yaml"
    raw = load_raw(p)
    raw["families"] = list(families)
    raw["profiles"]["tiny"]["poses"]["num_threads"] = 1
    write_raw(raw, p)


TINY_CAPTURES = ("trees_real",)   # the capture sources profiles/tiny.yaml ingests


def shrink_captures(root: Path, keep: tuple[str, ...]) -> None:
    """In the copy at `root`: `reconstruct@<source>` stages (and the report's deps on them) only for the
    capture sources `keep`. Under the tiny profile every other capture's stage only writes "not ingested",
    about 20 s a stage here, and one of them shows that path as well as five. dvc.yaml is edited as text:
    `reconbench ingest` adds a capture to the one-line `reconstruct_sources` list, comments kept."""
    p = root / "dvc.yaml"
    text = p.read_text()
    m = re.search(r"(?m)^\s*- reconstruct_sources: \[([^\]\n]*)\]", text)
    assert m, f"{p}: no one-line vars reconstruct_sources list"
    kept = [s.strip() for s in m.group(1).split(",") if s.strip() in keep]
    text = text[:m.start(1)] + ", ".join(kept) + text[m.end(1):]
    text = re.sub(r"(?m)^\s*- data/reconstructions/([\w.-]+)/manifest\.json\n",
                  lambda d: d.group(0) if d.group(1) in keep else "", text)
    p.write_text(text)


TINY_TARGET = "evaluate@volumetric"  # ingest -> poses -> dataset/train/evaluate of one family: ~1 min on 2 cores


@pytest.fixture(scope="session")
def tiny_volumetric_run(tmp_path_factory, worker_id) -> Path:
    """One uninterrupted `dvc repro evaluate@volumetric` of the tiny profile (`shrink_tiny`) per
    session, for tests that compare a disturbed run against it. Returns the copy's root (read it only).
    Under pytest-xdist the workers share one run: the first to need it builds it under a file lock in
    the session's common temp folder, the others wait for it and read it."""
    from filelock import FileLock

    shared = tmp_path_factory.getbasetemp() if worker_id == "master" else tmp_path_factory.getbasetemp().parent
    parent, done = shared / "tiny_volumetric_shared", shared / "tiny_volumetric_shared.ok"
    with FileLock(str(shared / "tiny_volumetric_shared.lock")):
        if not done.is_file():
            shutil.rmtree(parent, ignore_errors=True)   # a run another worker failed half-way
            parent.mkdir()
            root = copy_repo(parent)
            shrink_tiny(root, ["volumetric"])
            proc = subprocess.run(["dvc", "repro", TINY_TARGET], cwd=root, env=repo_env(root),
                                  capture_output=True, text=True)
            assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
            done.write_text(str(root))
    return Path(done.read_text())


# Files whose tests take minutes (the end-to-end runs), collected first: with `pytest -n 2 --dist loadfile`
# and `--no-loadscope-reorder` (`make test`) each worker then starts on one of them instead of one worker
# ending alone on the longest.
HEAVY_FIRST = ("test_multi_machine_e2e.py", "test_pipeline_e2e.py", "test_crash_e2e.py", "test_flow.py",
               "test_serve.py", "test_jobs.py", "test_procs.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # stable: the rest keep their order


def tiny_metrics(root: Path) -> dict:
    """The metrics files a TINY_TARGET run writes (poses and volumetric)."""
    return {f: json.loads((root / "reports" / "metrics" / f).read_text()) for f in ("poses.json", "volumetric.json")}


def without_timings(m):
    """Metrics with wall-clock fields (seconds, throughput) dropped: they differ between any two runs."""
    if isinstance(m, dict):
        return {k: without_timings(v) for k, v in m.items()
                if not re.search(r"^sec_|(_s|seconds|_sec|per_sec|per_second|throughput|_time|_ms|ms_per_sample)$", k)}
    if isinstance(m, list):
        return [without_timings(v) for v in m]
    return m
