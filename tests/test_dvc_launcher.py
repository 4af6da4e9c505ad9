"""Issue 14.7: DVC stage commands find the venv's Python both from an activated venv and as `.venv/bin/dvc repro`
with the venv's bin NOT on PATH (where a plain `python` is a system one without reconbench)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, copy_repo
from reconbench.config import load_raw, write_raw

pytestmark = pytest.mark.slow
VENV = Path(sys.prefix)  # the venv these tests run in


def tiny_ingest_repo(tmp_path: Path) -> Path:
    """A repo copy whose active profile ingests one 3-view ring (a few seconds), and a system `python` on PATH."""
    root = copy_repo(tmp_path)
    raw = load_raw(root / "params.yaml")
    raw["profiles"]["launch"] = {"ingest": {"max_image_size": 64, "sources": [
        {"name": "ring", "kind": "synthetic_ring", "options": {"n_views": 3, "width": 32, "height": 24}}]}}
    raw["profile"] = "launch"
    write_raw(raw, root / "params.yaml")
    sysbin = tmp_path / "sysbin"
    sysbin.mkdir()
    (sysbin / "python").symlink_to("/usr/bin/python3")  # a Python without the project's packages
    return root


def bare_env(root: Path, path: str) -> dict[str, str]:
    keep = {k: os.environ[k] for k in ("HOME", "LANG", "TMPDIR") if k in os.environ}
    return keep | {"PATH": path, "PYTHONPATH": str(root / "lib"), "MLFLOW_TRACKING_URI": f"sqlite:///{root / 'mlflow.db'}",
                   "PREFECT_HOME": str(root / ".prefect")}


def test_venv_dvc_repro_without_the_venv_on_path(tmp_path):
    root = tiny_ingest_repo(tmp_path)
    (root / ".venv").symlink_to(VENV)  # what scripts/setup.sh makes: the repo's own .venv
    env = bare_env(root, f"{tmp_path / 'sysbin'}:/usr/bin:/bin")
    proc = subprocess.run([str(root / ".venv" / "bin" / "dvc"), "repro", "ingest"], cwd=root, env=env,
                          capture_output=True, text=True, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "ModuleNotFoundError" not in out and "[ingest] 1 scenes: ring" in out
    assert (root / "data" / "scenes" / "ring" / "scene.json").is_file()


def test_dvc_repro_from_an_activated_venv(tmp_path):
    root = tiny_ingest_repo(tmp_path)  # no .venv in the repo: the activated one is used
    env = bare_env(root, f"{VENV / 'bin'}:{tmp_path / 'sysbin'}:/usr/bin:/bin") | {"VIRTUAL_ENV": str(VENV)}
    proc = subprocess.run(["dvc", "repro", "ingest"], cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert (root / "data" / "scenes" / "ring" / "scene.json").is_file()


def test_launcher_says_how_to_fix_a_missing_python(tmp_path):
    lonely = tmp_path / "repo" / "scripts"
    lonely.mkdir(parents=True)
    (lonely / "python").write_bytes((REPO / "scripts" / "python").read_bytes())
    bin_dir = tmp_path / "bin"  # a PATH with the shell tools but no python
    bin_dir.mkdir()
    for tool in ("dirname",):
        (bin_dir / tool).symlink_to(f"/usr/bin/{tool}")
    proc = subprocess.run(["/bin/sh", str(lonely / "python"), "-c", "print(1)"], env={"PATH": str(bin_dir)},
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 127 and "activate the venv" in proc.stderr and len(proc.stderr.splitlines()) == 1
    proc = subprocess.run(["/bin/sh", str(lonely / "python"), "-c", "import sys; print(sys.prefix)"],
                          env={"PATH": str(bin_dir), "RECONBENCH_PYTHON": sys.executable},
                          capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == sys.prefix
