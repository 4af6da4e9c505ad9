"""Prefect orchestration of the DVC pipeline. Prefect calls DVC, never around it.

`pipeline_flow` runs every DVC stage as a Prefect task, one at a time in graph order
(`dvc repro -s <stage>`: DVC alone decides whether the stage is stale; it holds a repo lock, so
stages run sequentially), streams each stage's output into the Prefect log, fails on a non-zero
exit, and retries a failed stage `flow.retries` times. `serve()` serves it as a deployment on a cron
schedule (`flow.cron` in params.yaml).
"""

from __future__ import annotations

import os
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

from reconbench.config import REPO_ROOT, from_dict, load_raw, resolve


@dataclass
class FlowConfig:
    retries: int = 1
    retry_delay_s: int = 10
    cron: str = "0 3 * * *"
    deployment: str = "reconbench-nightly"


def flow_config(root: Path = REPO_ROOT) -> FlowConfig:
    return from_dict(FlowConfig, resolve(load_raw(root / "params.yaml")).get("flow", {}), "flow")


def stage_order(root: Path = REPO_ROOT) -> list[str]:
    """DVC stage names (e.g. "train@mvs") in an order where every stage follows its dependencies."""
    import networkx as nx
    from dvc.repo import Repo

    with Repo(str(root)) as repo:
        graph = repo.index.graph  # edges point from a stage to the stages it depends on
        order = list(reversed(list(nx.topological_sort(graph))))
        return [s.addressing for s in order if s.addressing not in ("dvc.yaml",) and not s.is_data_source]


def dvc_bin() -> str:
    cand = Path(sys.executable).with_name("dvc")
    return str(cand) if cand.exists() else "dvc"


def run_dvc_stage(stage: str, root: Path, pipeline_id: str, echo=print) -> None:
    """`dvc repro -s <stage>` with its output streamed line by line; raises on a non-zero exit."""
    env = dict(os.environ, RECONBENCH_PIPELINE_ID=pipeline_id)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    from reconbench.procs import run_group

    def emit(line: str) -> None:
        if line.strip():
            echo(f"[{stage}] {line.rstrip()}")

    # own process group: SIGTERM/SIGINT of the flow reach dvc and its stage, and this returns only once they
    # have stopped (then raises procs.Interrupted, which Prefect does not retry)
    rc = run_group([dvc_bin(), "repro", "-s", stage], cwd=root, env=env, on_line=emit)
    if rc != 0:
        raise RuntimeError(f"DVC stage {stage!r} failed with exit code {rc}; see its log above")


def _make_flow():
    from prefect import flow, get_run_logger, task

    @task(name="dvc-stage", task_run_name="{stage}")
    def dvc_stage(stage: str, root: str, pipeline_id: str) -> str:
        logger = get_run_logger()
        run_dvc_stage(stage, Path(root), pipeline_id, echo=logger.info)
        return stage

    @flow(name="reconbench-pipeline", log_prints=True)
    def pipeline_flow(root: str = str(REPO_ROOT), stages: list[str] | None = None) -> list[str]:
        """Run the DVC pipeline stage by stage in graph order."""
        cfg = flow_config(Path(root))
        pid = os.environ.get("RECONBENCH_PIPELINE_ID") or f"prefect-{uuid.uuid4().hex[:12]}"
        order = stage_order(Path(root))
        if stages:
            unknown = sorted(set(stages) - set(order))
            if unknown:
                raise ValueError(f"unknown stage(s) {unknown}; stages: {order}")
            order = [s for s in order if s in stages]
        done = []
        task_fn = dvc_stage.with_options(retries=cfg.retries, retry_delay_seconds=cfg.retry_delay_s)
        for st in order:
            done.append(task_fn(st, root, pid))
        return done

    return pipeline_flow


_FLOW = None


def get_flow():
    """The Prefect flow object (built lazily so importing this module does not import Prefect)."""
    global _FLOW
    if _FLOW is None:
        _FLOW = _make_flow()
    return _FLOW


def serve(root: Path = REPO_ROOT, cron: str | None = None) -> None:
    """Serve the flow as a deployment on a cron schedule (blocks; Ctrl-C to stop)."""
    cfg = flow_config(root)
    get_flow().serve(name=cfg.deployment, cron=cron or cfg.cron, parameters={"root": str(root)})
