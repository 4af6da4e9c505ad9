"""kill -9 a real tiny pipeline once in `ingest` and once in training, rerun it, and get the uninterrupted
run's metrics, no temp leftovers and no MLflow run left RUNNING (issue 9 item 7)."""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import psutil
import pytest

from conftest import TINY_TARGET, copy_repo, repo_env, shrink_tiny, tiny_metrics, without_timings

pytestmark = pytest.mark.slow

TEMP = re.compile(r"\.(tmp|old)\.")  # any temp name, PID-tagged or not


def start_repro(root: Path) -> subprocess.Popen:
    return subprocess.Popen(["dvc", "repro", TINY_TARGET], cwd=root, env=repo_env(root), process_group=0,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stage_processes(repro: subprocess.Popen, script_args: str) -> list[psutil.Process]:
    """The running stage: every descendant of `repro` whose command line contains `script_args`, deepest
    first (the shell DVC starts, the `scripts/python` launcher until it execs, and the Python itself)."""
    found = []
    try:
        children = psutil.Process(repro.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    for p in children:
        try:  # a process may end (the launcher execs, a shell exits) while it is looked at
            if script_args in " ".join(p.cmdline()):
                found.append((len(p.parents()), p))
        except psutil.Error:
            pass
    return [p for _, p in sorted(found, key=lambda dp: dp[0], reverse=True)]


def stage_run_running(root: Path, stage: str) -> bool:
    """True once the stage's own MLflow run is open (it is RUNNING in the store)."""
    import sqlite3

    db = root / "mlflow.db"
    if not db.exists():
        return False
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as con:
            rows = con.execute("SELECT 1 FROM runs r JOIN tags t ON t.run_uuid = r.run_uuid WHERE t.key = 'stage' "
                               "AND t.value = ? AND r.status = 'RUNNING'", (stage,)).fetchall()
    except sqlite3.Error:  # the store is being created or migrated
        return False
    return bool(rows)


def kill_when(repro: subprocess.Popen, script_args: str, ready, whole_group: bool, timeout: float = 1200) -> str:
    """SIGKILL the stage `script_args` (or dvc's whole process group) once `ready()`; return dvc's output.

    Every process of the stage is killed, so that no part of it goes on to end its MLflow run cleanly."""
    deadline = time.monotonic() + timeout
    while True:
        assert repro.poll() is None, f"dvc ended before the kill:\n{repro.stdout.read()[-3000:]}"
        assert time.monotonic() < deadline, "the stage never reached the point to kill it"
        procs = stage_processes(repro, script_args)
        if procs and ready():
            break
        time.sleep(0.05)
    if whole_group:
        os.killpg(repro.pid, signal.SIGKILL)
    else:
        for p in procs:
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
    out = repro.communicate(timeout=120)[0]
    assert repro.returncode != 0
    psutil.wait_procs(procs, timeout=30)
    return out


def temp_leftovers(root: Path) -> list[str]:
    return [str(p.relative_to(root)) for d in ("data", "reports") for p in (root / d).rglob("*") if TEMP.search(p.name)]


def runs(root: Path):
    import mlflow

    mlflow.set_tracking_uri(f"sqlite:///{root / 'mlflow.db'}")
    return mlflow.search_runs(experiment_names=["reconbench"])


def test_sigkill_in_ingest_and_in_training_then_rerun(tiny_volumetric_run, tmp_path):
    t0 = time.perf_counter()
    root = copy_repo(tmp_path)
    shrink_tiny(root, ["volumetric"])
    try:
        # 1. kill -9 dvc and the ingest stage while it writes scenes (a half-written data/.scenes.tmp.*)
        repro = start_repro(root)
        half_written = lambda: any(p.is_file() for p in (root / "data").glob(".scenes.tmp.*/*/images/*"))  # noqa: E731
        kill_when(repro, "stages/ingest.py", half_written, whole_group=True)
        assert [p.name for p in (root / "data").glob(".scenes.tmp.*")], "the kill left no temp folder to clean"
        assert "RUNNING" in set(runs(root)["status"])

        # 2. rerun; kill -9 the training stage once a model has checkpointed (some done, one mid-way)
        repro = start_repro(root)
        models = root / "data" / "models" / "volumetric"
        checkpointed = lambda: any(models.rglob("last.pt")) and stage_run_running(root, "train@volumetric")  # noqa: E731
        out = kill_when(repro, "stages/family.py train volumetric", checkpointed, whole_group=False)
        assert "Running stage 'train@volumetric'" in out
        assert not (root / "data" / ".scenes.tmp").exists() and not list((root / "data").glob(".scenes.tmp.*"))

        # 3. rerun to the end
        proc = subprocess.run(["dvc", "repro", TINY_TARGET], cwd=root, env=repo_env(root), capture_output=True,
                              text=True)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    finally:
        for p in psutil.process_iter():
            try:
                if os.getpgid(p.pid) == repro.pid:
                    p.kill()
            except (ProcessLookupError, psutil.Error):
                pass
    print(f"kill/rerun test (after the shared uninterrupted run): {time.perf_counter() - t0:.1f} s")

    # bit-identical apart from wall-clock fields: training resumed exactly, SfM runs on one thread
    assert without_timings(tiny_metrics(root)) == without_timings(tiny_metrics(tiny_volumetric_run))
    assert temp_leftovers(root) == []
    r = runs(root)
    assert "RUNNING" not in set(r["status"]), r[["tags.stage", "status"]]
    killed = r[r["status"] == "KILLED"]
    assert {"ingest", "train@volumetric"} <= set(killed["tags.stage"]), r[["tags.stage", "status", "tags.pid"]]
    assert killed["tags.killed_reason"].str.contains("is gone").all()
    assert set(r[r["status"] == "FINISHED"]["tags.stage"]) >= {"ingest", "poses", "train@volumetric", TINY_TARGET}
