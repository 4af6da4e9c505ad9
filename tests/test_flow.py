"""The Prefect flow runs DVC stages in graph order, streams logs, fails on a non-zero exit, retries."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import copy_repo, repo_env, shrink_tiny, tiny_metrics, without_timings

pytestmark = pytest.mark.slow

FLOW_SCRIPT = textwrap.dedent("""
    import json, sys
    from reconbench.flows import get_flow
    state = get_flow()(root=sys.argv[1], stages=json.loads(sys.argv[2]) or None, return_state=True)
    print("FLOW_STATE", state.type.value)
    print("FLOW_RESULT", state.result(raise_on_failure=False))
""")


def run_flow(root: Path, env: dict, stages: list[str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", FLOW_SCRIPT, str(root), json.dumps(stages or [])], cwd=root,
                          env=env, capture_output=True, text=True, timeout=1200)


def toy_repo(tmp_path: Path, params_flow: str) -> Path:
    """A minimal DVC repo whose stage `flaky` fails on its first run and succeeds on the second."""
    root = tmp_path / "toy"
    root.mkdir()
    (root / "params.yaml").write_text(f"profile: default\nprofiles: {{default: {{}}}}\nflow: {params_flow}\n")
    (root / "dvc.yaml").write_text(textwrap.dedent("""
        stages:
          first:
            cmd: echo first > a.txt
            outs: [a.txt]
          flaky:
            cmd: if [ ! -f attempted ]; then touch attempted; echo flaky-failed; exit 3; fi; cat a.txt > b.txt
            deps: [a.txt]
            outs: [b.txt]
    """))
    env = repo_env(root)
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    subprocess.run(["dvc", "init", "-q"], cwd=root, check=True, env=env)
    return root


def test_flow_retries_a_failed_stage_once(tmp_path):
    root = toy_repo(tmp_path, "{retries: 1, retry_delay_s: 0}")
    env = repo_env(root) | {"PREFECT_HOME": str(tmp_path / "prefect")}
    proc = run_flow(root, env)
    out = proc.stdout + proc.stderr
    assert "FLOW_STATE COMPLETED" in out, out[-3000:]
    assert "flaky-failed" in out  # the stage's own log was streamed
    assert (root / "b.txt").read_text().strip() == "first"


def test_flow_fails_on_nonzero_exit_without_retries(tmp_path):
    root = toy_repo(tmp_path, "{retries: 0, retry_delay_s: 0}")
    env = repo_env(root) | {"PREFECT_HOME": str(tmp_path / "prefect")}
    proc = run_flow(root, env)
    out = proc.stdout + proc.stderr
    assert "FLOW_STATE FAILED" in out, out[-3000:]
    assert "DVC stage 'flaky' failed with exit code" in out and "flaky-failed" in out
    assert not (root / "b.txt").exists()


# One family's chain of the tiny pipeline (the whole tiny pipeline runs once, in tests/test_pipeline_e2e.py)
FLOW_STAGES = ["ingest", "poses", "dataset@volumetric", "train@volumetric", "evaluate@volumetric"]


def test_flow_runs_one_family_of_the_tiny_pipeline_as_dvc_does(tiny_volumetric_run, tmp_path):
    """The flow runs the stages it is given in graph order (listed here out of order), each as its DVC
    stage: the metrics equal those of the session's `dvc repro evaluate@volumetric` (conftest, shared with
    the crash test) but for wall-clock fields, and every stage has its MLflow run under the flow's id."""
    root = copy_repo(tmp_path)
    shrink_tiny(root, ["volumetric"])
    env = repo_env(root) | {"PREFECT_HOME": str(tmp_path / "prefect"), "RECONBENCH_PIPELINE_ID": "flow-test"}
    proc = run_flow(root, env, stages=list(reversed(FLOW_STAGES)))
    out = proc.stdout + proc.stderr
    assert "FLOW_STATE COMPLETED" in out, out[-5000:]
    order = [line.split("[")[1].split("]")[0] for line in out.splitlines() if "Running stage" in line and "[" in line]
    assert order == FLOW_STAGES, order
    assert without_timings(tiny_metrics(root)) == without_timings(tiny_metrics(tiny_volumetric_run))
    import mlflow

    mlflow.set_tracking_uri(env["MLFLOW_TRACKING_URI"])
    runs = mlflow.search_runs(experiment_names=["reconbench"], filter_string="tags.pipeline_id = 'flow-test'")
    assert set(FLOW_STAGES) <= set(runs["tags.stage"]), sorted(set(runs["tags.stage"]))
